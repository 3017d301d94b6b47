# Parameters of record (every one, with its default; `ros2 run lpv_recorder record --help`).
# ros2 run lpv_recorder record --ros-args --params-file <prefix>/share/lpv_recorder/config/record.yaml
# Add what differs after the file, e.g. `-p output:=run.bag -p topics:=[/rho,/clock]`.
/**:
  ros__parameters:
    output: ""
    topics: [""]
    num_followers: -1
    chunk_size: 262144
    flush_period: 0.2
    max_bagfile_duration: 60.0
    drain_time: 0.3
    drain_max: 10.0
    ready_file: ""
    counts_file: ""
    executor: waitset

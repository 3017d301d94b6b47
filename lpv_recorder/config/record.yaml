# Parameters of the recorder (every one, with its default; `ros2 run lpv_bringup record --help`),
# but `topics` (a string array, unset: the network's topics; add e.g. topics:=[/rho,/clock]).
/**:
  ros__parameters:
    output: ""
    num_followers: -1
    chunk_size: 262144
    flush_period: 0.2
    max_bagfile_duration: 60.0
    drain_time: 0.3
    drain_max: 10.0
    ready_file: ""
    counts_file: ""
    executor: waitset

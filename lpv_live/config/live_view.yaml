# Parameters of live_view (every one, with its default; `ros2 run lpv_live live_view --help`).
# ros2 run lpv_live live_view --ros-args --params-file <prefix>/share/lpv_live/config/live_view.yaml
# Add what differs after the file, e.g. `-p port:=8765 -p host:=0.0.0.0`.
/**:
  ros__parameters:
    port: 8765
    host: 127.0.0.1
    topics: ["*"]
    num_followers: -1
    scenario: ""
    timing: lockstep
    period: 0.0
    horizon: 0.0
    uncertainty: ""
    seed: 0
    reference: true
    queue_bytes: 1048576
    backlog: 65536
    ready_file: ""
    summary_file: ""

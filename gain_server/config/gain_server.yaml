# Parameters of gain_server (every one, with its default; `ros2 run gain_server gain_server --help`).
# ros2 run gain_server gain_server --ros-args --params-file <prefix>/share/gain_server/config/gain_server.yaml
# Add what differs after the file, e.g. `-p schedule_file:=out/paper/schedule.json`.
/**:
  ros__parameters:
    schedule_file: ""
    scenario: ""
    mode: interpolated
    expected_hash: ""
    executor: waitset
    key_file: ""
    limits: ""
    allow_unproven_gains: false
    autostart: true

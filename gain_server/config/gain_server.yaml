# Parameters of gain_server (every one, with its default; `ros2 run gain_server gain_server --help`).
# Add what differs after the file, e.g. `-p schedule_file:=out/paper/schedule.json` (the
# README's line); the proof is checked against `scenario` if set, else the one it carries.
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

# Parameters of gain_server (every one, with its default; `ros2 run gain_server gain_server --help`).
# With `scenario` set the schedule's proof is checked against it before it is published.
/**:
  ros__parameters:
    schedule_file: out/paper/schedule.json
    scenario: paper_example
    mode: interpolated
    expected_hash: ""
    executor: waitset
    key_file: ""
    limits: ""
    allow_unproven_gains: false

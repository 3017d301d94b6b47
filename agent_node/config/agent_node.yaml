# Parameters of agent_node (every one, with its default; `ros2 run agent_node agent_node --help`).
# agent_id is per follower: add `-p agent_id:=I` after the file.
/**:
  ros__parameters:
    agent_id: 0
    mode: interpolated
    expected_hash: ""
    expected_digest: ""
    key_file: ""
    report_file: ""
    executor: waitset
    allow_unproven_gains: false

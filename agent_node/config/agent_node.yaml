# Parameters of agent_node (every one, with its default; `ros2 run agent_node agent_node --help`).
# ros2 run agent_node agent_node --ros-args --params-file <prefix>/share/agent_node/config/agent_node.yaml
# Add what differs after the file, e.g. `-p agent_id:=3`.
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
    autostart: true

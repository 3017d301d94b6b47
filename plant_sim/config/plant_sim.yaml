# Parameters of plant_sim (every one, with its default; `ros2 run plant_sim plant_sim --help`).
# ros2 run plant_sim plant_sim --ros-args --params-file <prefix>/share/plant_sim/config/plant_sim.yaml
# Add what differs after the file, e.g. `-p result_file:=out/plant.json -p exit_on_done:=true`.
/**:
  ros__parameters:
    scenario: paper_example
    timing: lockstep
    period: 0.0
    horizon: 0.0
    uncertainty: ""
    seed: 0
    timeout: 5.0
    start_when_matched: true
    expected_readers: [""]
    start_timeout: 0.0
    discovery_wait: 4.0
    result_file: ""
    start_file: ""
    ready_file: ""
    exit_on_done: false
    executor: waitset
    autostart: true

# Parameters of the live network for the paper's example (node: ros__parameters: form).
gain_server:
  ros__parameters:
    scenario: paper_example
    mode: interpolated
plant_sim:
  ros__parameters:
    scenario: paper_example
    timing: lockstep
    period: 0.005
    timeout: 5.0

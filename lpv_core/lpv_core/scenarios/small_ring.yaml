# A small example that designs, simulates and runs live in seconds: the paper's agents
# (m = 3 kg, kbar(rho) = 2.4 - 1.4 rho, springs and dampers 0.1) on a ring of 5 masses,
# leader 0 and followers 1..4, communication chain 1 -> 2 -> 3 -> 4 pinned at 1,
# rho(t) = cos(t), random springs in [0, 1] redrawn every second, a 6 s horizon.
name: small_ring
description: Four followers on a ring, chain 1 -> 4 pinned at 1, random springs (seconds)
followers: 4
msd:
  mass: 3.0              # m [kg]
  kbar: [2.4, -1.4]      # kbar(rho) = 2.4 - 1.4 rho [N/m]
  spring: 0.1            # k_{i,1} [N/m]
  damper: 0.1            # k_{i,2} [N/(m/s)]
  springs: ring          # i-1 - i for i = 1..4 and 4 - 0
communication:
  edges: [[1, 2], [2, 3], [3, 4]]
  pinned: [1]
gamma: [-1.0, 1.0]
rho: {type: cos, amplitude: 1.0, omega: 1.0}
uncertainty: {class: unit_interval, model: random, hold: 1.0, seed: 7, per: spring}
cost:
  Q: [[10.0, 0.0], [0.0, 100.0]]
  R: [[0.001]]
initial_states:          # [alpha_i [m], alpha_i_dot [m/s]], leader first
  - [0.5, 0.0]
  - [0.4, 0.0]
  - [0.2, 0.1]
  - [0.3, 0.0]
  - [0.0, 0.3]
design:
  points: [-1.0, -0.3333333333333333, 0.3333333333333333, 1.0]
simulation:
  horizon: 6.0           # J over [0, 6] s
  period: 0.005          # control period h [s]
  headway: 1.0           # delta_x = 1 m in alpha_i - alpha_{i-1} + delta_x

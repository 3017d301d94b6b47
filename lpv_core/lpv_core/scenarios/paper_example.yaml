# Section 4 of Cheng & Ugrinovskii: 21 masses (leader 0, followers 1..20) on a ring of
# springs/dampers, each mass tied to the wall by kbar(rho) = 2.4 - 1.4 rho, rho(t) = cos t.
name: paper_example
description: Coupled mass-spring-damper ring of Section 4 (Figs. 2-9, Table 1)
followers: 20
msd:
  mass: 3.0              # m [kg]
  kbar: [2.4, -1.4]      # kbar(rho) = 2.4 - 1.4 rho [N/m]
  spring: 0.1            # k_{i,1} [N/m]
  damper: 0.1            # k_{i,2} [N/(m/s)]
  springs: ring          # k_{i,*} between masses i-1 and i, k_{0,*} between 20 and 0
                         # (decision: the ring closes 20-0, docs/reproduction.md)
communication:
  # Fig. 'control graph': the dashed segments elide nodes, read as the directed chain
  # 1 -> 2 -> ... -> 20 (errata 10, docs/reproduction.md).
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 11], [11, 12], [12, 13], [13, 14], [14, 15], [15, 16], [16, 17], [17, 18], [18, 19], [19, 20]]
  pinned: [1, 8, 12, 15] # agents observing the leader (g_i = 1)
gamma: [-1.0, 1.0]
rho: {type: cos, amplitude: 1.0, omega: 1.0}
uncertainty:
  class: unit_interval   # Delta_ij in [0, 1], physical springs (errata 11)
  model: nominal         # Delta = 1: k_{i,1} = k_{i,2} = 0.1 as simulated in the paper
  per: spring            # Delta_ij = Delta_ji
cost:
  Q: [[10.0, 0.0], [0.0, 100.0]]
  R: [[0.001]]
initial_states:          # Table 1, [alpha_i [m], alpha_i_dot [m/s]]
  - [0.5, 0]   # x_0(0)
  - [0.45, 0]   # x_1(0)
  - [0.4, 0]   # x_2(0)
  - [0.3, 0]   # x_3(0)
  - [0.2, 0]   # x_4(0)
  - [0.15, 0]   # x_5(0)
  - [0.25, 0]   # x_6(0)
  - [0.35, 0]   # x_7(0)
  - [0.45, 0]   # x_8(0)
  - [0.55, 0]   # x_9(0)
  - [0.65, 0]   # x_10(0)
  - [0.55, 0]   # x_11(0)
  - [0.45, 0]   # x_12(0)
  - [0.35, 0]   # x_13(0)
  - [0.45, 0]   # x_14(0)
  - [0.5, 0]   # x_15(0)
  - [0.4, 0]   # x_16(0)
  - [0.3, 0.1]   # x_17(0)
  - [0.2, 0.2]   # x_18(0)
  - [0.1, 0.3]   # x_19(0)
  - [0, 0.4]   # x_20(0)
design:
  points: [-1.0, -0.3333333333333333, 0.3333333333333333, 1.0]
  beta: auto             # 0.3111 = ||A(rho) - A(rho_s)|| over the full spacing (errata 8)
  objective: bound       # minimise the Theorem 1 bound (errata 4)
simulation:
  horizon: 12.0          # J over [0, 12] s (errata 12)
  period: 0.005          # control period h [s] of the sampled/live loop
  headway: 1.0           # delta_x = 1 m in alpha_i - alpha_{i-1} + delta_x (h is the period)

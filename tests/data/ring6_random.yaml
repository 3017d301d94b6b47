# Six followers on a ring of springs, communication ring 1 -> 2 -> ... -> 6 -> 1 pinned at
# 1 and 4, random springs, unit weights Q = I, R = 1: the default design (4 points, corners
# auto) solves Theorem 1 everywhere but gives no Theorem 2 guarantee (q >> 1);
# `lpv synth --try-harder` finds one (tests/test_try_harder.py).
name: ring6_random
description: Six masses on a ring, pinned 1 and 4, random springs (no guarantee by default)
followers: 6
msd:
  mass: 3.0
  kbar: [2.4, -1.4]
  spring: 0.1
  damper: 0.1
  springs: ring
communication:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]
  pinned: [1, 4]
gamma: [-1.0, 1.0]
rho: {type: cos, amplitude: 1.0, omega: 1.0}
uncertainty: {class: unit_interval, model: random, hold: 0.5, seed: 1, per: spring}
cost:
  Q: [[1.0, 0.0], [0.0, 1.0]]
  R: [[1.0]]
initial_states:
  - [0.5, 0]
  - [0.45, 0]
  - [0.4, 0]
  - [0.3, 0]
  - [0.2, 0]
  - [0.15, 0]
  - [0.25, 0]
simulation: {horizon: 6.0}

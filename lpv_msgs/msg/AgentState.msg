# State x_i(t_k) of one agent at one control step.
# Published by the plant on `agent_<id>/state`.

# Simulation time t_k at which the state is sampled (sim time, see /clock).
builtin_interfaces/Time stamp

# Agent index: 0 is the leader, 1..N are the followers.
uint32 id

# State vector x_i, length n; units per scenario, e.g. [m, m/s] for position and
# velocity of a mass-spring-damper agent.
float64[] x

# Control step index k of this sample.
uint64 step

# Control input u_i computed by follower i.
# Published by the agent on `agent_<id>/control`, read by the plant.

# Time at which u was computed (sim time, see /clock).
builtin_interfaces/Time stamp

# Follower index, 1..N.
uint32 id

# Control input vector u_i, length p; units per scenario, e.g. [N] for a force.
float64[] u

# Control step index k that u is meant for (held by the plant over [t_k, t_k + h]).
uint64 step

# Stamp of the newest state message used to compute u; stamp - state_stamp is the
# sensing-to-actuation latency.
builtin_interfaces/Time state_stamp

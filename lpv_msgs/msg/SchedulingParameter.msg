# Scheduling parameter rho(t) of the LPV model at one control step.
# Published by the plant on `rho`, read by every follower.

# Simulation time t_k at which rho and rho_dot are sampled (sim time, see /clock).
builtin_interfaces/Time stamp

# Scheduling parameter rho(t_k), dimensionless, within [rho_min, rho_max] of the schedule.
float64 rho

# Rate of change d rho/dt at t_k, in 1/s.
float64 rho_dot

# Control step index k (t_k = t_0 + k*h); pairs rho with the states of the same step.
uint64 step

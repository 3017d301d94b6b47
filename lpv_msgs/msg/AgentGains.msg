# Gain table and communication data of one follower; an element of GainSchedule.agents.

# Follower index, 1..N.
uint32 id

# Communication in-neighbours S^c_i: ids of the followers whose states agent i reads
# (followers only; the leader is covered by `pinned`).
uint32[] neighbors

# Pinning gain g_i: true if agent i reads the leader's state (g_i = 1).
bool pinned

# vartheta_i, the graph-dependent scalar of agent i used in the gain
# K_i(rho) = -(vartheta_i sigma)^-1 R^-1 B1' Y(rho)^-1; dimensionless.
float64 vartheta

# Grid of rho values on which K_i is sampled, non-decreasing, dimensionless. It contains
# every design and corner point. A value may appear twice: see `gains`.
float64[] rho_grid

# K_i sampled on rho_grid: for grid point k, the p*n matrix K_i(rho_grid[k]) row-major at
# gains[k*p*n : (k+1)*p*n]; units of u per unit of x. Between grid points K_i is linearly
# interpolated. At a repeated grid point the later entry applies for rho >= that point and
# the earlier one for rho below it, which encodes the jumps of a switching schedule exactly.
float64[] gains

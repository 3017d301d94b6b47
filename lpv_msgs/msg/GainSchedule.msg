# The complete gain schedule of a scenario. Published latched (reliable, transient_local,
# depth 1) by the gain server on `gain_schedule`; every follower takes its own entry.

# Time at which the schedule was synthesized or loaded.
builtin_interfaces/Time stamp

# Scenario name, e.g. "paper_example".
string scenario

# SHA-256 of the scenario content the schedule was computed from, lowercase hex
# (64 characters); agents and plant check it against their own scenario.
string scenario_hash

# State dimension n of every agent.
uint32 n

# Input dimension p of every agent.
uint32 p

# Number of followers N (agent ids 1..N; id 0 is the leader).
uint32 num_followers

# Range [rho_min, rho_max] of the scheduling parameter the schedule covers, dimensionless.
float64 rho_min
float64 rho_max

# Design points of rho at which the LMIs were solved, ascending, dimensionless.
float64[] design_points

# Corner points of rho, ascending, dimensionless: the ends underline rho_{s+1} and
# bar rho_s of the overlap between neighbouring design points rho_s < rho_{s+1}
# (rho_s < underline rho_{s+1} < bar rho_s < rho_{s+1}).
float64[] corner_points

# 'interpolated' (K_i blended between design gains across the corner intervals, Lemma 1)
# or 'switching' (K_i piecewise constant, a design gain per region, jumps encoded in the
# tables by repeated grid points).
string mode

# Certified admissible rate: the closed loop is guaranteed for |d rho/dt| <= rho_dot_max,
# in 1/s. NaN if no rate is certified.
float64 rho_dot_max

# Guaranteed upper bound of the consensus performance cost certified by Theorem 2
# (units of the scenario's quadratic cost in Q, R); NaN if there is no guarantee.
float64 performance_bound

# Largest relative error of linearly interpolating the tables in `agents` against the
# exact K_i(rho), max over agents and rho of ||K_table - K_exact|| / ||K_exact||.
float64 table_rel_error

# One entry per follower, in ascending id order.
AgentGains[] agents

# sha256 (lowercase hex) of this message's content (every field above except stamp, and
# every entry of `agents`), computed by lpv_core.integrity.wire_digest; agents recompute
# it and refuse a schedule whose digest does not match.
string digest

# HMAC-SHA256 (lowercase hex) of `digest` under the shared key of `lpv synth --key`;
# empty if the schedule is not signed. Agents holding the key accept only signed
# schedules whose signature matches.
string signature

# The scenario the gains were designed for and their proof (Theorem 1's LMI decision
# vectors at every design point), canonical JSON of format "lpv-proof/1"
# (lpv_core.proof.wire_proof); empty if the schedule carries none. Agents check the
# fields above against it (lpv_core.proof.verify_wire_proof) before they act on a gain.
# Not covered by `digest`: it is checked against what the digest covers.
string proof

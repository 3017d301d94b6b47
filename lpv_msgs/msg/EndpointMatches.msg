# One node's own ends of the run's topics, from its DDS matched counts (no graph search).
# Published latched on `_matched` whenever it changes (reliable, transient_local, depth 1):
# a plant started by hand waits on it before step 0 for what it cannot see from its side,
# the recorder's readers and the agents' control writers (plant_sim.readiness).

# The reporting node's name (an agent group: its hub, _agents_<lo>_<hi>).
string node
# Topics (relative names) whose reader of this node has matched a writer.
string[] reading
# The followers whose control writers this node holds (none: it writes no control).
uint32[] followers
# The fewest readers any of those control writers has matched.
uint32 control_readers_min

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Before step 0: check every reader and writer the graph implies is matched, by name.

Agent i must read its own state, x_j for j in S^c_i, x_0 if pinned, and rho; every node
of ``expected_readers`` (e.g. the recorder) must read every state topic and rho; every
control topic must have agent_i as a writer.  Another reader (a hand-started recorder)
never stands in for a missing agent.  A node of ``JOIN_WHEN_PRESENT`` (the recorder) that
is in the graph before step 0 joins ``expected_readers`` by itself: a recorder started
before a hand-run network records it from step 0 with no parameter.  The plant sees only
its own side of each match, so for a recorder (:data:`REPORTED_READERS`) step 0 also
waits for the other sides, from the reports on ``_matched`` (:mod:`lpv_ros.matches`): the
recorder's readers of every state topic, rho and every control topic have matched their
writers, and every follower's control writer has matched the plant and the recorder.
Measured without this (README's hand-run network, recorder first, about half the runs):
the bag missed steps 0 to 460-880, or the controls of 270-940 steps.  When the network is
ready, the plant says so in a file (:func:`write_ready_file`), the signal the runner waits
for.  Before and during the
run, :class:`plant_sim.foreign.ForeignWatch` (importable from here too) looks for writers
on the run's per-step topics that are not the run's: another network on the same ROS
domain.
"""

from __future__ import annotations

import time
from pathlib import Path

from lpv_core.jsondata import write_json_atomic
from lpv_core.scenario import Scenario
from lpv_ros.topics import (
    RECORDER_NODE,
    RHO,
    agent_node_name,
    control_topic,
    readers_by_agent,
    state_topic,
)

# the foreign-writer watch, importable from here as before
from .foreign import STATE_TOPICS_PER_CHECK, Foreign, ForeignWatch, unknown_name

__all__ = ["NetworkGate", "ForeignWatch", "Foreign", "needed_readers", "write_ready_file",
           "JOIN_WHEN_PRESENT", "REPORTED_READERS", "DISCOVERY_WAIT", "STATE_TOPICS_PER_CHECK"]

#: Node names that, once in the plant's graph (same namespace) before step 0, must read
#: every state topic and rho like ``expected_readers``: a recorder started first.
JOIN_WHEN_PRESENT = frozenset({RECORDER_NODE})
#: Seconds a plant started by hand waits from its start before step 0, so that a node of
#: :data:`JOIN_WHEN_PRESENT` that was up before it is in its graph: a participant learns of
#: one already there at that one's next announcement (Fast DDS's default period 3 s,
#: measured up to 3.3 s on a loaded host; lpv_ros's profile 0.5 s).  Measured without
#: it: the README's plant was ready 1 s after its start and saw the recorder 2 s later.
#: The plant's parameter ``discovery_wait``; ``lpv run`` knows whom it started (none).
DISCOVERY_WAIT = 4.0
#: Readers whose own side of their matches step 0 waits for, from their reports on
#: ``_matched`` (:class:`lpv_ros.matches.MatchBoard`); each also reads every control, so
#: every follower's control writer must have matched the plant and each of them.
REPORTED_READERS = frozenset({RECORDER_NODE})


def needed_readers(sc: Scenario, extra: set[str]) -> tuple[list[set[str]], set[str]]:
    """Node names that must read each state topic x_0..x_N, and those that must read rho."""
    readers: list[set[str]] = [{agent_node_name(i) for i in sc.pinned}]
    readers += [{agent_node_name(i)} for i in range(1, sc.N + 1)]
    for j, i in sc.comm_edges:
        readers[j].add(agent_node_name(i))
    rho = {agent_node_name(i) for i in range(1, sc.N + 1)} | extra
    return [r | extra for r in readers], rho


def _names(ids) -> str:
    return ", ".join(f"agent_{i}" for i in ids)


class NetworkGate:
    """What the plant's network still lacks before step 0, from the node's ROS graph.

    A look at the graph by topic (the readers or writers of one topic, with their node
    names) costs time in the number of endpoints of the whole graph (rmw's graph cache
    is searched entity by entity): one per topic at every poll is quadratic in N (at
    N = 1000, 2000 looks at some 6000 endpoints every 50 ms kept the plant's core busy
    while the agents started on the same cores).  So each endpoint's matched count (the
    plant's own writer or reader: no graph search) is read at every poll, and its
    topic's graph is looked at again only when that count changed since the last look,
    or when that look did not settle it (a reader discovered but not matched yet, or
    its node's name not known yet) while its matched count is enough for it to be ready.
    A poll of a network that is complete and unchanged costs 2N + 2 matched counts.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (its graph queries and namespace are used).
    state_pubs, rho_pub, control_subs
        The plant's writers of x_0..x_N and rho, and its readers of u_1..u_N (index 1..N).
    sc : Scenario
    extra : set of str
        Node names that must read every state topic and rho besides the agents.
    join : set of str, optional
        Node names that join ``extra`` once the graph shows them (default
        :data:`JOIN_WHEN_PRESENT`): checked at every poll until they have joined.
    board : lpv_ros.matches.MatchBoard, optional
        The reports on ``_matched``; default: the gate subscribes (on ``node``) once a
        node of :data:`REPORTED_READERS` is among the readers it waits for.
    discovery_wait : float, optional
        Seconds from the gate's creation during which a node of ``join`` not seen yet may
        still be up (:data:`DISCOVERY_WAIT`); 0: none.
    clock : callable, optional
        Monotonic seconds (``time.monotonic``).
    """

    def __init__(self, node, state_pubs: list, rho_pub, control_subs: list, sc: Scenario,
                 extra: set[str], join: frozenset[str] = JOIN_WHEN_PRESENT,
                 board=None, discovery_wait: float = 0.0, clock=time.monotonic) -> None:
        self.node, self.state_pubs, self.rho_pub = node, state_pubs, rho_pub
        self.board = board
        self.clock = clock
        self.discovered_by = clock() + max(0.0, discovery_wait)
        #: the topics a reported reader must have matched: x_0..x_N, rho, u_1..u_N
        self.reported_topics = frozenset(
            [state_topic(i) for i in range(sc.N + 1)] + [RHO]
            + [control_topic(i) for i in range(1, sc.N + 1)])
        self.control_subs, self.N, self.sc = control_subs, sc.N, sc
        self.extra = set(extra)
        self._join = set(join) - self.extra
        self.readers_needed, self.rho_readers_needed = needed_readers(sc, self.extra)
        #: endpoint -> (matched count, node names or None: not settled) of its last look
        self._seen: dict[object, tuple[int, frozenset[str] | None]] = {}
        #: looks at the graph so far (each one a search of the whole graph)
        self.graph_looks = 0

    def _names(self, endpoint, count: int, infos_of, all_matched: bool = True,
               enough: bool = True) -> frozenset[str] | None:
        """Node names at the other end of ``endpoint`` (None: not settled yet).

        ``count`` is its matched count now; ``infos_of(topic)`` the graph's endpoints of
        the topic's other side.  Settled: the graph shows every matched endpoint (it may
        learn of one after DDS matched it) with its node's name and, with
        ``all_matched``, every endpoint the graph shows is matched.  A look that did not
        settle it is made again at the next call, unless ``enough`` is False (too few
        matched for the endpoint to be ready: only a new count is looked at).
        """
        seen = self._seen.get(endpoint)
        if seen is not None and seen[0] == count and (seen[1] is not None or not enough):
            return seen[1]
        self.graph_looks += 1
        ns = self.node.get_namespace()
        infos = [i for i in infos_of(endpoint.topic_name) if i.node_namespace == ns]
        if len(infos) < count or (all_matched and count < len(infos)) or \
                any(unknown_name(i) for i in infos):
            self._seen[endpoint] = (count, None)  # graph and matching disagree yet
            return None
        names = frozenset(name for i in infos for name in readers_by_agent(i.node_name))
        self._seen[endpoint] = (count, names)
        return names

    def _least(self, need: set[str]) -> int:
        """The fewest matched readers that can hold the node names ``need``.

        Every name of ``extra`` is a node of its own; the agents' names may all be one
        hub's.  Below it the topic is not ready whatever the graph says: no look.
        """
        extra = len(need & self.extra)
        return extra + (len(need) > extra)

    def _readers(self, pub, need: set[str]) -> frozenset[str]:
        """Agent (and other) node names reading ``pub``'s topic, if all are matched.

        A reader counts by its node name (the hidden hub ``_agents_<lo>_<hi>`` for its
        agents), and only once this writer has matched as many subscriptions as the ROS
        graph shows (discovered is not yet matched: a message published then would be
        lost to it).  With fewer matched readers than ``need`` takes (:meth:`_least`)
        the topic is not ready whatever the graph shows: it is looked at once per count
        (the names it shows say what is missing), not at every poll.
        """
        count = pub.get_subscription_count()
        names = self._names(pub, count, self.node.get_subscriptions_info_by_topic,
                            enough=count >= self._least(need))
        return frozenset() if names is None else names

    def _writes(self, i: int) -> bool:
        """Whether agent_i is a matched writer of ``agent_<i>/control`` (by node name)."""
        sub = self.control_subs[i]
        count = sub.get_publisher_count()
        if count < 1:
            return False
        # as before: a writer in the graph need not be matched yet (the name decides)
        names = self._names(sub, count, self.node.get_publishers_info_by_topic,
                            all_matched=False)
        return names is not None and agent_node_name(i) in names

    def _join_present(self) -> None:
        """Readers of :data:`JOIN_WHEN_PRESENT` in the graph join the needed readers."""
        names_of = getattr(self.node, "get_node_names_and_namespaces", None)
        if not self._join or names_of is None:
            return
        ns = self.node.get_namespace()
        present = {name for name, space in names_of() if space == ns} & self._join
        if not present:
            return
        self._join -= present
        self.extra |= present
        self.readers_needed, self.rho_readers_needed = needed_readers(self.sc, self.extra)
        log = getattr(self.node, "get_logger", None)
        if log is not None:
            log().info(f"{', '.join(sorted(present))} in the graph: step 0 waits until it "
                       "reads every state topic and rho (it records the run from step 0)")

    def gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready)."""
        self._join_present()
        gaps = []
        for i, (pub, need) in enumerate(zip(self.state_pubs, self.readers_needed)):
            missing = need - self._readers(pub, need)
            if missing:
                gaps.append(f"agent_{i}/state lacks {', '.join(sorted(missing))}")
        missing = self.rho_readers_needed - self._readers(self.rho_pub,
                                                          self.rho_readers_needed)
        if missing:
            gaps.append(f"rho lacks {len(missing)} readers ({', '.join(sorted(missing)[:4])}"
                        f"{', ...' if len(missing) > 4 else ''})")
        silent = [i for i in range(1, self.N + 1) if not self._writes(i)]
        if silent:
            gaps.append(f"no control writer from {_names(silent)}")
        return gaps + self._reported_gaps() + self._discovery_gaps()

    def _discovery_gaps(self) -> list[str]:
        """The discovery window, while a node of ``join`` may be up and not seen yet."""
        left = self.discovered_by - self.clock()
        if not self._join or left <= 0:
            return []
        return [f"{left:.1f} s of the discovery window left (a {', '.join(sorted(self._join))}"
                " started before the plant is seen within it)"]

    def _reported_gaps(self) -> list[str]:
        """What the reported readers' own sides lack, from their reports on ``_matched``."""
        readers = sorted(self.extra & REPORTED_READERS)
        if not readers:
            return []
        if self.board is None:
            from lpv_ros.matches import MatchBoard  # rclpy: only for a real node

            self.board = MatchBoard(self.node, reporters=self.N + 8)  # each follower alone
        gaps = []
        for name in readers:
            report = self.board.reports.get(name)
            if report is None:
                gaps.append(f"no report from {name} yet of what its readers matched")
                continue
            lack = sorted(self.reported_topics - report.reading)
            if lack:
                more = ", ..." if len(lack) > 4 else ""
                gaps.append(f"{name}'s readers of {len(lack)} topics have not matched their "
                            f"writers yet ({', '.join(lack[:4])}{more})")
        need = 1 + len(readers)  # the plant and each reported reader
        have = self.board.control_readers()
        unknown = [i for i in range(1, self.N + 1) if i not in have]
        low = [i for i in range(1, self.N + 1) if i in have and have[i] < need]
        if unknown:
            more = ", ..." if len(unknown) > 4 else ""
            gaps.append(f"no report yet from the process of {_names(unknown[:4])}{more} of "
                        "what its control writers matched")
        if low:
            more = ", ..." if len(low) > 4 else ""
            gaps.append(f"the control writers of {_names(low[:4])}{more} have matched "
                        f"{min(have[i] for i in low)} of {need} readers (the plant, "
                        f"{', '.join(readers)})")
        return gaps


def write_ready_file(path: str | Path, timing: str, steps: int) -> None:
    """Write the ready file atomically (:func:`lpv_core.jsondata.write_json_atomic`).

    Its content is one JSON object ``{"ready": true, "wall_time": ..., "timing": ...,
    "steps": ...}``; a reader never sees a partial file.
    """
    write_json_atomic(path, {"ready": True, "wall_time": time.time(), "timing": timing,
                             "steps": steps})

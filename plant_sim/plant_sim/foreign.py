# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Writers on the run's per-step topics that are not the run's: another network on the domain.

Before step 0, at a look every second during the run and at its end, the plant looks at
the writers of its topics (:class:`ForeignWatch`); a foreign one ends the run 'failed'
(docs/faults.md).  No rclpy here: the node's graph queries are called on the node given.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

from lpv_ros.topics import agent_node_name

__all__ = ["ForeignWatch", "Foreign", "participant", "unknown_name", "STATE_TOPICS_PER_CHECK"]

#: State topics a foreign-writer check looks at (in turn: all of them every
#: ceil((N + 1) / this) checks), besides rho and clock at every check.
STATE_TOPICS_PER_CHECK = 64


def participant(gid) -> str:
    """The RTPS participant of an endpoint gid: its GUID prefix (12 bytes), in hex."""
    return bytes(gid)[:12].hex()


@dataclass(frozen=True)
class Foreign:
    """A writer on one of the run's topics that is not the run's."""

    topic: str
    node: str  # namespace/name
    participant: str  # GUID prefix, hex

    def words(self) -> str:
        """``NODE (participant P) publishes TOPIC``."""
        return f"{self.node} (participant {self.participant}) publishes {self.topic}"


class ForeignWatch:
    """Writers on the run's per-step topics that are not the run's, from the ROS graph.

    ``rho``, ``clock`` and every ``agent_<i>/state`` have one writer in a run, the plant:
    a writer of another RTPS participant (the GUID prefix of its gid) is foreign, whatever
    its node name (another network's plant is also ``plant_sim``).  ``agent_<i>/control``
    has agent_i as its writer (its process may restart, and a dead process's writer stays
    in the graph until its lease runs out, under the same name): a writer under another
    node name or namespace is foreign.

    A look at the graph by topic searches every endpoint of the graph (rmw's graph cache),
    so a check looks at a bounded number of topics, not at all 2N + 2: a control topic's
    writers are read from the graph only when the plant's reader of it has matched a
    different number of writers since they were last all decided (a DDS count, no
    search: a foreign writer that can deliver to the plant is matched); ``rho`` and
    ``clock`` are looked at in every check (another network's plant writes them); the
    state topics :data:`STATE_TOPICS_PER_CHECK` at a time, in turn (all of them in
    every check up to that many followers).  :attr:`graph_looks` counts the looks.

    Another network's agent under the same name cannot be told from a restarted agent:
    :meth:`shared` lists the control topics written by more than one participant under
    the agent's name over the run (with the agents of a network that has left, a plant
    starts: both networks' nodes have the same names), which the plant names in the
    reason of a run that did not end well.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node.
    own_pubs : list
        The plant's writers (rho, clock, the states).
    control_subs : list
        The plant's readers of u_1..u_N (index 1..N; index 0 unused).
    probe_type : type
        A message type for the one-off writer by which the plant learns its participant.
    own_nodes : list, optional
        Every node of the plant's process that hosts its writers (``node`` and the
        hidden nodes of its further participants, :mod:`lpv_ros.shards`): each one's
        participant is the plant's own.
    """

    def __init__(self, node, own_pubs: list, control_subs: list, probe_type: type,
                 every_check: int = 2, own_nodes: list | None = None) -> None:
        self.node = node
        topics = [p.topic_name for p in own_pubs]
        #: looked at in every check (rho, clock), and the state topics, in turn
        self.always, self.in_turn = topics[:every_check], topics[every_check:]
        self._turn = 0  # the first state topic of the next check
        self.controls = [(s, s.topic_name, agent_node_name(i))
                         for i, s in enumerate(control_subs) if s is not None]
        #: graph look-ups so far (each searches the whole graph)
        self.graph_looks = 0
        self.ns = node.get_namespace()
        #: the participants of the plant's process (None: not known)
        self.own = {p for p in (_own_participant(n, probe_type)
                                for n in (own_nodes or [node])) if p is not None} or None
        self.found: list[Foreign] = []
        self._seen: set[tuple[str, str, str]] = set()
        #: control topic -> participants that wrote it under the agent's own name
        self.writers: dict[str, set[str]] = {t: set() for _, t, _ in self.controls}
        #: control topic -> its matched writer count when its writers were last all
        #: decided: the list is read again only when the count changes
        self._decided: dict[str, int] = {}

    def _own_turn(self) -> list[str]:
        """The plant's topics this check looks at: rho, clock and the next state topics."""
        states, k = self.in_turn, STATE_TOPICS_PER_CHECK
        if len(states) <= k:
            return self.always + states
        start = self._turn
        self._turn = (start + k) % len(states)
        return self.always + [states[(start + j) % len(states)] for j in range(k)]

    def check(self) -> list[Foreign]:
        """Look at the graph once; return the foreign writers not reported before."""
        new = []
        node = self.node
        if self.own is not None:
            for topic in self._own_turn():
                self.graph_looks += 1
                if node.count_publishers(topic) > 1:
                    self.graph_looks += 1
                    new += [Foreign(topic, _node(i), participant(i.endpoint_gid))
                            for i in node.get_publishers_info_by_topic(topic)
                            if participant(i.endpoint_gid) not in self.own]
        for sub, topic, agent in self.controls:
            count = sub.get_publisher_count()  # matched writers: no graph search
            if count < 1 or self._decided.get(topic) == count:
                continue
            decided = True
            self.graph_looks += 1
            for i in node.get_publishers_info_by_topic(topic):
                if unknown_name(i):  # its node's name not discovered yet: not foreign, not known
                    decided = False
                elif (i.node_namespace, i.node_name) == (self.ns, agent):
                    self.writers[topic].add(participant(i.endpoint_gid))
                else:
                    new.append(Foreign(topic, _node(i), participant(i.endpoint_gid)))
            if decided:
                self._decided[topic] = count
        fresh = [f for f in new if (f.topic, f.node, f.participant) not in self._seen]
        self._seen.update((f.topic, f.node, f.participant) for f in fresh)
        self.found += fresh
        return fresh

    def shared(self) -> list[str]:
        """Control topics written by more than one participant under the agent's name."""
        return [t for _, t, _ in self.controls if len(self.writers[t]) > 1]


def _own_participant(node, probe_type: type) -> str | None:
    """Find ``node``'s participant, from a writer on a topic of its own (then destroyed)."""
    pub = node.create_publisher(probe_type, f"_lpv_self_{uuid.uuid4().hex}", 1)
    try:  # the graph holds a local writer as soon as it is created
        infos = node.get_publishers_info_by_topic(pub.topic_name)
    finally:
        node.destroy_publisher(pub)
    return participant(infos[0].endpoint_gid) if infos else None


def unknown_name(info) -> bool:
    """The graph has the writer but not yet its node's name (rmw's placeholder names)."""
    return info.node_name == "_NODE_NAME_UNKNOWN_" or \
        info.node_namespace == "_NODE_NAMESPACE_UNKNOWN_"


def _node(info) -> str:
    # a plant topic's foreign writer is told by its participant at once, its name may
    # come later: the detail says so rather than wait (the run must not take its data)
    if unknown_name(info):
        return "a node not named yet"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"

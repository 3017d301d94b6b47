# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Before step 0: check every reader and writer the graph implies is matched, by name.

Agent i must read its own state, x_j for j in S^c_i, x_0 if pinned, and rho; every node
of ``expected_readers`` (e.g. the recorder) must read every state topic and rho; every
control topic must have agent_i as a writer.  Another reader (a hand-started recorder)
never stands in for a missing agent.  When the network is ready, the plant says so in a
file (:func:`write_ready_file`), the signal the runner waits for.
"""

from __future__ import annotations

import time
from pathlib import Path

from lpv_core.jsondata import write_json_atomic
from lpv_core.scenario import Scenario
from lpv_ros.topics import agent_node_name, readers_by_agent

__all__ = ["NetworkGate", "needed_readers", "write_ready_file"]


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

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (its graph queries and namespace are used).
    state_pubs, rho_pub, control_subs
        The plant's writers of x_0..x_N and rho, and its readers of u_1..u_N (index 1..N).
    sc : Scenario
    extra : set of str
        Node names that must read every state topic and rho besides the agents.
    """

    def __init__(self, node, state_pubs: list, rho_pub, control_subs: list, sc: Scenario,
                 extra: set[str]) -> None:
        self.node, self.state_pubs, self.rho_pub = node, state_pubs, rho_pub
        self.control_subs, self.N = control_subs, sc.N
        self.readers_needed, self.rho_readers_needed = needed_readers(sc, extra)

    def _readers(self, pub) -> set[str]:
        """Agent (and other) node names reading ``pub``'s topic, if all are matched.

        A reader counts by its node name (the hidden hub ``_agents_<lo>_<hi>`` for its
        agents), and only once this writer has matched as many subscriptions as the ROS graph shows
        (discovered is not yet matched: a message published then would be lost to it).
        """
        ns = self.node.get_namespace()
        infos = [i for i in self.node.get_subscriptions_info_by_topic(pub.topic_name)
                 if i.node_namespace == ns]
        if pub.get_subscription_count() < len(infos):
            return set()
        return {name for i in infos for name in readers_by_agent(i.node_name)}

    def gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready)."""
        gaps = []
        for i, (pub, need) in enumerate(zip(self.state_pubs, self.readers_needed)):
            missing = need - self._readers(pub)
            if missing:
                gaps.append(f"agent_{i}/state lacks {', '.join(sorted(missing))}")
        missing = self.rho_readers_needed - self._readers(self.rho_pub)
        if missing:
            gaps.append(f"rho lacks {len(missing)} readers ({', '.join(sorted(missing)[:4])}"
                        f"{', ...' if len(missing) > 4 else ''})")
        ns = self.node.get_namespace()
        silent = [i for i in range(1, self.N + 1)
                  if self.control_subs[i].get_publisher_count() < 1
                  or agent_node_name(i) not in {
                      w.node_name for w in self.node.get_publishers_info_by_topic(
                          self.control_subs[i].topic_name) if w.node_namespace == ns}]
        if silent:
            gaps.append(f"no control writer from {_names(silent)}")
        return gaps


def write_ready_file(path: str | Path, timing: str, steps: int) -> None:
    """Write the ready file atomically (:func:`lpv_core.jsondata.write_json_atomic`).

    Its content is one JSON object ``{"ready": true, "wall_time": ..., "timing": ...,
    "steps": ...}``; a reader never sees a partial file.
    """
    write_json_atomic(path, {"ready": True, "wall_time": time.time(), "timing": timing,
                             "steps": steps})

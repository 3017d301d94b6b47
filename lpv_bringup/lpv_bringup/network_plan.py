# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The nodes of the paper's network as a plan: what the launch file starts, without launch.

``launch`` and ``launch_ros`` are not on PyPI, so ``lpv_bringup/launch/network.launch.py``
cannot run here; it only maps :func:`network_nodes` to ``launch_ros.actions.Node``.  The
plan derives N from the schedule file (or the scenario), so the launch file follows the
scenario instead of a ``followers`` argument, and the tests check the plan here: the node
names ``lpv run`` gives its network, every parameter one the node declares.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lpv_ros.topics import GAIN_SERVER_NODE, PLANT_NODE, agent_node_name

__all__ = ["NodeSpec", "network_nodes", "followers_of"]


@dataclass
class NodeSpec:
    """One node of the plan: ``ros2 run package executable`` named ``name`` with ``parameters``."""

    package: str
    executable: str
    name: str
    parameters: dict = field(default_factory=dict)


def followers_of(scenario: str, schedule_file: str = "") -> int:
    """N: the schedule file's (checked against its digests) if given, else the scenario's."""
    if schedule_file:
        from lpv_core.gains import load_schedule

        return load_schedule(schedule_file).N
    from lpv_core.scenario import load_scenario

    return load_scenario(scenario).N


def network_nodes(scenario: str = "paper_example", schedule_file: str = "",
                  timing: str = "lockstep", mode: str = "interpolated") -> list[NodeSpec]:
    """Gain server, plant and one agent node per follower, N from the schedule or scenario.

    The gain server gets ``scenario`` too, so that it checks the schedule's proof against
    it (:mod:`lpv_core.proof`); the plant ends its process after the horizon
    (``exit_on_done``), as with ``ros2 run`` by hand.
    """
    n = followers_of(scenario, schedule_file)
    nodes = [
        NodeSpec("gain_server", "gain_server", GAIN_SERVER_NODE,
                 {"scenario": scenario, "schedule_file": schedule_file, "mode": mode}),
        NodeSpec("plant_sim", "plant_sim", PLANT_NODE,
                 {"scenario": scenario, "timing": timing, "exit_on_done": True}),
    ]
    nodes += [NodeSpec("agent_node", "agent_node", agent_node_name(i),
                       {"agent_id": i, "mode": mode}) for i in range(1, n + 1)]
    return nodes

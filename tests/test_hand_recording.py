# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Recording a hand-run network (issue 33): a recorder started first gets every step.

The plant's readiness gate (plant_sim.readiness.NetworkGate) adds a recorder it sees in
the graph to the readers step 0 waits for, with no ``expected_readers`` parameter; an
incomplete replay says which steps are missing and why.  The end-to-end case (recorder
first, then the README's `ros2 run` lines, the bag complete) is in tests/test_readme.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from lpv_core.families import ring_chain
from lpv_core.scenario import scenario_from_dict

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("plant_sim", "lpv_bringup", "lpv_ros", "lpv_analysis", "lpv_bag"):  # sources
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
from plant_sim.readiness import NetworkGate  # noqa: E402


class _Info:
    def __init__(self, name: str, ns: str = "/") -> None:
        self.node_name, self.node_namespace = name, ns


class _Endpoint:
    def __init__(self, topic: str) -> None:
        self.topic_name, self.matched = topic, 0

    def get_subscription_count(self) -> int:
        return self.matched

    get_publisher_count = get_subscription_count


class _Graph:
    """The plant node's graph: readers and writers by topic, and the node names."""

    def __init__(self) -> None:
        self.readers: dict[str, list[_Info]] = {}
        self.writers: dict[str, list[_Info]] = {}
        self.nodes: list[tuple[str, str]] = [("plant_sim", "/")]

    def get_namespace(self) -> str:
        return "/"

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        return list(self.nodes)

    def get_subscriptions_info_by_topic(self, topic: str) -> list[_Info]:
        return list(self.readers.get(topic, []))

    def get_publishers_info_by_topic(self, topic: str) -> list[_Info]:
        return list(self.writers.get(topic, []))

    def create_subscription(self, msg_type, topic: str, callback, qos):
        """The gate's subscription to ``_matched``: the test hands it the reports."""
        self.subscribed = (msg_type, topic, callback)
        return object()


def _network(N: int = 5):
    sc = scenario_from_dict(ring_chain(N), f"ring_chain_{N}")
    node = _Graph()
    states = [_Endpoint(f"agent_{i}/state") for i in range(N + 1)]
    rho = _Endpoint("rho")
    controls = [None] + [_Endpoint(f"agent_{i}/control") for i in range(1, N + 1)]
    hub = f"_agents_1_{N}"
    for ep in [*states, rho]:
        node.readers[ep.topic_name] = [_Info(hub)]
        ep.matched = 1
    for i in range(1, N + 1):
        node.writers[controls[i].topic_name] = [_Info(f"agent_{i}")]
        controls[i].matched = 1
    return node, states, rho, controls, NetworkGate(node, states, rho, controls, sc, set())


def _recorder_reads(node: _Graph, states, rho) -> None:
    for ep in [*states, rho]:
        node.readers[ep.topic_name].append(_Info("recorder"))
        ep.matched += 1


def _report(node: _Graph, name: str, reading=(), followers=(), readers: int = 0) -> None:
    """A node's report on ``_matched`` (lpv_ros.matches) reaches the plant."""
    from lpv_msgs.msg import EndpointMatches

    msg_type, topic, callback = node.subscribed
    assert msg_type is EndpointMatches and topic == "_matched"
    callback(EndpointMatches(node=name, reading=list(reading), followers=list(followers),
                             control_readers_min=readers))


def _all_topics(N: int) -> list[str]:
    return ([f"agent_{i}/state" for i in range(N + 1)] + ["rho"]
            + [f"agent_{i}/control" for i in range(1, N + 1)])


def test_without_a_recorder_the_agents_suffice():
    node, _s, _r, _c, gate = _network()
    assert gate.gaps() == []
    assert gate.board is None and not hasattr(node, "subscribed")  # no report waited for


def test_a_recorder_in_the_graph_is_waited_for_until_it_reads_everything():
    node, states, rho, _c, gate = _network()
    node.nodes.append(("recorder", "/"))  # started first: in the graph, not subscribed yet
    gaps = gate.gaps()
    assert len(gaps) == len(states) + 1 + 2, gaps
    assert all("recorder" in g or "from the process of" in g for g in gaps), gaps
    _recorder_reads(node, states, rho)  # the plant's side of every match
    assert gate.gaps() == [
        "no report from recorder yet of what its readers matched",
        "no report yet from the process of agent_1, agent_2, agent_3, agent_4, ... of what "
        "its control writers matched"]
    _report(node, "recorder", _all_topics(5))
    _report(node, "_agents_1_5", followers=range(1, 6), readers=2)
    assert gate.gaps() == []


def test_the_recorder_s_own_side_and_the_control_writers_are_waited_for():
    """The plant's writers matched the recorder's readers, but not every one of those
    readers has matched its writer, nor every control writer the recorder: step 0 waits
    (what was lost otherwise: the first steps, or controls the plant had)."""
    node, states, rho, _c, gate = _network()
    node.nodes.append(("recorder", "/"))
    _recorder_reads(node, states, rho)
    gate.gaps()
    _report(node, "recorder", [t for t in _all_topics(5) if t != "agent_2/control"])
    _report(node, "_agents_1_3", followers=[1, 2, 3], readers=2)
    _report(node, "agent_4", followers=[4], readers=1)  # a follower alone: plant only yet
    _report(node, "agent_5", followers=[5], readers=2)
    assert gate.gaps() == [
        "recorder's readers of 1 topics have not matched their writers yet (agent_2/control)",
        "the control writers of agent_4 have matched 1 of 2 readers (the plant, recorder)"]
    _report(node, "recorder", _all_topics(5))  # the newest report of a node counts
    _report(node, "agent_4", followers=[4], readers=2)
    assert gate.gaps() == []


def test_a_recorder_of_another_namespace_is_not_waited_for():
    node, _s, _r, _c, gate = _network()
    node.nodes.append(("recorder", "/other"))
    assert gate.gaps() == []


def test_a_recorder_once_seen_stays_needed():
    """A recorder that was in the graph and left is still waited for: step 0 never goes out
    to a bag that would miss it silently."""
    node, states, rho, _c, gate = _network()
    node.nodes.append(("recorder", "/"))
    assert gate.gaps()
    node.nodes.pop()
    assert gate.gaps() and all("recorder" in g or "from the process of" in g for g in gate.gaps())
    _recorder_reads(node, states, rho)
    _report(node, "recorder", _all_topics(5))
    _report(node, "_agents_1_5", followers=range(1, 6), readers=2)
    assert gate.gaps() == []


def _info(**kw) -> dict:
    base = {"complete": False, "missing_steps": [], "last_step": 99, "held_steps": 0}
    return {**base, **kw}


def test_incomplete_says_the_recording_began_late():
    from lpv_analysis.replay import incomplete_reason

    why = incomplete_reason(_info(missing_steps=[[0, 41]]))
    assert why.startswith("steps 0-41 of 0-99 missing: the recording began after"), why
    assert "start the recorder before the network" in why


def test_incomplete_names_lost_steps_and_held_inputs():
    from lpv_analysis.replay import incomplete_reason

    why = incomplete_reason(_info(missing_steps=[0, [17, 19], 60], held_steps=3))
    assert "steps 0 of 0-99 missing: the recording began after" in why, why
    assert "steps 17-19, 60 of 0-99 missing: some agent's state" in why, why
    assert "3 steps lack some follower's input" in why, why
    assert incomplete_reason(_info(complete=True)) is None

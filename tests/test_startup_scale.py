# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Start-up at scale without a stopwatch: what start-up costs is counted, not timed.

Issue "scale": at N = 1000 on one host the network took minutes to be ready.  What grew
faster than N: the plant's readiness poll looked at the ROS graph once per topic every
50 ms (a graph look searches every endpoint of the graph), every grouped follower's node
carried 15 DDS endpoints (parameter and type description services) and its own
subscription to the latched schedule, whose size grows with N.  These tests count graph
looks, endpoints and subscriptions, and check that run.json reports memory per process.
"""

from __future__ import annotations

import os
import random
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest

from lpv_core.families import ring_chain
from lpv_core.scenario import scenario_from_dict

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("agent_node", "plant_sim", "lpv_bringup", "lpv_ros"):  # the source trees
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
from plant_sim.readiness import NetworkGate  # noqa: E402


@dataclass
class Info:
    """An endpoint of the graph as rclpy's TopicEndpointInfo shows it."""

    node_name: str
    node_namespace: str = "/"


class Endpoint:
    """The plant's writer or reader of one topic: its matched count."""

    def __init__(self, topic: str) -> None:
        self.topic_name, self.matched = topic, 0

    def get_subscription_count(self) -> int:
        return self.matched

    get_publisher_count = get_subscription_count


class Graph:
    """The plant node's graph queries over a dict topic -> [Info], counting the looks."""

    def __init__(self) -> None:
        self.readers: dict[str, list[Info]] = {}
        self.writers: dict[str, list[Info]] = {}
        self.looks = 0

    def get_namespace(self) -> str:
        return "/"

    def get_subscriptions_info_by_topic(self, topic: str) -> list[Info]:
        self.looks += 1
        return list(self.readers.get(topic, []))

    def get_publishers_info_by_topic(self, topic: str) -> list[Info]:
        self.looks += 1
        return list(self.writers.get(topic, []))


def _gate(N: int, extra: set[str] | None = None):
    sc = scenario_from_dict(ring_chain(N), f"ring_chain_{N}")
    node = Graph()
    states = [Endpoint(f"agent_{i}/state") for i in range(N + 1)]
    rho = Endpoint("rho")
    controls = [None] + [Endpoint(f"agent_{i}/control") for i in range(1, N + 1)]
    return sc, node, states, rho, controls, NetworkGate(node, states, rho, controls, sc,
                                                        extra or set())


def _join(node: Graph, states, rho, controls, N: int, hub: str = "_agents_1_{N}") -> None:
    """The whole network as one hub process: its readers of every input, each matched."""
    hub = hub.format(N=N)
    for ep in [*states, rho]:
        node.readers[ep.topic_name] = [Info(hub)]
        ep.matched = 1
    for i in range(1, N + 1):
        node.writers[controls[i].topic_name] = [Info(f"agent_{i}")]
        controls[i].matched = 1


def test_a_ready_unchanged_network_is_polled_without_a_graph_look():
    N = 50
    _sc, node, states, rho, controls, gate = _gate(N)
    assert gate.gaps()  # nothing there yet
    _join(node, states, rho, controls, N)
    assert gate.gaps() == []
    first = node.looks
    assert first <= 2 * (2 * N + 2)  # each endpoint looked at about once since it changed
    for _ in range(20):  # the plant polls every 50 ms until it starts
        assert gate.gaps() == []
    assert node.looks == first  # matched counts only: no search of the graph


def test_only_the_endpoint_whose_count_changed_is_looked_at_again():
    N = 30
    _sc, node, states, rho, controls, gate = _gate(N, extra={"recorder"})
    _join(node, states, rho, controls, N)
    gaps = gate.gaps()
    assert len(gaps) == N + 2 and all("recorder" in g for g in gaps)  # every state + rho
    before = node.looks
    node.readers["agent_7/state"].append(Info("recorder"))
    states[7].matched = 2
    gaps = gate.gaps()
    assert node.looks == before + 1 and not any(g.startswith("agent_7/") for g in gaps)


def test_a_discovered_reader_not_matched_or_unnamed_is_looked_at_until_it_is():
    N = 4
    _sc, node, states, rho, controls, gate = _gate(N)
    _join(node, states, rho, controls, N, hub="_agents_1_3")  # agent_4 not there yet
    node.readers["agent_4/state"].append(Info("_NODE_NAME_UNKNOWN_"))  # discovered only
    node.readers["agent_3/state"].append(Info("agent_4"))  # in the graph, not matched
    # a topic with an unmatched reader counts none of its readers (as before the cache)
    assert "agent_3/state lacks agent_3, agent_4" in gate.gaps()
    looks = node.looks
    assert "agent_3/state lacks agent_3, agent_4" in gate.gaps()
    assert node.looks == looks + 2  # the two unsettled topics, looked at again
    node.readers["agent_4/state"] = [Info("_agents_1_3"), Info("agent_4")]
    states[4].matched, states[3].matched = 2, 2
    node.readers["rho"].append(Info("agent_4"))
    rho.matched = 2
    assert gate.gaps() == []


def test_a_match_the_graph_does_not_show_yet_is_looked_at_until_it_does():
    N = 2
    _sc, node, states, rho, controls, gate = _gate(N)
    _join(node, states, rho, controls, N)
    node.readers["agent_2/state"], node.writers["agent_1/control"] = [], []
    gaps = gate.gaps()  # matched by DDS, not in the graph yet: nobody counts
    assert "agent_2/state lacks agent_2" in gaps and "no control writer from agent_1" in gaps
    node.readers["agent_2/state"] = [Info("_agents_1_2")]
    node.writers["agent_1/control"] = [Info("agent_1")]
    assert gate.gaps() == []  # the same matched counts, looked at again


def test_a_control_writer_counts_by_its_agent_name_only():
    N = 3
    _sc, node, states, rho, controls, gate = _gate(N)
    _join(node, states, rho, controls, N)
    node.writers["agent_2/control"] = [Info("someone_else")]
    assert gate.gaps() == ["no control writer from agent_2"]
    node.writers["agent_2/control"].append(Info("agent_2"))
    controls[2].matched = 2
    assert gate.gaps() == []


# ---------------------------------------------------------------- grouped followers
def _ros():
    msgs = pytest.importorskip("lpv_msgs.msg", reason="build the workspace first")
    if not hasattr(msgs, "GainSchedule"):
        pytest.skip("lpv_msgs is not built")
    import rclpy

    return rclpy


@pytest.fixture
def ctx():
    rclpy = _ros()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.SystemRandom().randint(1, 200))
    yield context
    rclpy.shutdown(context=context)


def test_grouped_followers_share_the_schedule_and_carry_no_services(ctx):
    from agent_node.agent_group import _agent, build_parser
    from agent_node.agent_hub import AgentHub

    opts = build_parser().parse_args(["--ids", "1-3", "--shared-inputs"])
    hub = AgentHub("_agents_1_3", context=ctx)
    agents = [_agent(i, opts, hub, context=ctx) for i in (1, 2, 3)]
    alone = _agent(4, opts, None, context=ctx)
    try:
        # one gain_schedule reader for the three grouped followers, one for the lone one
        subs = [s.topic_name for n in (hub, *agents, alone) for s in n.subscriptions]
        assert subs.count("/gain_schedule") == 2
        assert all(a._schedule_sub is hub._schedule_sub for a in agents)
        for a in agents:  # no parameter or type description services on a grouped node
            assert list(a.services) == [] and a.get_parameter("agent_id").value == a.agent_id
        assert len(list(alone.services)) >= 7  # a follower on its own keeps them
        # every schedule the hub receives goes to each follower, also to one adopted later
        seen = []
        for a in agents:
            a.schedule_callback = lambda msg, i=a.agent_id: seen.append((i, msg))
        hub._schedule_callback("S")
        assert seen == [(1, "S"), (2, "S"), (3, "S")]
        late = SimpleNamespace(_schedule_sub=hub._schedule_sub,
                               schedule_callback=lambda msg: seen.append(("late", msg)))
        hub.adopt(late)
        assert seen[-1] == ("late", "S")
    finally:
        for n in (*agents, alone, hub):
            n.destroy_node()


# ---------------------------------------------------------------- memory in run.json
def test_run_json_reports_peak_memory_of_every_process(tmp_path):
    from lpv_bringup.processes import Proc
    from lpv_bringup.run_report import process_keys

    procs = []
    for name, kind, peak in (("plant_sim", "plant", 130.0), ("agents_1-1000", "agent", 900.5),
                             ("gain_server", "gain_server", 140.2)):
        p = Proc(name, kind, [], SimpleNamespace(pid=os.getpid(), returncode=0),
                 tmp_path / f"{name}.log")
        p.sample()  # this process's own /proc figures
        assert p.peak_rss_mb > 0
        p.peak_rss_mb = peak
        procs.append(p)
    keys = process_keys(procs, {"steps": 10, "rss_mb_last_step": 120.0})
    assert {k: v["peak_rss_mb"] for k, v in keys["processes"].items()} == {
        "plant_sim": 130.0, "agents_1-1000": 900.5, "gain_server": 140.2}
    assert keys["peak_rss_mb_total"] == pytest.approx(1170.7)
    assert keys["agent_peak_rss_mb_max"] == 900.5


def test_the_supervisor_reads_the_plant_s_memory_at_every_poll(tmp_path, monkeypatch):
    from lpv_bringup import supervisor as sv

    class Plant:
        """A plant that ends after a few polls, counting its samples."""

        def __init__(self) -> None:
            self.polls, self.samples, self.log = 0, 0, tmp_path / "plant.log"
            self.popen = SimpleNamespace(returncode=0)

        @property
        def alive(self) -> bool:
            self.polls += 1
            return self.polls <= 5

        def sample(self) -> None:
            self.samples += 1

    plant = Plant()
    group = SimpleNamespace(procs=[plant], samples=0)
    group.sample = lambda: setattr(group, "samples", group.samples + 1)
    monkeypatch.setattr(sv, "POLL_SECONDS", 0.0)
    monkeypatch.setattr(sv, "SAMPLE_SECONDS", 1e12)  # the group's sampling: never here
    sup = sv.Supervisor(group, tmp_path / "ready", "restart", lambda s: None)
    sup.run(plant, limit=3600.0)
    assert group.samples == 0 and plant.samples == 5  # one read of the plant a poll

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

    def create_subscription(self, *_args):  # the gate's reports (lpv_ros.matches): none
        return object()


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
    # every state, rho, and the recorder's own side (its report, the control writers')
    assert len(gaps) == N + 4, gaps
    assert all("recorder" in g or "from the process of" in g for g in gaps), gaps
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


def test_a_topic_with_too_few_matched_readers_is_looked_at_once_per_count():
    """A state topic must be read by the hub and the recorder: with one matched reader it
    is not ready whatever the graph shows, so the graph is searched once for that count
    (what the wait line names), not at every poll (at N = 1000 most topics wait so for
    seconds, and each look searches the whole graph)."""
    N = 40
    _sc, node, states, rho, controls, gate = _gate(N, extra={"recorder"})
    _join(node, states, rho, controls, N)
    for ep in [*states, rho]:  # the recorder discovered, not matched: graph and count agree
        node.readers[ep.topic_name] = [Info("_agents_1_40")]
    gate.gaps()
    first = node.looks
    for _ in range(20):
        assert all("recorder" in g or "from the process of" in g for g in gate.gaps())
    assert node.looks == first  # nothing changed: no look


class _Pub:
    """A writer or reader of the plant: its topic and matched count."""

    def __init__(self, topic: str, matched: int = 1) -> None:
        self.topic_name, self.matched = topic, matched

    def get_publisher_count(self) -> int:
        return self.matched


class _Graph:
    """The plant's graph queries, counting each look at a topic."""

    def __init__(self) -> None:
        self.looks = 0

    def get_namespace(self) -> str:
        return "/"

    def create_publisher(self, _type, topic, _depth):
        return _Pub(topic)

    def destroy_publisher(self, _pub) -> None:
        pass

    def count_publishers(self, _topic: str) -> int:
        self.looks += 1
        return 1

    def get_publishers_info_by_topic(self, topic: str) -> list:
        self.looks += 1
        i = int(topic.split("_")[1].split("/")[0]) if topic.startswith("agent_") else 0
        return [SimpleNamespace(node_name=f"agent_{i}", node_namespace="/",
                                endpoint_gid=bytes(16))]


@pytest.mark.parametrize("N", [20, 1000])
def test_a_foreign_writer_check_looks_at_a_bounded_number_of_topics(N):
    """Each check looks at rho, clock and at most STATE_TOPICS_PER_CHECK state topics (in
    turn), and at a control topic only when its matched writer count changed: at
    N = 1000 the plant's 2N + 2 graph searches a second are 66, and none for the controls
    of a network that does not change."""
    from plant_sim.readiness import STATE_TOPICS_PER_CHECK, ForeignWatch

    node = _Graph()
    own = [_Pub("rho"), _Pub("clock"), *(_Pub(f"agent_{i}/state") for i in range(N + 1))]
    controls = [None, *(_Pub(f"agent_{i}/control") for i in range(1, N + 1))]
    watch = ForeignWatch(node, own, controls, object)
    node.looks = 0
    assert watch.check() == []
    first = node.looks  # every control decided once
    assert first == 2 + min(N + 1, STATE_TOPICS_PER_CHECK) + N
    for _ in range(5):
        node.looks = 0
        assert watch.check() == []
        assert node.looks == 2 + min(N + 1, STATE_TOPICS_PER_CHECK)
    controls[3].matched = 2  # a second writer on agent_3/control: looked at again
    node.looks = 0
    watch.check()
    assert node.looks == 2 + min(N + 1, STATE_TOPICS_PER_CHECK) + 1
    # every state topic is looked at within ceil((N + 1) / STATE_TOPICS_PER_CHECK) checks
    seen = set()
    for _ in range(-(-(N + 1) // STATE_TOPICS_PER_CHECK)):
        seen.update(watch._own_turn())
    assert seen == {p.topic_name for p in own}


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


def _writers_of(node) -> set[str]:
    """The topics ``node`` writes, as the ROS graph shows them (rosout included)."""
    return {t for t, _types in node.get_publisher_names_and_types_by_node(
        node.get_name(), node.get_namespace())}


def test_a_grouped_follower_has_no_writer_of_its_own_before_its_schedule(ctx):
    """No /parameter_events and no /rosout writer on a grouped follower's node (a lone
    follower keeps both): every writer of a participant is looked through for each
    acknowledgement it receives."""
    from agent_node.agent_group import _agent, build_parser
    from agent_node.agent_hub import AgentHub

    opts = build_parser().parse_args(["--ids", "1-2", "--shared-inputs"])
    hub = AgentHub("_agents_1_2", context=ctx)
    agents = [_agent(i, opts, hub, context=ctx) for i in (1, 2)]
    alone = _agent(3, opts, None, context=ctx)
    try:
        for a in agents:
            assert list(a.publishers) == [] and _writers_of(a) == set()
            a.get_logger().info("still logged, to the process's log")
        assert {"/parameter_events", "/rosout"} <= _writers_of(alone)
    finally:
        for n in (*agents, alone, hub):
            n.destroy_node()


def test_only_the_hub_and_lone_followers_are_given_to_the_executor(ctx):
    """A grouped follower has nothing for an executor (its schedule and inputs are its
    hub's): rclpy's executor gathers every entity of every node it holds at each wait,
    so a thousand of them cost a thousand nodes' look-ups a wait."""
    from agent_node.agent_group import _agent, build_parser
    from agent_node.agent_hub import AgentHub
    from agent_node.agent_node import executor_nodes

    opts = build_parser().parse_args(["--ids", "1-3", "--shared-inputs"])
    hub = AgentHub("_agents_1_3", context=ctx)
    agents = [_agent(i, opts, hub, context=ctx) for i in (1, 2, 3)]
    alone = _agent(4, opts, None, context=ctx)
    try:
        assert executor_nodes([hub, *agents, alone]) == [hub, alone]
        for a in agents:
            assert not list(a.subscriptions) and not list(a.timers)
    finally:
        for n in (*agents, alone, hub):
            n.destroy_node()


class _Sub:
    """A subscription stand-in counting its matched-writer look-ups."""

    topic_name = "/gain_schedule"

    def __init__(self, publishers: int = 1) -> None:
        self.publishers, self.calls = publishers, 0

    def get_publisher_count(self) -> int:
        self.calls += 1
        return self.publishers


@pytest.mark.parametrize("K", [3, 1000])
def test_the_hub_looks_at_its_schedule_topic_once_a_check_whatever_its_followers(ctx, K):
    """The followers of a hub share its gain_schedule reader: one count per graph check
    (at N = 1000 there were a thousand, each of the same subscription), and the graph's
    list of writers read once for all when there are two."""
    from agent_node.agent_hub import AgentHub

    hub = AgentHub("_agents_1_3", context=ctx)
    try:
        said = []
        hub.agents = [SimpleNamespace(multiple_schedule_publishers=said.append)
                      for _ in range(K)]
        hub._schedule_sub = sub = _Sub()
        hub._graph_callback()
        assert sub.calls == 1 and said == []
        sub.publishers = 2
        looks = []
        hub.get_publishers_info_by_topic = lambda t: looks.append(t) or [
            SimpleNamespace(node_name=name, node_namespace="/") for name in ("a", "b")]
        hub._graph_callback()
        assert sub.calls == 2 and len(looks) == 1 and len(said) == K
    finally:
        hub.destroy_node()


def test_the_hub_says_what_its_side_has_matched(ctx, tmp_path):
    """The hub's ready file: its inputs with no matched writer, its followers configured,
    the fewest readers of a control writer (the plant sees only its own side); the same
    control writers' matches on ``_matched`` for a plant started by hand (once a change)."""
    import json

    from agent_node.agent_hub import AgentHub, hub_ready_file
    from lpv_ros.matches import MatchReport

    path = hub_ready_file(tmp_path, 1, 2)
    hub = AgentHub("_agents_1_2", ready_file=path, context=ctx)
    try:
        hub.agents = [SimpleNamespace(agent_id=i, configured=True, _control_pub=SimpleNamespace(
            get_subscription_count=lambda n=n: n)) for i, n in ((1, 2), (2, 1))]
        hub._match_callback()
        assert json.loads(path.read_text()) == {
            "agents": 2, "configured": 2, "inputs": 0, "inputs_unmatched": 0,
            "control_readers_min": 1}
        assert hub.reporter.last == MatchReport("_agents_1_2", frozenset(), (1, 2), 1)
        hub._match_callback()
        assert hub.reporter.published == 1  # unchanged: not published again
    finally:
        hub.destroy_node()


# ---------------------------------------------------------------- the start gate
def test_the_plant_starts_once_the_other_ends_have_matched(tmp_path):
    """The runner's start file: written once the recorder lists every topic of the
    network as matched and every hub has its inputs matched, its followers configured
    and each control writer matched by the plant and the recorder."""
    import json

    from lpv_bringup.readiness import StartGate
    from lpv_ros.topics import network_topics

    N = 5
    rec, hub, start = tmp_path / "rec.ready", tmp_path / "_agents_1_5.ready", tmp_path / "go"
    gate = StartGate(start, N, rec, {hub: N})
    assert not gate.poll() and not start.exists()
    topics = network_topics(N)
    rec.write_text(json.dumps({"matched": [f"/{t}" for t in topics if t != "rho"]}))
    hub.write_text(json.dumps({"agents": N, "configured": N, "inputs": N + 2,
                               "inputs_unmatched": 0, "control_readers_min": 1}))
    lacks = gate.missing()
    assert len(lacks) == 2 and "1 topics (rho)" in lacks[0] and "at least" in lacks[1]
    assert not gate.poll()
    rec.write_text(json.dumps({"matched": [f"/{t}" for t in topics]}))
    hub.write_text(json.dumps({"agents": N, "configured": N, "inputs": N + 2,
                               "inputs_unmatched": 0, "control_readers_min": 2}))
    assert gate.poll() and json.loads(start.read_text())["start"] is True
    assert StartGate(tmp_path / "go2", N, None, {}).poll()  # no recorder, no hub: at once


def test_the_writers_heartbeat_less_often_in_a_large_network():
    """The heartbeat period grows with N beyond HEARTBEAT_FOLLOWERS (each heartbeat is
    offered to every reader of the receiving participant), bounded; the profile says so."""
    import xml.etree.ElementTree as ET

    from lpv_ros import topics

    assert topics.heartbeat_seconds(20) == topics.HEARTBEAT_SECONDS
    assert topics.heartbeat_seconds(topics.HEARTBEAT_FOLLOWERS) == topics.HEARTBEAT_SECONDS
    assert topics.heartbeat_seconds(500) == pytest.approx(5 * topics.HEARTBEAT_SECONDS)
    assert topics.heartbeat_seconds(10**6) == topics.HEARTBEAT_MAX_SECONDS
    ns = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    for n in (20, 1000):
        el = ET.fromstring(topics.fastdds_profile(followers=n)).find(f".//{ns}heartbeatPeriod")
        period = float(el.findtext(f"{ns}sec")) + 1e-9 * float(el.findtext(f"{ns}nanosec"))
        assert period == pytest.approx(topics.heartbeat_seconds(n))


def test_a_step_sent_again_to_its_missing_followers_is_counted_per_state(tmp_path):
    """The bag check expects each state topic's copies the plant sent again (only the
    inputs of the followers that had not answered), rho and clock in every copy."""
    import json

    from lpv_bringup.run_files import RunFiles
    from lpv_bringup.run_report import bag_check
    from lpv_ros.topics import network_topics

    N = 3
    files = RunFiles(tmp_path)
    files.logs.mkdir(parents=True)
    received = {t: 5 for t in network_topics(N)}
    received.update({"gain_schedule": 1, "rho": 7, "clock": 7, "agent_2/state": 7,
                     "agent_3/state": 6})
    files.recorder_counts.write_text(json.dumps({"received": received}))
    res = {"published_steps": 5, "republished_steps": 2,
           "republished_states": {"2": 2, "3": 2}}
    reports = {i: {"controls_published": 5} for i in range(1, N + 1)}
    out = bag_check(files, res, reports, N)
    assert out["bag_missing"] == {"agent_3/state": 1}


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


def test_a_follower_alone_says_what_its_control_writer_has_matched(ctx):
    """A follower without a hub reports its control writer's matches on ``_matched`` (a
    hand-run plant waits for them with a recorder), none before it has a writer."""
    from rclpy.parameter import Parameter

    from agent_node.agent_node import AgentNode
    from lpv_ros.matches import MatchReport

    node = AgentNode("agent_3", context=ctx, parameter_overrides=[
        Parameter("agent_id", Parameter.Type.INTEGER, 3)])
    try:
        assert not hasattr(node, "_reporter")  # nothing advertised before it configures
        node.start_reports()
        assert node._reporter.last == MatchReport("agent_3")  # no control writer yet
        node._control_pub = SimpleNamespace(get_subscription_count=lambda: 2)
        node.report_matches()
        assert node._reporter.last == MatchReport("agent_3", frozenset(), (3,), 2)
        node.report_matches()
        assert node._reporter.published == 2
    finally:
        node.destroy_node()


def test_a_plant_that_joins_late_gets_every_node_s_report(ctx):
    """Three nodes reported on ``_matched`` before the plant's board subscribed: it gets
    all three (each writer's latched sample arrives at once; a reader of depth 1, the
    writers' depth, kept only one and the plant waited for the others for ever)."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from lpv_ros.matches import MatchBoard, MatchReporter

    ns = f"/late_{random.SystemRandom().randint(0, 10**6)}"
    writers = [Node(f"writer_{k}", namespace=ns, context=ctx) for k in range(3)]
    plant = Node("plant", namespace=ns, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        for k, w in enumerate(writers):
            MatchReporter(w).report(followers=[k + 1], control_readers_min=2)
            executor.add_node(w)
        board = MatchBoard(plant, reporters=8)
        executor.add_node(plant)
        deadline = time.monotonic() + 10.0
        while len(board.reports) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert sorted(board.reports) == ["writer_0", "writer_1", "writer_2"], board.reports
        assert board.control_readers() == {1: 2, 2: 2, 3: 2}
    finally:
        executor.shutdown()
        for n in [*writers, plant]:
            n.destroy_node()

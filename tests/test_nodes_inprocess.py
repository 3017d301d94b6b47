# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ROS nodes in one process: gain server, 20 agents and the plant of the paper example.

Every network gets a private rclpy Context on a random domain id (discovery limited to
this host), its nodes built with that context and a SingleThreadedExecutor spun in a
background thread until a stop flag; teardown joins the thread before destroying
anything.  Needs the built workspace: ``tools/setup_ros.sh .venv`` then
``source tools/ros_env.sh`` (the module is skipped otherwise).
"""

from __future__ import annotations

import json
import os
import random
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from lpv_core.design import synthesize
from lpv_core.gains import load_schedule, schedule_dict
from lpv_core.scenario import load_scenario
from lpv_core.simulate import simulate_sampled

rclpy = pytest.importorskip(
    "rclpy", reason="rclpy is not importable (install the ROS 2 wheels: tools/setup_ros.sh)")
_NOT_BUILT = ("lpv_msgs is not importable: build the workspace (tools/setup_ros.sh .venv) "
              "and `source tools/ros_env.sh` before pytest")
# Without the built workspace, the source folder lpv_msgs/msg can still be found as an
# empty namespace package: require a generated message class.
if not hasattr(pytest.importorskip("lpv_msgs.msg", reason=_NOT_BUILT), "AgentState"):
    pytest.skip(_NOT_BUILT, allow_module_level=True)

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("gain_server", "agent_node", "plant_sim"):  # the source trees, not install/
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

# After the skips: these need rclpy and the built messages.
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from agent_node.agent_group import GroupedFollower  # noqa: E402
from agent_node.agent_hub import AgentHub  # noqa: E402
from agent_node.agent_node import AgentNode  # noqa: E402
from gain_server.gain_server_node import GainServer  # noqa: E402
from lpv_msgs.msg import AgentState, ControlInput, GainSchedule, SchedulingParameter  # noqa: E402
from lpv_ros import spin  # noqa: E402
from lpv_ros.qos import profile  # noqa: E402
from lpv_ros.topics import SCHEDULE_QOS, hub_node_name  # noqa: E402
from plant_sim.plant_sim_node import PlantSim  # noqa: E402

PERIOD = 0.005
HORIZON = 0.1  # 20 steps at h = 5 ms
N = 20
# Wall-clock bounds: generous, only reached if something hangs.
RUN_TIMEOUT = 30.0
GRAPH_TIMEOUT = 10.0


def params(**values) -> list[Parameter]:
    """Build parameter overrides from keyword arguments."""
    return [Parameter(name, value=value) for name, value in values.items()]


def wait_until(predicate, timeout: float, poll: float = 0.01) -> bool:
    """Return True as soon as ``predicate()`` holds, False after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    gate = threading.Event()
    while not predicate():
        if time.monotonic() > deadline:
            return False
        gate.wait(poll)
    return True


class Network:
    """Nodes of one private context, spun by one executor in a background thread.

    The nodes go in a namespace of their own (``kw`` holds it with the context): topics
    and node names never clash with another network of the same process or domain.
    """

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        self.ns = f"/net_{uuid.uuid4().hex[:8]}"
        self.kw = {"context": self.ctx, "namespace": self.ns}
        self.domain_id = random.SystemRandom().randint(1, 200)
        rclpy.init(context=self.ctx, domain_id=self.domain_id)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.nodes: list[Node] = []
        self.loop = spin.WaitLoop(self.executor, lambda: [
            src for node in list(self.nodes) for src in getattr(node, "wake_sources", list)()],
            cold_seconds=0.01)
        self._stop = threading.Event()
        self._turn = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # as the nodes' own processes do (executor 'waitset', the default): the per-step
        # inputs in one wait set, everything else on the executor
        # (the plain test nodes here, stand-ins and fake plants, are served every 10 ms)
        while not self._stop.is_set():
            with self._turn:
                self.loop.turn()

    def paused(self) -> threading.Lock:
        """A context in which the loop stands still (between two turns)."""
        return self._turn

    def add(self, node: Node) -> Node:
        """Spin ``node`` from now on (also while the executor runs)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        """Stop the thread, then shut down the executor, the nodes and the context."""
        self._stop.set()
        self._thread.join(timeout=10.0)
        assert not self._thread.is_alive(), "executor thread did not stop"
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def net():
    """Yield a fresh network and tear it down cleanly after the test."""
    network = Network()
    yield network
    network.close()


@pytest.fixture(scope="module")
def paper():
    """Synthesize the paper example once: (scenario, schedule mapping)."""
    sc = load_scenario("paper_example")
    return sc, schedule_dict(synthesize(sc))


@pytest.fixture(scope="module")
def schedule_path(paper, tmp_path_factory) -> Path:
    """Write schedule.json of the paper example to a temporary folder."""
    path = tmp_path_factory.mktemp("schedule") / "schedule.json"
    path.write_text(json.dumps(paper[1]))
    return path


def add_server(net: Network, schedule_path: Path, **extra) -> GainServer:
    """Add a gain server for the paper example's schedule file."""
    overrides = params(schedule_file=str(schedule_path), scenario="paper_example", **extra)
    return net.add(GainServer(parameter_overrides=overrides, **net.kw))


def add_agent(net: Network, i: int, name: str | None = None) -> AgentNode:
    """Add follower i, named agent_<i> unless told otherwise."""
    return net.add(AgentNode(name or f"agent_{i}", parameter_overrides=params(agent_id=i),
                             **net.kw))


def topics(pairs) -> set[str]:
    """Return the topic names of a names-and-types list."""
    return {name for name, _types in pairs}


# ----------------------------------------------------------------------------- (a), (b)


@pytest.fixture(scope="module")
def lockstep_run(schedule_path, tmp_path_factory):
    """Run a gain server, 20 agents and a lockstep plant (20 steps) to completion."""
    network = Network()
    try:
        result_file = tmp_path_factory.mktemp("run") / "result.json"
        add_server(network, schedule_path)
        agents = [add_agent(network, i) for i in range(1, N + 1)]
        plant = network.add(PlantSim(parameter_overrides=params(
            scenario="paper_example", timing="lockstep", period=PERIOD, horizon=HORIZON,
            result_file=str(result_file), timeout=10.0), **network.kw))
        finished = plant.done_event.wait(RUN_TIMEOUT)
        yield network, plant, agents, result_file, finished
    finally:
        network.close()


def test_lockstep_network_reproduces_sampled_reference(lockstep_run, paper, schedule_path):
    """J of the live lockstep run equals the sampled reference's J to rounding."""
    _net, plant, agents, result_file, finished = lockstep_run
    assert finished, f"plant did not finish; still missing: {plant.network_gaps()}"
    res = json.loads(result_file.read_text())
    assert res["status"] == "done", res["reason"]
    assert res["steps"] == 20
    assert res["missed_steps"] == 0
    assert res["controls_received"] == 20 * N
    assert all(a.controls_published >= 20 and a.bad_steps == 0 for a in agents)

    sc = paper[0]
    sched = load_schedule(schedule_path)
    tables = {i: a.tables["interpolated"] for i, a in sched.agents.items()}
    neighbors = {i: a.neighbors for i, a in sched.agents.items()}
    pinned = {i: a.pinned for i, a in sched.agents.items()}
    ref = simulate_sampled(sc, tables, neighbors, pinned, period=PERIOD, horizon=HORIZON)
    assert abs(res["J"] - ref.J) <= 1e-6 * ref.J, (res["J"], ref.J)
    np.testing.assert_allclose(np.array(res["final_state"]), ref.X[-1], rtol=1e-9,
                               atol=1e-12)
    assert res["t_final"] == pytest.approx(HORIZON)
    rd = ref.rel_distance
    assert res["rel_distance_min"] == pytest.approx(rd.min(), rel=1e-9)
    assert res["rel_distance_max"] == pytest.approx(rd.max(), rel=1e-9)


def test_agents_subscribe_to_exactly_their_neighbours(lockstep_run, schedule_path):
    """Each agent reads its own, its neighbours' (and if pinned the leader's) states only."""
    net, _plant, agents, _result, _finished = lockstep_run
    sched = load_schedule(schedule_path)
    ns = net.ns
    for agent in agents:
        i = agent.agent_id
        entry = sched.agents[i]
        want_subs = {f"{ns}/gain_schedule", f"{ns}/rho", f"{ns}/agent_{i}/state",
                     *(f"{ns}/agent_{j}/state" for j in entry.neighbors)}
        if entry.pinned:
            want_subs.add(f"{ns}/agent_0/state")
        # and its report of what its control writer matched (lpv_ros.matches): no data
        want_pubs = {f"{ns}/agent_{i}/control", f"{ns}/_matched", "/rosout",
                     "/parameter_events", f"{ns}/agent_{i}/transition_event"}  # managed

        def graph(agent=agent):
            # the states are read by the agent's own node: one node per follower
            name, ns = agent.get_name(), agent.get_namespace()
            return (topics(agent.get_subscriber_names_and_types_by_node(name, ns)),
                    topics(agent.get_publisher_names_and_types_by_node(name, ns)))

        want = (want_subs, want_pubs)
        assert wait_until(lambda graph=graph, want=want: graph() == want, GRAPH_TIMEOUT), (
            f"agent {i}: subscriptions/publications {graph()} != {want}")


def test_one_node_per_follower_reads_the_states(lockstep_run):
    """The graph holds one node per follower (no helper node): each reads its own inputs."""
    net, _plant, agents, _result, _finished = lockstep_run
    names = {name for name, ns in agents[0].get_node_names_and_namespaces() if ns == net.ns}
    assert names == {"gain_server", "plant_sim", *(f"agent_{i}" for i in range(1, N + 1))}
    readers = {i.node_name for i in agents[0].get_subscriptions_info_by_topic(
        f"{net.ns}/agent_3/state")}
    assert readers == {"agent_3", "agent_4"}


# ----------------------------------------------------------------------------- (c)


def test_late_joining_agent_gets_the_latched_schedule(net, schedule_path):
    """An agent created after the schedule went out still receives it (transient_local)."""
    server = add_server(net, schedule_path)
    assert server.error is None and server.schedule_msg is not None
    agent = add_agent(net, 8, name="late_agent_8")
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    entry = load_schedule(schedule_path).agents[8]
    assert agent.neighbors == entry.neighbors and agent.pinned == entry.pinned
    for rho in (-1.0, -0.35, 0.0, 0.31, 1.0):
        np.testing.assert_array_equal(agent.table.K(rho), entry.tables["interpolated"].K(rho))


# ----------------------------------------------------------------------------- (d)


def _lifecycle(net: Network, client: Node, node_name: str):
    """``(get_state, change)``: the node's state label, a transition by label (its result),
    through its lifecycle services as ``ros2 lifecycle get/set`` calls them (an answer
    Fast DDS loses is asked again: lpv_ros.lifecycle_call)."""
    from lifecycle_msgs.msg import Transition

    from lpv_ros.lifecycle_call import LifecycleClient

    node = LifecycleClient(client, f"{net.ns}/{node_name}")
    assert wait_until(node.ready, GRAPH_TIMEOUT)
    ids = {"configure": Transition.TRANSITION_CONFIGURE,
           "activate": Transition.TRANSITION_ACTIVATE,
           "deactivate": Transition.TRANSITION_DEACTIVATE,
           "cleanup": Transition.TRANSITION_CLEANUP}

    def answer(pending):
        out = []
        assert wait_until(lambda: out.append(pending.poll()) or out[-1] is not None,
                          RUN_TIMEOUT), "no answer from the lifecycle service"
        return out[-1]

    def state() -> str:
        return answer(node.state()).current_state.label

    def change(label: str) -> bool:
        return answer(node.transition(ids[label]))

    return state, change


def test_the_gain_server_is_a_managed_node(net, schedule_path):
    """``autostart:=false``: unconfigured and silent; *configure* loads and checks the
    schedule (inactive: still nothing on the wire); *activate* publishes it latched;
    *deactivate* withdraws it (a reader that joins then gets none); *activate* serves the
    same schedule again; *cleanup* forgets it."""
    server = add_server(net, schedule_path, autostart=False)
    manager = net.add(Node("manager", **net.kw))
    state, change = _lifecycle(net, manager, "gain_server")

    def joiner() -> list:
        got: list = []
        probe = net.add(Node(f"probe_{uuid.uuid4().hex[:6]}", **net.kw))
        probe.create_subscription(GainSchedule, "gain_schedule", got.append,
                                  profile(SCHEDULE_QOS))
        return got

    assert state() == "unconfigured" and server.schedule_msg is None
    assert server.publisher is None and server.count_publishers("gain_schedule") == 0
    assert change("configure") and state() == "inactive"
    assert server.error is None and server.proof_checked and server.schedule_msg is None
    assert change("activate") and state() == "active"
    first = joiner()
    assert wait_until(lambda: len(first) == 1, GRAPH_TIMEOUT)
    assert first[0].digest == server.schedule_msg.digest
    assert change("deactivate") and state() == "inactive"
    assert server.publisher is None
    late = joiner()
    assert not wait_until(lambda: bool(late), 0.5)  # withdrawn: a reader joining gets none
    assert change("activate") and state() == "active"
    assert wait_until(lambda: len(late) == 1, GRAPH_TIMEOUT)
    assert late[0].digest == first[0].digest  # the same schedule, the same proof
    assert change("deactivate") and change("cleanup") and state() == "unconfigured"
    assert server.schedule_msg is None


def test_a_gain_server_that_cannot_configure_stays_unconfigured(net, tmp_path):
    """A bad schedule file: *configure* fails with the one-line error, nothing published."""
    server = net.add(GainServer(parameter_overrides=params(
        schedule_file=str(tmp_path / "missing.json"), autostart=False), **net.kw))
    manager = net.add(Node("manager", **net.kw))
    state, change = _lifecycle(net, manager, "gain_server")
    assert not change("configure") and state() == "unconfigured"
    assert "schedule file not found" in server.error and server.publisher is None


def test_unknown_agent_id_publishes_nothing(net, schedule_path, capfd):
    """agent_id 99 logs one clear error and advertises nothing but the node defaults."""
    add_server(net, schedule_path)
    agent = add_agent(net, 99)
    assert wait_until(lambda: agent.error is not None, GRAPH_TIMEOUT)
    expected = "agent_id 99 not in schedule for scenario paper_example (followers 1..20)"
    assert agent.error == expected
    assert not agent.configured and agent.controls_published == 0
    name, ns = agent.get_name(), agent.get_namespace()
    assert topics(agent.get_publisher_names_and_types_by_node(name, ns)) <= {
        "/rosout", "/parameter_events", f"{net.ns}/agent_99/transition_event"}
    assert topics(agent.get_subscriber_names_and_types_by_node(name, ns)) <= {
        f"{net.ns}/gain_schedule"}
    logged = capfd.readouterr().err
    assert "[ERROR]" in logged and expected in logged, logged


def _assert_nothing_published(net: Network, server: GainServer) -> None:
    """Configure failed: the server stays unconfigured, with no writer of gain_schedule
    (a managed node advertises its topic only once active), and a reader gets nothing."""
    received: list[GainSchedule] = []
    probe = net.add(Node("probe", **net.kw))
    sub = probe.create_subscription(GainSchedule, "gain_schedule", received.append,
                                    profile(SCHEDULE_QOS))
    assert not wait_until(lambda: bool(received) or sub.get_publisher_count() > 0, 0.5)
    assert server.publisher is None and server.schedule_msg is None
    assert server.count_publishers("gain_schedule") == 0


def test_gain_server_with_wrong_expected_hash_publishes_nothing(net, paper, schedule_path):
    """expected_hash mismatch: one error naming both hashes, no schedule on the wire."""
    server = add_server(net, schedule_path, expected_hash="0" * 64)
    true_hash = paper[1]["scenario_hash"]
    assert server.error is not None and true_hash in server.error and "0" * 64 in server.error
    _assert_nothing_published(net, server)


def test_gain_server_with_other_scenario_publishes_nothing(net, paper, schedule_path,
                                                           paper_yaml, tmp_path):
    """A scenario whose content differs from the schedule's: both hashes named."""
    text = paper_yaml.read_text()
    assert "horizon: 12.0" in text
    other = tmp_path / "other.yaml"
    other.write_text(text.replace("horizon: 12.0", "horizon: 11.0"))
    other_hash = load_scenario(str(other)).content_hash()
    server = net.add(GainServer(parameter_overrides=params(
        schedule_file=str(schedule_path), scenario=str(other)), **net.kw))
    assert server.error is not None
    assert paper[1]["scenario_hash"] in server.error and other_hash in server.error
    _assert_nothing_published(net, server)


class SilentAgent(Node):
    """Stands in for follower i: reads what agent i reads, never sends a valid u_i.

    On its own state it answers with a malformed control (p + 1 values), which the plant
    must reject.
    """

    def __init__(self, i: int, neighbors: list[int], pinned: bool, p: int, **kwargs) -> None:
        super().__init__(f"agent_{i}", **kwargs)
        self.i, self.p = i, p
        self.subs = [self.create_subscription(AgentState, f"agent_{j}/state",
                                              self.state_callback, 10)
                     for j in [i, *neighbors, *([0] if pinned else [])]]
        self.rho_sub = self.create_subscription(SchedulingParameter, "rho",
                                                lambda _msg: None, 10)
        self.control_pub = self.create_publisher(ControlInput, f"agent_{i}/control", 10)

    def state_callback(self, msg: AgentState) -> None:
        """Answer the own state with a control of the wrong length."""
        if msg.id == self.i:
            self.control_pub.publish(ControlInput(id=self.i, u=[0.0] * (self.p + 1),
                                                  step=msg.step))


def network_with_stand_in(net: Network, schedule_path: Path, stand_in: type, i: int = 7):
    """A gain server and the 20 followers, follower i replaced by ``stand_in``."""
    sched = load_schedule(schedule_path)
    add_server(net, schedule_path)
    for j in range(1, N + 1):
        if j == i:
            a = sched.agents[i]
            net.add(stand_in(i, a.neighbors, a.pinned, sched.p, **net.kw))
        else:
            add_agent(net, j)


def test_plant_times_out_naming_the_silent_agent(net, schedule_path, tmp_path):
    """A follower that never answers ends the run with 'timeout' after `timeout` s."""
    network_with_stand_in(net, schedule_path, SilentAgent)
    result_file = tmp_path / "timeout.json"
    plant = net.add(PlantSim(parameter_overrides=params(
        horizon=HORIZON, timeout=1.0, result_file=str(result_file)), **net.kw))
    assert plant.done_event.wait(RUN_TIMEOUT), f"no end; missing: {plant.network_gaps()}"
    assert plant.status == "timeout"
    assert plant.reason == "step 0: no control from agent_7 after 1.0 s"
    res = json.loads(result_file.read_text())
    assert res["status"] == "timeout" and res["steps"] == 0
    assert res["missed_per_agent"]["7"] == 1 and res["missed_steps"] == 1
    assert res["missed_by_step"] == {"0": [7]}
    assert res["controls_rejected"] >= 1  # the malformed control of the stand-in


class FakePlant(Node):
    """Publishes hand-made rho and states for one follower and records its controls."""

    def __init__(self, i: int, reads: list[int], **kwargs) -> None:
        super().__init__("fake_plant", **kwargs)
        self.i = i
        self.state_pubs = {j: self.create_publisher(AgentState, f"agent_{j}/state", 10)
                           for j in reads}
        self.rho_pub = self.create_publisher(SchedulingParameter, "rho", 10)
        self.controls: list[ControlInput] = []
        self.sub = self.create_subscription(ControlInput, f"agent_{i}/control",
                                            self.controls.append, 10)

    def matched(self) -> bool:
        """Whether the agent reads every topic and the control writer is matched."""
        return (all(p.get_subscription_count() >= 1 for p in self.state_pubs.values())
                and self.rho_pub.get_subscription_count() >= 1
                and self.sub.get_publisher_count() >= 1)

    def send(self, step: int, rho: float = 0.5, bad: dict | None = None) -> None:
        """Publish one step as the plant does (rho, then the states by id); ``bad`` maps
        an agent id to the x to send instead."""
        self.rho_pub.publish(SchedulingParameter(rho=rho, step=step))
        for j, pub in sorted(self.state_pubs.items()):
            x = (bad or {}).get(j, [0.1 * j, 0.0])
            pub.publish(AgentState(id=j, x=[float(v) for v in x], step=step))


def agent_with_fake_plant(net: Network, schedule_path: Path, i: int = 8):
    """Follower i (8: neighbour 7, pinned) configured, fed by a FakePlant; (agent, fake, entry)."""
    add_server(net, schedule_path)
    entry = load_schedule(schedule_path).agents[i]
    agent = add_agent(net, i)
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    fake = net.add(FakePlant(i, [i, *entry.neighbors, 0], **net.kw))
    assert wait_until(fake.matched, GRAPH_TIMEOUT)
    return agent, fake, entry


def send_served(agent: AgentNode, fake: FakePlant, step: int, **kw) -> None:
    """Send one step and wait until the agent answered it (a control or none, if bad).

    One step at a time: an agent that holds several complete steps answers the newest.
    """
    fake.send(step, **kw)
    assert wait_until(lambda: agent.last_step >= step, GRAPH_TIMEOUT), agent.summary()


def test_agent_skips_steps_with_bad_inputs(net, schedule_path, capfd):
    """NaN or wrong-length states and rho outside Gamma: logged, no control that step."""
    agent, fake, entry = agent_with_fake_plant(net, schedule_path)
    send_served(agent, fake, 0)
    send_served(agent, fake, 1, bad={7: [float("nan"), 0.0]})
    send_served(agent, fake, 2, rho=1.5)
    fake.send(3, bad={0: [0.0, 0.0, 0.0]})  # x_0 undecodable: step 3 never complete
    assert wait_until(lambda: agent.bad_steps >= 3, GRAPH_TIMEOUT)
    send_served(agent, fake, 4)
    assert wait_until(lambda: len(fake.controls) >= 2 and agent.bad_steps >= 3, GRAPH_TIMEOUT)
    assert [c.step for c in fake.controls] == [0, 4]
    assert agent.bad_steps == 3
    K = entry.tables["interpolated"].K(0.5)
    x8, x7, x0 = np.array([0.8, 0.0]), np.array([0.7, 0.0]), np.array([0.0, 0.0])
    np.testing.assert_allclose(np.asarray(fake.controls[-1].u), -K @ ((x7 - x8) + (x0 - x8)),
                               rtol=1e-12)
    logged = capfd.readouterr().err
    assert "step 1: no control: state of agent 7 is not finite" in logged, logged


def test_agent_serves_a_step_whose_inputs_come_after_its_wake_input(net, schedule_path):
    """Agent 8 is woken by x_8, the last of its inputs the plant publishes.  x_8 first, rho
    and the other states 0.2 s later (DDS does not order across topics): the agent waits
    for them in its wait set (its wake set changes) and answers once, then goes back to
    waking on x_8 alone; a step sent in the plant's order is served from one wake."""
    agent, fake, _entry = agent_with_fake_plant(net, schedule_path)
    steps = agent.inputs.steps
    assert steps.wake_key is None and len(steps.wake_subscriptions()) == 4  # none delivered
    fake.state_pubs[8].publish(AgentState(id=8, x=[0.8, 0.0], step=0))
    assert wait_until(lambda: steps.late_states == 1, GRAPH_TIMEOUT)
    assert fake.controls == [] and agent.last_step == -1 and steps.wake_key == 8
    assert len(steps.wake_subscriptions()) == 4  # rho and x_0, x_7, x_8
    fake.rho_pub.publish(SchedulingParameter(rho=0.5, step=0))
    for j in (0, 7):
        fake.state_pubs[j].publish(AgentState(id=j, x=[0.1 * j, 0.0], step=0))
    assert wait_until(lambda: len(fake.controls) >= 1, GRAPH_TIMEOUT)
    assert agent.inputs.steps.late_states == 1 and fake.controls[0].step == 0
    fake.send(1)  # in order again: served from one wake
    assert wait_until(lambda: len(fake.controls) >= 2, GRAPH_TIMEOUT)
    assert fake.controls[1].step == 1 and agent.inputs.steps.late_states == 1
    assert agent.inputs.steps.wake_subscriptions() == [agent.inputs.steps.wake_sub]


def test_hub_agent_joining_late_does_not_take_the_others_wake(net, schedule_path):
    """A reader created late in a hub does not stop the other agents' steps.

    The hub is woken once a step by one input, the last the plant publishes of those it
    reads.  Agent 2 joins a hub where agent 1 runs: its new reader of x_2 outranks every
    input so far, but a new reader receives nothing until the plant's writer has matched
    it (here: x_2 has no writer yet).  Had it become the wake input at once, nothing
    would wake the hub, and agent 1 would answer only at the loop's next poll (a minute
    away here; in a realtime run its readers' 10-sample histories overflow meanwhile and
    steps are lost for good).  Agent 1 answers every step from its wake; agent 2 from
    the first steps its x_2 comes, which then wakes the hub.
    """
    add_server(net, schedule_path)
    hub = net.add(AgentHub(hub_node_name(1, 2), **net.kw))

    def join(i: int) -> AgentNode:
        agent = net.add(GroupedFollower(f"agent_{i}", hub=hub, parameter_overrides=params(
            agent_id=i), **net.kw))
        assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
        return agent

    first = join(1)  # pinned, no neighbours: x_0, x_1 and rho
    fake = net.add(FakePlant(1, [0, 1], **net.kw))
    assert wait_until(fake.matched, GRAPH_TIMEOUT)
    for k in range(3):
        send_served(first, fake, k)
    second = join(2)  # x_1, x_2 and rho: x_2 outranks the hub's inputs so far
    net.loop.defer_service(60.0)  # no poll of the hub from now on: only wakes
    for k in range(3, 8):
        send_served(first, fake, k)
    assert second.controls_published == 0 and hub.inputs.steps.wake_key == 1
    x2 = fake.create_publisher(AgentState, "agent_2/state", 10)  # the late match
    assert wait_until(lambda: x2.get_subscription_count() >= 1, GRAPH_TIMEOUT)
    fake.state_pubs[2] = x2
    for k in range(8, 12):
        send_served(first, fake, k)
    assert wait_until(lambda: second.last_step >= 11, GRAPH_TIMEOUT), second.summary()
    assert hub.inputs.steps.wake_key == 2 and first.controls_published == 12


def test_agent_answers_only_the_newest_of_the_steps_it_holds(net, schedule_path):
    """Five complete steps queued while the agent was busy: it answers step 4 alone.

    A follower that fell behind takes the newest state and skips the stale steps: it
    never answers a step older than the newest complete one it holds.
    """
    agent, fake, _entry = agent_with_fake_plant(net, schedule_path)
    send_served(agent, fake, 0)
    with net.paused():  # one participant: each publish is queued at the reader at once
        for k in range(1, 6):
            fake.send(k)
    assert wait_until(lambda: agent.last_step >= 5, GRAPH_TIMEOUT), agent.summary()
    assert wait_until(lambda: len(fake.controls) >= 2, GRAPH_TIMEOUT)
    assert [c.step for c in fake.controls] == [0, 5]
    assert agent.summary()["skipped_steps"] == 4 and agent.controls_published == 2


def test_agent_answers_a_step_sent_again_with_the_same_control(net, schedule_path):
    """The lockstep plant's second send of a step (its u was lost) gets the same u again."""
    agent, fake, _entry = agent_with_fake_plant(net, schedule_path)
    fake.send(0)
    assert wait_until(lambda: len(fake.controls) >= 1, GRAPH_TIMEOUT)
    fake.send(0)  # as the plant does after 1 s without this agent's control
    assert wait_until(lambda: len(fake.controls) >= 2, GRAPH_TIMEOUT)
    first, again = fake.controls[:2]
    assert (again.step, list(again.u), again.stamp) == (first.step, list(first.u), first.stamp)
    assert agent.resent == 1 and agent.controls_published == 1 and agent.conflicts == 0
    fake.send(1)
    assert wait_until(lambda: len(fake.controls) >= 3, GRAPH_TIMEOUT)
    assert fake.controls[2].step == 1 and agent.resent == 1


def test_plant_gives_up_waiting_for_an_absent_network(net, tmp_path):
    """With start_timeout, a plant nobody listens to ends with 'timeout', naming the gaps."""
    result_file = tmp_path / "absent.json"
    plant = net.add(PlantSim(parameter_overrides=params(
        horizon=HORIZON, start_timeout=0.3, result_file=str(result_file)), **net.kw))
    assert plant.done_event.wait(RUN_TIMEOUT)
    assert plant.status == "timeout" and not plant.started
    assert plant.reason.startswith("network not ready after 0.3 s: agent_0/state lacks "
                                   "agent_1, agent_12, agent_15, agent_8")
    res = json.loads(result_file.read_text())
    assert res["status"] == "timeout" and res["steps"] == 0


# ----------------------------------------------------------------------------- integrity


def test_extra_reader_does_not_stand_in_for_an_agent(net, schedule_path, tmp_path):
    """Defect 6: a reader of every topic (a hand-started recorder) is not agent_5."""
    add_server(net, schedule_path)
    for i in range(1, N + 1):
        if i != 5:
            add_agent(net, i)
    probe = net.add(Node("recorder_by_hand", **net.kw))
    for j in range(N + 1):
        probe.create_subscription(AgentState, f"agent_{j}/state", lambda _m: None, 10)
    probe.create_subscription(SchedulingParameter, "rho", lambda _m: None, 10)
    plant = net.add(PlantSim(parameter_overrides=params(
        horizon=HORIZON, start_timeout=3.0, result_file=str(tmp_path / "r.json")), **net.kw))
    assert plant.done_event.wait(RUN_TIMEOUT)
    assert plant.status == "timeout" and not plant.started, plant.reason
    assert "agent_5/state lacks agent_5" in plant.reason, plant.reason
    assert "no control writer from agent_5" in plant.reason


def test_second_rho_publisher_is_reported_and_its_values_refused(net, schedule_path):
    """Defect 7: two writers on rho are logged once; a different rho for a step is refused."""
    add_server(net, schedule_path)
    entry = load_schedule(schedule_path).agents[8]
    agent = add_agent(net, 8)
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    fake = net.add(FakePlant(8, [8, *entry.neighbors, 0], **net.kw))
    rogue = net.add(Node("rogue_rho", **net.kw))
    rogue_pub = rogue.create_publisher(SchedulingParameter, "rho", 10)
    assert wait_until(fake.matched, GRAPH_TIMEOUT)
    assert wait_until(lambda: rogue_pub.get_subscription_count() >= 1, GRAPH_TIMEOUT)
    fake.send(0, rho=0.5)
    assert wait_until(lambda: len(fake.controls) >= 1, GRAPH_TIMEOUT)
    rogue_pub.publish(SchedulingParameter(rho=0.9, step=0))  # a second value for step 0
    assert wait_until(lambda: agent.conflicts >= 1, GRAPH_TIMEOUT)
    assert wait_until(lambda: any(e["kind"] == "multiple_publishers" for e in agent.events),
                      GRAPH_TIMEOUT)
    ev = [e for e in agent.events if e["kind"] == "multiple_publishers"]
    assert len(ev) == 1 and ev[0]["topic"].endswith("/rho") and "rogue_rho" in ev[0]["detail"]
    assert [c.step for c in fake.controls] == [0]  # the refused value made no control
    assert agent.summary()["conflicts"] == 1


def test_agent_keeps_its_table_against_another_design(net, schedule_path, tmp_path):
    """Defect 3: with expected_hash set, another design's schedule is refused once."""
    sched = load_schedule(schedule_path)
    add_server(net, schedule_path)
    agent = net.add(AgentNode("agent_3", parameter_overrides=params(
        agent_id=3, expected_hash=sched.scenario_hash), **net.kw))
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    sc = load_scenario("paper_example")
    sc.override_design(corners=0.5)
    other = tmp_path / "other.json"
    other.write_text(json.dumps(schedule_dict(synthesize(sc))))
    net.add(GainServer("rogue_server", parameter_overrides=params(
        schedule_file=str(other)), **net.kw))
    assert wait_until(lambda: agent.schedules_refused >= 1, GRAPH_TIMEOUT)
    assert agent.digest == sched.raw["digests"]["interpolated"]
    refused = [e for e in agent.events if e["kind"] == "schedule_refused"]
    assert len(refused) == 1 and "expected" in refused[0]["detail"]


# ----------------------------------------------------------------------------- faults


def test_restarted_gain_server_is_taken_silently(net, schedule_path):
    """A gain server that dies and comes back with the same schedule changes nothing."""
    server = add_server(net, schedule_path)
    agent = add_agent(net, 4)
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    digest, received = agent.digest, agent.schedules_received
    net.executor.remove_node(server)
    net.nodes.remove(server)
    server.destroy_node()
    again = add_server(net, schedule_path)
    assert wait_until(lambda: again.publisher.get_subscription_count() >= 1, GRAPH_TIMEOUT)
    sub = agent._schedule_sub
    assert wait_until(lambda: sub.get_publisher_count() == 1, GRAPH_TIMEOUT)
    # the latched schedule reaches the agent again
    assert wait_until(lambda: agent.schedules_received > received, GRAPH_TIMEOUT)
    assert agent.digest == digest and agent.schedules_refused == 0
    assert agent.events == [] and agent.error is None


def test_agent_reports_a_stale_neighbour_once(net, schedule_path):
    """A neighbour's state that stops arriving is logged once; no control meanwhile."""
    agent, fake, entry = agent_with_fake_plant(net, schedule_path)
    for k in range(5):
        send_served(agent, fake, k)
    assert wait_until(lambda: len(fake.controls) >= 5, GRAPH_TIMEOUT)
    silent = fake.state_pubs.pop(7)  # neighbour 7's state stops
    for k in range(5, 30):
        fake.send(k)
    assert wait_until(lambda: agent.stale_inputs >= 1, GRAPH_TIMEOUT)
    stale = [e for e in agent.events if e["kind"] == "stale_input"]
    assert len(stale) == 1 and stale[0]["topic"].endswith("agent_7/state")
    assert len(fake.controls) == 5  # held: the plant keeps the last u
    fake.state_pubs[7] = silent
    for k in range(30, 33):
        send_served(agent, fake, k)
    assert wait_until(lambda: len(fake.controls) >= 8, GRAPH_TIMEOUT)
    again = [e for e in agent.events if e["kind"] == "stale_input"]
    assert len(again) == 1, [(e["detail"], e["wall_time"]) for e in again]


class DeafOnceAgent(SilentAgent):
    """Stands in for follower i: misses the first delivery of every step, answers repeats."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.seen: dict[int, int] = {}

    def state_callback(self, msg: AgentState) -> None:
        """Answer its own state with u = 0, but only the second time a step arrives."""
        if msg.id != self.i:
            return
        self.seen[msg.step] = self.seen.get(msg.step, 0) + 1
        if self.seen[msg.step] == 2:
            self.control_pub.publish(ControlInput(id=self.i, u=[0.0] * self.p, step=msg.step))


def test_lockstep_plant_sends_a_step_again(net, schedule_path, tmp_path):
    """A control missing for 1 s makes the lockstep plant send the step again: the run ends."""
    network_with_stand_in(net, schedule_path, DeafOnceAgent)
    result_file = tmp_path / "repeat.json"
    plant = net.add(PlantSim(parameter_overrides=params(
        horizon=3 * PERIOD, timeout=3.0, result_file=str(result_file)), **net.kw))
    assert plant.done_event.wait(RUN_TIMEOUT), f"no end; missing: {plant.network_gaps()}"
    res = json.loads(result_file.read_text())
    assert res["status"] == "done" and res["steps"] == 3, res["reason"]
    assert res["republished_steps"] == 3  # every step once, for agent 7
    assert res["conflicts"] == 0  # the other agents ignored the identical repeats

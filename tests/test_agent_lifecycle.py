# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The followers as managed nodes (issue 32): their transitions through lifecycle services.

In one process, on the network helpers of tests/test_nodes_inprocess.py.  A follower on
its own is the managed node ``agent_<i>``: with ``autostart:=false`` it answers nothing
until configured and activated.  The followers of an ``agent_group`` process have no
lifecycle services (and no ``transition_event`` writer) of their own: the hidden
``_agents_<lo>_<hi>`` drives them all, with or without shared inputs.  *deactivate* stops
the controls (the inputs are still stored), *activate* answers the step that came
meanwhile; in lockstep an agent process deactivated mid-run leaves J_live equal to the
reference in every bit.  A parameter of the wrong type is one line and exit status 1.
"""
# ruff: noqa: F811 - the network's fixtures are imported, and named by the tests that use them

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the in-process network helpers
from rclpy.node import Node  # noqa: E402
from test_nodes_inprocess import (  # noqa: E402
    GRAPH_TIMEOUT,
    RUN_TIMEOUT,
    FakePlant,
    N,
    _lifecycle,
    add_agent,
    add_server,
    net,  # noqa: F401 - fixture
    paper,  # noqa: F401 - fixture
    params,
    schedule_path,  # noqa: F401 - fixture
    topics,
    wait_until,
)

from agent_node.agent_group import _agent, build_parser  # noqa: E402
from agent_node.agent_hub import AgentHub  # noqa: E402
from agent_node.agent_node import AgentNode  # noqa: E402
from agent_node.manager import FollowerManager  # noqa: E402
from lpv_core.gains import load_schedule  # noqa: E402
from lpv_msgs.msg import ControlInput  # noqa: E402
from lpv_ros.topics import RHO, hub_node_name  # noqa: E402
from plant_sim.plant_sim_node import PlantSim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The services rclpy gives a managed node (lifecycle_msgs), by their last name.
LIFECYCLE_SERVICES = {"change_state", "get_state", "get_available_states",
                      "get_available_transitions", "get_transition_graph"}
#: Seconds in which nothing may arrive where nothing is expected (in one process).
QUIET = 0.5
PERIOD = 0.005
#: 200 steps: a deactivation asked after step 5 lands mid-run.
HORIZON = 1.0
#: Seconds an agent process stays inactive mid-run: past the lockstep plant's 1 s resend
#: of a step, well within its timeout.
PAUSE = 1.5
PLANT_TIMEOUT = 10.0
#: Seconds for what was on the wire at a deactivation to arrive (in one process: ms).
SETTLE = 0.2


class GroupPlant(FakePlant):
    """A :class:`FakePlant` feeding followers ``ids`` and recording each one's controls."""

    def __init__(self, ids: list[int], reads: list[int], **kwargs) -> None:
        super().__init__(ids[0], reads, **kwargs)
        self.got = {i: [] for i in ids}
        self.got[ids[0]] = self.controls
        self.control_subs = [self.create_subscription(ControlInput, f"agent_{i}/control",
                                                      self.got[i].append, 10)
                             for i in ids[1:]]

    def matched(self) -> bool:
        """Every follower reads its inputs and each control writer is matched."""
        return super().matched() and all(s.get_publisher_count() >= 1
                                         for s in self.control_subs)

    def steps(self) -> dict[int, list[int]]:
        """The steps each follower answered, in order."""
        return {i: [c.step for c in got] for i, got in self.got.items()}


def reads_of(schedule_path: Path, ids: list[int]) -> list[int]:
    """The states followers ``ids`` read (their own, their neighbours', x_0 if pinned)."""
    agents = load_schedule(schedule_path).agents
    return sorted({j for i in ids for j in (i, *agents[i].neighbors,
                                            *([0] if agents[i].pinned else []))})


def services_of(client: Node, name: str, ns: str) -> set[str]:
    """The last names of the services node ``name`` offers, as the ROS graph shows them."""
    return {s.rsplit("/", 1)[-1] for s, _types in
            client.get_service_names_and_types_by_node(name, ns)}


def stored(inputs, step: int) -> bool:
    """Whether ``inputs`` (an AgentInputs) hold rho of ``step``."""
    return inputs is not None and inputs.newest(RHO) >= step


# ----------------------------------------------------------------------------- alone


def test_a_lone_follower_with_autostart_false_answers_only_once_active(net, schedule_path):
    """Unconfigured: no schedule read, nothing advertised; *configure*: the schedule comes
    and the data topics are set up, but a step is only stored; *activate*: that step is
    answered; *deactivate*: no control (the next step stored), *activate* answers it;
    *cleanup* withdraws the control writer, and *configure* + *activate* serve again."""
    i = 8
    add_server(net, schedule_path)
    agent = net.add(AgentNode(f"agent_{i}", parameter_overrides=params(
        agent_id=i, autostart=False), **net.kw))
    manager = net.add(Node("manager", **net.kw))
    state, change = _lifecycle(net, manager, f"agent_{i}")
    fake = net.add(FakePlant(i, reads_of(schedule_path, [i]), **net.kw))
    assert state() == "unconfigured" and agent.error is None
    assert LIFECYCLE_SERVICES <= services_of(manager, f"agent_{i}", net.ns)
    name, ns = agent.get_name(), agent.get_namespace()
    assert topics(agent.get_subscriber_names_and_types_by_node(name, ns)) == set()
    assert not wait_until(lambda: agent.configured or fake.sub.get_publisher_count() > 0,
                          QUIET)
    assert change("configure") and state() == "inactive"
    assert wait_until(lambda: agent.configured, GRAPH_TIMEOUT), agent.error
    assert wait_until(fake.matched, GRAPH_TIMEOUT)  # inactive, the endpoints are there
    fake.send(0)
    assert wait_until(lambda: stored(agent.inputs, 0), GRAPH_TIMEOUT)
    assert not wait_until(lambda: bool(fake.controls), QUIET) and agent.last_step == -1
    assert change("activate") and state() == "active"
    assert wait_until(lambda: len(fake.controls) == 1, GRAPH_TIMEOUT)
    assert fake.controls[0].step == 0  # the step stored while inactive, answered now
    assert change("deactivate") and state() == "inactive"
    fake.send(1)
    assert wait_until(lambda: stored(agent.inputs, 1), GRAPH_TIMEOUT)
    assert not wait_until(lambda: len(fake.controls) > 1, QUIET)
    assert change("activate")
    assert wait_until(lambda: len(fake.controls) == 2, GRAPH_TIMEOUT)
    assert fake.controls[1].step == 1 and agent.controls_published == 2
    assert change("deactivate") and change("cleanup") and state() == "unconfigured"
    assert not agent.configured and agent.inputs is None
    assert wait_until(lambda: fake.sub.get_publisher_count() == 0, GRAPH_TIMEOUT)
    assert change("configure") and change("activate")
    assert wait_until(lambda: agent.configured and fake.matched(), GRAPH_TIMEOUT)
    fake.send(0)  # a new buffer: the plant's run starts over for it
    assert wait_until(lambda: len(fake.controls) == 3, GRAPH_TIMEOUT)
    assert [t["transition"] for t in agent.transitions] == [
        "configure", "activate", "deactivate", "activate", "deactivate", "cleanup",
        "configure", "activate"]


# ----------------------------------------------------------------------------- grouped


@pytest.mark.parametrize("shared", [True, False], ids=["shared_inputs", "own_inputs"])
def test_a_group_s_hidden_manager_drives_every_follower(net, schedule_path, shared):
    """``agent_group --ids 1-3``: the lifecycle services are the hidden ``_agents_1_3``'s
    only (no follower has one, nor a ``transition_event`` writer); its transitions take
    all three followers through configure, activate, deactivate, activate and cleanup."""
    ids = [1, 2, 3]
    add_server(net, schedule_path)
    opts = build_parser().parse_args(["--ids", "1-3", *(["--shared-inputs"] * shared)])
    manager = net.add((AgentHub if shared else FollowerManager)(
        hub_node_name(1, 3), parameter_overrides=params(autostart=False), **net.kw))
    followers = [net.add(_agent(i, opts, manager if shared else None, manager, **net.kw))
                 for i in ids]
    client = net.add(Node("lifecycle_client", **net.kw))
    state, change = _lifecycle(net, client, "_agents_1_3")
    assert LIFECYCLE_SERVICES <= services_of(client, "_agents_1_3", net.ns)
    for i in ids:
        assert not LIFECYCLE_SERVICES & services_of(client, f"agent_{i}", net.ns)
    plant = net.add(GroupPlant(ids, reads_of(schedule_path, ids), **net.kw))

    def inputs() -> list:
        return [manager.inputs] if shared else [f.inputs for f in followers]

    assert state() == "unconfigured" and manager.transitions == []
    assert not wait_until(lambda: any(f.configured for f in followers), QUIET)
    assert change("configure") and state() == "inactive"
    assert wait_until(lambda: all(f.configured for f in followers), GRAPH_TIMEOUT)
    assert wait_until(plant.matched, GRAPH_TIMEOUT)
    for i in ids:  # a grouped follower writes its control only (and, alone, _matched)
        writers = topics(client.get_publisher_names_and_types_by_node(f"agent_{i}", net.ns))
        assert not any(t.endswith("transition_event") for t in writers), writers
    plant.send(0)
    assert wait_until(lambda: all(stored(x, 0) for x in inputs()), GRAPH_TIMEOUT)
    assert not wait_until(lambda: any(plant.got.values()), QUIET)
    assert change("activate") and state() == "active"
    assert wait_until(lambda: plant.steps() == {i: [0] for i in ids}, GRAPH_TIMEOUT)
    assert change("deactivate") and state() == "inactive"
    plant.send(1)
    assert wait_until(lambda: all(stored(x, 1) for x in inputs()), GRAPH_TIMEOUT)
    assert not wait_until(lambda: plant.steps() != {i: [0] for i in ids}, QUIET)
    assert change("activate")
    assert wait_until(lambda: plant.steps() == {i: [0, 1] for i in ids}, GRAPH_TIMEOUT)
    assert change("deactivate") and change("cleanup") and state() == "unconfigured"
    assert not any(f.configured or f.inputs is not None for f in followers)
    assert wait_until(lambda: not any(s.get_publisher_count() for s in plant.control_subs),
                      GRAPH_TIMEOUT)
    assert [t["transition"] for t in manager.transitions] == [
        "configure", "activate", "deactivate", "activate", "deactivate", "cleanup"]


def test_a_follower_that_cannot_configure_refuses_its_group_s_configure(net, tmp_path):
    """A key file that cannot be read: the manager's *configure* fails naming the follower
    (one line), every follower stays unconfigured."""
    opts = build_parser().parse_args(["--ids", "1-2", "--shared-inputs",
                                      "--key-file", str(tmp_path / "missing.key")])
    hub = net.add(AgentHub(hub_node_name(1, 2), parameter_overrides=params(autostart=False),
                           **net.kw))
    followers = [net.add(_agent(i, opts, hub, **net.kw)) for i in (1, 2)]
    state, change = _lifecycle(net, net.add(Node("lifecycle_client", **net.kw)),
                               "_agents_1_2")
    assert not change("configure") and state() == "unconfigured"
    assert hub.error.startswith("agent_1: ") and "missing.key" in hub.error
    assert not any(f._schedule_sub is not None for f in followers) and hub.agents == []


def _env(**extra) -> dict:
    """The environment of a node process started from the source tree."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=os.pathsep.join(
        [str(ROOT / "agent_node"), os.environ.get("PYTHONPATH", "")]), **extra)


@pytest.mark.parametrize("shared", [True, False], ids=["shared_inputs", "own_inputs"])
def test_an_agent_group_process_is_driven_through_its_hidden_node(net, schedule_path, shared):
    """``agent_group --ids 1-3 --ros-args -p autostart:=false`` as its own process (its
    wait loop, which services the lifecycle services less often once all are active):
    nothing advertised until *configure*, no control until *activate*, none while
    deactivated, the pending step answered at *activate*; SIGINT ends it cleanly."""
    ids = [1, 2, 3]
    add_server(net, schedule_path)
    plant = net.add(GroupPlant(ids, reads_of(schedule_path, ids), **net.kw))
    client = net.add(Node("lifecycle_client", **net.kw))
    p = subprocess.Popen(
        [sys.executable, "-m", "agent_node.agent_group", "--ids", "1-3",
         *(["--shared-inputs"] * shared), "--ros-args", "-r", f"__ns:={net.ns}",
         "-p", "autostart:=false"], env=_env(ROS_DOMAIN_ID=str(net.domain_id)),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    writers = [plant.sub, *plant.control_subs]
    try:
        state, change = _lifecycle(net, client, "_agents_1_3")
        assert state() == "unconfigured"
        assert not wait_until(lambda: any(w.get_publisher_count() for w in writers), QUIET)
        assert change("configure") and state() == "inactive"
        assert wait_until(plant.matched, GRAPH_TIMEOUT)  # the schedule came: all set up
        plant.send(0)
        assert not wait_until(lambda: any(plant.got.values()), QUIET)
        assert change("activate")
        assert wait_until(lambda: plant.steps() == {i: [0] for i in ids}, GRAPH_TIMEOUT)
        plant.send(1)
        assert wait_until(lambda: plant.steps() == {i: [0, 1] for i in ids}, GRAPH_TIMEOUT)
        assert change("deactivate") and state() == "inactive"
        plant.send(2)
        assert not wait_until(lambda: plant.steps() != {i: [0, 1] for i in ids}, QUIET)
        assert change("activate")
        assert wait_until(lambda: plant.steps() == {i: [0, 1, 2] for i in ids},
                          GRAPH_TIMEOUT)
    finally:
        p.send_signal(signal.SIGINT)
        out = p.communicate(timeout=30)[0]
    assert p.returncode == 0 and "Traceback" not in out, out


# ----------------------------------------------------------------------------- lockstep


def test_an_agent_process_deactivated_mid_run_leaves_j_the_reference(net, paper, schedule_path,
                                                                     tmp_path):
    """Followers 1-10 alone, 11-20 one process (a hub).  After step 5 the process is
    deactivated for longer than the plant's 1 s resend: none of its followers sends a
    control meanwhile and the plant waits; activated again it answers the open step, and
    J_live equals the sampled reference in every bit (as lpv run computes J_reference)."""
    from lpv_bringup.run_report import reference

    grouped = list(range(11, N + 1))
    add_server(net, schedule_path)
    for i in range(1, 11):
        add_agent(net, i)
    opts = build_parser().parse_args(["--ids", "11-20", "--shared-inputs"])
    hub = net.add(AgentHub(hub_node_name(11, N), **net.kw))
    followers = [net.add(_agent(i, opts, hub, **net.kw)) for i in grouped]
    result = tmp_path / "plant.json"
    plant = net.add(PlantSim(parameter_overrides=params(
        scenario="paper_example", timing="lockstep", period=PERIOD, horizon=HORIZON,
        timeout=PLANT_TIMEOUT, result_file=str(result)), **net.kw))
    state, change = _lifecycle(net, net.add(Node("lifecycle_client", **net.kw)),
                               hub_node_name(11, N))
    # the plant's own step and the followers' own counts (a probe's queue can lag behind)
    assert wait_until(lambda: plant.loop is not None and plant.loop.k >= 5, RUN_TIMEOUT), \
        plant.network_gaps()
    assert change("deactivate") and state() == "inactive"
    time.sleep(SETTLE)  # what was on the wire at the deactivation arrives
    held, sent = plant.loop.k, sum(f.controls_published for f in followers)
    time.sleep(PAUSE)
    # inactive: no control, not even for the step sent again
    assert sum(f.controls_published for f in followers) == sent
    assert plant.loop.k == held < HORIZON / PERIOD  # mid-run: the plant waits for them
    assert change("activate") and state() == "active"
    assert plant.done_event.wait(RUN_TIMEOUT), plant.network_gaps()
    res = json.loads(result.read_text())
    assert res["status"] == "done" and res["steps"] == HORIZON / PERIOD, res["reason"]
    sc, sched = paper[0], load_schedule(schedule_path)
    assert res["J"] == reference(sc, sched, "interpolated", PERIOD, HORIZON)
    assert [t["transition"] for t in hub.transitions] == [
        "configure", "activate", "deactivate", "activate"]


# ----------------------------------------------------------------------------- start


@pytest.mark.parametrize(("ros_args", "line"), [
    (["-p", "agent_id:=x"], "parameter agent_id must be of type int, not str"),
    ([], "parameter agent_id = 0 is unset or invalid: set the follower id"),
    (["-p", "agent_id:=3", "-p", "mode:=fast"], "parameter mode = 'fast' is not one of"),
])
def test_a_refused_parameter_is_one_line_and_exit_status_1(ros_args, line):
    res = subprocess.run([sys.executable, "-m", "agent_node.agent_node", "--ros-args",
                          *ros_args], env=_env(ROS_DOMAIN_ID=str(
                              random.SystemRandom().randint(100, 230))),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1, res
    lines = [x for x in (res.stdout + res.stderr).splitlines() if x.strip()]
    assert len(lines) == 1 and "[ERROR]" in lines[0] and line in lines[0], lines
    assert "Traceback" not in res.stderr

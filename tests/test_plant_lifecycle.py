"""The plant as a managed node (issue 32): its transitions through its lifecycle services.

In one process, on the network helpers of tests/test_nodes_inprocess.py: with
``autostart:=false`` the plant waits unconfigured and silent; *configure* then
*activate* runs it; a refused *configure* is one line and FAILURE; *deactivate* mid-run
pauses a lockstep run (no step taken or published meanwhile) and *activate* goes on, with
J_live still the reference's in every bit; a realtime pause is not counted late: the
deadlines count again from the activation.
"""
# ruff: noqa: F811 - the network's fixtures are imported, and named by the tests that use them

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the in-process network helpers
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from test_nodes_inprocess import (  # noqa: E402
    GRAPH_TIMEOUT,
    RUN_TIMEOUT,
    N,
    Network,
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

from lpv_core.gains import load_schedule  # noqa: E402
from lpv_msgs.msg import AgentState  # noqa: E402
from lpv_ros import spin  # noqa: E402
from plant_sim.plant_sim_node import PlantSim, run  # noqa: E402
from plant_sim.stepping import START_STEPS  # noqa: E402

PERIOD = 0.005
#: Long enough that a deactivation requested after step 5 lands mid-run (200 steps).
PAUSE_HORIZON = 1.0
#: Seconds the plant stays inactive.
PAUSE = 1.0
#: Seconds for what was on the wire at a deactivation to arrive (in one process: ms).
SETTLE = 0.2


def plant_params(**extra) -> list:
    """A plant of the paper example that starts as soon as the network is matched."""
    return params(**{"scenario": "paper_example", "period": PERIOD, "discovery_wait": 0.0,
                     **extra})


def network(net: Network, schedule_path: Path) -> list:
    """The gain server and the 20 followers; a probe of x_0 (the plant's first state)."""
    add_server(net, schedule_path)
    for i in range(1, N + 1):
        add_agent(net, i)
    seen: list[int] = []  # the step of every x_0 received
    probe = net.add(Node("probe", **net.kw))
    probe.create_subscription(AgentState, "agent_0/state", lambda m: seen.append(m.step),
                              10 * N)
    return seen


def manager_of(net: Network):
    """``(state, change)`` of the plant's lifecycle services, from a manager node."""
    return _lifecycle(net, net.add(Node("manager", **net.kw)), "plant_sim")


def silent_for(net: Network, plant: PlantSim, seen: list, seconds: float) -> bool:
    """Whether the plant took, published and sent no step for ``seconds``: its own counts
    stand still and no state of a later step reaches the probe (whose queue may still
    deliver earlier ones: it can lag behind under one executor)."""
    k, published = plant.loop.k, plant.stepper.published_steps
    return not wait_until(lambda: (plant.loop.k, plant.stepper.published_steps) != (
        k, published) or max(seen, default=-1) > k, seconds)


def test_with_autostart_false_the_plant_waits_unconfigured_and_silent(net):
    plant = net.add(PlantSim(parameter_overrides=plant_params(autostart=False), **net.kw))
    state, _change = manager_of(net)
    assert state() == "unconfigured" and plant.error is None and plant.loop is None
    assert not wait_until(lambda: plant.count_publishers("rho") > 0, 0.5)
    name, ns = plant.get_name(), plant.get_namespace()
    assert topics(plant.get_publisher_names_and_types_by_node(name, ns)) <= {
        "/rosout", "/parameter_events", f"{net.ns}/plant_sim/transition_event"}
    assert topics(plant.get_subscriber_names_and_types_by_node(name, ns)) == set()
    assert not plant.started and plant.status is None and plant.transitions == []


def test_configure_then_activate_runs_and_cleanup_releases(net, schedule_path, tmp_path):
    seen = network(net, schedule_path)
    result = tmp_path / "plant.json"
    plant = net.add(PlantSim(parameter_overrides=plant_params(
        horizon=0.1, timeout=10.0, result_file=str(result), autostart=False), **net.kw))
    state, change = manager_of(net)
    assert change("configure") and state() == "inactive"
    assert plant.count_publishers("rho") == 1  # the endpoints exist, nothing goes out
    assert not wait_until(lambda: bool(seen) or plant.started, 0.5)
    assert change("activate") and state() == "active"
    assert plant.done_event.wait(RUN_TIMEOUT), plant.network_gaps()
    res = json.loads(result.read_text())
    assert res["status"] == "done" and res["steps"] == 20 and res["paused_seconds"] == 0.0
    assert change("deactivate") and change("cleanup") and state() == "unconfigured"
    assert wait_until(lambda: plant.count_publishers("rho") == 0, GRAPH_TIMEOUT)
    assert [t["transition"] for t in plant.transitions] == [
        "configure", "activate", "deactivate", "cleanup"]


def test_a_refused_configure_is_one_line_and_failure(net, capfd):
    plant = net.add(PlantSim(parameter_overrides=plant_params(
        scenario="no_such_scenario", autostart=False), **net.kw))
    state, change = manager_of(net)
    assert not change("configure") and state() == "unconfigured"
    assert plant.error.startswith("no_such_scenario: scenario: no such file")
    assert plant.count_publishers("rho") == 0 and plant.loop is None
    errors = [line for line in capfd.readouterr().err.splitlines() if "[ERROR]" in line]
    assert errors == [errors[0]] and errors[0].endswith(f"plant_sim not configured: "
                                                        f"{plant.error}"), errors
    assert plant.transitions[-1]["result"] == "failed"


@pytest.mark.parametrize("executor", ["waitset", "single"])
def test_a_lockstep_run_paused_mid_run_gives_the_reference_j(net, paper, schedule_path,
                                                             tmp_path, executor):
    """*deactivate* after step 5: nothing is taken or published while inactive (the
    controls of the open step wait in their readers, ``waitset``, or are dropped and asked
    for again at *activate*, ``single``); *activate* goes on with the open step, and J_live
    equals the sampled reference exactly (as lpv run computes J_reference)."""
    from lpv_bringup.run_report import reference

    seen = network(net, schedule_path)
    result = tmp_path / "plant.json"
    plant = net.add(PlantSim(parameter_overrides=plant_params(
        horizon=PAUSE_HORIZON, timeout=10.0, executor=executor, result_file=str(result),
        autostart=False), **net.kw))
    state, change = manager_of(net)
    assert change("configure") and change("activate")
    assert wait_until(lambda: plant.loop.k >= 5, RUN_TIMEOUT), plant.network_gaps()
    assert change("deactivate") and state() == "inactive"
    paused_at = plant.loop.k
    assert plant.status is None and paused_at < plant.steps  # mid-run
    time.sleep(SETTLE)
    assert silent_for(net, plant, seen, PAUSE)  # inactive: no step taken or published
    assert plant.loop.k == paused_at and max(seen) <= paused_at
    assert change("activate") and state() == "active"
    assert plant.done_event.wait(RUN_TIMEOUT)
    res = json.loads(result.read_text())
    assert res["status"] == "done" and res["steps"] == plant.steps, res["reason"]
    assert res["paused_seconds"] >= PAUSE
    assert wait_until(lambda: max(seen) == plant.steps, GRAPH_TIMEOUT)  # the final state
    assert res["republished_steps"] <= 1  # at most the open step, asked for again
    sc, sched = paper[0], load_schedule(schedule_path)
    assert res["J"] == reference(sc, sched, "interpolated", PERIOD, PAUSE_HORIZON)
    assert [t["transition"] for t in plant.transitions] == [
        "configure", "activate", "deactivate", "activate"]


def test_a_realtime_pause_is_not_counted_late(net, schedule_path, tmp_path):
    """Realtime, paused 5 steps after the start handshake: no tick while inactive; at
    *activate* the deadlines count again (the open step closes one period after the
    activation, nothing is caught up), and the controls that came during the pause are in
    time."""
    h = 0.01  # the sampled loop is stable up to 12.5 ms (not at 20 ms)
    seen = network(net, schedule_path)
    result = tmp_path / "plant.json"
    plant = PlantSim(parameter_overrides=params(
        scenario="paper_example", timing="realtime", period=h, horizon=1.0,
        discovery_wait=0.0, result_file=str(result), autostart=False), **net.kw)
    executor = SingleThreadedExecutor(context=net.ctx)  # as its process runs it
    executor.add_node(plant)
    stopper = spin.Stopper()
    thread = threading.Thread(target=run, args=(plant, executor, stopper), daemon=True)
    thread.start()
    try:
        state, change = manager_of(net)
        assert change("configure") and change("activate")
        assert wait_until(lambda: plant.loop.k >= START_STEPS + 5, RUN_TIMEOUT), \
            plant.network_gaps()
        assert change("deactivate") and state() == "inactive"
        k = plant.loop.k
        time.sleep(SETTLE)
        assert silent_for(net, plant, seen, PAUSE) and plant.stepper.deadline() == float("inf")
        before = time.monotonic()
        assert change("activate")
        after = time.monotonic()
        closes = plant.clock.deadline(k)  # the open step's deadline, counted again
        assert before + h <= closes <= after + h
        assert plant.done_event.wait(RUN_TIMEOUT)
    finally:
        stopper.event.set()
        thread.join(timeout=10.0)
        executor.shutdown()
        plant.destroy_node()
    res = json.loads(result.read_text())
    assert res["steps"] == plant.steps and res["paused_seconds"] >= PAUSE
    assert str(k) not in res["missed_by_step"], res["missed_by_step"]

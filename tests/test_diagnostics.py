# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""/diagnostics: the levels and values of a status (no ROS), its CDR bytes, and live networks.

The unit tests drive :func:`lpv_ros.diagnostics.plant_status` and ``agent_status`` with
made-up stats; one holds them against the plant's own verdict (:class:`PlantLoop`).  Two
network tests: one in-process (the plant, a hub of three followers, a follower on its
own and an observer in one context, so every status is waited for) and one ``lpv run``
of a four-follower ring in two agent processes, observed from outside while the runner is
held and read back from its bag.  Every wait ends on its event, bounded by a hang guard.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import string
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from lpv_ros.diagnostics import (
    AGENT_MAX_LATE_FRACTION,
    ERROR,
    OK,
    WARN,
    AgentStats,
    PlantStats,
    Status,
    agent_status,
    encode_array,
    plant_status,
)

ROOT = Path(__file__).resolve().parents[1]
#: Hang guard of every wait [s]: only a hung network reaches it.
HANG_SECONDS = 120.0
POLL_SECONDS = 0.05
PLANT_KEYS = {"state", "timing", "step", "steps", "period_ms", "achieved_period_ms",
              "jitter_ms", "late_controls", "late_fraction", "max_late_fraction",
              "latency_ms_p99", "u_age_steps_max", "gaps", "gaps_open", "overruns",
              "republished_steps", "J", "scenario_hash", "integrity_events", "restarts"}
AGENT_KEYS = {"state", "schedule_digest", "bound", "mode", "proof_checked", "last_step",
              "controls_published", "achieved_period_ms", "late_steps", "late_fraction",
              "max_late_fraction", "u_age_steps", "gaps", "bad_steps", "conflicts",
              "schedules_refused", "resent", "integrity_events", "restarts"}


def plant_stats(**changes) -> PlantStats:
    """The stats of a clean realtime run at step 1000 of 2000 (N = 20), with ``changes``."""
    base = dict(node="plant_sim", hardware_id="host pid 1", timing="realtime",
                state="running", step=1000, steps=2000, period=0.005,
                step_walls=[10.0 + 0.005 * k for k in range(201)], late_controls=0,
                controls=20000, max_late_fraction=0.001, latency_ms_p99=0.8,
                u_age_steps_max=0, gaps=0, gaps_open=0, overruns=0, republished=0,
                J=12.5, scenario_hash="ab" * 32, events=0)
    return PlantStats(**{**base, **changes})


def agent_stats(**changes) -> AgentStats:
    """The stats of follower 3 answering every step up to 999, with ``changes``."""
    base = dict(node="agent_3", hardware_id="host pid 2", configured=True, error=None,
                digest="cd" * 32, bound=290.74, mode="interpolated", proof_checked=True,
                last_step=999, controls_published=1000, period=0.005, skipped=0,
                newest_step=999, stale_inputs=0, bad_steps=0, conflicts=0,
                schedules_refused=0, resent=0, events=0)
    return AgentStats(**{**base, **changes})


def keys(status: Status) -> set[str]:
    return {k for k, _v in status.values}


# ----------------------------------------------------------------------------- levels


def test_a_clean_run_is_ok_with_every_key():
    s = plant_status(plant_stats())
    assert s.level == OK and s.name == "plant_sim: loop" and s.hardware_id == "host pid 1"
    assert keys(s) == PLANT_KEYS and len(s.values) == len(PLANT_KEYS)
    assert s.message == "running: step 1000/2000"
    assert float(s.value("achieved_period_ms")) == pytest.approx(5.0)
    assert float(s.value("jitter_ms")) == pytest.approx(0.0, abs=1e-6)
    assert s.value("late_controls") == "0" and s.value("restarts") == "n/a"
    a = agent_status(agent_stats())
    assert a.level == OK and a.name == "agent_3: controller" and keys(a) == AGENT_KEYS
    assert a.value("schedule_digest") == "cd" * 32 and float(a.value("bound")) == 290.74
    assert a.value("u_age_steps") == "0" and a.value("state") == "controlling"


def test_late_controls_above_the_limit_warn():
    """Late controls over ``max_late_fraction`` (realtime) warn, at the limit they do not."""
    at = plant_status(plant_stats(late_controls=20))  # 0.1 %: not above
    over = plant_status(plant_stats(late_controls=21))
    assert at.level == OK and over.level == WARN
    assert "max_late_fraction" in over.message and over.value("late_controls") == "21"
    # lockstep: a late control is a timeout, judged by the run's status, not the fraction
    assert plant_status(plant_stats(timing="lockstep", late_controls=21)).level == OK
    assert plant_status(plant_stats(state="degraded", reason="21 of 20000 late")).level \
        == WARN


@pytest.mark.parametrize("state", ["diverged", "timeout", "failed"])
def test_a_run_that_ended_badly_is_an_error(state):
    s = plant_status(plant_stats(state=state, reason="step 3: tracking error too large"))
    assert s.level == ERROR and s.message.startswith(f"{state}: step 3")
    assert s.value("state") == state


def test_integrity_events_warn_and_a_done_run_is_ok():
    assert plant_status(plant_stats(events=1)).level == WARN
    done = plant_status(plant_stats(state="done", step=2000))
    assert done.level == OK and done.message == "done"
    waiting = plant_status(plant_stats(state="waiting", step=0, step_walls=[]))
    assert waiting.level == OK and waiting.value("achieved_period_ms") == "n/a"


def test_agent_levels():
    limit = AGENT_MAX_LATE_FRACTION
    over = int(limit * 1000) + 1  # of 1000 steps
    assert agent_status(agent_stats(skipped=over)).level == WARN
    assert agent_status(agent_stats(skipped=int(limit * 1000))).level == OK
    assert agent_status(agent_stats(events=2)).level == WARN
    assert agent_status(agent_stats(schedules_refused=1)).level == WARN
    refused = agent_status(agent_stats(configured=False, error="bad digest", last_step=-1,
                                       digest="", bound=math.nan))
    assert refused.level == ERROR and refused.message == "not controlling: bad digest"
    assert refused.value("bound") == "n/a" and refused.value("schedule_digest") == "n/a"
    waiting = agent_status(agent_stats(configured=False, last_step=-1, newest_step=-1))
    assert waiting.level == OK and waiting.value("state") == "waiting"
    behind = agent_status(agent_stats(newest_step=1003))
    assert behind.value("u_age_steps") == "4"


def test_the_plant_warns_exactly_when_its_run_ends_degraded(monkeypatch):
    """The status's WARN for late controls is the plant's ``degraded`` verdict, not a copy."""
    from lpv_core.model import DeltaSchedule
    from lpv_core.scenario import load_scenario

    monkeypatch.syspath_prepend(str(ROOT / "plant_sim"))  # the source tree
    from plant_sim.plant_loop import PlantLoop

    sc = load_scenario("paper_example")
    steps = 100
    controls = steps * sc.N
    limit = float(sc.simulation.max_late_fraction)
    for late in (0, int(limit * controls), int(limit * controls) + 1, 50):
        loop = PlantLoop(sc, DeltaSchedule.for_run(sc, "", 0), "realtime", 0.005, steps)
        loop.k = steps
        loop.record.missed.flat[:late] = True
        ended = loop.end_of_horizon()
        status = plant_status(plant_stats(late_controls=late, controls=controls,
                                          max_late_fraction=limit))
        assert (ended.status == "degraded") == (status.level == WARN), late


# ----------------------------------------------------------------------------- CDR


def test_the_cdr_bytes_are_the_message():
    """encode_array gives what rclpy makes of to_message (every field, every alignment)."""
    pytest.importorskip("rclpy")
    pytest.importorskip("diagnostic_msgs.msg")
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message, serialize_message

    from lpv_ros.diagnostics import to_message

    rng = random.Random(31)

    def text() -> str:
        return "".join(rng.choice(string.ascii_letters + " :.") for _ in range(rng.randint(0, 9)))

    for _ in range(300):
        statuses = [Status(rng.randint(0, 3), text(), text(), text(),
                           tuple((text(), text()) for _ in range(rng.randint(0, 4))))
                    for _ in range(rng.randint(0, 4))]
        stamp, frame = rng.randint(0, 2 ** 41), text()
        data = encode_array(statuses, stamp, frame)
        msg = to_message(statuses, stamp, frame)
        # rclpy leaves its padding bytes unset: compare lengths and what the bytes decode to
        assert len(data) == len(serialize_message(msg))
        assert deserialize_message(data, DiagnosticArray) == msg


# ----------------------------------------------------------------------------- networks


def need_network():
    """Skip without rclpy, diagnostic_msgs or the built workspace; return rclpy."""
    rclpy = pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    pytest.importorskip("diagnostic_msgs.msg", reason="ros-jazzy-diagnostic-msgs is missing")
    if not hasattr(pytest.importorskip("lpv_msgs.msg"), "AgentState"):
        pytest.skip("lpv_msgs is not built (source tools/ros_env.sh)")
    return rclpy


def wait_for(predicate, timeout: float = HANG_SECONDS, alive=None) -> bool:
    """True once ``predicate()`` holds; False after ``timeout`` s or once ``alive()`` fails."""
    deadline = time.monotonic() + timeout
    gate = threading.Event()
    while not predicate():
        if time.monotonic() > deadline or (alive is not None and not alive()):
            return False
        gate.wait(POLL_SECONDS)
    return True


def statuses_of(msg) -> dict[str, dict]:
    """A DiagnosticArray as {name: {level, message, hardware_id, values}}."""
    return {s.name: {"level": s.level[0] if isinstance(s.level, bytes) else int(s.level),
                     "message": s.message, "hardware_id": s.hardware_id,
                     "values": {kv.key: kv.value for kv in s.values}} for s in msg.status}


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    """A four-follower ring chain scenario (YAML) and its schedule file."""
    import yaml

    from lpv_core.design import synthesize
    from lpv_core.families import ring_chain
    from lpv_core.gains import schedule_dict
    from lpv_core.scenario import load_scenario

    folder = tmp_path_factory.mktemp("ring")
    scenario = folder / "ring_chain_4.yaml"
    scenario.write_text(yaml.safe_dump(ring_chain(4)))
    schedule = folder / "schedule.json"
    schedule.write_text(json.dumps(schedule_dict(synthesize(load_scenario(scenario)))))
    return scenario, schedule


@pytest.mark.nodes
def test_every_node_of_an_in_process_network_reports(ring, tmp_path, monkeypatch):
    """Plant, a hub of followers 1-3 and follower 4 alone: one array per 'process' each."""
    rclpy = need_network()
    for pkg in ("gain_server", "agent_node", "plant_sim"):  # the source trees
        monkeypatch.syspath_prepend(str(ROOT / pkg))
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from agent_node.agent_group import GroupedFollower
    from agent_node.agent_hub import AgentHub
    from agent_node.agent_node import AgentNode, process_diagnostics
    from gain_server.gain_server_node import GainServer
    from lpv_ros.qos import profile
    from lpv_ros.topics import DIAGNOSTICS, DIAGNOSTICS_QOS, hub_node_name
    from plant_sim.plant_sim_node import PlantSim

    scenario, schedule = ring
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(1, 200))
    kw = {"context": ctx, "namespace": f"/diag_{uuid.uuid4().hex[:8]}"}
    executor = SingleThreadedExecutor(context=ctx)
    nodes = []
    arrays: list = []
    stop = threading.Event()

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    def agent(i, hub=None):  # grouped: a follower its hub drives, else a managed node
        grouped = {"hub": hub} if hub is not None else {}
        return add((GroupedFollower if grouped else AgentNode)(f"agent_{i}", **grouped,
                                                               parameter_overrides=[
            Parameter("agent_id", value=i), Parameter("executor", value="single")], **kw))

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=POLL_SECONDS)

    thread = threading.Thread(target=spin, daemon=True)
    try:
        observer = add(rclpy.create_node("observer", context=ctx))
        observer.create_subscription(DiagnosticArray, DIAGNOSTICS,
                                     lambda m: arrays.append(statuses_of(m)),
                                     profile(DIAGNOSTICS_QOS))
        add(GainServer(parameter_overrides=[
            Parameter("schedule_file", value=str(schedule)),
            Parameter("scenario", value=str(scenario))], **kw))
        hub = add(AgentHub(hub_node_name(1, 3), waitset=False, **kw))
        grouped = [agent(i, hub) for i in (1, 2, 3)]
        alone = agent(4)
        process_diagnostics([hub, *grouped])  # as run_agents does in each agent process
        process_diagnostics([alone])
        plant = add(PlantSim(parameter_overrides=[
            Parameter("scenario", value=str(scenario)), Parameter("timing", value="lockstep"),
            Parameter("horizon", value=0.1), Parameter("executor", value="single"),
            Parameter("timeout", value=HANG_SECONDS),
            Parameter("result_file", value=str(tmp_path / "plant.json"))], **kw))
        thread.start()
        assert plant.done_event.wait(HANG_SECONDS), plant.network_gaps()
        steps = plant.steps

        def seen(names: set[str], done) -> dict | None:
            return next((a for a in list(arrays) if set(a) == names and done(a)), None)

        def answered(a: dict) -> bool:  # every follower of the array answered the last step
            return all(int(s["values"]["last_step"]) >= steps - 1 for s in a.values())

        group_names = {f"agent_{i}: controller" for i in (1, 2, 3)}
        assert wait_for(lambda: seen({"plant_sim: loop"},
                                     lambda a: a["plant_sim: loop"]["values"]["state"]
                                     == "done")
                        and seen(group_names, answered)
                        and seen({"agent_4: controller"}, answered)), arrays[-4:]
    finally:
        stop.set()
        thread.join(timeout=10)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
    result = json.loads((tmp_path / "plant.json").read_text())
    assert result["status"] == "done"
    # every array holds its own process's statuses only: one, three, one
    assert {frozenset(a) for a in arrays} <= {frozenset({"plant_sim: loop"}),
                                              frozenset(group_names),
                                              frozenset({"agent_4: controller"})}
    final = seen({"plant_sim: loop"}, lambda a: a["plant_sim: loop"]["values"]["state"]
                 == "done")["plant_sim: loop"]
    assert final["level"] == OK and set(final["values"]) == PLANT_KEYS
    assert final["values"]["step"] == str(steps)
    assert float(final["values"]["J"]) == pytest.approx(result["J"], rel=1e-9)
    for a in (seen(group_names, answered), seen({"agent_4: controller"}, answered)):
        for status in a.values():
            assert status["level"] == OK and set(status["values"]) == AGENT_KEYS
            assert status["values"]["state"] == "controlling"
            assert status["values"]["schedule_digest"] == alone.digest
            assert status["hardware_id"].endswith(f"pid {os.getpid()}")


def _pids(logs: Path) -> dict:
    from lpv_bringup.readiness import read_json

    return (read_json(logs / "pids.json") or {}).get("processes", {})


def _recorder_matched_diagnostics(logs: Path) -> bool:
    from lpv_bringup.readiness import read_json

    state = read_json(logs / "recorder.ready") or {}
    return any(t.rstrip("/").endswith("diagnostics") for t in state.get("matched", []))


@pytest.mark.nodes
def test_an_lpv_run_publishes_and_records_diagnostics(ring, tmp_path):
    """``lpv run`` of the ring in two agent processes: one array per process, in the bag.

    The runner is held (SIGSTOP to it alone; its nodes run on) once it has started both
    agent processes, until an outside observer has had both processes' arrays and the
    recorder has matched ``/diagnostics`` and two arrays more of each have come; then the
    run goes on.  The lockstep run is the reference bit for bit, its bag complete.
    """
    rclpy = need_network()
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    from lpv_ros.qos import profile
    from lpv_ros.topics import DIAGNOSTICS, DIAGNOSTICS_QOS

    scenario, _schedule = ring
    out, logs = tmp_path / "run", tmp_path / "run" / "logs"
    domain = random.SystemRandom().randint(110, 160)
    groups = ({"agent_1: controller", "agent_2: controller"},
              {"agent_3: controller", "agent_4: controller"})
    arrays: list = []
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("observer", context=ctx)
    node.create_subscription(DiagnosticArray, DIAGNOSTICS,
                             lambda m: arrays.append(statuses_of(m)), profile(DIAGNOSTICS_QOS))
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=POLL_SECONDS)

    def from_both(since: int = 0, count: int = 1) -> bool:
        return all(sum(set(a) == g for a in arrays[since:]) >= count for g in groups)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    held = False
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", str(scenario), "--out", str(out),
           "--horizon", "0.5", "--agents-per-process", "2", "--timeout", "120",
           "--domain-id", str(domain), "-q"]
    try:
        with open(tmp_path / "runner.log", "w+") as log:
            p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
            try:
                alive = lambda: p.poll() is None  # noqa: E731
                if wait_for(lambda: sum(n.startswith("agents_") for n in _pids(logs)) >= 2,
                            alive=alive):
                    os.kill(p.pid, signal.SIGSTOP)
                    held = True
                    wait_for(lambda: from_both() and _recorder_matched_diagnostics(logs))
                    mark = len(arrays)
                    wait_for(lambda: from_both(mark, 2))
            finally:
                if held:
                    os.kill(p.pid, signal.SIGCONT)
                try:
                    p.wait(timeout=600)
                except subprocess.TimeoutExpired:
                    p.send_signal(signal.SIGINT)
                    p.wait(timeout=60)
            log.seek(0)
            text = log.read()
    finally:
        stop.set()
        thread.join(timeout=10)
        if not thread.is_alive():
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    assert held and p.returncode == 0, text[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["J_live"] == run["J_reference"], run["reason"]
    assert run["bag_complete"] and run["bag_messages"] == run["bag_expected"]
    assert run["bag_diagnostics"] >= 4 and run["J_bag"] == pytest.approx(run["J_live"],
                                                                          rel=1e-12)
    # live: each agent process sends one array holding its own two followers
    assert from_both(0, 3), arrays[-6:]
    agent_arrays = [a for a in arrays if "plant_sim: loop" not in a]
    assert all(set(a) in groups for a in agent_arrays), agent_arrays[-4:]
    for a in agent_arrays:
        assert all(set(s["values"]) == AGENT_KEYS and s["level"] == OK for s in a.values())
    # the bag: every node's status, the plant's verdict among them
    with Reader(out / "bag") as reader:
        conns = [c for c in reader.connections if c.topic == DIAGNOSTICS]
        assert conns and conns[0].msgtype == "diagnostic_msgs/msg/DiagnosticArray"
        recorded = [statuses_of(deserialize_message(raw, DiagnosticArray))
                    for _c, _t, raw in reader.messages(connections=conns)]
    names = set().union(*recorded)
    assert names == {"plant_sim: loop", *groups[0], *groups[1]}
    final = [a["plant_sim: loop"] for a in recorded if "plant_sim: loop" in a][-1]
    assert final["values"]["state"] == "done" and final["level"] == OK
    assert set(final["values"]) == PLANT_KEYS and final["values"]["step"] == str(run["steps"])
    analysis = json.loads((out / "analysis.json").read_text())
    assert analysis["complete"] and analysis["messages"].get(DIAGNOSTICS, 0) >= 4
    assert not [w for r in analysis["runs"].values() for w in r["warnings"]
                if "diagnostics" in w]

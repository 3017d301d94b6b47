# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Two networks on one ROS domain: the runner picks a free domain, the plant names a foreign one.

- ``lpv_bringup.domain``: a private run's domain has no participant on this host (the
  RTPS ports of a live rclpy participant mark its domain as used), and two pickers in
  one host do not take the same domain;
- the plant (in-process): a writer on ``agent_1/control`` under another node, or a
  second plant on ``rho`` (same node name, another participant), ends the run 'failed'
  with a reason naming the foreign network; a same-named writer of another participant
  on a control topic (what a restarted agent leaves behind) is not foreign;
- two ``lpv run`` on one explicit domain: a run that meets the other ends 'failed' and
  says so.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from lpv_bringup.domain import (
    PRIVATE_DOMAINS,
    _reserve,
    domain_in_use,
    domain_ports,
    pick_free_domain,
    run_domain,
)
from lpv_bringup.errors import RunError

ROOT = Path(__file__).resolve().parents[1]
#: Wall-clock bounds, only reached if something hangs.
GRAPH_TIMEOUT = 15.0
RUN_TIMEOUT = 300.0


def _free_domains(k: int) -> list[int]:
    """k domains of PRIVATE_DOMAINS that no participant of this host uses now."""
    free = [d for d in PRIVATE_DOMAINS if not domain_in_use(d)]
    assert len(free) >= k, "this host uses nearly every ROS domain"
    return free[-k:]  # the top ones: random private runs rarely sit there


def wait_until(predicate, timeout: float, poll: float = 0.02) -> bool:
    """True as soon as ``predicate()`` holds, False after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    gate = threading.Event()
    while not predicate():
        if time.monotonic() > deadline:
            return False
        gate.wait(poll)
    return True


# ----------------------------------------------------------------------------- the picker


def test_the_ports_of_a_domain_are_the_rtps_well_known_ones():
    """Domain 0 starts at 7410/7411 (participant 0), each participant 2 ports further."""
    ports = domain_ports(0)
    assert ports[:4] == [7410, 7411, 7412, 7413]
    assert domain_ports(1)[0] == 7660 and max(domain_ports(1)) < 7400 + 2 * 250


def test_the_picker_skips_a_domain_with_a_live_participant():
    """A live rclpy participant on domain d: d is in use, and a private run avoids it."""
    rclpy = pytest.importorskip("rclpy")
    busy, free = _free_domains(2)
    assert not domain_in_use(busy)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=busy)
    node = rclpy.create_node(f"probe_{uuid.uuid4().hex[:6]}", context=ctx)
    try:
        assert domain_in_use(busy)
        domain, skipped = pick_free_domain([busy, free])
        assert domain == free and skipped in ([], [busy])  # tried in random order
        with pytest.raises(RunError, match="no free ROS domain"):
            pick_free_domain([busy])
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert not domain_in_use(busy)  # its ports are free again


def test_a_picked_domain_is_reserved_for_this_process():
    """A second picker (another runner) cannot take the domain this one picked."""
    domain, _ = pick_free_domain()
    assert _reserve(domain) is None
    with pytest.raises(RunError):
        pick_free_domain([domain])


def test_run_domain_keeps_its_precedence_and_says_why():
    """--domain-id, then ROS_DOMAIN_ID, else a free private domain, in words."""
    assert run_domain(3, {"ROS_DOMAIN_ID": "42"}) == (3, "--domain-id")
    assert run_domain(None, {"ROS_DOMAIN_ID": "42"}) == (42, "ROS_DOMAIN_ID")
    domain, why = run_domain(None, {})
    assert domain in PRIVATE_DOMAINS and "no participant on this host" in why
    with pytest.raises(RunError, match="not a domain id"):
        run_domain(None, {"ROS_DOMAIN_ID": "233"})


# ----------------------------------------------------------------------------- the plant


@pytest.fixture
def two_networks():
    """Two rclpy contexts (participants) on one free domain, one namespace: (make, kw).

    ``make(k, name)`` creates a node in context k (0: the run's, 1: the foreign one),
    spun by the run's executor thread; everything is torn down afterwards.
    """
    rclpy = pytest.importorskip("rclpy")
    if not hasattr(pytest.importorskip("lpv_msgs.msg"), "ControlInput"):
        pytest.skip("lpv_msgs is not built")
    from rclpy.executors import SingleThreadedExecutor

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain, = _free_domains(1)
    ns = f"/net_{uuid.uuid4().hex[:8]}"
    contexts = [rclpy.Context(), rclpy.Context()]
    for ctx in contexts:
        rclpy.init(context=ctx, domain_id=domain)
    executor = SingleThreadedExecutor(context=contexts[0])
    nodes = []
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()

    def make(k, factory):
        node = factory({"context": contexts[k], "namespace": ns})
        nodes.append(node)
        if k == 0:
            executor.add_node(node)
        return node

    try:
        yield make, domain
    finally:
        stop.set()
        thread.join(timeout=10.0)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        for ctx in contexts:
            rclpy.shutdown(context=ctx)


def _plant(make, tmp_path):
    for pkg in ("plant_sim",):  # the source tree, as tests/test_nodes_inprocess.py
        if str(ROOT / pkg) not in sys.path:
            sys.path.insert(0, str(ROOT / pkg))
    from rclpy.parameter import Parameter

    from plant_sim.plant_sim_node import PlantSim

    result = tmp_path / "plant.json"
    overrides = [Parameter("horizon", value=0.1), Parameter("start_timeout", value=60.0),
                 Parameter("result_file", value=str(result))]
    return make(0, lambda kw: PlantSim(parameter_overrides=overrides, **kw)), result


def _writer(make, k, name, msg_type, topic):
    from rclpy.node import Node

    node = make(k, lambda kw: Node(name, **kw))
    return node, node.create_publisher(msg_type, topic, 10)


def test_the_plant_names_a_foreign_writer_on_a_control_topic(two_networks, tmp_path):
    """The run's agent_1 and another network's follower_1 both write agent_1/control:
    the plant records the foreign writer and ends 'failed', naming the foreign network;
    agent_2 of the other participant (same name: as a restarted agent's old writer) is
    not foreign."""
    from lpv_msgs.msg import ControlInput

    make, domain = two_networks
    _writer(make, 0, "agent_1", ControlInput, "agent_1/control")
    _writer(make, 1, "follower_1", ControlInput, "agent_1/control")
    _writer(make, 0, "agent_2", ControlInput, "agent_2/control")
    _writer(make, 1, "agent_2", ControlInput, "agent_2/control")
    plant, result = _plant(make, tmp_path)
    assert plant.done_event.wait(GRAPH_TIMEOUT), plant.network_gaps()
    assert plant.status == "failed" and not plant.started, plant.reason
    assert f"a foreign network on ROS_DOMAIN_ID={domain}" in plant.reason
    assert "follower_1" in plant.reason and "agent_1/control" in plant.reason
    events = [e for e in plant.events if e["kind"] == "foreign_publisher"]
    assert [e["topic"].rsplit("/", 2)[-2:] for e in events] == [["agent_1", "control"]]
    assert "/follower_1 (participant " in events[0]["detail"]
    assert [t.rsplit("/", 2)[-2] for t in plant.foreign.shared()] == ["agent_2"]
    res = json.loads(result.read_text())
    assert res["status"] == "failed" and res["events"] == plant.events


def test_the_plant_names_a_second_plant_by_its_participant(two_networks, tmp_path):
    """Another network's plant (also named plant_sim) writing rho: foreign by participant."""
    from lpv_msgs.msg import SchedulingParameter

    make, domain = two_networks
    _writer(make, 1, "plant_sim", SchedulingParameter, "rho")
    plant, _ = _plant(make, tmp_path)
    assert plant.done_event.wait(GRAPH_TIMEOUT), plant.network_gaps()
    assert plant.status == "failed", plant.reason
    assert f"a foreign network on ROS_DOMAIN_ID={domain}: " in plant.reason
    ev, = [e for e in plant.events if e["kind"] == "foreign_publisher"]
    assert ev["topic"].endswith("/rho") and "/plant_sim (participant " in ev["detail"]
    assert plant.foreign.own and not any(  # none of the plant's own participants
        own in ev["detail"] for own in plant.foreign.own)


# ----------------------------------------------------------------------------- two runs


def _lpv_run(out: Path, domain: int, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
           "--no-record", "--domain-id", str(domain), "-q", *extra]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env)


@pytest.mark.nodes
def test_two_runs_on_one_domain_say_so(tmp_path):
    """A realtime run A is stepping when run B starts on its domain: the run that sees
    the other's plant ends 'failed' (exit 1) with a reason naming the foreign network; a
    run that did not end 'done' names it too (B may start with A's agents, which have its
    agents' names, and time out once they leave); on a loaded host the other may end
    degraded, late by its own reason or by an integrity event the other's messages caused
    (its agents read the other's states on the shared topics)."""
    from lpv_bringup.readiness import plant_ready
    from lpv_bringup.run_files import RunFiles

    domain, _ = pick_free_domain()  # held: no private run takes it
    a = _lpv_run(tmp_path / "a", domain, "--timing", "realtime", "--horizon", "30")
    b = None
    try:
        ready = RunFiles(tmp_path / "a").plant_ready
        assert wait_until(lambda: plant_ready(ready) is not None or a.poll() is not None,
                          RUN_TIMEOUT), "run A did not start"
        assert a.poll() is None, a.communicate()[1][-2000:]
        b = _lpv_run(tmp_path / "b", domain, "--horizon", "0.2")
        b.communicate(timeout=RUN_TIMEOUT)
        a.communicate(timeout=RUN_TIMEOUT)
    finally:
        for p in (a, b):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    runs = {k: json.loads((tmp_path / k / "run.json").read_text()) for k in "ab"}
    codes = {"a": a.returncode, "b": b.returncode}
    foreign = f"foreign network on ROS_DOMAIN_ID={domain}"
    seen = {k: (r["status"], r["reason"]) for k, r in runs.items()}
    met = [k for k, r in runs.items() if r["status"] == "failed" and foreign in r["reason"]]
    assert met, seen
    for k, r in runs.items():  # the other: done, or late on a loaded host (its own reason),
        # or degraded by what the other's messages did to its agents before it saw the
        # other's plant (B's agents read A's states on the shared topics: a stale input)
        assert r["status"] == "done" or foreign in r["reason"] or (
            r["status"] == "degraded" and ("late" in r["reason"]
                                           or "integrity events" in r["reason"])), seen
        assert codes[k] == (0 if r["status"] == "done" else 1), (k, codes[k], seen)
    for k in met:  # the other plant, by its participant (same node name, or not named yet)
        ev = [e for e in runs[k]["integrity_events"] if e["kind"] == "foreign_publisher"]
        assert ev, runs[k]["integrity_events"]
        assert re.match(r"(/plant_sim|a node not named yet) \(participant [0-9a-f]{24}\) "
                        r"publishes /", ev[0]["detail"]), ev[0]["detail"]

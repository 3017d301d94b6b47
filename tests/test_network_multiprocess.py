"""The live network through separate processes (`lpv run`), checked from outside by rclpy."""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
lpv_msgs = pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from lpv_ros import topics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.nodes


#: Hang guard of the waits of this module [s]: a bound only a hung run or network reaches
#: (each wait ends on its event; nothing here waits for a time to pass).
HANG_SECONDS = 120.0
#: Poll interval of those waits [s] (as the runner's own: process supervision, not timing).
POLL_SECONDS = 0.05
#: ``--timeout`` of the short lockstep runs [s]: the plant's wait for a step's controls as a
#: hang guard (the default 5 s is a wall-clock bound a starved agent process can exceed;
#: a control that never comes still ends the run with status 'timeout').
LOCKSTEP_HANG = "120"
#: Nodes of the run the outside observer must see in its graph.
SEEN_NODES = frozenset({"gain_server", "agent_3", "agent_20"})


def wait_for(predicate, timeout: float, alive=None) -> bool:
    """True once ``predicate()`` holds; False after ``timeout`` s or once ``alive()`` fails."""
    deadline = time.monotonic() + timeout
    gate = threading.Event()
    while not predicate():
        if time.monotonic() > deadline or (alive is not None and not alive()):
            return False
        gate.wait(POLL_SECONDS)
    return True


class Observer:
    """An outside rclpy client on the run's domain: the latched schedule and the graph.

    Its Fast DDS profile is whichever this process loaded first (Fast DDS reads
    FASTRTPS_DEFAULT_PROFILES_FILE once, at the first participant: an earlier in-process
    test decides it); that changes only how soon it matches, which nothing here relies on.
    """

    def __init__(self, domain_id: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("observer", context=self.ctx)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.schedules, self.node_names = [], set()
        self.node.create_subscription(lpv_msgs.GainSchedule, "gain_schedule",
                                      self.schedules.append, latched)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)
            self.node_names.update(self.node.get_node_names())

    def complete(self) -> bool:
        """True once the schedule arrived and every node of :data:`SEEN_NODES` was seen."""
        return bool(self.schedules) and SEEN_NODES <= self.node_names

    def close(self) -> None:
        """Stop the spin thread, then tear down; never blocks the test session.

        rclpy 7.1 can deadlock destroying a node whose executor is still in use by another
        thread: if the thread has not stopped, the context is left to the interpreter's
        exit (the thread is a daemon) rather than torn down under it.
        """
        self.stop.set()
        self.thread.join(timeout=10)
        if self.thread.is_alive():
            return
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def agent_processes_started(logs: Path) -> int:
    """How many agent processes the runner has started (its ``pids.json``), counted once
    it has started the lifecycle manager too (the agents configure only when managed)."""
    from lpv_bringup.readiness import read_json

    processes = (read_json(logs / "pids.json") or {}).get("processes", {})
    if "lifecycle_manager" not in processes:
        return 0
    return sum(1 for name in processes if name.startswith("agent"))


def recorder_matched(logs: Path, topics_needed: set[str]) -> bool:
    """True once the recorder's ready file says it matched every topic of ``topics_needed``."""
    from lpv_bringup.readiness import read_json, relative_topic

    state = read_json(logs / "recorder.ready")
    return state is not None and topics_needed <= {relative_topic(t)
                                                   for t in state.get("matched", [])}


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A recorded 4 s lockstep run of the paper example, seen from outside meanwhile.

    Once the runner has started the gain server and the agents, it is held (SIGSTOP to the
    runner alone: the nodes run on in sessions of their own) until the outside observer
    has the latched schedule and has seen the nodes of :data:`SEEN_NODES`, and the
    recorder has matched what the runner waits for before it starts the plant; then it
    goes on.  A held runner stops no node, so what the observer sees no longer races the
    run's end (the run once ended before the observer matched, on a loaded host), and the
    runner's own start-up wait is over the moment it resumes.  Every wait ends on its
    event, bounded by :data:`HANG_SECONDS`.  agent_3's controls are checked in the bag:
    the recorder is a reader the plant waits for before step 0, so it has every one.
    """
    from lpv_bringup.deployment import followers_per_process, usable_cores

    out = tmp_path_factory.mktemp("live")
    logs = out / "logs"
    domain = random.randint(110, 160)
    agent_procs = -(-20 // followers_per_process(20, "auto", 0, usable_cores()))
    needed = {topics.GAIN_SCHEDULE, *(topics.control_topic(i) for i in range(1, 21))}
    obs = Observer(domain)
    held = False
    try:
        cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
               "--horizon", "4.0", "--domain-id", str(domain), "-q"]
        # output to files: a held runner must not find a pipe of ours full when it resumes
        with open(out.parent / f"{out.name}.stdout", "w+") as so, \
                open(out.parent / f"{out.name}.stderr", "w+") as se:
            p = subprocess.Popen(cmd, stdout=so, stderr=se, text=True, cwd=ROOT)
            try:
                if wait_for(lambda: agent_processes_started(logs) >= agent_procs,
                            HANG_SECONDS, alive=lambda: p.poll() is None):
                    os.kill(p.pid, signal.SIGSTOP)
                    held = True
                    wait_for(lambda: obs.complete() and recorder_matched(logs, needed),
                             HANG_SECONDS)
            finally:
                if held:
                    os.kill(p.pid, signal.SIGCONT)
                try:
                    p.wait(timeout=600)
                except subprocess.TimeoutExpired:
                    p.send_signal(signal.SIGINT)  # the runner stops its nodes, then exits
                    p.wait(timeout=60)
            so.seek(0)
            se.seek(0)
            r = subprocess.CompletedProcess(cmd, p.returncode, so.read(), se.read())
        yield r, out, obs, held
    finally:
        obs.close()


def test_run_completes_and_matches_reference(live_run):
    r, out, _, _ = live_run
    assert r.returncode == 0, r.stderr[-2000:]
    run = json.loads((out / "run.json").read_text())
    for key in ("mode", "period", "steps", "J_live", "J_reference", "rel_distance_min",
                "rel_distance_max", "missed_steps", "latency_ms_p50", "latency_ms_p99",
                "wall_seconds"):
        assert key in run
    assert run["status"] == "done" and run["mode"] == "lockstep" and run["steps"] == 800
    assert abs(run["J_live"] - run["J_reference"]) <= 1e-6 * run["J_reference"]
    assert run["missed_steps"] == 0
    # defect 5 of the integrity issue: the lockstep bag is complete and gives the same J
    assert run["bag_complete"] is True and run["bag_missing"] == {}, run["bag_missing"]
    assert run["bag_messages"] == run["bag_expected"] > 0
    assert run["J_bag"] == pytest.approx(run["J_live"], rel=1e-12)
    md = (out / "run.md").read_text()  # the run in words, beside run.json
    assert md.startswith("# Live run of paper_example: DONE") and "sampled reference" in md
    assert run["integrity_events"] == [] and run["schedules_refused"] == 0
    # every process was stopped cleanly by the runner
    assert all(p["returncode"] is not None for p in run["processes"].values())
    # lpv run drove the managed nodes: all configured, then activated, the plant last
    life = run["lifecycle"]
    assert life["status"] == "active" and life["reason"] is None
    assert [(t["transition"], t["result"]) for t in life["transitions"]] == [
        ("configure", "ok")] * 3 + [("activate", "ok")] * 3
    assert [t["node"] for t in life["transitions"][3:]] == ["gain_server", "_agents_1_20",
                                                           "plant_sim"]
    assert "J_live" in r.stdout and "J_reference" in r.stdout and "bound" in r.stdout
    # lockstep runs plant and agents SCHED_BATCH by default, and the agents say they did
    assert run["scheduling"] == "batch"
    reports = [json.loads(f.read_text()) for f in (out / "logs" / "agents").glob("*.json")]
    assert len(reports) == 20 and {r["scheduling"] for r in reports} == {"batch"}


def test_messages_crossed_processes(live_run):
    import numpy as np

    from lpv_bag.bag_reader import read_bag

    r, out, obs, held = live_run
    assert held, ("the runner was never held: it ended, or did not start its agents within "
                  f"{HANG_SECONDS:g} s: {r.stderr[-2000:]}")
    # into this process: the latched schedule from the gain server's process, and the
    # run's nodes in the observer's graph (the runner was held until both were there)
    assert obs.schedules, ("the latched gain schedule did not reach an outside subscriber "
                           f"within {HANG_SECONDS:g} s (spin thread alive "
                           f"{obs.thread.is_alive()}, nodes seen {sorted(obs.node_names)})")
    sched = obs.schedules[-1]
    assert sched.scenario == "paper_example" and len(sched.agents) == 20
    assert SEEN_NODES <= obs.node_names, sorted(obs.node_names)
    # from the agents' process into the recorder's: agent_3's control of every step, as
    # the plant's process got them (J_live equals the reference: the other test)
    run = json.loads((out / "run.json").read_text())
    bag = read_bag(out / "bag")
    u3 = bag.agent_controls[3]
    assert set(range(run["steps"])) <= set(u3), "agent_3's controls are missing from the bag"
    assert all(u.shape == (bag.p,) and np.isfinite(u).all() for u in u3.values())
    assert any(np.any(u != 0.0) for u in u3.values())  # computed, not a placeholder
    assert not [w for w in bag.warnings if "agent_3/control" in w], bag.warnings


def test_ros2_run_agent_by_hand():
    ros2 = shutil.which("ros2")
    if ros2 is None:
        pytest.skip("no ros2 on PATH (source tools/ros_env.sh)")
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(161, 200)))
    p = subprocess.Popen([ros2, "run", "agent_node", "agent_node", "--ros-args", "-p",
                          "agent_id:=3"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=env)
    lines: list[str] = []
    try:
        # the node logs as soon as it is up; Fast DDS may print transport warnings first
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "gain schedule" in line.lower() or "gain_schedule" in line:
                break
        assert any("gain schedule" in ln.lower() or "gain_schedule" in ln for ln in lines), lines
    finally:
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=20)
    assert p.returncode == 0, out
    assert "Traceback" not in out


@pytest.mark.parametrize("executor", ["waitset", "single"])
def test_grouped_agents_give_the_same_run(tmp_path, executor):
    # --agents-per-process: the same 20 agent nodes in 2 processes, under the wait set
    # (default; the controls of a process computed together, lpv_core.model.ConsensusBatch)
    # and the SingleThreadedExecutor (a callback per message): J equal to the reference in
    # every bit, as the one-process-per-follower network
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(tmp_path),
           "--horizon", "0.1", "--agents-per-process", "10", "--no-record", "-q",
           "--executor", executor, "--timeout", LOCKSTEP_HANG]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["status"] == "done" and run["steps"] == 20 and run["executor"] == executor
    assert run["J_live"] == run["J_reference"]
    assert sorted(run["processes"]) == ["agents_1-10", "agents_11-20", "gain_server",
                                        "lifecycle_manager", "plant_sim"]
    # both agent processes are managed through their hidden nodes, the plant activated last
    activated = [t["node"] for t in run["lifecycle"]["transitions"]
                 if t["transition"] == "activate"]
    assert activated[0] == "gain_server" and activated[-1] == "plant_sim"
    assert sorted(activated[1:-1]) == ["_agents_11_20", "_agents_1_10"]


def test_fifty_followers_in_the_default_deployment(tmp_path):
    # scale: N = 50 (a ring/chain, every 5th pinned) in the default deployment (as many
    # followers per process as the host's cores ask for) becomes ready and reproduces
    # the reference
    import yaml

    from lpv_bringup.deployment import followers_per_process
    from lpv_core.families import ring_chain

    scenario = tmp_path / "ring_chain_50.yaml"
    scenario.write_text(yaml.safe_dump(ring_chain(50)))
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", str(scenario), "--out",
           str(tmp_path / "run"), "--horizon", "0.1", "--no-record", "-q",
           "--timeout", LOCKSTEP_HANG]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["status"] == "done", (run["reason"], r.stderr[-2000:])
    per = followers_per_process(50, "auto", 0, run["usable_cores"])
    assert run["steps"] == 20 and run["agents_per_process"] == per
    assert run["agents_per_process_requested"] == "auto"
    assert sum(1 for k in run["processes"] if k.startswith("agent")) == -(-50 // per)
    assert run["J_live"] == run["J_reference"]  # bit for bit, grouped
    assert run["startup_seconds"] is not None and run["startup_seconds"] > 0

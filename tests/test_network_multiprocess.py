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


class Observer:
    """An outside rclpy client on the run's domain: latched schedule, one control topic."""

    def __init__(self, domain_id: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("observer", context=self.ctx)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.schedules, self.controls, self.node_names = [], [], set()
        self.node.create_subscription(lpv_msgs.GainSchedule, "gain_schedule",
                                      self.schedules.append, latched)
        self.node.create_subscription(lpv_msgs.ControlInput, "agent_3/control",
                                      self.controls.append, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)
            self.node_names.update(self.node.get_node_names())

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


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("live")
    domain = random.randint(110, 160)
    # The observer discovers as the run's participants do (lpv_ros's Fast DDS profile,
    # which lpv run then takes as the user's), and the run is 4 s of lockstep (800 steps,
    # a second or more of stepping): on the default profile and a 0.25 s run it missed
    # the run's writers in 2 of 9 runs of this module on a quiet host, and with 1 s it
    # still missed agent_3's controls once in the whole suite (the schedule is latched;
    # the controls are not, so the observer must match before the steps are over).
    saved = os.environ.get(topics.PROFILES_ENV)
    if saved is None:
        topics.use_fastdds_profile(os.environ, out.parent / f"{out.name}_fastdds.xml")
    obs = Observer(domain)
    try:
        cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
               "--horizon", "4.0", "--domain-id", str(domain), "-q"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
        # the latched schedule reaches a late observer too; a bounded wait that only a
        # failing run pays in full, 30 s so a host at load 20 still delivers it
        deadline = time.monotonic() + 30
        while not obs.schedules and time.monotonic() < deadline:
            time.sleep(0.05)
        yield r, out, obs
    finally:
        obs.close()
        if saved is None:
            os.environ.pop(topics.PROFILES_ENV, None)


def test_run_completes_and_matches_reference(live_run):
    r, out, _ = live_run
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
    assert "J_live" in r.stdout and "J_reference" in r.stdout and "bound" in r.stdout
    # lockstep runs plant and agents SCHED_BATCH by default, and the agents say they did
    assert run["scheduling"] == "batch"
    reports = [json.loads(f.read_text()) for f in (out / "logs" / "agents").glob("*.json")]
    assert len(reports) == 20 and {r["scheduling"] for r in reports} == {"batch"}


def test_messages_crossed_processes(live_run):
    _, _, obs = live_run
    assert obs.schedules, ("the latched gain schedule did not reach an outside subscriber "
                           f"(controls seen {len(obs.controls)}, spin thread alive "
                           f"{obs.thread.is_alive()}, nodes seen {sorted(obs.node_names)})")
    sched = obs.schedules[-1]
    assert sched.scenario == "paper_example" and len(sched.agents) == 20
    assert len(obs.controls) >= 10, "agent_3's controls were not seen from outside"
    assert all(c.id == 3 for c in obs.controls)
    seen = {n for n in obs.node_names}
    # (the plant lives for well under a second here: its controls arrived, which is what
    # this test checks; the long-lived nodes must be in the observer's graph)
    assert {"gain_server", "agent_3", "agent_20"} <= seen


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
           "--executor", executor]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["status"] == "done" and run["steps"] == 20 and run["executor"] == executor
    assert run["J_live"] == run["J_reference"]
    assert sorted(run["processes"]) == ["agents_1-10", "agents_11-20", "gain_server",
                                        "plant_sim"]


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
           str(tmp_path / "run"), "--horizon", "0.1", "--no-record", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["status"] == "done", (run["reason"], r.stderr[-2000:])
    per = followers_per_process(50, "auto", 0, run["usable_cores"])
    assert run["steps"] == 20 and run["agents_per_process"] == per
    assert run["agents_per_process_requested"] == "auto"
    assert sum(1 for k in run["processes"] if k.startswith("agent")) == -(-50 // per)
    assert run["J_live"] == run["J_reference"]  # bit for bit, grouped
    assert run["startup_seconds"] is not None and run["startup_seconds"] > 0

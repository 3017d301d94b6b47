"""Integrity in the live network: refused schedules, honest status, readers by name.

One test per defect of the integrity issue that needs nodes (the core's are in
test_integrity.py): a tampered schedule refused by the gain server and by `lpv run`, a
rogue gain server mid-run that changes no gain, a forced divergence that exits non-zero,
a realtime bag that is complete, an extra reader that does not stand in for an agent,
and a second rho publisher that is reported.
"""

import copy
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")

from lpv_bringup.readiness import plant_ready  # noqa: E402
from lpv_bringup.run_files import RunFiles  # noqa: E402
from lpv_bringup.runner import (  # noqa: E402
    DEFAULT_RT_PRIORITY,
    ensure_schedule,
    find_executable,
    rt_priority_available,
    set_policy,
)
from lpv_core.cli import main as lpv_main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _exe(pkg: str, name: str) -> str:
    try:
        return str(find_executable(pkg, name))
    except Exception as exc:  # noqa: BLE001 - a skip reason, not a failure
        pytest.skip(f"{pkg} not built: {exc}")


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth")
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out / "schedule.json"


def _lpv_run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", *args, "-q"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("how", ["gain", "nan", "removed"])
def test_gain_server_refuses_a_tampered_file(synth, tmp_path, how):
    """Defect 2: the gain server exits 1 with one error line, publishing nothing."""
    raw = json.loads(synth.read_text())
    bad = copy.deepcopy(raw)
    if how == "gain":
        bad["agents"][2]["interpolated"]["gains"][1] *= -50.0
    elif how == "nan":
        bad["agents"][2]["interpolated"]["gains"][1] = float("nan")
    else:
        del bad["agents"][5:]
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(bad))
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(170, 200)))
    r = subprocess.run([_exe("gain_server", "gain_server"), "--ros-args", "-p",
                        f"schedule_file:={path}"], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 1
    errors = [ln for ln in (r.stdout + r.stderr).splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and "digest" in errors[0] and str(path) in errors[0], errors
    assert "Traceback" not in r.stdout + r.stderr


def test_run_does_not_reuse_a_tampered_schedule(synth, tmp_path):
    """Defect 2: `lpv run` says which check failed and synthesizes again."""
    raw = json.loads(synth.read_text())
    raw["agents"][0]["interpolated"]["gains"][0] *= -50.0
    (tmp_path / "schedule.json").write_text(json.dumps(raw))
    said: list[str] = []
    _sc, sched, _path = ensure_schedule("paper_example", tmp_path, said.append)
    assert any("not reusing" in s and "digest" in s for s in said), said
    tampered = raw["agents"][0]["interpolated"]["gains"][0]
    assert sched.raw["agents"][0]["interpolated"]["gains"][0] == pytest.approx(-tampered / 50)
    # a schedule of another design (other corners) is not reused either
    other = tmp_path / "other"
    assert lpv_main(["synth", "paper_example", "--out", str(other), "-q",
                     "--corner-fraction", "0.5"]) == 0
    said.clear()
    ensure_schedule("paper_example", other, said.append)
    assert any("scenario hash" in s and "not this design" in s for s in said), said


def test_rogue_gain_server_changes_no_gain(tmp_path):
    """Defect 3: a second gain server with another design mid-run is refused by all agents."""
    rogue_dir = tmp_path / "rogue"
    assert lpv_main(["synth", "paper_example", "--out", str(rogue_dir), "-q",
                     "--corner-fraction", "0.5"]) == 0
    out = tmp_path / "run"
    out.mkdir()
    domain = random.randint(110, 160)
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
           "--horizon", "20.0", "--agents-per-process", "10", "--no-record",
           "--domain-id", str(domain), "-q"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=ROOT)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    ready = RunFiles(out).plant_ready
    rogue = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and run.poll() is None:
            if plant_ready(ready) is not None:
                break
            time.sleep(0.02)
        rogue = subprocess.Popen([_exe("gain_server", "gain_server"), "--ros-args", "-r",
                                  "__node:=rogue_server", "-p",
                                  f"schedule_file:={rogue_dir / 'schedule.json'}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 env=env)
        stdout, stderr = run.communicate(timeout=300)
    finally:
        if rogue is not None:
            rogue.send_signal(signal.SIGINT)
            rogue.communicate(timeout=20)
        if run.poll() is None:
            run.kill()
    res = json.loads((out / "run.json").read_text())
    assert res["steps"] == 4000
    # no agent took the rogue table: the run is the sampled reference exactly
    assert abs(res["J_live"] - res["J_reference"]) <= 1e-9 * res["J_reference"]
    kinds = {(e["kind"], e["topic"].rsplit("/", 1)[-1]) for e in res["integrity_events"]}
    assert ("schedule_refused", "gain_schedule") in kinds or res["schedules_refused"] > 0, kinds
    # and the run says so: not a clean 'done'
    assert res["status"] == "degraded" and run.returncode == 1, (res["status"], stderr)
    assert "DEGRADED" in stdout


def test_divergence_is_reported_and_exits_nonzero(tmp_path):
    """Defect 4: an unstable loop (h = 30 ms > 13.6 ms) ends 'diverged', exit 1."""
    r = _lpv_run("--out", str(tmp_path), "--period", "0.03", "--horizon", "1.0",
                 "--no-record", "--agents-per-process", "20")
    assert r.returncode == 1, r.stderr[-2000:]
    res = json.loads((tmp_path / "run.json").read_text())
    assert res["status"] == "diverged" and res["steps"] < 33, res["reason"]
    assert "max_tracking_error" in res["reason"] or "max_control" in res["reason"]
    last = r.stdout.strip().splitlines()[-1]
    assert "DIVERGED" in last and "run.json" in last


def test_short_realtime_run_has_a_complete_bag(tmp_path):
    """Defect 5: a realtime run (100 Hz, 2 s, grouped) records every message it sent.

    Also the real-time issue's CI run: it finishes, writes the timing keys of run.json, and
    its J is finite and within 5 % of the sampled reference.
    """
    r = _lpv_run("--out", str(tmp_path), "--timing", "realtime", "--period", "0.01",
                 "--horizon", "2", "--agents-per-process", "20")
    res = json.loads((tmp_path / "run.json").read_text())
    assert res["steps"] == 200 and res["mode"] == "realtime", res["reason"]
    for key in ("late_controls", "late_fraction", "latency_ms_p50", "latency_ms_p99",
                "latency_ms_max", "cpu_seconds_per_step", "J_reference_delayed"):
        assert res[key] is not None, key
    assert {"plant", "agent", "gain_server", "recorder"} <= set(res["cpu_seconds_per_step"])
    assert abs(res["J_live"] - res["J_reference"]) <= 0.05 * res["J_reference"]
    assert 0 <= res["late_fraction"] <= 1 and res["latency_ms_p50"] > 0
    assert res["bag_complete"] is True, res["bag_missing"]
    assert res["bag_messages"] == res["bag_expected"] > 3 * 200
    assert r.returncode == (0 if res["status"] == "done" else 1)
    # realtime: plant, agents and recorder SCHED_RR where permitted (--rt-priority auto),
    # else the normal policy (batch is lockstep's: it delays a woken agent); the hub for
    # grouped followers
    if rt_priority_available(DEFAULT_RT_PRIORITY):
        assert res["rt_priority"] == DEFAULT_RT_PRIORITY and res["scheduling"] == "rr"
        reports = [json.loads(f.read_text())
                   for f in (tmp_path / "logs" / "agents").glob("*.json")]
        assert reports and {r["scheduling"] for r in reports} == {"rr"}
    else:
        assert res["rt_priority"] == 0 and res["scheduling"] == "normal"
    assert res["shared_inputs"] is True


@pytest.mark.parametrize("policy, priority", [(os.SCHED_BATCH, 0), (os.SCHED_FIFO, 3)],
                         ids=["batch", "fifo"])
def test_set_policy_changes_every_thread_of_a_process(policy, priority):
    """The runner's policy change reaches every thread (those Fast DDS started too);
    SCHED_BATCH, a normal priority, needs no permission."""
    if priority and not rt_priority_available(priority):
        pytest.skip("real-time scheduling is not permitted for this user")
    code = ("import threading, time; [threading.Thread(target=time.sleep, args=(5,)).start()"
            " for _ in range(3)]; time.sleep(5)")
    child = subprocess.Popen([sys.executable, "-c", code])
    try:
        time.sleep(0.5)
        assert set_policy(child.pid, policy, priority) == 4
        for tid in os.listdir(f"/proc/{child.pid}/task"):
            assert os.sched_getscheduler(int(tid)) == policy
    finally:
        child.kill()
        child.wait()

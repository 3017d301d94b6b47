"""Faults the live network survives: a follower process killed, a run interrupted.

- realtime: a killed agent group is restarted by `lpv run` (the default), its followers
  rejoin from the latched schedule; the plant holds their last u meanwhile, records the
  gap per agent and the run ends `degraded` with run.json saying what happened;
- lockstep: a killed agent is named by the plant, which stops once its timeout has passed
  (and well within 10x the slack a quiet host needs);
- Ctrl-C on `lpv run`: every node ends without a traceback in any log, run.json says
  `interrupted`.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")

from lpv_bringup.readiness import plant_ready  # noqa: E402
from lpv_bringup.run_files import RunFiles  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _start(out: Path, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
           "--no-record", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, start_new_session=True)


def _wait_ready(out: Path, run: subprocess.Popen, timeout: float = 120) -> None:
    """Wait for the plant's ready file (written when the network is ready, before step 0)."""
    ready = RunFiles(out).plant_ready
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert run.poll() is None, run.communicate()
        if plant_ready(ready) is not None:
            return
        time.sleep(0.02)
    pytest.fail("the network did not become ready")


def _children(run: subprocess.Popen) -> dict[str, int]:
    """Node processes started by this `lpv run` (by their `__node:=` or `--ids`)."""
    out = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = [c.decode() for c in (proc / "cmdline").read_bytes().split(b"\0") if c]
        except OSError:
            continue
        if int(stat[1]) != run.pid:  # parent pid
            continue
        for k, c in enumerate(cmd):
            if c.startswith("__node:="):
                out[c.split("=", 1)[1]] = int(proc.name)
            if c == "--ids":
                out[f"agents_{cmd[k + 1]}"] = int(proc.name)
    return out


def _kill_child(tmp_path, run, name, delay):
    """Once the run is ready and ``delay`` seconds later, SIGKILL its child process ``name``."""
    _wait_ready(tmp_path, run)
    time.sleep(delay)
    os.kill(_children(run)[name], signal.SIGKILL)


def test_killed_agent_group_is_restarted_and_rejoins(tmp_path):
    run = _start(tmp_path, "--timing", "realtime", "--period", "0.01", "--horizon", "6",
                 "--agents-per-process", "5")
    try:
        _kill_child(tmp_path, run, "agents_6-10", 1.0)
        stdout, stderr = run.communicate(timeout=240)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    res = json.loads((tmp_path / "run.json").read_text())
    assert res["steps"] == 600, res["reason"]
    ev = res["process_events"]
    assert len(ev) == 1 and ev[0]["name"] == "agents_6-10" and ev[0]["code"] == -9, ev
    assert ev[0]["action"] == "restarted" and res["restarts"] == {"agents_6-10": 1}
    # the plant held their last u, recorded a gap for each, and they came back
    # (on a loaded machine a stall of every process may open short gaps for all: the
    # killed ones have the longest, and it closes before the end)
    assert {str(i) for i in range(6, 11)} <= set(res["gaps"]), res["gaps"]

    def longest(i):
        return max((b - a for a, b in res["gaps"].get(str(i), [])), default=0)

    for i in range(6, 11):
        first, last = max(res["gaps"][str(i)], key=lambda g: g[1] - g[0])
        assert 0 < first < last < 599, (i, res["gaps"][str(i)])
        assert longest(i) > max(longest(j) for j in (*range(1, 6), *range(11, 21)))
    assert res["status"] == "degraded" and run.returncode == 1
    assert "agents_6-10 exited with code -9" in res["reason"]
    # J is the host's real-time performance (a busy host delays every control): only
    # that a cost was integrated over the whole horizon is the mechanism's
    assert res["J_live"] is not None and math.isfinite(res["J_live"]) and res["J_live"] > 0
    assert "DEGRADED" in stdout.strip().splitlines()[-1]
    # the restarted group runs at the network's real-time policy too (2 s after restart)
    if res["rt_priority"]:
        report = json.loads((tmp_path / "logs" / "agents" / "agent_6.json").read_text())
        assert report["scheduling"] == "rr", report["scheduling"]


def test_lockstep_names_a_killed_agent_and_stops_in_time(tmp_path):
    run = _start(tmp_path, "--horizon", "30", "--timeout", "2", "--agents-per-process", "1",
                 "--on-agent-exit", "continue")
    try:
        _wait_ready(tmp_path, run)
        time.sleep(0.5)
        os.kill(_children(run)["agent_7"], signal.SIGKILL)
        t_kill = time.time()
        run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    res = json.loads((tmp_path / "run.json").read_text())
    # the mechanism: the plant names the agent, says which step it waited for, and the
    # runner reports the timeout (run.json, exit 1)
    assert res["status"] == "timeout" and "agent_7" in res["reason"], res["reason"]
    assert run.returncode == 1
    plant_log = (tmp_path / "logs" / "plant_sim.log").read_text()
    line = next(ln for ln in plant_log.splitlines() if "no control from agent_7 after 2.0 s" in ln)
    stamp = float(line.split("[")[2].split("]")[0])
    result = json.loads((tmp_path / "plant_result.json").read_text())
    published = result["timeout_step_published"]
    assert published is not None and math.isfinite(published), result
    # it waited the whole timeout for the step before giving up (log stamp and publication
    # time are both wall clock; 0.1 s for their rounding)
    assert stamp - published >= 2.0 - 0.1, (stamp - published)
    # the time bound is the contract: the plant stops once the timeout is up, after the
    # kill or after the step it waited for if that went out later. A quiet host needs
    # 1 s beyond the timeout; a loaded host (a busy core beside the suite, 24 processes
    # on 2 cores) delays the step's publication and the plant's wake-up, so the slack is
    # 10x that: a plant that waited for the run's end (30 s) or forever still fails
    LOADED = 10.0
    assert published - t_kill < 1.5 * LOADED, (published - t_kill)
    since = max(t_kill, published)
    assert stamp - since < 2.0 + 1.0 * LOADED, (stamp - t_kill, stamp - since)


def test_interrupted_run_leaves_no_traceback(tmp_path):
    run = _start(tmp_path, "--horizon", "30", "--agents-per-process", "5")
    try:
        _wait_ready(tmp_path, run)
        time.sleep(0.5)
        os.killpg(run.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
        run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 130
    res = json.loads((tmp_path / "run.json").read_text())
    assert res["status"] == "interrupted"
    logs = list((tmp_path / "logs").glob("*.log"))
    assert len(logs) >= 6
    for log in logs:
        text = log.read_text()
        assert "Traceback" not in text and "RCLError" not in text, (log.name, text[-2000:])

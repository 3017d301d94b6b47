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
import yaml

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


def _lpv_run(*args: str, timeout: float = 300,
             scenario: str = "paper_example") -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", scenario, *args, "-q"]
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


def test_gain_server_refuses_a_resealed_edit_against_the_scenario(synth, tmp_path):
    """Issue: digests recomputed after the edit (seal_schedule) pass; with ``scenario`` set
    (as lpv run starts it) the gain server checks the proof and publishes nothing."""
    from lpv_core.integrity import seal_schedule

    bad = json.loads(synth.read_text())
    for a in bad["agents"]:
        a["interpolated"]["gains"] = [g / 2 for g in a["interpolated"]["gains"]]
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(seal_schedule(bad)))
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(170, 200)))
    r = subprocess.run([_exe("gain_server", "gain_server"), "--ros-args", "-p",
                        f"schedule_file:={path}", "-p", "scenario:=paper_example"],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1
    errors = [ln for ln in (r.stdout + r.stderr).splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and "not what the proof gives" in errors[0], errors
    assert "Traceback" not in r.stdout + r.stderr


def test_gain_server_publishes_a_proved_design_without_a_guarantee(tmp_path,
                                                                   gain_server_output):
    """A design with no Theorem 2 guarantee (rho three times faster than any q < 1
    allows) has a proof all the same: the gain server checks it and publishes (its log
    once failed formatting the missing bound, and the network never became ready)."""
    text = (ROOT / "lpv_core" / "lpv_core" / "scenarios" / "paper_example.yaml").read_text()
    fast = tmp_path / "fast.yaml"
    fast.write_text(text.replace("rho: {type: cos, amplitude: 1.0, omega: 1.0}",
                                 "rho: {type: cos, amplitude: 1.0, omega: 3.0}"))
    assert yaml.safe_load(fast.read_text())["rho"]["omega"] == 3.0
    assert lpv_main(["synth", str(fast), "--out", str(tmp_path / "s"), "-q"]) == 0
    raw = json.loads((tmp_path / "s" / "schedule.json").read_text())
    assert raw["performance_bound"] is None  # no guarantee
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(170, 200)), PYTHONUNBUFFERED="1")
    out = gain_server_output([_exe("gain_server", "gain_server"), "--ros-args", "-p",
                              f"schedule_file:={tmp_path / 's' / 'schedule.json'}", "-p",
                              f"scenario:={fast}"], env)
    assert "bound none" in out and "published the gain schedule" in out, out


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


def _four_followers(paper_yaml: Path, out: Path) -> Path:
    """The paper's ring cut to 4 followers (a chain, 1 and 3 pinned): a light realtime load."""
    d = yaml.safe_load(paper_yaml.read_text())
    d["name"], d["followers"] = "four_followers", 4
    d["communication"] = {"edges": [[1, 2], [2, 3], [3, 4]], "pinned": [1, 3]}
    d["initial_states"] = d["initial_states"][:5]
    f = out / "four_followers.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


#: run.json keys of a realtime run (docs/run-report.md)
REALTIME_KEYS = ("status", "reason", "timing", "period", "horizon", "steps", "J_live",
                 "J_reference", "J_reference_delayed", "late_controls", "late_fraction",
                 "missed_steps", "missed_per_agent", "overruns", "latency_ms_p50",
                 "latency_ms_p99", "latency_ms_max", "u_age_steps_max", "windows",
                 "cpu_seconds_per_step", "bag_complete", "bag_messages", "bag_expected",
                 "bag_missing", "integrity_events", "process_events", "rt_priority",
                 "scheduling", "shared_inputs")


def test_short_realtime_run_has_a_complete_bag(tmp_path, paper_yaml):
    """Defect 5: a realtime run (125 Hz, 2 s, grouped) records every message it sent.

    Also the real-time issue's CI run, as machinery, not performance (how late a busy
    host's controls are is the host's, bench/ measures it): deadlines kept and late
    controls counted the same way everywhere, a status that agrees with those figures,
    the timing keys of run.json. 4 followers at h = 8 ms: a light load, and a loop that
    stays stable with 10 ms of actuation delay (the sampled reference with delay; at 20 ms
    even the undelayed loop is unstable, `lpv max-period`: 18.9 ms), so a loaded host
    makes it late, not divergent.
    """
    from lpv_core.scenario import load_scenario

    scen = _four_followers(paper_yaml, tmp_path)
    out = tmp_path / "run"
    r = _lpv_run("--out", str(out), "--timing", "realtime", "--period", "0.008",
                 "--horizon", "2", "--agents-per-process", "4", scenario=str(scen))
    res = json.loads((out / "run.json").read_text())
    N, steps = 4, 250
    assert res["steps"] == steps and res["timing"] == "realtime", res["reason"]
    assert res["period"] == 0.008 and res["horizon"] == 2.0
    missing = [k for k in REALTIME_KEYS if k not in res]
    assert not missing, missing
    for key in ("late_controls", "late_fraction", "latency_ms_p50", "latency_ms_p99",
                "latency_ms_max", "cpu_seconds_per_step", "J_reference_delayed"):
        assert res[key] is not None, key
    assert {"plant", "agent", "gain_server", "recorder"} <= set(res["cpu_seconds_per_step"])
    # late controls: one count, the same per agent, per window and as a fraction
    late = res["late_controls"]
    assert set(res["missed_per_agent"]) == {str(i) for i in range(1, N + 1)}
    assert late == sum(res["missed_per_agent"].values()) == res["missed_steps"]
    assert sum(w["late_controls"] for w in res["windows"]) == late
    assert res["windows"][0]["t0"] == 0 and res["windows"][-1]["t1"] == pytest.approx(2.0)
    assert res["late_fraction"] == pytest.approx(late / (steps * N))
    assert 0 <= res["late_fraction"] <= 1
    # the deadlines were computed and the latencies measured against them
    assert 0 < res["latency_ms_p50"] <= res["latency_ms_p99"] <= res["latency_ms_max"]
    assert isinstance(res["overruns"], int) and res["overruns"] >= 0
    assert set(res["u_age_steps_max"]) == {str(i) for i in range(1, N + 1)}
    assert res["J_live"] is not None and res["J_live"] > 0  # finite: JSON has no inf
    # the status agrees with the figures: 'done' only within the scenario's
    # max_late_fraction, 'degraded' naming the late fraction when beyond it
    max_late = load_scenario(scen).simulation.max_late_fraction
    assert res["status"] in ("done", "degraded"), (res["status"], res["reason"])
    if res["late_fraction"] > max_late:
        assert res["status"] == "degraded" and "max_late_fraction" in res["reason"], res
    if res["status"] == "done":
        assert res["late_fraction"] <= max_late and res["reason"] is None
        assert not res["integrity_events"] and not res["process_events"]
    else:
        assert res["reason"], res
    assert r.returncode == (0 if res["status"] == "done" else 1)
    assert res["status"].upper() in r.stdout.strip().splitlines()[-1]
    # every message sent is in the bag, late or not
    assert res["bag_complete"] is True, res["bag_missing"]
    assert res["bag_messages"] == res["bag_expected"] > 3 * steps
    # realtime: plant, agents and recorder SCHED_RR where permitted (--rt-priority auto),
    # else the normal policy (batch is lockstep's: it delays a woken agent); the hub for
    # grouped followers
    if rt_priority_available(DEFAULT_RT_PRIORITY):
        assert res["rt_priority"] == DEFAULT_RT_PRIORITY and res["scheduling"] == "rr"
        reports = [json.loads(f.read_text())
                   for f in (out / "logs" / "agents").glob("*.json")]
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

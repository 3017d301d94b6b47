"""Live network benchmark: the real-time issue's targets beside the measured figures.

Runs `lpv run` (lpv_bringup.runner.run_network) on the paper example in both deployments
(one process per follower; all 20 followers in one agent_group process) under the three
executors (``waitset``, the default: per-step inputs in one rcl wait set; the Python
SingleThreadedExecutor, the baseline), in
lockstep (steps/s, J_live = J_reference) and in realtime at h = 5 ms with the recorder
on (late controls, sensing-to-actuation latency, J against the sampled reference and
against the reference with the measured median actuation delay), realtime also with
the default ``--rt-priority auto`` (SCHED_RR 10 for plant, agents and recorder, where
permitted), ``--rt-priority 0`` (normal policy) and ``--scheduling batch``; lockstep
under lpv run's default (SCHED_BATCH) and ``--scheduling normal``; plus the grouped
deployment at
h = 1 ms.  CPU per step is counted from step 0 (start-up excluded) for every process
kind; peak RSS per agent process.  Each run of it also measures the floor of this
machine (bench/bench_floor.py: the same processes and messages doing no work), so the
figures of a noisy shared machine can be read against what it allowed that hour.

Usage (after `source tools/ros_env.sh`):
    python bench/bench_network.py [--lockstep 4] [--realtime 60] [--json out.json]
    python bench/bench_network.py --quick      # 2 s lockstep, 10 s realtime
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lpv_bringup.runner import RunError, run_network

#: The issue's targets (target 1: one process per follower; 2: grouped; 3: lockstep).
TARGETS = {
    ("realtime", 1): {"late_fraction": 0.001, "latency_ms_p99": 2.0, "J_rel": 0.005},
    ("realtime", 20): {"late_controls": 0, "latency_ms_p99": 1.0},
    ("lockstep", 1): {"steps_per_second": 250},
    ("lockstep", 20): {"steps_per_second": 500},
}


def _cpu(run: dict) -> dict:
    return {k: v["cpu_seconds_per_step"] for k, v in run["cpu_seconds_per_step"].items()}


def measure(timing: str, app: int, executor: str, horizon: float, period: float = 0.005,
            record: bool = True, rt_priority: int | None = None,
            scheduling: str = "auto") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            run = run_network("paper_example", tmp, timing=timing, period=period,
                              horizon=horizon, quiet=True, record=record,
                              agents_per_process=app, executor=executor,
                              rt_priority=rt_priority, scheduling=scheduling)
        except RunError as exc:  # e.g. a run that never finished: a row that says so
            return _failed(timing, app, executor, rt_priority, scheduling, period,
                           horizon, record, str(exc), time.perf_counter() - t0)
        wall = time.perf_counter() - t0
    agents = [v for k, v in run["processes"].items() if k.startswith("agent")]
    cpu = _cpu(run)
    row = {
        "timing": timing, "agents_per_process": app, "executor": executor,
        "rt_priority": run.get("rt_priority", 0), "scheduling": run.get("scheduling"),
        "bag_complete": run.get("bag_complete"),
        "period_ms": 1e3 * period, "horizon": horizon, "record": record,
        "status": run["status"], "reason": run.get("reason"), "steps": run["steps"],
        "steps_per_second": run["steps_per_second"], "late_controls": run["late_controls"],
        "late_fraction": run["late_fraction"], "latency_ms_p50": run["latency_ms_p50"],
        "latency_ms_p99": run["latency_ms_p99"], "latency_ms_max": run["latency_ms_max"],
        "J_live": run["J_live"], "J_reference": run["J_reference"],
        "J_rel": run["J_rel_diff"], "J_reference_delayed": run.get("J_reference_delayed"),
        "J_rel_delayed": run.get("J_rel_diff_delayed"), "cpu_ms_per_step": {
            k: 1e3 * v for k, v in cpu.items()},
        "cpu_cores_at_rate": sum(cpu.values()) / period,
        "agent_peak_rss_mb": max((a["peak_rss_mb"] for a in agents), default=None),
        "bag_missing": run.get("bag_missing"), "startup_seconds": run.get("startup_seconds"),
        "wall_seconds": wall,
    }
    target = TARGETS.get((timing, app))
    if (target and period == 0.005 and executor == "waitset" and scheduling == "auto"
            and rt_priority is None):
        row["target"] = target
        row["meets"] = {k: _meets(k, row, v) for k, v in target.items()}
    return row


def _failed(timing, app, executor, rt_priority, scheduling, period, horizon, record,
            reason: str, wall: float) -> dict:
    """The row of a run that raised (it did not finish): every figure None."""
    return {"timing": timing, "agents_per_process": app, "executor": executor,
            "rt_priority": rt_priority, "scheduling": "rr" if rt_priority else scheduling,
            "period_ms": 1e3 * period, "horizon": horizon, "record": record,
            "status": "failed", "reason": reason, "steps": None, "steps_per_second": None,
            "late_controls": None, "late_fraction": None, "latency_ms_p50": None,
            "latency_ms_p99": None, "latency_ms_max": None, "J_live": None,
            "J_reference": None, "J_rel": None, "J_reference_delayed": None,
            "J_rel_delayed": None, "cpu_ms_per_step": {}, "cpu_cores_at_rate": 0.0,
            "agent_peak_rss_mb": None, "bag_missing": None, "startup_seconds": None,
            "wall_seconds": wall}


def _meets(key: str, row: dict, want: float) -> bool | None:
    got = abs(row["J_rel"]) if key == "J_rel" else row.get(key)
    if got is None:
        return None
    return got >= want if key == "steps_per_second" else got <= want


def show(row: dict) -> None:
    if row["status"] == "failed":
        print(f"| {row['timing']} | {row['agents_per_process']} | {row['executor']}, "
              f"{row['scheduling']} | {row['period_ms']:g} | failed: {row['reason']} |",
              flush=True)
        return
    cpu = ", ".join(f"{k} {v:.3f}" for k, v in row["cpu_ms_per_step"].items())
    p50, p99 = row["latency_ms_p50"], row["latency_ms_p99"]
    jd = "-" if row["J_rel_delayed"] is None else f"{row['J_rel_delayed']:.2e}"
    lat = "n/a" if p50 is None else f"{p50:.2f} / {p99:.2f}"
    ex = f"{row['executor']}, {row['scheduling']}" + (
        f" {row['rt_priority']}" if row.get("rt_priority") else "")
    sps = f"{row['steps_per_second'] or 0:.0f}"
    if len(row.get("steps_per_second_runs", [])) > 1:
        sps += " ({:.0f}-{:.0f})".format(min(row["steps_per_second_runs"]),
                                         max(row["steps_per_second_runs"]))
    print(f"| {row['timing']} | {row['agents_per_process']} | {ex} | "
          f"{row['period_ms']:g} | {row['status']} | {sps} | "
          f"{row['late_controls']} ({100 * (row['late_fraction'] or 0):.2f} %) | "
          f"{lat} | {'-' if row['J_rel'] is None else format(row['J_rel'], '.2e')} | {jd} | "
          f"{cpu} ({row['cpu_cores_at_rate']:.2f} cores at 1/h) | "
          f"{row['agent_peak_rss_mb']:.1f} |"
          + (f" {row['meets']}" if "meets" in row else ""), flush=True)


def floor(extra: list[str], seconds: float) -> dict:
    """One row of bench/bench_floor.py (its JSON line), run in a fresh process."""
    proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name("bench_floor.py")),
                             "--seconds", str(seconds), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=60 + 20 * seconds)
    except subprocess.TimeoutExpired:  # a floor run that hung: its whole group goes
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"floor": True, "args": extra, "error": f"no result after "
                f"{60 + 20 * seconds:.0f} s (killed)"}
    for line in reversed(stdout.splitlines()):
        if line.startswith("{"):
            return {"floor": True, **json.loads(line)}
    return {"floor": True, "args": extra, "error": (stderr or stdout)[-300:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lockstep", type=float, default=4.0, help="lockstep horizon [s]")
    ap.add_argument("--realtime", type=float, default=60.0, help="realtime horizon [s]")
    ap.add_argument("--quick", action="store_true", help="2 s lockstep, 10 s realtime")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each lockstep configuration (median shown)")
    ap.add_argument("--json", help="also write every row to this file")
    args = ap.parse_args()
    if args.quick:
        args.lockstep, args.realtime = 2.0, 10.0
    print(f"# bench_network  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  "
          f"{os.cpu_count()} cores  python {platform.python_version()}")
    print("| timing | agents/process | executor | h [ms] | status | steps/s | late | "
          "latency p50 / p99 [ms] | J rel. diff | J rel. diff (delayed ref.) | "
          "CPU ms per step | agent peak RSS [MB] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    # scheduling auto: batch in lockstep, normal in realtime (lpv run's default); the
    # other policy beside it for the waitset executor.  Lockstep rows are short: each
    # configuration runs --repeat times, interleaved (the machine's load drifts within
    # minutes), and the row shows the median run with the range of steps/s
    configs = [(app, executor, sched) for app in (1, 20)
               for executor, sched in (("waitset", "auto"), ("waitset", "normal"),
                                       ("single", "auto"))]
    runs: dict[tuple, list[dict]] = {c: [] for c in configs}
    for _ in range(args.repeat):
        for app, executor, sched in configs:
            runs[(app, executor, sched)].append(measure(
                "lockstep", app, executor, args.lockstep, record=False, scheduling=sched))
    for c in configs:
        done = sorted(runs[c], key=lambda r: r["steps_per_second"] or 0.0)
        row = dict(done[len(done) // 2])
        row["steps_per_second_runs"] = [r["steps_per_second"] for r in runs[c]]
        if "target" in row:
            row["meets"] = {k: _meets(k, row, v) for k, v in row["target"].items()}
        rows.append(row)
        show(row)
    # realtime: the default (auto: SCHED_RR 10 for plant, agents and recorder where
    # permitted), the normal policy (--rt-priority 0), batch, and the other executors
    for app in (1, 20):
        for executor, prio, sched in (("waitset", None, "auto"), ("waitset", 0, "auto"),
                                      ("waitset", 0, "batch"), ("single", None, "auto")):
            rows.append(measure("realtime", app, executor, args.realtime, rt_priority=prio,
                                scheduling=sched))
            show(rows[-1])
    rows.append(measure("realtime", 20, "waitset", min(args.realtime, 20.0), period=0.001))
    show(rows[-1])
    print("\nfloor (bench/bench_floor.py, same hour):")
    lock = [["--lockstep"], ["--lockstep", "--batch"], ["--lockstep", "--group"],
            ["--lockstep", "--group", "--batch"]]
    for extra in [x for _ in range(args.repeat) for x in lock] + [
            [], ["--fifo", "10"], ["--group"], ["--group", "--fifo", "10"]]:
        seconds = min(args.realtime, 20.0) if "--lockstep" not in extra else 10.0
        rows.append(floor(extra, seconds))
        print(json.dumps(rows[-1]), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()

"""The live network against its floor, back to back in one invocation: the real-time targets.

The floor (bench/bench_floor.py) runs the same processes, topics, QoS, Fast DDS profile
and publication order doing no work; hosts of one kind differ by ~2x per message, so the
network is judged by its ratio to the floor measured on the same host in the same run.
Each pair runs floor then network, ``--repeat`` times interleaved; the table shows each
pair and the verdict on the targets of the real-time issue:

- realtime 200 Hz, default deployment (``lpv run``'s ``--agents-per-process auto``),
  recorder on: status done, late <= 0.1 %, |J / J_reference_delayed - 1| <= 0.5 %,
  p99 <= the grouped floor's p99 + 1 ms, CPU per step <= 1.25x the grouped floor's per
  process kind (plant, agents, recorder) and <= 1.15x in total;
- lockstep: >= 0.8x the floor's steps/s, one process per follower and grouped, with
  J_live = J_reference exactly;
- realtime 1 kHz, default deployment, recorder on, beside the grouped floor at 1 kHz
  (``bench_floor.py --group --h 0.001 --rr 10``): late <= the floor's + 0.1 percentage
  point, |J / J_reference_delayed - 1| <= 0.5 %, and done wherever the floor holds
  (<= 0.05 % late); ``--repeat`` pairs;
- realtime 200 Hz with one core kept busy (``--busy``, ``--repeat`` runs): an honest
  status (done only within the limits).

Usage (after ``source tools/ros_env.sh``)::

    python bench/bench_vs_floor.py                   # 20 s realtime, 4 s lockstep, 2 pairs
    python bench/bench_vs_floor.py --realtime 10 --repeat 1 --json out.json
    python bench/bench_vs_floor.py --lean       # + the floor with the plant's physics
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

from bench_network import floor
from host import Steal, cpu_model

from lpv_bringup.runner import RunError, run_network

RATIO_CPU = 1.25  # network CPU per step <= this times the floor's, per process kind
RATIO_CPU_TOTAL = 1.15  # ... and in total (issue 34)
RATIO_LOCKSTEP = 0.8  # lockstep steps/s >= this times the floor's
LATE = 0.001
KHZ_MARGIN = 0.001  # at 1 kHz: late fraction <= the floor's + this
KHZ_FLOOR_HOLDS = 0.0005  # where the 1 kHz floor is this late at most, the network is done
J_REL = 0.005
P99_MARGIN_MS = 1.0


def network(timing: str, horizon: float, period: float = 0.005, **kw) -> dict:
    """One ``lpv run`` of the paper example; its run.json figures (or the failure)."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            run = run_network("paper_example", tmp, timing=timing, period=period,
                              horizon=horizon, quiet=True, **kw)
        except RunError as exc:
            return {"status": "failed", "reason": str(exc)}
    cpu = {k: 1e3 * v["cpu_seconds_per_step"] for k, v in run["cpu_seconds_per_step"].items()
           if k in ("plant", "agent", "recorder")}
    return {"status": run["status"], "reason": run.get("reason"),
            "agents_per_process": run.get("agents_per_process"),
            "steps_per_s": run["steps_per_second"], "late_fraction": run["late_fraction"],
            "p50": run["latency_ms_p50"], "p99": run["latency_ms_p99"],
            "J_live": run["J_live"], "J_reference": run["J_reference"],
            "J_reference_delayed": run.get("J_reference_delayed"),
            "cpu_ms_per_step": cpu, "cores": sum(cpu.values()) / (period * 1e3)}


def _ratio(a, b) -> float | None:
    return a / b if a is not None and b else None


def _j_rel(net: dict) -> float | None:
    """|J_live / J_reference_delayed - 1| of a realtime run (None without both)."""
    jd = net.get("J_reference_delayed")
    return abs(net["J_live"] / jd - 1) if net.get("J_live") and jd else None


def _floor_args(rr: int) -> list[str]:
    """The grouped realtime floor, SCHED_RR at ``rr`` as lpv run's default (0: normal)."""
    return ["--group", "--rr", str(rr)] if rr else ["--group"]


def realtime_pair(seconds: float, rr: int, lean: bool = False) -> dict:
    """The grouped floor, then the default deployment, realtime 200 Hz with the recorder.

    ``lean``: between them also the floor whose plant does its physics
    (``bench_floor.py --lean-plant``): what the plant's work alone costs.
    """
    args = _floor_args(rr)
    with Steal() as steal:
        fl = floor(args, seconds)
        lean_fl = floor(args + ["--lean-plant"], seconds) if lean else None
        net = network("realtime", seconds)
    cpu_f, cpu_n = fl.get("cpu_ms_per_step", {}), net.get("cpu_ms_per_step", {})
    ratios = {k: _ratio(cpu_n.get(k), cpu_f.get(k)) for k in ("plant", "agent", "recorder")}
    ratios["total"] = _ratio(sum(cpu_n.values()), sum(cpu_f.values()))
    j_rel = _j_rel(net)
    meets = {
        "status done": net["status"] == "done",
        "late <= 0.1 %": net.get("late_fraction") is not None and net["late_fraction"] <= LATE,
        "J within 0.5 % of delayed ref.": j_rel is not None and j_rel <= J_REL,
        "p99 <= floor p99 + 1 ms": (net.get("p99") is not None and fl.get("p99") is not None
                                    and net["p99"] <= fl["p99"] + P99_MARGIN_MS),
        **{f"CPU {k} <= {RATIO_CPU_TOTAL if k == 'total' else RATIO_CPU:g}x floor":
           v is not None and v <= (RATIO_CPU_TOTAL if k == "total" else RATIO_CPU)
           for k, v in ratios.items()},
    }
    row = {"kind": "realtime", "floor": fl, "network": net, "cpu_ratio": ratios,
           "J_rel_delayed": j_rel, "meets": meets, "steal": steal.fraction}
    if lean_fl is not None:
        row["lean_floor"] = lean_fl
        row["lean_plant_ratio"] = _ratio(lean_fl.get("cpu_ms_per_step", {}).get("plant"),
                                         cpu_f.get("plant"))
    return row


def lockstep_pair(seconds: float, grouped: bool) -> dict:
    """The floor, then the network, in lockstep (SCHED_BATCH as lpv run), no recorder."""
    with Steal() as steal:
        fl = floor(["--lockstep", "--batch"] + (["--group"] if grouped else []), 10.0)
        net = network("lockstep", seconds, record=False,
                      agents_per_process=20 if grouped else 1)
    ratio = _ratio(net.get("steps_per_s"), fl.get("steps_per_s"))
    exact = net.get("J_live") is not None and net["J_live"] == net["J_reference"]
    return {"kind": "lockstep", "grouped": grouped, "floor": fl, "network": net,
            "steps_ratio": ratio, "steal": steal.fraction,
            "meets": {"steps/s >= 0.8x floor": ratio is not None and ratio >= RATIO_LOCKSTEP,
                      "J_live = J_reference": exact}}


def khz_pair(seconds: float, rr: int) -> dict:
    """The grouped floor at 1 kHz, then the default deployment at 1 kHz (recorder on)."""
    with Steal() as steal:
        fl = floor(_floor_args(rr) + ["--h", "0.001"], seconds)
        net = network("realtime", seconds, period=0.001)
    j_rel = _j_rel(net)
    late_f, late_n = fl.get("late_fraction"), net.get("late_fraction")
    floor_holds = late_f is not None and late_f <= KHZ_FLOOR_HOLDS
    meets = {
        "late <= floor's + 0.1 point": (late_f is not None and late_n is not None
                                        and late_n <= late_f + KHZ_MARGIN),
        "J within 0.5 % of delayed ref.": j_rel is not None and j_rel <= J_REL,
        "done where the floor holds": not floor_holds or net["status"] == "done",
    }
    return {"kind": "realtime 1 kHz", "floor": fl, "network": net, "floor_holds": floor_holds,
            "J_rel_delayed": j_rel, "meets": meets, "steal": steal.fraction}


@contextlib.contextmanager
def busy_core():
    """One process spinning beside the run (a core taken by something else)."""
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        spin.kill()
        spin.wait()


def overload(seconds: float) -> dict:
    """The default deployment, realtime 200 Hz with the recorder, one core kept busy."""
    with busy_core():
        net = network("realtime", seconds)
    return {"kind": "realtime, one core busy", "network": net,
            "meets": {"status honest (not done unless within the limits)":
                      net["status"] != "done" or (net.get("late_fraction") or 0) <= LATE}}


def _fmt(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def show(row: dict) -> None:
    fl, net = row["floor"], row["network"]
    if row["kind"] == "realtime":
        r = row["cpu_ratio"]
        print(f"| realtime 200 Hz | floor: {_fmt(100 * (fl.get('late_fraction') or 0), '.3f')} "
              f"% late, p99 {_fmt(fl.get('p99'))} ms, CPU {fl.get('cpu_ms_per_step')} | "
              f"{net['status']} ({net.get('agents_per_process')}/proc): "
              f"{_fmt(100 * (net.get('late_fraction') or 0), '.3f')} % late, p99 "
              f"{_fmt(net.get('p99'))} ms, J {_fmt(net.get('J_live'), '.4f')} vs delayed ref. "
              f"{_fmt(net.get('J_reference_delayed'), '.4f')}, CPU "
              f"{ {k: round(v, 3) for k, v in net.get('cpu_ms_per_step', {}).items()} } | "
              f"ratios {', '.join(f'{k} {_fmt(v)}' for k, v in r.items())} |", flush=True)
    elif row["kind"] == "realtime 1 kHz":
        print(f"| realtime 1 kHz | floor: {_fmt(100 * (fl.get('late_fraction') or 0), '.3f')} "
              f"% late, p99 {_fmt(fl.get('p99'))} ms | {net['status']}: "
              f"{_fmt(100 * (net.get('late_fraction') or 0), '.3f')} % late, p99 "
              f"{_fmt(net.get('p99'))} ms, J {_fmt(net.get('J_live'), '.4f')} vs delayed ref. "
              f"{_fmt(net.get('J_reference_delayed'), '.4f')}, {_fmt(net.get('cores'))} cores "
              f"| floor {'holds' if row['floor_holds'] else 'does not hold'} |", flush=True)
    else:
        print(f"| lockstep {'grouped' if row['grouped'] else '1/proc'} | floor "
              f"{_fmt(fl.get('steps_per_s'), '.0f')} steps/s | {net['status']}: "
              f"{_fmt(net.get('steps_per_s'), '.0f')} steps/s, J_live "
              f"{'=' if row['meets']['J_live = J_reference'] else '!='} J_reference | "
              f"ratio {_fmt(row['steps_ratio'])} |", flush=True)
    if "lean_floor" in row:
        lf = row["lean_floor"]
        print(f"|   | floor with the plant's physics (--lean-plant) | "
              f"{_fmt(100 * (lf.get('late_fraction') or 0), '.3f')} % late, p99 "
              f"{_fmt(lf.get('p99'))} ms, CPU {lf.get('cpu_ms_per_step')} | plant "
              f"{_fmt(row['lean_plant_ratio'])}x the floor's: the physics alone |", flush=True)
    failed = [k for k, ok in row["meets"].items() if not ok]
    steal = row.get("steal")
    print(f"|   | targets | {'all met' if not failed else 'missed: ' + '; '.join(failed)} | "
          f"host steal {_fmt(None if steal is None else 100 * steal, '.1f')} % |", flush=True)


def summary(rows: list[dict]) -> str:
    """One line per target: in how many of its rows it was met."""
    met: dict[str, list[bool]] = {}
    for row in rows:
        kind = row["kind"] + (f" {'grouped' if row['grouped'] else '1/proc'}"
                              if row["kind"] == "lockstep" else "")
        for name, ok in row["meets"].items():
            met.setdefault(f"{kind}: {name}", []).append(bool(ok))
    return "\n".join(f"# {name}: {sum(oks)} of {len(oks)}" for name, oks in met.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--realtime", type=float, default=20.0, help="realtime horizon [s]")
    ap.add_argument("--lockstep", type=float, default=4.0, help="lockstep horizon [s]")
    ap.add_argument("--repeat", type=int, default=2, help="pairs of each kind")
    ap.add_argument("--rr", type=int, default=10,
                    help="the realtime floor's SCHED_RR priority, as lpv run's default "
                         "(0: normal policy)")
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--busy", action="store_true",
                    help="also one realtime run with a busy loop beside it")
    ap.add_argument("--lean", action="store_true",
                    help="also the floor whose plant does its physics in each realtime pair "
                         "(bench_floor.py --lean-plant: what the plant's work alone costs)")
    ap.add_argument("--json", help="also write every row to this file")
    a = ap.parse_args()
    print(f"# bench_vs_floor  {time.strftime('%Y-%m-%d %H:%M')}  {cpu_model()}  "
          f"{len(os.sched_getaffinity(0))} cores  python {platform.python_version()}",
          flush=True)
    rows = []
    for _ in range(a.repeat):
        rows.append(realtime_pair(a.realtime, a.rr, a.lean))
        show(rows[-1])
        if not a.no_lockstep:
            for grouped in (False, True):
                rows.append(lockstep_pair(a.lockstep, grouped))
                show(rows[-1])
    for _ in range(a.repeat if a.busy else 0):
        rows.append(overload(a.realtime))
        net = rows[-1]["network"]
        print(f"| realtime, one core busy | {net['status']}: "
              f"{_fmt(100 * (net.get('late_fraction') or 0), '.3f')} % late, p99 "
              f"{_fmt(net.get('p99'))} ms, J {_fmt(net.get('J_live'), '.4f')} vs delayed ref. "
              f"{_fmt(net.get('J_reference_delayed'), '.4f')} | {rows[-1]['meets']} |",
              flush=True)
    for _ in range(a.repeat):
        rows.append(khz_pair(min(a.realtime, 10.0), a.rr))
        show(rows[-1])
    print(summary(rows), flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Scale of the live network against its floor: N = 20 ... 1000 followers, h = 5 ms.

For each N, the ring/chain family (``lpv_core.families.ring_chain(N)``, every 5th follower
pinned) is written as a scenario file and measured side by side, in the same run:

- the floor (bench/bench_floor.py ``--lockstep --batch --group``: the same processes and
  messages doing no work), and ``lpv run`` in lockstep in the default deployment, without
  and with the recorder: steps/s and their ratio to the floor's (of the medians, and the
  median of each repeat's run over the floor run just before it: the host's speed drifts
  within minutes), CPU per step by kind
  (plant, agents, recorder, total: run.json's ``cpu_seconds_per_step``, start-up
  excluded), start-up to ready (run.json ``startup_seconds``), peak RSS per process;
- ``lpv synth`` and ``lpv simulate`` wall time (each in a fresh process, ``--out`` a
  temporary folder; simulate runs the scenario's horizon, which ``--sim-horizon`` sets
  in the scenario file, 2 s by default: the verb has no ``--horizon``);
- then the largest N of the list whose realtime 200 Hz run holds (<= 0.1 % of controls
  late), for the floor (``--group --rr 10``, recorder on) and the network (default
  deployment, recorder on): a bisection over the sorted list, then over the integers
  between the last size that holds and the first that does not (to ``--resolution``),
  assuming that a size which holds means every smaller one does; the two bisections
  advance in turn, each network run beside a floor run.

Every part runs in its own process under the size's time budget (``--timeout``): a part
that fails or runs out of time is a cell that says so, and the sweep goes on.

Usage (after ``source tools/ros_env.sh``)::

    python bench/bench_scale.py                                  # 20 ... 1000
    python bench/bench_scale.py --sizes 20 50 100 --horizon 1 --no-realtime
    python bench/bench_scale.py --json out/scale.json --figure out/scale.png
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from bench_network import floor
from host import Steal, cpu_model

from lpv_core.families import ring_chain

ROOT = Path(__file__).resolve().parents[1]
H = 0.005  # the control period of every run [s]
LATE = 0.001  # a realtime run holds with at most this fraction of controls late
KINDS = ("plant", "agent", "recorder")  # the process kinds whose CPU is counted
LPV = [sys.executable, "-m", "lpv_core.cli"]


class Budget:
    """The seconds left of one size's time budget."""

    def __init__(self, seconds: float) -> None:
        self.end = time.monotonic() + seconds

    def left(self) -> float:
        return self.end - time.monotonic()


def run_process(cmd: list[str], timeout: float) -> tuple[float, str | None]:
    """Run ``cmd``; its wall time and None, or what went wrong in one line.

    On timeout (or Ctrl-C, raised again) the process is stopped (:func:`_stop`).
    """
    if timeout <= 0:
        return 0.0, "skipped (the size's budget was spent)"
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, cwd=ROOT)
    try:
        _, err = proc.communicate(timeout=timeout)
    except (subprocess.TimeoutExpired, KeyboardInterrupt) as exc:
        _stop(proc)
        if isinstance(exc, KeyboardInterrupt):
            raise
        return time.perf_counter() - t0, f"timed out after {timeout:.0f} s"
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (err or "").strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        return wall, f"exit {proc.returncode}: {last[0][:160]}"
    return wall, None


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM (``lpv run`` stops its nodes in stages), the process group killed after 60 s."""
    proc.terminate()
    try:
        proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()


def offline(verb: str, scenario: Path, out: Path, timeout: float) -> dict:
    """``lpv synth`` or ``lpv simulate`` of the scenario into ``out``: its wall time."""
    wall, error = run_process(LPV + [verb, str(scenario), "--out", str(out), "-q"], timeout)
    return {"wall_s": wall, "error": error}


def _peak_mb(processes: dict) -> dict:
    """The largest peak RSS [MB] of each process kind, where run.json has it."""
    peaks: dict[str, float] = {}
    for name, p in processes.items():
        kind = next((k for k in ("plant", "agent", "recorder", "gain") if k in name), name)
        if p.get("peak_rss_mb") is not None:
            peaks[kind] = max(peaks.get(kind, 0.0), p["peak_rss_mb"])
    return peaks


def network(scenario: Path, out: Path, schedule: Path | None, timing: str, horizon: float,
            record: bool, timeout: float) -> dict:
    """One ``lpv run`` (default deployment) in its own process; its run.json figures."""
    cmd = LPV + ["run", str(scenario), "--out", str(out), "--timing", timing, "--period",
                 str(H), "--horizon", str(horizon), "-q"]
    cmd += ([] if record else ["--no-record"]) + (
        ["--schedule", str(schedule)] if schedule is not None and schedule.is_file() else [])
    wall, error = run_process(cmd, timeout)
    try:
        run = json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        run = {}
    status = run.get("status")
    if run.get("steps_per_second") is None or status in (None, "interrupted"):
        # our timeout says so; else run.json's own reason (e.g. network not ready)
        ours = status in (None, "interrupted") or not run.get("reason")
        why = error if ours else f"{status}: {run['reason']}"[:200]
        return {"status": "failed", "error": why or "no run.json", "wall_s": wall}
    cpu = {k: 1e3 * v["cpu_seconds_per_step"]
           for k, v in (run.get("cpu_seconds_per_step") or {}).items() if k in KINDS}
    return {"status": status, "error": None if status == "done" else run.get("reason"),
            "steps_per_s": run.get("steps_per_second"),
            "late_fraction": run.get("late_fraction"),
            "J_equal": run.get("J_live") is not None and run.get("J_live") == run.get(
                "J_reference"),
            "cpu_ms_per_step": cpu, "startup_s": run.get("startup_seconds"),
            "agent_processes": sum(k.startswith("agent") for k in run.get("processes", {})),
            "peak_rss_mb": _peak_mb(run.get("processes", {})), "wall_s": wall}


def lockstep_floor(scenario: Path, horizon: float) -> dict:
    """The grouped floor in lockstep, SCHED_BATCH as lpv run (bench_network.floor)."""
    row = floor(["--lockstep", "--batch", "--group", "--scenario", str(scenario)], horizon)
    return {**row, "error": row.get("error")}


def _median_run(runs: list[dict]) -> dict:
    """The run of median steps/s among those that gave one (else the first)."""
    ok = sorted((r for r in runs if r.get("steps_per_s")), key=lambda r: r["steps_per_s"])
    return ok[(len(ok) - 1) // 2] if ok else runs[0]


def scenario_file(N: int, folder: Path, sim_horizon: float | None) -> Path:
    """ring_chain(N) with h = 5 ms (and ``sim_horizon``, if given) as a YAML file."""
    data = ring_chain(N)
    data["simulation"] = {"period": H, **({"horizon": sim_horizon} if sim_horizon else {})}
    path = folder / f"ring_chain_{N}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def measure_size(N: int, folder: Path, a: argparse.Namespace) -> dict:
    """Every figure of one size, each part under what is left of the size's budget."""
    budget = Budget(a.timeout)
    scenario = scenario_file(N, folder, a.sim_horizon)
    row: dict = {"N": N}
    with Steal() as steal:
        row["synth"] = offline("synth", scenario, folder / "synth", budget.left())
        say(N, f"synth {_took(row['synth'])}")
        schedule = folder / "synth" / "schedule.json"
        runs: dict[str, list[dict]] = {"floor": [], "network": [], "recorder": []}
        for r in range(a.repeat):
            runs["floor"].append(lockstep_floor(scenario, a.horizon) if budget.left() > 0
                                 else {"error": "skipped (the size's budget was spent)"})
            for key, record in (("network", False), ("recorder", True)):
                runs[key].append(network(scenario, folder / f"{key}_{r}", schedule,
                                         "lockstep", a.horizon, record, budget.left()))
            say(N, "lockstep " + ", ".join(
                f"{k} {_fmt(v[-1].get('steps_per_s'), '.0f')} steps/s"
                + (f" ({v[-1]['error']})" if v[-1].get("error") else "")
                for k, v in runs.items()))
        if not a.no_simulate:  # last: a long simulation spends no other part's budget
            row["simulate"] = offline("simulate", scenario, folder / "simulate", budget.left())
            say(N, f"simulate {_took(row['simulate'])}")
    row.update({k: _median_run(v) for k, v in runs.items()})
    row["runs"] = runs
    row["steal"] = steal.fraction
    for key in ("network", "recorder"):
        row[f"{key}_ratio"] = _ratio(row[key].get("steps_per_s"),
                                     row["floor"].get("steps_per_s"))
        # the host's speed drifts within minutes: each run against the floor run just
        # before it (the same repeat), then the median of those ratios
        pairs = sorted(q for q in (_ratio(n.get("steps_per_s"), f.get("steps_per_s"))
                                   for f, n in zip(runs["floor"], runs[key])) if q is not None)
        row[f"{key}_pair_ratio"] = (statistics.median(pairs) if pairs else None)
        row[f"{key}_pair_ratios"] = pairs
    return row


def realtime_holds(who: str, N: int, folder: Path, a: argparse.Namespace) -> dict:
    """One short realtime 200 Hz run of ``who`` (floor or network) at size N."""
    scenario = folder / f"ring_chain_{N}.yaml"
    if not scenario.is_file():
        scenario = scenario_file(N, folder, a.sim_horizon)
    if who == "floor":
        got = floor(["--group", "--rr", "10", "--scenario", str(scenario)], a.realtime)
        ok = got.get("error") is None
    else:
        got = network(scenario, folder / f"realtime_{time.monotonic_ns()}",
                      folder / "synth" / "schedule.json", "realtime", a.realtime, True,
                      a.timeout)
        ok = got.get("status") == "done"
    late = got.get("late_fraction")
    held = ok and late is not None and late <= LATE
    trial = {"N": N, "held": held, "late_fraction": late,
             "error": got.get("error") if not ok else None}
    print(f"[scale] realtime {who} N = {N}: {'holds' if held else 'does not hold'} "
          f"({_fmt(None if late is None else 100 * late, '.3f')} % late"
          f"{', ' + str(trial['error']) if trial['error'] else ''})", flush=True)
    return trial


def bisection(sizes: list[int], resolution: float):
    """The sizes to try, one at a time: send whether each held; returns the largest that held.

    First over the sorted sizes; then, between the largest that holds and the next that
    does not, over the integers until the gap is at most ``resolution`` of the size that
    holds (the list's steps are 2-2.5x apart: too coarse to say whether one side holds at
    0.8x the other's).  A generator, so two bisections can run side by side.
    """
    lo, hi = -1, len(sizes)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        held = yield sizes[mid]
        lo, hi = (mid, hi) if held else (lo, mid)
    if hi == len(sizes):  # the largest size holds: nothing above it was asked for
        return sizes[lo]
    good, bad = (sizes[lo] if lo >= 0 else 0), sizes[hi]
    while bad - good > max(1, int(resolution * good)):
        N = (good + bad) // 2
        held = yield N
        good, bad = (N, bad) if held else (good, N)
    return good or None


def largest_holding(sizes: list[int], folders: dict[int, Path], a: argparse.Namespace,
                    tmp: Path) -> dict:
    """The floor's and the network's bisections for the largest N whose realtime run holds.

    The two advance in turn, a floor run then a network run, so each of the network's
    trials sits beside one of the floor's (the host's speed drifts within minutes: one
    bisection after the other compared two phases of the host).  A size between the
    list's gets its folder under ``tmp``.
    """
    live = {who: bisection(sizes, a.resolution) for who in ("floor", "network")}
    asked = {who: next(gen) for who, gen in live.items()}
    out: dict = {who: {"largest_N": None, "trials": []} for who in live}
    while live:
        for who in list(live):
            N = asked[who]
            folder = folders.get(N) or tmp / f"N{N}"
            folder.mkdir(exist_ok=True)
            trial = realtime_holds(who, N, folder, a)
            out[who]["trials"].append(trial)
            try:
                asked[who] = live[who].send(trial["held"])
            except StopIteration as done:
                out[who]["largest_N"] = done.value
                del live[who]
    return out


def say(N: int, text: str) -> None:
    print(f"[scale] N = {N}: {text}", flush=True)


def _ratio(a, b) -> float | None:
    return a / b if a is not None and b else None


def _fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def _cell_s(part: dict | None) -> str:
    """A wall time [s], or what went wrong."""
    if part is None:
        return "-"
    return part["error"] if part.get("error") else f"{part['wall_s']:.1f}"


def _took(part: dict) -> str:
    """A progress line's wall time, or what went wrong."""
    return part["error"] or f"{part['wall_s']:.1f} s"


def _steps(run: dict) -> str:
    if run.get("steps_per_s") is None:
        return str(run.get("error") or run.get("status") or "no figure")[:80]
    return f"{run['steps_per_s']:.0f}" + (f" ({run['status']})" if run.get(
        "status") not in (None, "done") else "")


def _cpu(run: dict) -> str:
    """CPU ms per step: plant, agents[, recorder], total."""
    cpu = run.get("cpu_ms_per_step") or {}
    if not cpu or run.get("steps_per_s") is None:
        return "-"
    parts = [_fmt(cpu.get(k)) for k in KINDS if k != "recorder" or k in cpu]
    return ", ".join(parts + [_fmt(sum(cpu.values()))])


def _peaks(run: dict) -> str:
    """Peak RSS [MB]: plant, largest agent process, recorder."""
    p = run.get("peak_rss_mb") or {}
    return " / ".join(_fmt(p.get(k), ".0f") for k in KINDS)


def show(rows: list[dict], a: argparse.Namespace) -> None:
    """The two tables of the sweep (markdown)."""
    print("\n| N | floor steps/s | network steps/s | ratio (median of pairs) | "
          "+ recorder steps/s | ratio (median of pairs) | "
          "CPU ms/step floor (plant, agents, total) | network (plant, agents, total) | "
          "+ recorder (plant, agents, recorder, total) | steal |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['N']} | {_steps(r['floor'])} | {_steps(r['network'])} | "
              f"{_fmt(r['network_ratio'])} ({_fmt(r['network_pair_ratio'])}) | "
              f"{_steps(r['recorder'])} | "
              f"{_fmt(r['recorder_ratio'])} ({_fmt(r['recorder_pair_ratio'])}) | "
              f"{_cpu(r['floor'])} | {_cpu(r['network'])} | "
              f"{_cpu(r['recorder'])} | "
              f"{_fmt(None if r['steal'] is None else 100 * r['steal'], '.1f')} % |")
    print("\n| N | agent processes | start-up to ready [s] (network, + recorder) | "
          "peak RSS [MB] plant / agent process / recorder (network; + recorder) | "
          f"lpv simulate [s] ({_sim_horizon(a)} s) | lpv synth [s] |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        net, rec = r["network"], r["recorder"]
        print(f"| {r['N']} | {net.get('agent_processes') or '-'} | "
              f"{_fmt(net.get('startup_s'), '.1f')}, {_fmt(rec.get('startup_s'), '.1f')} | "
              f"{_peaks(net)}; {_peaks(rec)} | {_cell_s(r.get('simulate'))} | "
              f"{_cell_s(r['synth'])} |")
    print(flush=True)


def _sim_horizon(a: argparse.Namespace) -> float:
    """The horizon ``lpv simulate`` runs: --sim-horizon, else the scenario's own."""
    from lpv_core.scenario import scenario_from_dict

    return a.sim_horizon or scenario_from_dict(ring_chain(20), "ring_chain_20").simulation.horizon


def figure(rows: list[dict], path: Path) -> None:
    """Log-log steps/s and CPU per step against N, floor and network (plot_style)."""
    from matplotlib.ticker import FormatStrFormatter

    from lpv_core.plot_style import _new_figure, _save

    fig, axes = _new_figure(1, 2, height=3.8, sharex=True)
    series = (("floor", "floor (no work)", "0.4", "s--"), ("network", "network", "C0", "o-"),
              ("recorder", "network + recorder", "C1", "^-"))
    for key, label, colour, style in series:
        pts = [(r["N"], r[key]) for r in rows if r[key].get("steps_per_s")]
        if not pts:
            continue
        N = [n for n, _ in pts]
        axes[0, 0].plot(N, [run["steps_per_s"] for _, run in pts], style, color=colour,
                        label=label)
        axes[0, 1].plot(N, [sum(run["cpu_ms_per_step"].values()) for _, run in pts], style,
                        color=colour, label=label)
    for ax, ylabel, title in ((axes[0, 0], "lockstep steps/s", "throughput"),
                              (axes[0, 1], "CPU per step [ms] (all processes)",
                               "CPU per step")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("followers N")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize="medium")
        for axis in (ax.xaxis, ax.yaxis):  # plain numbers, not powers of ten
            axis.set_major_formatter(FormatStrFormatter("%g"))
            axis.set_minor_formatter(FormatStrFormatter(""))
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend(fontsize="small")
    fig.suptitle(f"ring_chain(N) in lockstep, h = 5 ms, {cpu_model()}", fontsize="medium")
    _save(fig, path)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100, 200, 500, 1000],
                    metavar="N", help="follower counts (default 20 50 100 200 500 1000)")
    ap.add_argument("--horizon", type=float, default=2.0,
                    help="lockstep horizon of the floor and network runs [s] (default 2)")
    ap.add_argument("--sim-horizon", type=float, default=2.0,
                    help="horizon of lpv simulate [s], set in the scenario file as the verb "
                         "has no --horizon (default 2; 0: the scenario's own, 12 s)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="lockstep runs of each kind per size (the median is shown)")
    ap.add_argument("--timeout", type=float, default=600.0,
                    help="time budget of one size, and of one realtime run [s] (default 600)")
    ap.add_argument("--realtime", type=float, default=5.0,
                    help="horizon of each realtime 200 Hz run of the bisection [s]")
    ap.add_argument("--resolution", type=float, default=0.1,
                    help="the bisection goes on between the sizes until the gap is at most "
                         "this fraction of the size that holds (default 0.1)")
    ap.add_argument("--no-realtime", action="store_true", help="skip the realtime bisection")
    ap.add_argument("--no-simulate", action="store_true", help="skip lpv simulate")
    ap.add_argument("--json", type=Path, help="also write every figure to this file")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "img" / "scale.png",
                    help="the log-log figure (default docs/img/scale.png)")
    a = ap.parse_args(argv)
    if any(n < 1 or n > 2000 for n in a.sizes):
        ap.error("--sizes: every N must be between 1 and 2000")
    for name in ("horizon", "timeout", "realtime", "repeat", "resolution"):
        if getattr(a, name) <= 0:
            ap.error(f"--{name} must be positive")
    if a.sim_horizon < 0:
        ap.error("--sim-horizon must be positive (or 0: the scenario's own)")
    if a.json is not None and not a.json.parent.is_dir():
        ap.error(f"--json: no folder {a.json.parent}")
    a.sizes = sorted(set(a.sizes))
    return a


def main(argv: list[str] | None = None) -> None:
    a = _parse(argv)
    load0 = os.getloadavg()
    print(f"# bench_scale  {time.strftime('%Y-%m-%d %H:%M')}  {cpu_model()}  "
          f"{len(os.sched_getaffinity(0))} cores  python {platform.python_version()}  "
          f"load {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True)
    print(f"# ring_chain(N), h = {1e3 * H:g} ms, lockstep horizon {a.horizon:g} s, "
          f"repeat {a.repeat}, budget {a.timeout:.0f} s per size", flush=True)
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(a).items()}
    result: dict = {"host": {"cpu_model": cpu_model(), "cores": len(os.sched_getaffinity(0)),
                             "python": platform.python_version(), "load_before": load0},
                    "settings": {**settings, "h": H, "sim_horizon_s": _sim_horizon(a)}}
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmp:
        folders = {N: Path(tmp) / f"N{N}" for N in a.sizes}
        rows = []
        for N, folder in folders.items():
            folder.mkdir()
            rows.append(measure_size(N, folder, a))
        show(rows, a)
        result["sizes"] = rows
        if not a.no_realtime:
            result["realtime"] = largest_holding(a.sizes, folders, a, Path(tmp))
            for who, got in result["realtime"].items():
                tried = ", ".join(f"{t['N']} {'holds' if t['held'] else 'no'}"
                                  for t in got["trials"])
                print(f"realtime 200 Hz, {a.realtime:g} s runs, <= {100 * LATE:g} % late: "
                      f"largest N that holds, {who}: {got['largest_N'] or 'none'} "
                      f"(bisection over {a.sizes} and between: {tried})", flush=True)
            got = result["realtime"]
            share = _ratio(got["network"]["largest_N"], got["floor"]["largest_N"])
            result["realtime"]["network_over_floor"] = share
            print(f"realtime: the network holds at {_fmt(share)}x the floor's largest N "
                  "(issue 30's target: >= 0.8)", flush=True)
    load1 = os.getloadavg()
    result["host"]["load_after"] = load1
    print(f"# load after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))
    figure(rows, a.figure)
    print(f"# figure {a.figure}", flush=True)


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        sys.exit("bench_scale: interrupted")

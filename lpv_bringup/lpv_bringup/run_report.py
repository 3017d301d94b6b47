# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The report of a live run: its figures, the bag check, its status, run.json, the last line.

The run's status is ``done`` (exit 0) only for a clean run: a run that diverged, missed
its period, lost recorded messages or saw a foreign publisher says so in ``status``,
``reason``, its last line and a non-zero exit code.  docs/run-report.md lists every key.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from lpv_ros.topics import (
    CLOCK,
    DIAGNOSTICS,
    GAIN_SCHEDULE,
    PLANT_NODE,
    RHO,
    control_topic,
    state_topic,
)

from .processes import Proc
from .readiness import read_json, relative_topic
from .run_files import RunFiles
from .supervisor import exit_words

__all__ = ["EXIT_STATUS", "reference", "references", "agent_reports", "cpu_per_step",
           "bag_check", "figures", "process_keys", "integrity_keys", "plant_record_keys",
           "judge", "final_line", "failed_report", "analyze_bag"]

#: Exit code of `lpv run` per run status (anything else: 1).
EXIT_STATUS = {"done": 0}


def reference(sc, sched, gains: str, h: float, T: float, delay: float = 0.0) -> float:
    """J of the sampled reference: the same plant step, period and gains, without ROS."""
    from lpv_core.simulate import simulate_sampled

    tabs = {i: a.tables[gains] for i, a in sched.agents.items()}
    nb = {i: a.neighbors for i, a in sched.agents.items()}
    pn = {i: a.pinned for i, a in sched.agents.items()}
    return simulate_sampled(sc, tabs, nb, pn, period=h, horizon=T, mode=gains,
                            record_every=10 ** 9, delay=delay).J


def references(sc, sched, res: dict, timing: str, gains: str, h: float, T: float,
               say: Callable[[str], None]) -> tuple[float, float | None]:
    """J_reference, and for a realtime run J_reference_delayed (the median actuation delay)."""
    say("[run] computing the sampled reference at the same period")
    J_ref = reference(sc, sched, gains, h, T)
    if timing != "realtime" or res.get("latency_ms_p50") is None:
        return J_ref, None
    d = res["latency_ms_p50"] * 1e-3
    say(f"[run] and with the median actuation delay {1e3 * d:.3f} ms")
    return J_ref, reference(sc, sched, gains, h, T, delay=d)


def agent_reports(folder: Path) -> dict[int, dict]:
    """The agents' end-of-run reports by agent id (those that wrote one)."""
    reports = {}
    for f in sorted(folder.glob("agent_*.json")) if folder.is_dir() else []:
        rep = read_json(f)
        if rep is not None and "agent_id" in rep:
            reports[int(rep["agent_id"])] = rep
    return reports


def _rel(a: float | None, b: float | None) -> float | None:
    return abs(a - b) / abs(b) if a is not None and b else None


def figures(sc, sched, res: dict, *, timing: str, gains: str, h: float, T: float,
            say: Callable[[str], None]) -> dict:
    """What was run and how it went: the scenario, J against the references, timing."""
    J_ref, delayed = references(sc, sched, res, timing, gains, h, T, say)
    J_live = res.get("J")
    return {
        "scenario": sc.name, "scenario_hash": sched.scenario_hash,
        "schedule_digest": sched.raw["digests"][gains],
        "signed": bool(sched.raw.get("signatures")),
        "status": res.get("status"), "reason": res.get("reason"),
        "timing": timing, "gains": gains,
        "mode": timing,  # the old name of `timing`, kept one release (docs/run-report.md)
        "period": h, "horizon": T, "steps": res.get("steps"),
        "J_live": J_live, "J_reference": J_ref,
        "J_rel_diff": _rel(J_live, J_ref) if J_live is not None else None,
        "J_reference_delayed": delayed,
        "J_rel_diff_delayed": _rel(J_live, delayed) if delayed else None,
        "bound": sched.raw.get("performance_bound"),
        **{k: res.get(k) for k in (
            "rel_distance_min", "rel_distance_max", "late_controls", "late_fraction",
            "missed_steps", "missed_per_agent", "overruns", "latency_ms_p50",
            "latency_ms_p99", "latency_ms_max", "steps_per_second",
            "start_handshake_seconds", "start_handshake_steps")},
        "plant_wall_seconds": res.get("wall_seconds"),
    }


def cpu_per_step(procs: list[Proc], steps: int | None) -> dict:
    """CPU per step for every process kind, from step 0 on (start-up excluded) and total."""
    kinds: dict[str, list[Proc]] = {}
    for p in procs:
        kinds.setdefault(p.kind, []).append(p)
    steps = max(1, steps or 0)
    out = {}
    for k, ps in kinds.items():
        total = sum(p.cpu_total for p in ps)
        run = sum(p.cpu_total - (p.cpu_at_start if p.cpu_at_start is not None else 0.0)
                  for p in ps)
        out[k] = {"processes": len(ps), "cpu_seconds": round(total, 3),
                  "cpu_seconds_running": round(run, 3),
                  "cpu_seconds_per_step": run / steps,
                  "cpu_seconds_per_step_per_process": run / steps / len(ps),
                  "cpu_seconds_per_step_with_startup": total / steps}
    return out


def _process(p: Proc, res: dict) -> dict:
    """run.json's ``processes.<name>``."""
    out = {"peak_rss_mb": round(p.peak_rss_mb, 1), "cpu_seconds": round(p.cpu_total, 2),
           "restarts": p.restarts,
           "rss_mb_start": round(p.rss_at_start, 1) if p.rss_at_start is not None else None,
           "rss_mb_end": round(p.rss_mb, 1)}
    if p.kind == "plant":  # its own figure at its last step, before its end-of-run analysis
        out["rss_mb_last_step"] = res.get("rss_mb_last_step")
        out["participants"] = res.get("participants")
    out["returncode"] = p.popen.returncode
    out["pid"], out["pids"] = p.popen.pid, list(p.pids or [p.popen.pid])
    return out


def process_keys(procs: list[Proc], res: dict) -> dict:
    """Memory, CPU and restarts of every process."""
    agents = [p for p in procs if p.kind == "agent"]
    return {"processes": {p.name: _process(p, res) for p in procs},
            "cpu_seconds_per_step": cpu_per_step(procs, res.get("steps")),
            "agent_peak_rss_mb_max": max((p.peak_rss_mb for p in agents), default=None),
            # what the run asks of the host's memory at most (each process at its peak)
            "peak_rss_mb_total": round(sum(p.peak_rss_mb for p in procs), 1),
            "restarts": {p.name: p.restarts for p in procs if p.restarts}}


def integrity_keys(res: dict, reports: dict[int, dict]) -> dict:
    """Conflicting controls, refused schedules and every node's integrity events."""
    events = [{"node": PLANT_NODE, **e} for e in res.get("events", [])]
    for i, rep in sorted(reports.items()):
        events += [{"node": f"agent_{i}", **e} for e in rep.get("events", [])]
    return {"controls_conflicting": res.get("conflicts", 0) + sum(
                r.get("conflicts", 0) for r in reports.values()),
            "schedules_refused": sum(r.get("schedules_refused", 0) for r in reports.values()),
            "integrity_events": events}


def plant_record_keys(res: dict) -> dict:
    """The plant's record of late controls: gaps, the age of u, per-minute windows."""
    return {"gaps": res.get("gaps", {}), "u_age_steps_max": res.get("u_age_steps_max", {}),
            "windows": res.get("windows", [])}


def _received(files: RunFiles) -> dict | None:
    """Messages the recorder received per topic (its counts, else the bag's metadata)."""
    counts = read_json(files.recorder_counts)
    if counts is not None and counts.get("received") is not None:
        return counts["received"]
    meta_file = files.bag / "metadata.yaml"
    if not meta_file.is_file():
        return None
    import yaml

    info = yaml.safe_load(meta_file.read_text()).get("rosbag2_bagfile_information", {})
    return {relative_topic(t["topic_metadata"]["name"]): int(t["message_count"])
            for t in info.get("topics_with_message_count", [])}


def bag_check(files: RunFiles, res: dict, reports: dict[int, dict], N: int) -> dict:
    """Compare what the recorder received with what the plant and agents published."""
    expected = {GAIN_SCHEDULE: 1}  # the one latched schedule of the run's gain server
    # steps sent again by a waiting lockstep plant are in the bag too: rho and clock, and
    # the states the followers that had not answered read (republished_states; a plant
    # without it sent every state again)
    published = res.get("published_steps") or 0
    k = published + (res.get("republished_steps") or 0)
    again = res.get("republished_states")
    for topic in (RHO, CLOCK):
        expected[topic] = k
    for i in range(N + 1):
        expected[state_topic(i)] = k if again is None else published + int(again.get(str(i), 0))
    for i in range(1, N + 1):
        if i in reports:
            expected[control_topic(i)] = reports[i].get("controls_published", 0)
    received = _received(files)
    if received is None:
        return {"bag_messages": None, "bag_missing": None, "bag_complete": False}
    # /diagnostics are recorded beside the network's topics, not counted with them: no
    # node counts what it sent there, and a lost status does not make a run degraded
    diagnostics = {t: int(v) for t, v in received.items()
                   if t in (DIAGNOSTICS, DIAGNOSTICS.lstrip("/"))}
    received = {t: v for t, v in received.items() if t not in diagnostics}
    missing = {t: n - int(received.get(t, 0)) for t, n in expected.items()
               if n - int(received.get(t, 0)) > 0}
    return {"bag_messages": int(sum(int(v) for v in received.values())),
            "bag_expected": int(sum(expected.values())),
            "bag_missing": missing, "bag_complete": not missing,
            "bag_diagnostics": sum(diagnostics.values())}


def analyze_bag(bag: Path, out: Path, scenario: str, say: Callable[[str], None]) -> dict:
    """J and the paper's figures from the recorded bag (``lpv analyze``), beside run.json."""
    say("[run] analysing the bag: J from the recording and the paper's figures")
    try:
        from lpv_analysis.analyze import analyze

        ana = analyze([bag], out, scenario=scenario)
        return {"J_bag": ana.get("J"), "figures": ana.get("figures")}
    except Exception as exc:  # noqa: BLE001 - the run is done: report, keep run.json
        say(f"[run] bag analysis failed: {exc}")
        return {"J_bag": None}


def _exits(run: dict) -> list[dict]:
    """The run's process exits that count against it (the live view's does not)."""
    return [ev for ev in run.get("process_events") or [] if ev.get("kind") != "live_view"]


def _degradations(run: dict) -> list[str]:
    """Why a run that reached its horizon is not clean (empty: it is)."""
    why = []
    exits = _exits(run)
    if exits:
        ev = exits[0]
        why.append(f"{len(exits)} process exits, first: {ev['name']} "
                   f"{exit_words(ev['code'])} at {ev['wall_seconds']:.1f} s "
                   f"({ev['action']}); gaps per agent in run.json")
    if run.get("bag") is not None and run.get("bag_complete") is False:
        missing = run.get("bag_missing") or {}
        lost = sum(missing.values()) if missing else "?"
        why.append(f"the bag lost {lost} messages ({', '.join(list(missing)[:4])})")
    if run.get("integrity_events"):
        ev = run["integrity_events"][0]
        why.append(f"{len(run['integrity_events'])} integrity events, first: "
                   f"{ev['node']}: {ev['kind']} on {ev['topic']}")
    return why


def judge(run: dict, res: dict, plant_rc: int | None) -> tuple[str, str | None]:
    """The run's status and reason.

    The plant's verdict comes first (diverged, timeout, interrupted); a run that reached
    its horizon is ``degraded`` for every reason found (the plant's late controls, a
    process that exited, a lossy bag, an integrity event), all named in ``reason``.

    Parameters
    ----------
    run : dict
        The run.json mapping so far.
    res : dict
        The plant's result.
    plant_rc : int or None
        The plant's exit code.

    Returns
    -------
    tuple
        (status, reason or None).
    """
    status, reason = res.get("status") or "failed", res.get("reason")
    if status == "done" and plant_rc not in (0, None):
        return "failed", f"plant_sim {exit_words(plant_rc)}"
    J = run.get("J_live")
    if status in ("done", "degraded") and (J is None or not math.isfinite(J)):
        return "diverged", "J_live is not finite"
    if status not in ("done", "degraded"):
        return status, reason
    why = _degradations(run)
    if status == "degraded" and reason:  # the plant's own reason, after process exits
        why.insert(1 if _exits(run) else 0, reason)
    return ("degraded", "; ".join(why)) if why else ("done", None)


def final_line(run: dict, out: str | Path) -> str:
    """The one-line summary `lpv run` prints last (status first)."""
    b, lat = run["bound"], run["latency_ms_p99"]
    timing = run.get("timing", run.get("mode"))
    if run["J_live"] is None:
        line = (f"{run['scenario']} live ({timing}): {run['status'].upper()}: "
                f"{run.get('reason')}; J_live = n/a")
    else:
        line = (f"{run['scenario']} live ({timing}, h = {1e3 * run['period']:g} ms, "
                f"{run['steps']} steps): {run['status'].upper()}"
                f"{': ' + run['reason'] if run.get('reason') else ''}; "
                f"J_live = {run['J_live']:.6g}, J_reference = {run['J_reference']:.6f}")
    if run["J_rel_diff"] is not None:
        line += f" (rel. diff {run['J_rel_diff']:.2e})"
    if run.get("J_reference_delayed") is not None:
        line += f", J_reference_delayed = {run['J_reference_delayed']:.6f}"
    bound = "none (the design has no Theorem 2 guarantee)" if b is None else f"{b:.4f}"
    line += (f", bound = {bound}; late controls "
             f"{run['late_controls']}, latency p99 "
             f"{'n/a' if lat is None else f'{lat:.3f} ms'}")
    if run.get("bag") is not None:
        miss = run.get("bag_missing")
        line += (f"; bag {run.get('bag_messages')} messages, "
                 f"{'complete' if not miss else f'{sum(miss.values())} missing'}")
    if not run.get("proof_checked", True):
        line += "; proof not checked"
    return line + f"; {run['wall_seconds']:.1f} s -> {Path(out) / 'run.json'}"


def failed_report(sc, sched, failure: tuple[str, str], procs: list[Proc],
                  process_events: list[dict], files: RunFiles, wall: float,
                  known: dict | None = None) -> dict:
    """run.json of a run that did not get to its end (status failed or interrupted).

    Every figure known so far goes in: the plant's result if it wrote one (steps, J, late
    controls, gaps), the agents' reports, every process's memory, CPU, PIDs and return
    code, and ``known`` (the deployment, from the runner).
    """
    res = read_json(files.plant_result) or {}
    reports = agent_reports(files.agent_reports)
    return {
        "scenario": sc.name, "scenario_hash": sched.scenario_hash,
        "status": failure[0], "reason": failure[1], "steps": res.get("steps"),
        "J_live": res.get("J"), "plant_status": res.get("status"),
        "late_controls": res.get("late_controls"), **plant_record_keys(res),
        "wall_seconds": wall, **(known or {}), **process_keys(procs, res),
        **integrity_keys(res, reports), "process_events": process_events,
        "logs": str(files.logs)}

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``OUT/run.md``: what was designed and what was run, in words and figures, from run.json.

``lpv synth`` writes ``report.md`` (the design: Theorem 1 at every point, Theorem 2);
``lpv run`` writes ``run.md`` beside ``run.json`` for every ending of a run: the status in
a sentence, the design it ran (points, the certified bound or that there is none), the
cost J of the live run beside the sampled references and the bound, the timing, the bag,
integrity and processes, and the figures in the folder.  Keys: docs/run-report.md.
"""

from __future__ import annotations

from pathlib import Path

from lpv_core.jsondata import finite_or_none as _finite

__all__ = ["run_markdown", "PAPER"]

#: What the paper reports for its example (Section 4: J over [0, 12] s per gain mode and
#: the Theorem 2 bound), for the run report's "beside the paper" line; the differences and
#: their causes are in docs/reproduction.md.
PAPER = {"paper_example": {"horizon": 12.0, "J": {"interpolated": 39.7982,
                                                   "switching": 40.2858},
                           "bound": 329.1316}}


def _f(v, fmt: str = ".6g") -> str:
    if v is None:
        return "n/a"
    return "not finite" if _finite(v) is None else format(v, fmt)


def _pct(v) -> str:
    return "n/a" if _finite(v) is None else f"{100 * v:.3f} %"


def _verdict(run: dict) -> str:
    J, ref, bound = run.get("J_live"), _finite(run.get("J_reference")), _finite(run.get("bound"))
    if J is None:
        return "The run ended before a cost J could be measured."
    if _finite(J) is None:  # a diverged run: no percentage, no comparison with the bound
        return ("J_live is not finite (the state or the cost diverged), so it is compared "
                "with neither the references nor a bound.")
    words = []
    if ref:
        if J == ref:
            words.append("J_live equals the sampled reference in every bit (lockstep)")
        else:
            words.append(f"J_live is {100 * (J - ref) / ref:+.3f} % from the sampled reference")
    delayed = _finite(run.get("J_reference_delayed"))
    if delayed:
        words.append(f"{100 * (J - delayed) / delayed:+.3f} % from the reference with the "
                     "measured actuation delay")
    if bound is None:
        words.append("the design carries no Theorem 2 guarantee, so there is no bound to "
                     "compare with")
    else:
        words.append(f"{'below' if J <= bound else 'ABOVE'} the bound {bound:.6g} that "
                     "Theorem 2 guarantees for the design")
        status = str(run.get("status", "done"))
        if status != "done":  # the bound is the design's; say this run did not end cleanly
            why = f" ({run['reason']})" if run.get("reason") else ""
            words.append(f"the run ended {status}{why}, and the bound covers the design's "
                         "closed loop only where the run held it")
    text = "; ".join(words)
    return text[0].upper() + text[1:] + "."


def _design_sentence(design: dict) -> str:
    """The design a run used in a sentence: Theorem 1's points, Theorem 2's bound if any.

    ``performance_bound`` is finite only for a guaranteed design (eq. cost function TH2);
    ``rho_dot_max`` (eq. condition TH3) is then finite, or absent when no rate condition
    applies (a single design point or one Y for all: constant gains, Corollary 1).
    """
    pts = ", ".join(f"{r:+.4g}" for r in design.get("design_points") or [])
    b, rate = _finite(design.get("performance_bound")), _finite(design.get("rho_dot_max"))
    text = f"Theorem 1 solved and verified at rho = {pts}, interpolated by Lemma 1; "
    if b is None:
        return text + ("the design carries no Theorem 2 guarantee (no performance bound; "
                       "`lpv synth` says what would give one).")
    if rate is None:
        return text + (f"Theorem 2 guarantees J <= {b:.6g} for any rho(t) in Gamma (no "
                       "rate condition: the gains do not change with rho).")
    return text + f"Theorem 2 guarantees J <= {b:.6g} for sup|rho_dot| <= {rate:.4g}."


def run_markdown(run: dict, out: str | Path, design: dict | None = None) -> str:
    """The text of ``run.md`` for the run.json mapping ``run`` of folder ``out``.

    ``design``: ``design_points``, ``performance_bound``, ``rho_dot_max`` of the schedule
    the run used (its certificate, :mod:`lpv_core.proof`), if known.
    """
    out = Path(out)
    timing = run.get("timing") or run.get("mode")
    status = str(run.get("status", "unknown")).upper()
    reason = f": {run['reason']}" if run.get("reason") else ""
    lines = [f"# Live run of {run.get('scenario')}: {status}", ""]
    h = run.get("period")
    lines += [
        f"The network ran in {timing}"
        + (f" with h = {1e3 * h:g} ms, {run.get('steps')} steps" if h else "")
        + (f", {run.get('agents_per_process')} followers per agent process on "
           f"{run.get('usable_cores')} usable cores" if run.get("agents_per_process") else "")
        + f"; status **{status}**{reason}. {_verdict(run)}", ""]
    lines += ["## The design it ran", "",
              f"Schedule digest `{str(run.get('schedule_digest') or '')[:12]}`"
              f"{' (signed)' if run.get('signed') else ''}, gains {run.get('gains')}, "
              f"scenario hash `{str(run.get('scenario_hash') or '')[:12]}` "
              "(the design in `schedule.json`, its certificate in `report.md` when "
              "`lpv synth` wrote one); "
              + ("its gains were checked against their proof before any node acted on them."
                 if run.get("proof_checked", True) else
                 "**proof not checked**: the gains ran without the check that they are "
                 "Theorem 1's (`--allow-unproven-gains`)."), ""]
    if design:
        lines += [_design_sentence(design), ""]
    lines += ["## Cost J (eq. cost function)", "",
              "| live | sampled reference | delayed reference | from the bag | "
              "Theorem 2 bound |", "|---|---|---|---|---|",
              f"| {_f(run.get('J_live'))} | {_f(run.get('J_reference'))} | "
              f"{_f(run.get('J_reference_delayed'))} | {_f(run.get('J_bag'))} | "
              f"{_f(run.get('bound')) if _finite(run.get('bound')) is not None else 'none'} |",
              ""]
    paper = PAPER.get(str(run.get("scenario")))
    if paper is not None:
        Jp = paper["J"].get(str(run.get("gains")))
        same = run.get("horizon") == paper["horizon"] and _finite(run.get("J_live")) is not None
        lines += [f"Beside the paper (Section 4): J = {_f(Jp)} over [0, {paper['horizon']:g}] "
                  f"s with the {run.get('gains')} gains and a Theorem 2 bound of "
                  f"{paper['bound']}"
                  + (f"; this run's J_live is {100 * (run['J_live'] - Jp) / Jp:+.2f} % from "
                     "the paper's" if same and Jp else
                     "; this run's horizon is not the paper's, so its J is not compared")
                  + " (the differences and their causes: docs/reproduction.md).", ""]
    lines += ["## Timing", "",
              "| late controls | late fraction | latency p50 / p99 / max [ms] | steps/s | "
              "overruns |", "|---|---|---|---|---|",
              f"| {run.get('late_controls', 'n/a')} | {_pct(run.get('late_fraction'))} | "
              f"{_f(run.get('latency_ms_p50'), '.3f')} / {_f(run.get('latency_ms_p99'), '.3f')}"
              f" / {_f(run.get('latency_ms_max'), '.3f')} | "
              f"{_f(run.get('steps_per_second'), '.1f')} | {run.get('overruns', 'n/a')} |", ""]
    if timing == "realtime" and (out / "timing.png").is_file():
        lines += ["`timing.png` draws this realtime run's timing from run.json: the latency "
                  "of u after the plant's step (p50 and p99 per window, against the period "
                  "h), the late controls and the largest u age per follower.", ""]
    if run.get("bag") is not None:
        miss = run.get("bag_missing") or {}
        lines += ["## Bag", "",
                  f"`{run['bag']}`: {run.get('bag_messages')} messages of "
                  f"{run.get('bag_expected')} expected, "
                  + ("complete." if not miss else
                     f"{sum(miss.values())} missing ({', '.join(sorted(miss))}).")
                  + " Replay and analysis: docs/recording.md.", ""]
    events, procs = run.get("integrity_events") or [], run.get("process_events") or []
    lines += ["## Integrity and processes", "",
              f"{len(events)} integrity events"
              + (f" (first: {events[0].get('kind')} on {events[0].get('topic')})" if events
                 else "") + f"; {len(procs)} process exits"
              + (f" (first: {procs[0].get('name')}, {procs[0].get('action')})" if procs
                 else "") + ".", ""]
    figs = sorted(p.name for p in out.glob("*.png")) if out.is_dir() else []
    if figs:
        lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figs] + [""]
    lines += ["Every figure above and every key of `run.json`: docs/run-report.md.", ""]
    return "\n".join(lines)

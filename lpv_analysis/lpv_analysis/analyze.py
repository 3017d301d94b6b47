# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""`lpv analyze`: the numbers and the paper's figures of one or two recorded runs.

One bag gives ``analysis.json`` and the figures of :func:`lpv_core.plots.paper_figures`;
with two bags (an interpolated and a switching run of the same scenario) the control
signals and accelerations of both are drawn together and side by side
(:func:`lpv_core.plots.comparison_figure`, like the paper's Figs. 8 and 9).  The bags are
read by :mod:`lpv_bag.bag_reader` (rosbags), repaired by :mod:`lpv_bag.bag_repair`
(mcap) and replayed by :mod:`lpv_analysis.replay` (lpv_core's plant); nothing imports rclpy.
"""

from __future__ import annotations

from pathlib import Path

from lpv_bag.bag_reader import read_bag
from lpv_bag.bag_repair import repair_bag
from lpv_core.argtypes import check_out_dir
from lpv_core.errors import LPVError
from lpv_core.model import DeltaSchedule
from lpv_core.plots import comparison_figure, paper_figures
from lpv_core.progress import logger
from lpv_core.report import write_json
from lpv_core.scenario import load_scenario
from lpv_core.simulate import open_loop as simulate_open_loop

from .replay import reconstruct, run_summary, scenario_of

__all__ = ["analyze", "COMPARISON_FILE"]

_log = logger("analyze")

#: File name of the side-by-side figure of two runs.
COMPARISON_FILE = "comparison.png"


def _assign(runs: list) -> tuple[int, int | None]:
    """Indices of the interpolated and the switching run among one or two."""
    if len(runs) == 1:
        return 0, None
    modes = [r[1].mode for r in runs]
    if modes == ["switching", "interpolated"]:
        return 1, 0
    return 0, 1


def analyze(bags: list, out_dir: str | Path, scenario: str | Path | None = None,
            namespace: str | None = None, uncertainty: str | None = None,
            seed: int | None = None, period: float | None = None, figures: bool = True,
            open_loop: bool = True, repair: bool = False) -> dict:
    """Analyse one or two run bags; write ``analysis.json`` and the figures to ``out_dir``.

    Parameters
    ----------
    bags : list of str or Path
        One bag, or an interpolated and a switching run (in either order when their gain
        schedules name the mode; else first = interpolated).
    out_dir : str or Path
        Output folder (created).
    scenario : str or Path, optional
        Scenario name or YAML file; default: the one the bag carries (its gain schedule's
        proof, its metadata), hash-checked (:func:`lpv_analysis.replay.scenario_of`).
    namespace : str, optional
        Namespace of the network's topics when a bag holds several.
    uncertainty, seed : optional
        The plant's Delta(t) override, if the run used one (see :func:`reconstruct`).
    period : float, optional
        Control period [s]; default: from the state stamps.
    figures : bool, optional
        Draw the figures (default True).
    open_loop : bool, optional
        Add the "without control" accelerations panel (reference simulation with u = 0).
    repair : bool, optional
        Repair unfinalized bags first (:func:`lpv_bag.bag_repair.repair_bag`).

    Returns
    -------
    dict
        The content of ``analysis.json``: ``J``, ``J_switching`` (two bags, or one bag of
        a switching run), ``rel_distance_min``/``max``, ``max_abs_u``, ``control_jumps``,
        ``messages``, ``duration`` of the (first) interpolated run, ``runs`` with every
        run's full summary, ``repairs`` and ``figures``.

    Raises
    ------
    LPVError
        On any bad input (one line).

    Notes
    -----
    Progress lines go to the logger ``lpv.analyze`` (:mod:`lpv_core.progress`).
    """
    if not 1 <= len(bags) <= 2:
        raise LPVError("give one bag, or two (an interpolated and a switching run)")
    out = check_out_dir(out_dir)  # a file, or under one: one line before any bag is read
    repairs = _repair_all(bags) if repair else []
    sc = None
    if scenario is not None:
        sc = load_scenario(scenario)
    runs = _replay_all(bags, sc, namespace, uncertainty, seed, period)
    ia, ib = _assign(runs)
    summaries = [run_summary(*r) for r in runs]
    result = _result(bags, summaries, ia, ib)
    result["repairs"] = repairs
    out.mkdir(parents=True, exist_ok=True)
    if figures:
        _log.info("drawing the figures")
        result["figures"] = _figures(runs, ia, ib, out, open_loop, sc, uncertainty, seed)
    write_json(out / "analysis.json", result)
    return result


def _repair_all(bags: list) -> list[dict]:
    """Repair every bag that needs it, logging what was done; the repair reports."""
    repairs = []
    for b in bags:
        r = repair_bag(b)
        repairs.append(r)
        if r["repaired"]:
            _log.info(f"repaired {b}: {r['messages']} messages from {r['chunks']} complete "
                f"chunks ({r['dropped_bytes']} bytes of a cut chunk dropped)")
        else:
            _log.info(f"{b}: finalized, nothing to repair")
    return repairs


def _replay_all(bags: list, sc, namespace, uncertainty, seed, period) -> list[tuple]:
    """Read and reconstruct every bag; (run, result, info) each, of one scenario."""
    runs = []
    for b in bags:
        _log.info(f"reading {b}")
        run = read_bag(b, namespace=namespace)
        res, info = reconstruct(run, scenario=sc, uncertainty=uncertainty, seed=seed,
                                period=period)
        runs.append((run, res, info))
    if len(runs) == 2:
        h0, h1 = runs[0][2]["scenario_hash"], runs[1][2]["scenario_hash"]
        if h0 != h1:
            raise LPVError(f"{bags[0]} and {bags[1]} are runs of different scenarios "
                           f"({runs[0][2]['scenario']}, {runs[1][2]['scenario']})")
    return runs


def _result(bags: list, summaries: list[dict], ia: int, ib: int | None) -> dict:
    """The figures of ``analysis.json`` from the runs' summaries (before repairs, figures)."""
    a = summaries[ia]
    result = {
        "bags": [str(b) for b in bags],
        "scenario": a["scenario"], "scenario_hash": a["scenario_hash"], "mode": a["mode"],
        "J": a["J"],
        "rel_distance_min": a["rel_distance_min"], "rel_distance_max": a["rel_distance_max"],
        "max_abs_u": a["max_abs_u"], "control_jumps": a["control_jumps"],
        "messages": a["messages"], "duration": a["duration"], "period": a["period"],
        "steps": a["steps"], "complete": a["complete"],
        "state_residual_max": a["state_residual_max"],
        "proof_checked": all(s["proof_checked"] for s in summaries),
        "incomplete_reason": a["incomplete_reason"],
    }
    if ib is not None:
        result["J_switching"] = summaries[ib]["J"]
        result["max_abs_u_switching"] = summaries[ib]["max_abs_u"]
        result["control_jumps_switching"] = summaries[ib]["control_jumps"]
    elif a["mode"] == "switching":
        result["J_switching"] = a["J"]
    if "J_live" in a:
        result["J_live"], result["J_live_rel_diff"] = a["J_live"], a["J_live_rel_diff"]
    labels = ["interpolated", "switching"] if ib is not None else [a["mode"]]
    result["runs"] = {lab: summaries[j] for lab, j in zip(labels, (ia, ib))}
    return result


def _figures(runs, ia, ib, out: Path, open_loop: bool, sc, uncertainty, seed) -> dict:
    """Draw the paper's figures (and the comparison of two runs); name -> file."""
    ra = runs[ia][1]
    rb = runs[ib][1] if ib is not None else None
    ol = None
    if open_loop:
        if sc is None:  # the bag's own (reconstruct() resolved it the same way)
            sc = scenario_of(runs[ia][0])
        delta = DeltaSchedule.for_run(sc, uncertainty, seed)
        horizon = float(ra.t[-1])
        if horizon > 0:
            ol = simulate_open_loop(sc, delta, horizon=horizon,
                                    out_dt=max(float(ra.period or 0.01), horizon / 2000))
    prefix = f"{runs[ia][2]['scenario']} (recorded): "
    figs = paper_figures(ra, rb, ol, out, title_prefix=prefix)
    if rb is not None:
        comparison_figure(ra, rb, out / COMPARISON_FILE)
        figs["comparison"] = COMPARISON_FILE
    return figs

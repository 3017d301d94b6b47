# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Synthesis and simulation reports: ``report.json``, ``report.md``, ``simulation.json``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .jsondata import clean, write_text_atomic

__all__ = ["clean", "synthesis_report", "write_json", "report_markdown"]

DECISIONS = [
    ("errata 1", "Case 2 signs", "every case uses Case 1's minus signs; verified: Schur "
     "complement of Pi_i equals the ARI for all four cases (tests/test_lmi.py)"),
    ("errata 2", "variables", "Y and the reciprocals 1/nu_ij, 1/mu_ij, 1/pi_i, 1/nu_i0, 1/mu_0i; "
     "leader terms sum_k 1/mu_0k in every Z_i; factor N kept in -1/(N mu_0i)"),
    ("errata 3", "strictness", "Pi_i <= -margin I, Y >= margin I; every point re-verified in "
     "float64 (max eig of Pi_i and of the ARI)"),
    ("errata 4", "objective", "minimise lambda_hat/sigma^2 sum_i e_i(0)' Y^-1 e_i(0) via a Schur "
     "epigraph at every design point (bound, default), or all design points in one SDP with "
     "the rate handle -delta_s I <= Y_s - Y_{s+1} <= delta_s I searched for the smallest "
     "certified Theorem 2 bound (theorem2, docs/theorem2-design.md), or plain feasibility"),
    ("errata 5", "varrho", "reported with and without dgamma/drho = -1/(bar rho_s - underline "
     "rho_{s+1}); only the corrected one backs a guarantee"),
    ("errata 6", "Y in the bound", "Y_{rho(0)} (eq. cost function TH2)"),
    ("errata 7", "corners", "design.corners: auto (default) chooses each window's width and "
     "position inside the overlap of U_s and U_{s+1} between rho_s and rho_{s+1} (corners at "
     "least 0.25 % of the overlap inside it) for the smallest certified bound, without "
     "re-solving the LMIs; a number is a fixed centred fraction (0.9 before)"),
    ("errata 8", "beta_s",
     "max ||A(rho) - A(rho_s)|| over the full spacing [rho_{s-1}, rho_{s+1}]"),
    ("errata 9", "switching", "nearest design point, switch at midpoints, upper gain at the "
     "midpoint"),
    ("errata 10", "example graph", "communication chain 1 -> 2 -> ... -> 20, pinned 1, 8, 12, 15"),
    ("errata 11", "uncertainty", "classes unit_interval ([0,1], default) and unit_ball ([-1,1])"),
    ("errata 12", "horizon", "J over [0, horizon] (12 s in the example)"),
    ("decision 13", "rate condition", "design.rate_condition: pointwise (default) certifies "
     "with the proof's inequality ||d/dt Y^-1|| <= q lambda_min(Y^-1 B1 R^-1 B1' Y^-1 + Qbar) "
     "along rho(t), i.e. the rate envelope r(rho) = sup{|rho_dot(t)| : rho(t) = rho} times "
     "||dY^-1/drho|| over lambda_min at the same rho; uniform is eq. (condition TH3) as "
     "printed (global sup|rho_dot|, varrho, eta). Both are reported"),
    ("decision 14", "design points", "design.points: auto searches 1..max_points points "
     "(equally spaced, then a one-parameter end-clustering warp) for the smallest certified "
     "bound, re-solving the LMIs per candidate; every candidate is reported"),
]


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented, strict JSON."""
    write_text_atomic(path, json.dumps(clean(data), indent=2, allow_nan=False) + "\n")


def synthesis_report(design, backend: str, solve_seconds: float) -> dict:
    """The report.json mapping (keys named by issue 'Synthesis core' are a contract)."""
    sc, gd, cert = design.scenario, design.graphs, design.certificate
    grid, _, err = design.tables("interpolated")
    sgrid, _, _ = design.tables("switching")
    return {
        "scenario": sc.name, "scenario_hash": sc.content_hash(), "source": sc.source,
        "N": sc.N, "n": sc.n, "p": sc.p,
        "sigma": gd.sigma, "lambda_hat": gd.lambda_hat, "zeta": gd.zeta,
        "theta": gd.vartheta[1:].tolist(),
        "cases": {str(i): gd.case(i) for i in range(1, sc.N + 1)},
        "gamma": list(sc.gamma),
        "design_points": design.points,
        "beta": design.beta,
        "U": [list(u) for u in design.U],
        "corners": [list(c) for c in design.corners],
        "corner_fraction": sc.design.corner_fraction,
        "corners_mode": design.corner_choice.get("mode", "fixed"),
        "corner_choice": design.corner_choice,
        "rate_condition": cert.get("rate_condition"),
        "q_uniform": cert.get("q_uniform"), "bound_uniform": cert.get("bound_uniform"),
        "q_pointwise": cert.get("q_pointwise"), "bound_pointwise": cert.get("bound_pointwise"),
        "fixed_fraction": cert.get("fixed_fraction"),
        "point_search": design.point_search or None,
        "verified": cert.get("verified"),
        "switch_points": sorted(set(sgrid[1:-1].tolist())),
        "objective": sc.design.objective, "margin": sc.design.margin, "backend": backend,
        "objective_comparison": cert.get("objectives"),
        "objective_search": design.objective_search or None,
        "lmi": [s.to_report() for s in design.solutions],
        "eta": cert["eta"], "varrho": cert["varrho"],
        "varrho_paper_formula": cert["varrho_paper_formula"],
        "varrho_windows": cert["windows"],
        "sup_rho_dot": cert["sup_rho_dot"], "rho_dot_limit": cert["rho_dot_limit"],
        "q": cert["q"], "q_paper_formula": cert["q_paper_formula"],
        "rho_dot_max": cert["rho_dot_max"],
        "rho_dot_max_paper_formula": cert["rho_dot_max_paper_formula"],
        "guaranteed_paper_formula": cert.get("guaranteed_paper_formula"),
        "guaranteed": cert["guaranteed"], "guarantee_refused_because": cert["reason"] or None,
        "bound": cert["bound"], "bound_paper_formula": cert["bound_paper_formula"],
        "rho0": cert["rho0"], "bound_thm1_at_rho0": cert["bound_thm1_at_rho0"],
        "upsilon_max_eig": cert["upsilon_max_eig"], "upsilon_worst": cert["upsilon_worst"],
        "upsilon_points": cert["upsilon_points"],
        "table_points": int(grid.size), "table_rel_error": err,
        "solve_seconds": solve_seconds,
        "timings": design.timings,
        "decisions": [{"ref": r, "topic": t, "decision": d} for r, t, d in DECISIONS],
    }


def _f(v: Any, fmt: str = ".6g") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float) and not math.isfinite(v):
        return "no limit" if v > 0 else "n/a"  # +inf: a rate no condition restricts
    return format(v, fmt)


def _certified_rate(rep: dict, paper: bool) -> str:
    """The cell "sup abs(rho_dot) certified with this q": a rate only where q < 1.

    With q >= 1 (eq. condition TH3 fails) nothing is certified: the cell says so with q,
    never the rate the formula returns for that q.
    """
    if paper:
        q, ok = rep.get("q_paper_formula"), rep.get("guaranteed_paper_formula")
        if ok is None:  # a report.json written before the key: q alone decides
            ok = q is not None and q < 1
        value = rep.get("rho_dot_max_paper_formula")
    else:
        q, ok, value = rep.get("q"), rep.get("guaranteed"), rep.get("rho_dot_max")
    if ok:
        return _f(value, ".5g")
    return f"none (q = {_f(q, '.4g')} >= 1: no guarantee)" if q is not None and q >= 1 \
        else "none (no guarantee)"


def _choice_lines(rep: dict) -> list[str]:
    """The corners and design points the design chose, beside the fixed-fraction default."""
    cc = rep.get("corner_choice") or {}
    lines = [
        "## Corners and design points: what the design chose",
        "",
        f"Corners: **{rep.get('corners_mode', 'fixed')}** (rate condition "
        f"`{rep.get('rate_condition')}`, the one behind `q` and `bound` above"
        + (f"; chosen in {cc['seconds']:.3f} s, {', '.join(sorted(set(cc['method'])))}"
           if cc.get("method") else "") + ").",
        "",
        "| corners | windows | q pointwise | bound pointwise | q uniform (eq. TH3) | "
        "bound uniform |",
        "|---|---|---|---|---|---|",
        f"| chosen | {', '.join(f'[{a:+.4f}, {b:+.4f}]' for a, b in rep['corners'])} | "
        f"{_f(rep.get('q_pointwise'), '.4f')} | {_f(rep.get('bound_pointwise'), '.2f')} | "
        f"{_f(rep.get('q_uniform'), '.4f')} | {_f(rep.get('bound_uniform'), '.2f')} |",
    ]
    ff = rep.get("fixed_fraction")
    if ff:
        lines.append(
            f"| fixed fraction {ff['fraction']:g} (the former default) | "
            f"{', '.join(f'[{a:+.4f}, {b:+.4f}]' for a, b in ff['corners'])} | "
            f"{_f(ff['q_pointwise'], '.4f')} | {_f(ff['bound_pointwise'], '.2f')} | "
            f"{_f(ff['q_uniform'], '.4f')} | {_f(ff['bound_uniform'], '.2f')} |")
    lines.append("")
    ps = rep.get("point_search")
    if ps:
        lines += [
            f"Design points: **searched** (`design.points: auto`, up to {ps['max_points']} "
            f"points, {len(ps['candidates'])} candidates in {ps['seconds']:.2f} s); chosen: "
            f"{', '.join(f'{r:+.4f}' for r in ps['chosen'])}.",
            "",
            "| # | M | warp | design points | feasible | q | bound | note |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k, c in enumerate(ps["candidates"]):
            lines.append(
                f"| {k + 1} | {len(c['points'])} | {c['warp']:g} | "
                f"{', '.join(f'{r:+.3f}' for r in c['points'])} | "
                f"{'yes' if c['feasible'] else 'no'} | {_f(c['q'], '.4f')} | "
                f"{_f(c['bound'], '.2f')} | {c.get('note') or ''} |")
        lines.append("")
    return lines


_OBJECTIVE_ROWS = (("per_point", "per point (each design point's Theorem 1 bound)"),
                   ("joint", "joint (design points solved together, Theorem 2)"),
                   ("single_point", "single design point (Corollary 1, constant gain)"))


def _objective_lines(rep: dict) -> list[str]:
    """``design.objective: theorem2``: the three certificates side by side, the one carried."""
    cmp_, search = rep.get("objective_comparison"), rep.get("objective_search") or {}
    if not cmp_:
        return []
    carried = cmp_["carried"]
    lines = [
        "## Design objective: per-point, joint and single-point certificates",
        "",
        f"Objective `{rep.get('objective')}` (docs/theorem2-design.md), searched for the "
        f"`{cmp_.get('rate_condition')}` rate condition; the schedule carries the "
        f"**{carried.replace('_', '-')}** design.",
        "",
        "| design | q pointwise | bound pointwise | q uniform (eq. TH3) | bound uniform | "
        "carried |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in _OBJECTIVE_ROWS:
        row = cmp_.get(key) or {}
        if key == "joint" and row.get("tau") is not None:
            label += f", tau = {row['tau']:.4g}"
        if key == "single_point" and row.get("feasible") is False:
            label += ": infeasible"
        lines.append(f"| {label} | {_f(row.get('q_pointwise'), '.4f')} | "
                     f"{_f(row.get('bound_pointwise'), '.2f')} | "
                     f"{_f(row.get('q_uniform'), '.4f')} | {_f(row.get('bound_uniform'), '.2f')}"
                     f" | {'**yes**' if key == carried else ''} |")
    lines.append("")
    fo = search.get("first_order")
    if fo:
        lines += [
            f"At the common Y (tau = 0): d ln(Theorem 1 part)/d tau = "
            f"{fo['dlnp_dtau']:.4g}, dq/d tau = {fo['dq_dtau']:.4g}, so the bound "
            + ("falls" if fo["dlnbound_dtau"] < 0 else "rises")
            + f" as the Y_s part (d ln(bound)/d tau = {fo['dlnbound_dtau']:.4g}); "
            + ("the handle was searched." if search.get("searched") else
               "no search beyond it."),
            ""]
    cands = search.get("candidates") or []
    if cands:
        lines += ["| tau | status | q | bound | max norm(Y_s - Y_s+1) | a priori varrho bound "
                  "| varrho | seconds |", "|---|---|---|---|---|---|---|---|"]
        for c in cands:
            lines.append(f"| {c['tau']:.4g} | {c['status']} | {_f(c.get('q'), '.4f')} | "
                         f"{_f(c.get('bound'), '.2f')} | {_f(c.get('max_dY'), '.4g')} | "
                         f"{_f(c.get('varrho_handle_bound'), '.4g')} | "
                         f"{_f(c.get('varrho'), '.4g')} | {c['seconds']:.2f} |")
        lines.append("")
    return lines


def _try_harder_lines(rep: dict) -> list[str]:
    """``lpv synth --try-harder``: the scenario's design, what was tried, what was kept."""
    made = rep.get("try_harder")
    if not made:
        return []
    lines = ["## How this design was made (`--try-harder`)", "",
             f"The scenario's own design had no Theorem 2 guarantee (q = "
             f"{_f(made['default']['q'], '.4g')} >= 1); "
             + (f"kept the first guaranteed one: **{made['took']}**." if made.get("took")
                else "no option tried gave one, so this is the scenario's design."), "",
             "| options | guaranteed | q | bound | design points |", "|---|---|---|---|---|"]
    for a in made["attempts"]:
        pts = ", ".join(f"{r:+.3f}" for r in a.get("design_points") or [])
        lines.append(f"| `{a['options']}` | {'yes' if a['guaranteed'] else 'no'} | "
                     f"{_f(a.get('q'), '.4g')} | {_f(a.get('bound'), '.2f')} | "
                     f"{pts or a.get('error', '')} |")
    return lines + [""]


def report_markdown(rep: dict) -> str:
    """A readable summary of report.json."""
    lines = [
        f"# Synthesis report: {rep['scenario']}",
        "",
        f"Scenario hash `{rep['scenario_hash'][:16]}...`, N = {rep['N']} followers, "
        f"n = {rep['n']}, p = {rep['p']}, Gamma = {rep['gamma']}.",
        "",
        "## Topology (eq. sigma.lambdahat)",
        f"- sigma = {_f(rep['sigma'])}, lambda_hat = {_f(rep['lambda_hat'])}",
        f"- vartheta = {', '.join(_f(t, '.4g') for t in rep['theta'])}",
        "",
        "## Theorem 1 at the design points",
        "",
        "| rho_s | beta_s | U_s | status | max eig Pi | max eig ARI | Thm 1 bound | solve [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p, b, u in zip(rep["lmi"], rep["beta"], rep["U"]):
        lines.append(f"| {p['rho']:+.4f} | {b:.4f} | [{u[0]:+.4f}, {u[1]:+.4f}] | {p['status']} "
                     f"| {p['max_eig_pi']:.3e} | {p['max_eig_ari']:.3e} | "
                     f"{_f(p['bound_thm1'], '.4f')}"
                     f" | {p['timings']['solve']:.3f} |")
    lines += [
        "",
        "## Interpolation (Lemma 1) and the switching baseline",
        f"- corners (underline rho_(s+1), bar rho_s): "
        f"{', '.join(f'[{a:+.4f}, {b:+.4f}]' for a, b in rep['corners'])}",
        "- switching points (nearest design point): "
        + ", ".join(f"{r:+.4f}" for r in rep["switch_points"]),
        f"- reduced LMIs Upsilon_i on {rep['upsilon_points']} rho points with the interpolated "
        f"variables: max eig = {rep['upsilon_max_eig']:.3e} (must be < 0)",
        f"- gain table: {rep['table_points']} points, max relative interpolation error "
        f"{rep['table_rel_error']:.2e}",
        "",
        "## Theorem 2",
        "",
        "| quantity | corrected (d gamma / d rho included) | paper's formula (errata 5) |",
        "|---|---|---|",
        f"| eta | {_f(rep['eta'], '.5g')} | {_f(rep['eta'], '.5g')} |",
        f"| varrho | {_f(rep['varrho'], '.5g')} | {_f(rep['varrho_paper_formula'], '.5g')} |",
        f"| q, eq. (condition TH3) as printed | {_f(rep.get('q_uniform'), '.5g')} | "
        f"{_f(rep['q_paper_formula'], '.5g')} |",
        f"| q ({rep.get('rate_condition')} rate condition: used below) | {_f(rep['q'], '.5g')} "
        "| - |",
        f"| sup abs(rho_dot) certified with this q (rho_dot_max) | "
        f"{_certified_rate(rep, paper=False)} | {_certified_rate(rep, paper=True)} |",
        f"| largest sup abs(rho_dot) any q < 1 certifies (rho_dot_limit: rho(t) run "
        f"faster up to it) | {_f(rep['rho_dot_limit'], '.5g')} | - |",
        f"| bound (Y at rho(0) = {rep['rho0']:+.4g}, {rep.get('rate_condition')} q) | "
        f"{_f(rep['bound'], '.6g')} | "
        f"{_f(rep['bound_paper_formula'], '.6g')} |",
        "",
        f"sup abs(rho_dot) of the scenario: {_f(rep['sup_rho_dot'], '.5g')}. " + (
            "Guarantee holds." if rep["guaranteed"] else
            f"**No guarantee claimed**: {rep['guarantee_refused_because']}."),
        "",
    ]
    lines += _try_harder_lines(rep)
    lines += _objective_lines(rep)
    lines += _choice_lines(rep)
    lines += [
        f"Design wall time (build, compile, solve, verify every point): "
        f"{rep['solve_seconds']:.3f} s; Clarabel's own solve time "
        f"{rep['timings']['solve']:.3f} s.",
        "",
        "## Decisions where the paper is silent or wrong",
        "",
    ]
    lines += [f"- **{d['ref']}** ({d['topic']}): {d['decision']}" for d in rep["decisions"]]
    return "\n".join(lines) + "\n"

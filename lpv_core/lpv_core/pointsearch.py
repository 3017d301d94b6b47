# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Design points chosen by the design (beyond the paper): ``design.points: auto``.

The paper fixes the design points rho_s by hand (Section 4: -1, -1/3, 1/3, 1).  Here the
number M and the placement are searched for the smallest certified Theorem 2 bound
(eq. cost function TH2), re-solving the LMIs of Theorem 1 for every candidate; beta_s
follows from A(rho) (errata 8), U_s from eq. (designpoints), and the corners of each
candidate are chosen as ``design.corners`` says (:mod:`lpv_core.corners`).

Search (decision 14)
--------------------
Placement family: rho_s = T_w(u_s) for u_s equally spaced on [-1, 1] (Gamma's ends always
design points), with T_w(u) = (1 - w) u + w sin(pi u / 2) mapped onto Gamma: w = 0 is
equal spacing, w > 0 puts the points closer together near Gamma's ends (where a
cosine-like rho(t) is slow and the window widths matter least), w < 0 near its middle;
T_w is increasing for w in [-1, 1].

1. M = 1 .. max_points with w = 0;
2. for the two best M >= 3, w in {-0.5, 0.25, 0.5, 0.75, 1};
3. for the best (M >= 3, w) so far, a bounded scalar search over w (a few evaluations).

M = 1 is Corollary 1 (one design point covering Gamma, no interpolation, q = 0) and is a
candidate like any other: where its LMIs are feasible it may well give the smallest bound.

A candidate is feasible when every design point's LMIs are solved and verified, the U_s
cover Gamma and overlap, and Theorem 2 gives q < 1.  The best feasible candidate is then
fully certified (Upsilon_i < 0 on the grid, Lemma 1); if that fails the next best is
taken, so the search never returns an unverified design.  Every candidate is reported.

The search is the strategy only: how one candidate is designed and certified is handed
in as :class:`DesignSteps` (by :func:`lpv_core.design.synthesize`, which calls it for
``design.points: auto``), so this module does not import the design.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from scipy.optimize import minimize_scalar

from .errors import GraphError, LPVError
from .graphs import GraphData, analyse_graphs
from .lmi import LMIData
from .progress import logger
from .scenario import Scenario

__all__ = ["DesignSteps", "warped_points", "search_points"]

WARPS = (-0.5, 0.25, 0.5, 0.75, 1.0)


_log = logger("design")


class SearchedDesign(Protocol):
    """What the search reads and writes of a design (:class:`lpv_core.design.Design`)."""

    scenario: Scenario
    points: list[float]
    timings: dict
    point_search: dict


@dataclasses.dataclass(frozen=True)
class DesignSteps:
    """The steps of the design that the search calls for every candidate.

    Attributes
    ----------
    synthesize : callable
        ``synthesize(sc, *, backend, certify, workers, points, diagnose, prepared,
        solver_verbose) -> Design`` for fixed design points
        (:func:`lpv_core.design.synthesize`).
    certificate : callable
        ``certificate(design, check=False) -> dict``: the Theorem 2 certificate (q, bound,
        guaranteed, reason) without the Upsilon grid check
        (:func:`lpv_core.design.theorem2_certificate`).
    certify : callable
        ``certify(design) -> dict``: the full certificate, stored in the design, with
        ``verified`` (:func:`lpv_core.design.certify_design`).
    """

    synthesize: Callable[..., SearchedDesign]
    certificate: Callable[..., dict[str, Any]]
    certify: Callable[[SearchedDesign], dict[str, Any]]


def warped_points(gamma: tuple[float, float], M: int, warp: float) -> list[float]:
    """M design points T_w(u_s) on Gamma (see the module docstring); M = 1 gives the middle."""
    if M == 1:
        return [0.5 * (gamma[0] + gamma[1])]
    u = np.linspace(-1.0, 1.0, M)
    x = (1.0 - warp) * u + warp * np.sin(0.5 * np.pi * u)
    pts = gamma[0] + 0.5 * (x + 1.0) * (gamma[1] - gamma[0])
    pts[0], pts[-1] = gamma
    return [float(r) for r in pts]


def search_points(sc: Scenario, steps: DesignSteps, backend: str = "clarabel",
                  certify: bool = True, workers: int | None = None,
                  solver_verbose: bool = False) -> SearchedDesign:
    """Search the number and placement of the design points for the smallest certified bound.

    Parameters
    ----------
    sc : Scenario
        With ``design.points: auto`` and ``design.max_points``.
    steps : DesignSteps
        How a candidate is designed and certified.
    backend, certify, workers, solver_verbose
        As for :func:`lpv_core.design.synthesize`.

    Returns
    -------
    Design
        The best verified design; ``design.point_search`` lists every candidate.

    Raises
    ------
    LPVError
        If no candidate within the budget gives a verified design.
    """
    t0 = time.perf_counter()
    des = sc.design
    if des.beta != "auto" and len(des.beta) != 1:
        raise LPVError(f"{sc.source}: design.beta: with design.points: auto give 'auto' or one "
                       "number (beta_s follows from A(rho))")
    budget = des.max_points
    gd = analyse_graphs(sc)  # graph errors are not a property of the design points
    prepared: tuple[GraphData, LMIData] = (gd, LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R))
    sc_fixed = copy.copy(sc)
    sc_fixed.design = dataclasses.replace(des, points=None)
    cands: list[dict] = []
    designs: dict[int, SearchedDesign] = {}

    def run(M: int, warp: float, stage: int) -> float:
        pts = warped_points(sc.gamma, M, warp)
        for c in cands:  # the same points were tried already
            if c["points"] == pts:
                return c["bound"] if c["bound"] is not None else math.inf
        c = {"points": pts, "M": M, "warp": float(warp), "stage": stage, "feasible": False,
             "guaranteed": False, "q": None, "bound": None, "note": ""}
        t = time.perf_counter()
        try:
            d = steps.synthesize(sc_fixed, backend=backend, certify=False, workers=workers,
                                 points=pts, diagnose=False, prepared=prepared,
                                 solver_verbose=solver_verbose)
            cert = steps.certificate(d, check=False)
            c.update(feasible=True, guaranteed=cert["guaranteed"], q=cert["q"],
                     bound=cert["bound"], note=cert["reason"])
            designs[len(cands)] = d
        except GraphError:
            raise
        except LPVError as exc:
            c["note"] = str(exc).split(": ", 1)[-1][:160]
        c["seconds"] = time.perf_counter() - t
        cands.append(c)
        _log.info(f"point search [{len(cands)}] M = {M}, warp = {warp:+.3f}: "
                 + (f"q = {c['q']:.4f}, "
                    + ("no Theorem 2 guarantee" if c["bound"] is None
                       else f"bound = {c['bound']:.4f}")
                    if c["feasible"] else f"infeasible ({c['note'][:80]})"))
        return c["bound"] if c["bound"] is not None else math.inf

    for M in range(1, budget + 1):
        run(M, 0.0, 1)
    # the warp moves interior points only: placement is searched for M >= 3
    by_M = sorted((c for c in cands if c["bound"] is not None and c["M"] >= 3),
                  key=lambda c: c["bound"])
    for c in by_M[:2]:
        for w in WARPS:
            run(c["M"], w, 2)
    ok = [c for c in cands if c["bound"] is not None and c["M"] >= 3]
    if ok:
        best = min(ok, key=lambda c: c["bound"])
        lo, hi = max(-1.0, best["warp"] - 0.25), min(1.0, best["warp"] + 0.25)
        minimize_scalar(lambda w: run(best["M"], float(w), 3), bounds=(lo, hi),
                        method="bounded", options={"maxiter": 6, "xatol": 0.02})
    order = sorted((k for k, c in enumerate(cands) if c["bound"] is not None),
                   key=lambda k: cands[k]["bound"])
    chosen = None
    for k in order:
        d = designs[k]
        if certify:
            cert = steps.certify(d)
            cands[k]["verified"] = cert["verified"]
            if not cert["verified"]:
                cands[k]["note"] = "failed the Upsilon grid check"
                continue
        chosen = k
        break
    if chosen is None:
        raise LPVError(f"{sc.source}: design.points: auto: no verified design with up to "
                       f"{budget} design points ({len(cands)} candidates tried; raise "
                       "design.max_points or give design.points)")
    d = designs[chosen]
    d.scenario = sc
    seconds = time.perf_counter() - t0
    d.point_search = {"max_points": budget, "candidates": cands, "chosen": d.points,
                      "chosen_index": chosen, "seconds": seconds}
    d.timings["point_search"] = seconds
    d.timings["design_seconds"] = seconds
    _log.info(f"point search: {len(cands)} candidates in {seconds:.2f} s; chosen M = "
             f"{len(d.points)}: {', '.join(f'{r:+.4f}' for r in d.points)}")
    return d

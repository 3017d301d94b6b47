# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Beyond the paper: Monte Carlo over Delta(t), and the sampled-data (control period) check."""

from __future__ import annotations

import time

import numpy as np

from .model import DeltaSchedule
from .progress import logger
from .simulate import simulate_continuous, simulate_sampled, summary, tables_of

__all__ = ["monte_carlo", "sampling_check"]

_log = logger("analysis")


def monte_carlo(design, draws: int = 10, seed: int = 0, uclass: str | None = None,
                per: str | None = None, hold: float | None = None,
                mode: str = "interpolated") -> dict:
    """Closed-loop J over random piecewise-constant Delta(t) draws, against the bound.

    Each draw is a :class:`DeltaSchedule` of model ``random`` with seed ``seed + k``;
    the closed loop is the continuous-time one (the setting of Theorem 2).
    """
    sc = design.scenario
    saved = sc.uncertainty
    overrides = {"class": uclass, "per": per, "hold": hold}
    Js, rd_min, rd_max, t0 = [], [], [], time.perf_counter()
    for k in range(draws):
        delta = DeltaSchedule(sc, model="random", seed=seed + k, overrides=overrides)
        res = simulate_continuous(design, mode, delta=delta)
        s = summary(res)
        Js.append(s["J"])
        rd_min.append(s["rel_distance_min"])
        rd_max.append(s["rel_distance_max"])
        _log.info(f"  draw {k + 1}/{draws} (seed {seed + k}): J = {s['J']:.4f}")
    bound = design.certificate.get("bound") if design.certificate else None
    return {
        "draws": draws, "seed": seed, "mode": mode,
        "class": uclass or saved["class"], "per": per or saved["per"],
        "hold": hold or saved["hold"],
        "J": Js, "J_min": float(min(Js)), "J_max": float(max(Js)), "J_mean": float(np.mean(Js)),
        "bound": bound, "all_below_bound": bool(bound is not None and max(Js) <= bound),
        "rel_distance_min": float(min(rd_min)), "rel_distance_max": float(max(rd_max)),
        "wall_seconds": time.perf_counter() - t0,
    }


def sampling_check(design, tol: float = 0.01, h_max: float = 0.1,
                   mode: str = "interpolated") -> dict:
    """Largest control period h for which the sampled (ZOH) closed loop is stable / within tol.

    "Stable" over the horizon: J finite and the final tracking error norm below half the
    initial one.  "Within tol": |J_h - J_cont| <= tol J_cont, with J_cont the continuous
    closed loop's cost (same Delta).  Found on a geometric grid, then by bisection.
    """
    sc = design.scenario
    cont = simulate_continuous(design, mode)
    J_c = cont.J
    e0 = float(np.linalg.norm(sc.initial_errors()))
    tabs, nb, pn = tables_of(design, mode)
    cache: dict[float, dict] = {}

    def run(h: float) -> dict:
        if h not in cache:
            res = simulate_sampled(sc, tabs, nb, pn, period=h, mode=mode, record_every=10 ** 9)
            fin = float(np.linalg.norm(res.X[-1][0][None, :] - res.X[-1][1:]))
            stable = bool(np.isfinite(res.J) and fin < 0.5 * e0)
            cache[h] = {"h": h, "J": res.J, "stable": stable,
                        "rel_gap": abs(res.J - J_c) / J_c if np.isfinite(res.J) else float("inf")}
            _log.info(f"  h = {1e3 * h:7.3f} ms: J = {res.J:.5g}, "
                     f"{'stable' if stable else 'UNSTABLE'}, gap {cache[h]['rel_gap']:.2%}")
        return cache[h]

    def largest(pred) -> float | None:
        grid = [h for h in (0.001 * 2 ** k for k in range(12)) if h <= h_max]  # 1 ms doubling
        good = None
        for h in grid:
            if pred(run(h)):
                good = h
            else:
                break
        if good is None:
            return None
        if good == grid[-1]:
            return good
        lo, hi = good, good * 2
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if pred(run(mid)) else (lo, mid)
        return lo

    h_stable = largest(lambda r: r["stable"])
    h_tol = largest(lambda r: r["stable"] and r["rel_gap"] <= tol)
    period = sc.simulation.period
    at_period = run(period)
    return {
        "J_continuous": J_c, "tol": tol, "h_max_stable": h_stable, "h_max_within_tol": h_tol,
        "period": period, "J_at_period": at_period["J"], "gap_at_period": at_period["rel_gap"],
        "runs": sorted(cache.values(), key=lambda r: r["h"]),
    }

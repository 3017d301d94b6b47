# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The full offline design: LMIs at every design point, interpolation, Theorem 2 certificate.

:func:`synthesize` runs Section 3 end to end for a scenario and returns a :class:`Design`
holding everything the gain server, the simulator and the reports need.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from .errors import InfeasibleError, LPVError
from .graphs import GraphData, analyse_graphs
from .lmi import LMIData, pi_matrix
from .scenario import Scenario
from .schedule import (
    Interpolation,
    auto_beta,
    auto_design_points,
    build_table,
    corner_points,
    neighbourhood,
    switch_points,
    table_eval,
)
from .solver import PointSolution, _template, initial_error_gram, solve_point

__all__ = ["Design", "synthesize", "theorem2_certificate"]


@dataclass
class Design:
    """Result of the offline synthesis for one scenario."""

    scenario: Scenario
    graphs: GraphData
    lmi: LMIData
    points: list[float]
    beta: list[float]
    U: list[tuple[float, float]]
    corners: list[tuple[float, float]]
    solutions: list[PointSolution]
    interp: Interpolation
    certificate: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    # ---- gains, eq. (final gain) and eq. (fixed control gain)
    def Y(self, rho: float) -> np.ndarray:
        """Y_rho of eq. (definitionY)."""
        return self.lmi.layout.Y(self.interp.x(rho))

    def K_base(self, rho: float, mode: str = "interpolated") -> np.ndarray:
        """-(sigma)^{-1} R^{-1} B1' Y^{-1}: K_i(rho) = K_base(rho) / vartheta_i."""
        if mode == "switching":
            Y = self.solutions[self.interp.switching_index(rho)].Y
        else:
            Y = self.Y(rho)
        return -(1.0 / self.graphs.sigma) * self.lmi.Rinv @ self.scenario.B1.T @ np.linalg.inv(Y)

    def K(self, i: int, rho: float, mode: str = "interpolated") -> np.ndarray:
        """K_i(rho) = -(vartheta_i sigma)^{-1} R^{-1} B1' Y_rho^{-1} (eq. final gain)."""
        return self.K_base(rho, mode) / self.graphs.vartheta[i]

    def tables(self, mode: str = "interpolated") -> tuple[np.ndarray, np.ndarray, float]:
        """(grid, base values, max relative error) of the gain table of K_base.

        Per-follower tables are the base table divided by vartheta_i, so the relative
        interpolation error is the same for every follower.
        """
        key = f"_table_{mode}"
        if key in self.__dict__:
            return self.__dict__[key]
        sc = self.scenario
        if mode == "switching":
            sw = switch_points(self.points)
            grid = [sc.gamma[0]]
            vals = [self.solutions[0]]
            for s, r in enumerate(sw):
                grid += [r, r]
                vals += [self.solutions[s], self.solutions[s + 1]]
            grid.append(sc.gamma[1])
            vals.append(self.solutions[-1])
            c = -(1.0 / self.graphs.sigma) * self.lmi.Rinv @ sc.B1.T
            values = np.array([(c @ np.linalg.inv(v.Y)).ravel() for v in vals])
            out = (np.array(grid), values, 0.0)
        else:
            flat = [b for c in self.corners for b in c]
            grid, values = build_table(lambda r: self.K_base(r), sc.gamma,
                                       self.points + flat, self.corners,
                                       tol=sc.design["table_tol"])
            out = (grid, values, self._table_error(grid, values))
        self.__dict__[key] = out
        return out

    def _table_error(self, grid: np.ndarray, values: np.ndarray) -> float:
        """Max relative error of the linear table against the exact K on a dense check grid."""
        sc = self.scenario
        check = list(np.linspace(sc.gamma[0], sc.gamma[1], 2001))
        for lo, hi in self.corners:
            check += list(np.linspace(lo, hi, 401))
        err = 0.0
        for r in check:
            exact = self.K_base(r).ravel()
            approx = table_eval(grid, values, r)
            err = max(err, float(np.abs(approx - exact).max() / np.abs(exact).max()))
        return err


def _progress_noop(msg: str) -> None:
    pass


def synthesize(sc: Scenario, backend: str | None = None,
               progress: Callable[[str], None] = _progress_noop,
               certify: bool = True, workers: int | None = None) -> Design:
    """Run the offline design of Section 3 for a scenario.

    Steps: graphs and Assumption 1; design points and beta_s (eq. designpoints); U_s;
    corners; the LMIs of Theorem 1 at every design point (verified); the Lemma 1
    interpolation; the Theorem 2 certificate.

    ``backend`` (None: the scenario's ``design.backend``) is written into
    ``sc.design`` so that the scenario hash of the schedule covers the solver that made it.

    Raises
    ------
    GraphError, InfeasibleError, LPVError
        With one-line messages naming the node or design point.
    """
    t0 = time.perf_counter()
    if backend is not None:
        sc.design["backend"] = backend
    backend = sc.design.get("backend", "clarabel")
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    des = sc.design
    points = des["points"] or auto_design_points(sc.gamma, des["count"])
    if des["beta"] == "auto":
        beta = auto_beta(sc.A, points, sc.gamma)
    else:
        beta = list(des["beta"])
        if len(beta) == 1:
            beta = beta * len(points)
        if len(beta) != len(points):
            raise LPVError(f"{sc.source}: design.beta: expected 1 or {len(points)} values, "
                           f"got {len(beta)}")
    U = [neighbourhood(sc.A, r, b, sc.gamma) for r, b in zip(points, beta)]
    # coverage of Gamma by the scheduled assignment (rho below rho_1 uses point 1, ...)
    if not (U[0][0] <= sc.gamma[0] + 1e-12 and U[-1][1] >= sc.gamma[1] - 1e-12):
        raise LPVError(f"{sc.source}: design: U_1 = [{U[0][0]:.4g}, {U[0][1]:.4g}] and "
                       f"U_M = [{U[-1][0]:.4g}, {U[-1][1]:.4g}] do not cover Gamma = "
                       f"[{sc.gamma[0]:g}, {sc.gamma[1]:g}] (eq. designpoints)")
    corners = corner_points(points, U, des["corner_fraction"])
    for s, r in enumerate(switch_points(points)):
        if not (U[s][0] <= r <= U[s][1] and U[s + 1][0] <= r <= U[s + 1][1]):
            raise LPVError(f"switching point {r:.4g} lies outside U_{s + 1} or U_{s + 2}")
    W = initial_error_gram(sc.initial_errors()) if des["objective"] == "bound" else None
    if W is not None and not np.any(W):
        W = None
    if backend == "clarabel":
        progress(f"compiling the SDP of Theorem 1 once for all {len(points)} design points "
                 f"(N = {sc.N}, {data.layout.size} multipliers)")
        tpl = _template(data, W, des["margin"], [sc.A(r) for r in points])
        t_template = tpl.__dict__.pop("build_seconds", 0.0)  # counted once, here
    else:
        t_template = 0.0
    # the design points are independent SDPs: solve them two at a time, in forked worker
    # processes for large problems (Clarabel's set-up holds the GIL), threads otherwise
    workers = max(1, min(len(points), os.cpu_count() or 1, 2 if workers is None else workers))
    sols = []
    big = data.layout.size > 2000 and workers > 1 and "fork" in mp.get_all_start_methods()
    pool_cls = ProcessPoolExecutor if big else ThreadPoolExecutor
    kwargs = {"mp_context": mp.get_context("fork")} if big else {}
    with pool_cls(max_workers=workers, **kwargs) as pool:
        futures = [pool.submit(solve_point, data, sc.A(r), b, r, W, gd.lambda_hat, gd.sigma,
                               margin=des["margin"], backend=backend)
                   for r, b in zip(points, beta)]
        for s, (fut, r, b) in enumerate(zip(futures, points, beta)):
            try:
                sol = fut.result()
            except InfeasibleError as exc:
                for f in futures:
                    f.cancel()
                raise InfeasibleError(f"{sc.source}: {exc}", exc.rho, exc.node,
                                      exc.beta_feasible) from None
            progress(f"[{s + 1}/{len(points)}] rho = {r:+.4f} (beta = {b:.4f}): {sol.status}, "
                     f"max eig Pi = {sol.max_eig_pi:.3e}, Thm 1 bound = {sol.bound_thm1:.4f}, "
                     f"solve {sol.timings['solve']:.3f} s")
            sols.append(sol)
    interp = Interpolation(points, corners, [s_.x for s_ in sols])
    t_design = time.perf_counter() - t0
    d = Design(scenario=sc, graphs=gd, lmi=data, points=list(points), beta=beta, U=U,
               corners=corners, solutions=sols, interp=interp)
    d.timings = {
        "design_seconds": t_design,
        "build": t_template + sum(s_.timings["build"] for s_ in sols),
        "compile": sum(s_.timings["compile"] for s_ in sols),
        "solve": sum(s_.timings["solve"] for s_ in sols),
        "verify": sum(s_.timings["verify"] for s_ in sols),
    }
    if certify:
        progress("Theorem 2 certificate (eta, varrho, q, bound) and interpolation check")
        d.certificate = theorem2_certificate(d)
    return d


def _refine_max(f: Callable[[float], float], grid: np.ndarray) -> float:
    """Max of f on [0, 1]: dense grid, then a bounded local refinement around the best."""
    vals = np.array([f(g) for g in grid])
    k = int(np.argmax(vals))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    if hi > lo:
        res = minimize_scalar(lambda g: -f(g), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        return float(max(vals[k], -res.fun))
    return float(vals[k])


def theorem2_certificate(d: Design) -> dict:
    """eta, varrho (paper formula and corrected), q, admissible rate, bound (Theorem 2).

    * eta = min_rho lambda_min(Y_rho^-1 B1 R^-1 B1' Y_rho^-1 + Qbar) (eq. condition TH3).
    * varrho = sup ||d Y_rho^-1 / d rho||.  On window s, Y_rho = Y_gamma with
      d gamma/d rho = -1/(bar rho_s - underline rho_{s+1}), so
      d Y^-1/d rho = Y_gamma^-1 (Y_s - Y_{s+1}) Y_gamma^-1 / (bar rho_s - underline rho_{s+1}).
      The paper's eq. (Smooth 2) omits the divisor (errata 5): ``varrho_paper_formula``
      is reported beside the corrected ``varrho``, which alone is used for guarantees.
    * q: the scenario's design.q if given, else the smallest admissible
      q = sup|rho_dot| varrho / eta; the guarantee needs q < 1 and
      sup|rho_dot| <= eta q / varrho (= ``rho_dot_max``).
    * bound of eq. (cost function TH2) with Y_{rho(0)} (errata 6).
    """
    sc, gd, data = d.scenario, d.graphs, d.lmi
    BRB = sc.B1 @ data.Rinv @ sc.B1.T

    def lam_min(Y: np.ndarray) -> float:
        Yi = np.linalg.inv(Y)
        return float(np.linalg.eigvalsh(Yi @ BRB @ Yi + data.Qbar).min())

    etas = [lam_min(s.Y) for s in d.solutions]
    g = np.linspace(0.0, 1.0, 201)  # gamma grid of each window, refined by _refine_max
    varrho_paper, varrho, per_window = 0.0, 0.0, []
    for s in range(len(d.points) - 1):
        Ys, Yn = d.solutions[s].Y, d.solutions[s + 1].Y
        under, bar = d.corners[s]

        def Yg(gm: float, Ys=Ys, Yn=Yn) -> np.ndarray:
            return gm * Ys + (1 - gm) * Yn  # Y_gamma

        etas.append(-_refine_max(lambda gm: -lam_min(Yg(gm)), g))

        def dnorm(gm: float, Ys=Ys, Yn=Yn) -> float:
            Yi = np.linalg.inv(Yg(gm))
            return float(np.linalg.norm(Yi @ (Ys - Yn) @ Yi, 2))

        vp = _refine_max(dnorm, g)
        vc = vp / (bar - under)  # times |d gamma / d rho|
        per_window.append({"s": s + 1, "corners": [under, bar], "varrho_paper_formula": vp,
                           "varrho": vc})
        varrho_paper, varrho = max(varrho_paper, vp), max(varrho, vc)
    eta = float(min(etas))
    rate = sc.rho.sup_rate()
    e0 = sc.initial_errors()
    rho0 = float(sc.rho.value(0.0))
    base0 = gd.lambda_hat / gd.sigma ** 2 * float(np.sum(e0 * np.linalg.solve(d.Y(rho0), e0.T).T))

    def guarantee(vr: float) -> dict:
        if vr == 0.0:  # a single design point or identical Y: no rate restriction
            q = d.scenario.design["q"] or 0.0
            return {"q": q, "rho_dot_max": math.inf, "guaranteed": True,
                    "bound": base0 / (1 - q), "reason": ""}
        q_min = rate * vr / eta
        q = d.scenario.design["q"] if d.scenario.design["q"] is not None else q_min
        rdm = eta * q / vr
        ok = q < 1 and rate <= rdm * (1 + 1e-12)
        reason = "" if ok else (
            f"sup|rho_dot| = {rate:.4g} needs q = {q_min:.4g}" + (" >= 1" if q_min >= 1 else
                                                                   f" > chosen q = {q:.4g}"))
        return {"q": q, "rho_dot_max": rdm, "guaranteed": bool(ok),
                "bound": base0 / (1 - q) if ok else None, "reason": reason}

    corr, paper = guarantee(varrho), guarantee(varrho_paper)
    ups = interpolation_check(d)
    return {
        "eta": eta, "varrho": varrho, "varrho_paper_formula": varrho_paper,
        "windows": per_window, "sup_rho_dot": rate,
        "rho_dot_limit": eta / varrho if varrho > 0 else math.inf,
        "q": corr["q"], "rho_dot_max": corr["rho_dot_max"], "guaranteed": corr["guaranteed"],
        "bound": corr["bound"], "reason": corr["reason"],
        "q_paper_formula": paper["q"], "rho_dot_max_paper_formula": paper["rho_dot_max"],
        "guaranteed_paper_formula": paper["guaranteed"],
        "bound_paper_formula": paper["bound"],
        "rho0": rho0, "bound_thm1_at_rho0": base0,
        "upsilon_max_eig": ups["max_eig"], "upsilon_worst": ups["worst"],
        "upsilon_points": ups["points"],
    }


def interpolation_check(d: Design, max_evals: int = 40000) -> dict:
    """Max over a rho grid and all i of lambda_max(Upsilon_i(rho, x_rho)) with A(rho).

    The interpolated schedule must satisfy the reduced LMIs (LMI Dircted uncertain) at
    every rho in Gamma (Lemma 1 with eq. designpoints); this checks it independently of
    the argument, on every design and corner point and a uniform grid.
    """
    sc = d.scenario
    per = max(15, min(401, max_evals // max(sc.N, 1)))
    grid = set(np.linspace(sc.gamma[0], sc.gamma[1], per).tolist())
    grid.update(d.points)
    for lo, hi in d.corners:
        grid.update(np.linspace(lo, hi, 9).tolist())
    worst, where = -np.inf, (None, None)
    for r in sorted(grid):
        x, A = d.interp.x(r), sc.A(r)
        for i in range(1, sc.N + 1):
            e = float(np.linalg.eigvalsh(pi_matrix(d.lmi, i, x, A, 0.0, reduced=True)).max())
            if e > worst:
                worst, where = e, (r, i)
    return {"max_eig": worst, "worst": {"rho": where[0], "node": where[1]},
            "points": len(grid)}

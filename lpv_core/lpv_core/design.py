# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The full offline design: LMIs at every design point, interpolation, Theorem 2 certificate.

:func:`synthesize` runs Section 3 end to end for a scenario and returns a :class:`Design`
holding everything the gain server, the simulator and the reports need.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize_scalar

from .corners import envelope_breaks, optimise_corners, rate_envelope, window_profiles
from .errors import InfeasibleError, LPVError
from .graphs import GraphData, analyse_graphs
from .joint import JointSteps, joint_search
from .lmi import LMIData, pi_max_eigs
from .pointsearch import DesignSteps, search_points
from .progress import logger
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
from .solver import PointSolution, initial_error_gram, solve_point, template_cache

__all__ = ["Design", "synthesize", "theorem2_certificate"]

_log = logger("design")
#: Prefix of the attributes under which :meth:`Design.tables` keeps each mode's table.
_TABLE_KEY = "_table_"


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
    corner_choice: dict = field(default_factory=dict)
    point_search: dict = field(default_factory=dict)
    #: ``design.objective: theorem2``: the search record (:func:`lpv_core.joint.joint_search`)
    #: with the per-point, joint and single-point certificates.
    objective_search: dict = field(default_factory=dict)
    #: The per-point design a joint design falls back to should it fail the full check.
    alternative: Design | None = field(default=None, repr=False, compare=False)

    def with_corners(self, corners: list[tuple[float, float]]) -> Design:
        """The same LMI solutions interpolated with other corners (no certificate, no tables)."""
        return replace(self, corners=list(corners),
                       interp=Interpolation(self.points, list(corners),
                                            [s_.x for s_ in self.solutions]),
                       certificate={}, corner_choice={}, point_search={})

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
        key = _TABLE_KEY + mode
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
                                       tol=sc.design.table_tol)
            out = (grid, values, self._table_error(grid, values))
        self.__dict__[key] = out
        return out

    def forget_tables(self) -> None:
        """Drop the gain tables computed so far (the solutions or corners were replaced)."""
        for key in [k for k in self.__dict__ if k.startswith(_TABLE_KEY)]:
            del self.__dict__[key]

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


def synthesize(sc: Scenario, backend: str | None = None,
               certify: bool = True, workers: int | None = None,
               points: list[float] | None = None, diagnose: bool = True,
               prepared: tuple[GraphData, LMIData] | None = None,
               solver_verbose: bool = False) -> Design:
    """Run the offline design of Section 3 for a scenario.

    Steps: graphs and Assumption 1; design points and beta_s (eq. designpoints); U_s;
    the LMIs of Theorem 1 at every design point (verified); the corners (chosen by
    :func:`lpv_core.corners.optimise_corners` for ``design.corners: auto``, else the fixed
    centred fraction); the Lemma 1 interpolation; the Theorem 2 certificate.

    Parameters
    ----------
    sc : Scenario
    backend : {'clarabel', 'cvxpy'}
    certify : bool
        Compute the Theorem 2 certificate (and the Upsilon grid check).
    workers : int, optional
        Design points solved in parallel (default 2).
    points : list of float, optional
        Design points overriding the scenario's (used by the point search).
    diagnose : bool
        On infeasibility, bisect for the largest feasible beta (slow; off in the search).
    prepared : (GraphData, LMIData), optional
        The graphs and LMI data of ``sc`` (their compiled SDP template is reused).
    solver_verbose : bool
        Let Clarabel print its iteration log for every design point.

    Progress lines go to the logger ``lpv.design`` (:mod:`lpv_core.progress`).

    ``backend`` (None: the scenario's ``design.backend``) is written into ``sc.design``
    (:meth:`Scenario.override_design`) so that the scenario hash of the schedule covers
    the solver that made it.

    Raises
    ------
    GraphError, InfeasibleError, LPVError
        With one-line messages naming the node or design point.
    """
    if backend is not None:
        sc.override_design(backend=backend)
    backend = sc.design.backend
    des = sc.design
    if points is None and des.points == "auto":
        steps = DesignSteps(synthesize, theorem2_certificate, certify_design)
        return search_points(sc, steps, backend=backend, certify=certify, workers=workers,
                             solver_verbose=solver_verbose)
    t0 = time.perf_counter()
    if prepared is None:
        gd = analyse_graphs(sc)
        data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    else:
        gd, data = prepared
    points = list(points or des.points or auto_design_points(sc.gamma, des.count))
    if des.beta == "auto":
        beta = auto_beta(sc.A, points, sc.gamma)
    else:
        beta = list(des.beta)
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
    fixed = corner_points(points, U, des.corner_fraction)  # also checks the overlaps
    for s, r in enumerate(switch_points(points)):
        if not (U[s][0] <= r <= U[s][1] and U[s + 1][0] <= r <= U[s + 1][1]):
            raise LPVError(f"switching point {r:.4g} lies outside U_{s + 1} or U_{s + 2}")
    W = (initial_error_gram(sc.initial_errors()) if des.objective in ("bound", "theorem2")
         else None)
    if W is not None and not np.any(W):
        W = None
    if backend == "clarabel":
        _log.info(f"compiling the SDP of Theorem 1 once for all {len(points)} design points "
                 f"(N = {sc.N}, {data.layout.size} multipliers)")
        A_points = [sc.A(r) for r in points]
        _, t_template = template_cache(data).get(data, W, des.margin, A_points)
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
                               margin=des.margin, backend=backend, diagnose=diagnose,
                               verbose=solver_verbose)
                   for r, b in zip(points, beta)]
        for s, (fut, r, b) in enumerate(zip(futures, points, beta)):
            try:
                sol = fut.result()
            except InfeasibleError as exc:
                for f in futures:
                    f.cancel()
                raise InfeasibleError(f"{sc.source}: {exc}", exc.rho, exc.node,
                                      exc.beta_feasible) from None
            _log.info(f"[{s + 1}/{len(points)}] rho = {r:+.4f} (beta = {b:.4f}): {sol.status}, "
                     f"max eig Pi = {sol.max_eig_pi:.3e}, Thm 1 bound = {sol.bound_thm1:.4f}, "
                     f"solve {sol.timings['solve']:.3f} s")
            sols.append(sol)
    interp = Interpolation(points, fixed, [s_.x for s_ in sols])
    d = Design(scenario=sc, graphs=gd, lmi=data, points=list(points), beta=beta, U=U,
               corners=fixed, solutions=sols, interp=interp)
    d = place_corners(d)
    timings = {
        "build": t_template + sum(s_.timings["build"] for s_ in sols),
        "compile": sum(s_.timings["compile"] for s_ in sols),
        "solve": sum(s_.timings["solve"] for s_ in sols),
        "verify": sum(s_.timings["verify"] for s_ in sols),
        "corners": d.corner_choice["seconds"],
    }
    if des.objective == "theorem2" and backend == "clarabel":
        d = _theorem2_design(d, timings, workers)
    elif des.objective == "theorem2":
        raise LPVError(f"{sc.source}: design.objective: theorem2 needs design.backend: "
                       "clarabel (the joint SDP is built on its conic template)")
    d.timings = {"design_seconds": time.perf_counter() - t0, **timings}
    if certify:
        _log.info("Theorem 2 certificate (eta, varrho, q, bound) and interpolation check")
        certify_design(d)
    return d


def place_corners(d: Design) -> Design:
    """The corners as ``design.corners`` says: fixed centred fraction, or chosen (auto).

    ``d.corners`` must be the fixed-fraction corners; returns the design with the corners
    placed and ``corner_choice`` filled in (the LMIs are not re-solved).
    """
    des = d.scenario.design
    fixed = [tuple(c) for c in d.corners]
    d.corner_choice = {"mode": "fixed" if len(d.points) > 1 else "none (one design point)",
                       "fraction": des.corner_fraction,
                       "rate_condition": des.rate_condition, "seconds": 0.0,
                       "fixed_corners": [list(c) for c in fixed]}
    if des.corners == "auto" and len(d.points) > 1:
        t_c = time.perf_counter()
        choice = choose_corners(d)
        choice["seconds"] = time.perf_counter() - t_c  # profiles and optimisation
        d = d.with_corners(choice["corners"])  # keeps objective_search, alternative
        d.corner_choice = {"mode": "auto", "fraction": des.corner_fraction,
                           "rate_condition": des.rate_condition,
                           "seconds": choice["seconds"], "method": choice["method"],
                           "q_windows_grid": choice["q_windows"],
                           "fixed_corners": [list(c) for c in fixed]}
        _log.info(f"corners chosen for the smallest Theorem 2 bound ({des.rate_condition} "
                 f"rate condition) in {choice['seconds']:.3f} s: "
                 + ", ".join(f"[{a:+.4f}, {b:+.4f}]" for a, b in d.corners))
    return d


def _single_point_certificate(d: Design) -> dict:
    """Theorem 2 certificate of one design point covering Gamma (Corollary 1), for comparison.

    The middle of Gamma with beta from A(rho) (errata 8), objective ``bound``; memoised
    with the LMI data (the point search asks once per candidate).
    """
    sc = d.scenario
    des = sc.design
    key = ("single_point", des.margin, des.rate_condition, sc.initial_errors().tobytes())
    memo = d.lmi.solver_memo
    if key in memo:
        return memo[key]
    t0 = time.perf_counter()
    mid = 0.5 * (sc.gamma[0] + sc.gamma[1])
    one = copy.copy(sc)
    one.design = dataclasses.replace(des, objective="bound", points=(mid,), beta="auto")
    out: dict = {"points": [mid]}
    try:
        d1 = synthesize(one, certify=False, points=[mid], diagnose=False,
                        prepared=(d.graphs, d.lmi))
        cert = theorem2_certificate(d1, check=False)
        out.update({k: cert[k] for k in ("q", "bound", "guaranteed", "q_pointwise",
                                         "bound_pointwise", "q_uniform", "bound_uniform")},
                   feasible=True, beta=d1.beta[0])
    except LPVError as exc:  # InfeasibleError included: reported, not raised
        out.update(feasible=False, bound=None, bound_pointwise=None, bound_uniform=None,
                   note=str(exc).split(": ", 1)[-1][:160])
    out["seconds"] = time.perf_counter() - t0
    memo[key] = out
    return out


def _theorem2_design(d_pp: Design, timings: dict, workers: int) -> Design:
    """``design.objective: theorem2``: the joint search from the per-point design ``d_pp``.

    The single-point comparison is solved beside the joint solves; ``timings`` gets the
    search's share (``joint``).
    """
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=1) as pool:
        single = pool.submit(_single_point_certificate, d_pp)
        d, info = joint_search(d_pp, JointSteps(theorem2_certificate, place_corners),
                               workers=workers)
        info["single_point"] = single.result()
    d.objective_search = info
    d.alternative = d_pp if d is not d_pp else None
    timings["joint"] = time.perf_counter() - t0
    if d is not d_pp:
        timings["solve"] += sum(c.get("solve_seconds", 0.0) for c in info["candidates"])
    _log.info(f"theorem2 objective: {len(info['candidates'])} joint solves in "
              f"{timings['joint']:.2f} s; the schedule carries the {info['carried']} design")
    return d


def _base_of_Y(d: Design) -> Callable[[np.ndarray], float]:
    """Y -> lambda_hat/sigma^2 sum_i e_i(0)' Y^-1 e_i(0) (eq. cost function TH2 times 1 - q)."""
    e0 = d.scenario.initial_errors()
    c = d.graphs.lambda_hat / d.graphs.sigma ** 2

    def base(Y: np.ndarray) -> float:
        return c * float(np.sum(e0 * np.linalg.solve(Y, e0.T).T))

    return base


def choose_corners(d: Design) -> dict:
    """Corners minimising the certified bound for the solved design points (no LMI re-solve).

    The overlaps are those of U_s and U_{s+1} between rho_s and rho_{s+1} (errata 7);
    see :mod:`lpv_core.corners` for what is minimised and how.
    """
    sc, data = d.scenario, d.lmi
    BRB = sc.B1 @ data.Rinv @ sc.B1.T
    overlaps = corner_points(d.points, d.U, 1.0)
    profiles = window_profiles([s_.Y for s_ in d.solutions], overlaps, BRB, data.Qbar)
    Yi = [np.linalg.inv(s_.Y) for s_ in d.solutions]
    eta = min([float(np.linalg.eigvalsh(Y @ BRB @ Y + data.Qbar).min()) for Y in Yi]
              + [float(p.lam.min()) for p in profiles])  # eta of eq. (condition TH3), on the grid
    fractions = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, sc.design.corner_fraction]
    return optimise_corners(profiles, sc.rho, sc.design.rate_condition, eta,
                            float(sc.rho.value(0.0)), _base_of_Y(d), fractions)


def certify_design(d: Design) -> dict:
    """Theorem 2 certificate of ``d`` (stored in ``d.certificate``), with the comparisons.

    For automatic corners the certificate of the fixed-fraction corners is added
    (``fixed_fraction``) and, should the Upsilon grid check fail for the chosen corners
    (Lemma 1 says it cannot inside the overlaps), the design falls back to them.
    """
    cert = theorem2_certificate(d)
    if d.corner_choice.get("mode") == "auto":
        fixed = [tuple(c) for c in d.corner_choice["fixed_corners"]]
        ref = theorem2_certificate(d.with_corners(fixed), check=False)
        if not cert["upsilon_max_eig"] < 0:
            d.corners, d.interp = fixed, Interpolation(d.points, fixed, d.interp.xs)
            d.corner_choice["mode"] = "fixed (fallback: Upsilon check failed for auto corners)"
            cert = theorem2_certificate(d)
        cert["fixed_fraction"] = {
            "fraction": d.corner_choice["fraction"], "corners": [list(c) for c in fixed],
            **{k: ref[k] for k in ("q", "bound", "guaranteed", "q_uniform", "bound_uniform",
                                   "q_pointwise", "bound_pointwise", "varrho")}}
    if d.objective_search:
        if not cert["verified"] and d.alternative is not None:
            # the joint design failed the full check (Lemma 1 says it cannot): per-point
            alt = d.alternative
            d.solutions, d.interp, d.corners = alt.solutions, alt.interp, alt.corners
            d.corner_choice, d.alternative = alt.corner_choice, None
            d.objective_search["carried"] = "per_point"
            d.objective_search["fallback"] = "the joint design failed the Upsilon grid check"
            d.forget_tables()
            return certify_design(d)
        cert["objectives"] = objective_comparison(d.objective_search, cert)
    d.certificate = cert
    return cert


def objective_comparison(search: dict, cert: dict) -> dict:
    """Per-point, joint and single-point certificates side by side, and which is carried.

    The carried design's entry is its full certificate ``cert`` (Upsilon check included);
    the others are as the search computed them (no Upsilon grid).
    """
    keys = ("q_pointwise", "bound_pointwise", "q_uniform", "bound_uniform", "q", "bound",
            "guaranteed")
    carried = search.get("carried", "per_point")
    rows = {"per_point": dict(search.get("per_point") or {}),
            "joint": dict(search.get("joint") or {}),
            "single_point": dict(search.get("single_point") or {})}
    rows[carried] = {**rows[carried], **{k: cert.get(k) for k in keys},
                     "verified": cert.get("verified")}
    return {"carried": carried, "rate_condition": search.get("rate_condition"),
            **{name: {k: row.get(k) for k in keys + ("verified", "tau", "feasible")
                      if k in row} for name, row in rows.items()}}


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


def theorem2_certificate(d: Design, check: bool = True) -> dict:
    """eta, varrho (paper formula and corrected), q, admissible rate, bound (Theorem 2).

    * eta = min_rho lambda_min(Y_rho^-1 B1 R^-1 B1' Y_rho^-1 + Qbar) (eq. condition TH3).
    * varrho = sup ||d Y_rho^-1 / d rho||.  On window s, Y_rho = Y_gamma with
      d gamma/d rho = -1/(bar rho_s - underline rho_{s+1}), so
      d Y^-1/d rho = Y_gamma^-1 (Y_s - Y_{s+1}) Y_gamma^-1 / (bar rho_s - underline rho_{s+1}).
      The paper's eq. (Smooth 2) omits the divisor (errata 5): ``varrho_paper_formula``
      is reported beside the corrected ``varrho``, which alone is used for guarantees.
    * Two rate conditions (see :mod:`lpv_core.corners`): ``uniform``, eq. (condition TH3)
      as printed, q_uniform = sup|rho_dot| varrho / eta; ``pointwise``, the inequality
      ||d/dt Y_rho^-1|| <= q lambda_min(...) that the proof uses, along rho(t):
      q_pointwise = max_s sup_{rho in window s} r(rho) ||d Y^-1/d rho|| / lambda_min(...)
      with the rate envelope r of :func:`lpv_core.corners.rate_envelope`.  ``q``,
      ``bound``, ``guaranteed``, ``rho_dot_max`` are those of ``design.rate_condition``.
    * q: the scenario's design.q if given, else the smallest admissible one; the guarantee
      needs q < 1 and q >= the smallest admissible q.  ``rho_dot_max`` is the largest
      sup|rho_dot| of rho(t) run faster or slower that q still admits.
    * bound of eq. (cost function TH2) with Y_{rho(0)} (errata 6).
    * ``check``: also evaluate the reduced LMIs Upsilon_i on the rho grid (Lemma 1).
    """
    sc, data = d.scenario, d.lmi
    BRB = sc.B1 @ data.Rinv @ sc.B1.T

    def lam_min(Y: np.ndarray) -> float:
        Yi = np.linalg.inv(Y)
        return float(np.linalg.eigvalsh(Yi @ BRB @ Yi + data.Qbar).min())

    etas = [lam_min(s.Y) for s in d.solutions]
    g = np.linspace(0.0, 1.0, 201)  # gamma grid of each window, refined by _refine_max
    breaks = envelope_breaks(sc.rho)
    varrho_paper, varrho, q_point, per_window = 0.0, 0.0, 0.0, []
    for s in range(len(d.points) - 1):
        Ys, Yn = d.solutions[s].Y, d.solutions[s + 1].Y
        under, bar = d.corners[s]
        w = bar - under

        def Yg(gm: float, Ys=Ys, Yn=Yn) -> np.ndarray:
            return gm * Ys + (1 - gm) * Yn  # Y_gamma, eq. (definitionY)

        etas.append(-_refine_max(lambda gm: -lam_min(Yg(gm)), g))

        def dnorm(gm: float, Ys=Ys, Yn=Yn) -> float:
            Yi = np.linalg.inv(Yg(gm))
            return float(np.linalg.norm(Yi @ (Ys - Yn) @ Yi, 2))  # eq. (Smooth 2)

        def pointwise(gm: float, bar=bar, w=w) -> float:
            # r(rho) ||d Y^-1/d rho|| / lambda_min(M(rho)) at rho = bar - gamma w
            r = float(rate_envelope(sc.rho, bar - gm * w))
            return r * dnorm(gm) / (w * lam_min(Yg(gm))) if r > 0 else 0.0

        vp = _refine_max(dnorm, g)
        vc = vp / w  # times |d gamma / d rho|
        gb = [(bar - rb) / w for rb in breaks if under < rb < bar]
        qp = _refine_max(pointwise, np.unique(np.concatenate([g, gb])))
        per_window.append({"s": s + 1, "corners": [under, bar], "width": w,
                           "overlap": list(corner_points(d.points[s:s + 2], d.U[s:s + 2],
                                                         1.0)[0]),
                           "varrho_paper_formula": vp, "varrho": vc, "q_pointwise": qp})
        varrho_paper, varrho = max(varrho_paper, vp), max(varrho, vc)
        q_point = max(q_point, qp)
    eta = float(min(etas))
    rate = sc.rho.sup_rate()
    rho0 = float(sc.rho.value(0.0))
    base0 = _base_of_Y(d)(d.Y(rho0))
    q_fixed = d.scenario.design.q

    def guarantee(q_min: float, rdm_per_q: float) -> dict:
        if not d.corners or (q_min == 0.0 and varrho == 0.0):
            # a single design point or identical Y: no rate restriction (Corollary 1)
            q = q_fixed or 0.0
            return {"q": q, "rho_dot_max": math.inf, "guaranteed": True,
                    "bound": base0 / (1 - q), "reason": ""}
        q = q_fixed if q_fixed is not None else q_min
        ok = q < 1 and q_min <= q * (1 + 1e-12)
        reason = "" if ok else (
            f"sup|rho_dot| = {rate:.4g} needs q = {q_min:.4g}" + (" >= 1" if q_min >= 1 else
                                                                   f" > chosen q = {q:.4g}"))
        return {"q": q, "rho_dot_max": rdm_per_q * q, "guaranteed": bool(ok),
                "bound": base0 / (1 - q) if ok else None, "reason": reason}

    # largest sup|rho_dot| per unit q: eta/varrho (eq. condition TH3); pointwise, rho(t)
    # run k times faster scales q_pointwise by k
    unif_rdm = eta / varrho if varrho > 0 else math.inf
    point_rdm = rate / q_point if q_point > 0 else unif_rdm
    corr = guarantee(rate * varrho / eta, unif_rdm)
    point = guarantee(q_point, point_rdm)
    paper = guarantee(rate * varrho_paper / eta,
                      eta / varrho_paper if varrho_paper > 0 else math.inf)
    cond = d.scenario.design.rate_condition
    sel = point if cond == "pointwise" else corr
    ups = interpolation_check(d) if check else {"max_eig": None, "worst": None, "points": 0}
    return {
        "eta": eta, "varrho": varrho, "varrho_paper_formula": varrho_paper,
        "windows": per_window, "sup_rho_dot": rate, "rate_condition": cond,
        "rho_dot_limit": point_rdm if cond == "pointwise" else unif_rdm,
        "q": sel["q"], "rho_dot_max": sel["rho_dot_max"], "guaranteed": sel["guaranteed"],
        "bound": sel["bound"], "reason": sel["reason"],
        "q_uniform": corr["q"], "bound_uniform": corr["bound"],
        "guaranteed_uniform": corr["guaranteed"], "rho_dot_max_uniform": corr["rho_dot_max"],
        "rho_dot_limit_uniform": unif_rdm,
        "q_pointwise": point["q"], "bound_pointwise": point["bound"],
        "guaranteed_pointwise": point["guaranteed"],
        "q_paper_formula": paper["q"], "rho_dot_max_paper_formula": paper["rho_dot_max"],
        "guaranteed_paper_formula": paper["guaranteed"],
        "bound_paper_formula": paper["bound"],
        "rho0": rho0, "bound_thm1_at_rho0": base0,
        "upsilon_max_eig": ups["max_eig"], "upsilon_worst": ups["worst"],
        "upsilon_points": ups["points"],
        "verified": bool(sel["guaranteed"] and ups["max_eig"] is not None
                         and ups["max_eig"] < 0),
    }


def interpolation_check(d: Design, max_evals: int = 40000) -> dict:
    """Max over a rho grid and all i of lambda_max(Upsilon_i(rho, x_rho)) with A(rho).

    The interpolated schedule must satisfy the reduced LMIs (LMI Dircted uncertain) at
    every rho in Gamma (Lemma 1 with eq. designpoints); this checks it independently of
    the argument, on every design and corner point and a uniform grid, every follower at
    every grid point (a group of followers of the same block structure at a time).
    """
    sc = d.scenario
    per = max(15, min(401, max_evals // max(sc.N, 1)))
    grid = set(np.linspace(sc.gamma[0], sc.gamma[1], per).tolist())
    grid.update(d.points)
    for lo, hi in d.corners:
        grid.update(np.linspace(lo, hi, 9).tolist())
    worst, where = -np.inf, (None, None)
    for r in sorted(grid):
        # Upsilon_i of every follower at once (lpv_core.lmi.pi_max_eigs: NaN counts as +inf)
        e = pi_max_eigs(d.lmi, d.interp.x(r), sc.A(r), 0.0, reduced=True)
        k = int(np.argmax(e))  # the first follower attaining the largest eigenvalue
        if e[k] > worst:
            worst, where = float(e[k]), (r, k + 1)
    return {"max_eig": worst, "worst": {"rho": where[0], "node": where[1]},
            "points": len(grid)}

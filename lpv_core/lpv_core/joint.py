# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``design.objective: theorem2``: the design points solved together for Theorem 2's bound.

The per-point design (``design.objective: bound``) solves the LMIs of Theorem 1 at every
design point for that point's own bound (eq. cost function TH1), so neighbouring Y_s
differ as they like and Theorem 2's q, which grows with ||d Y_rho^-1 / d rho||, pays for
it.  Here the design points are one conic problem (docs/theorem2-design.md):

    minimise   sum_s w_s lambda_hat/sigma^2 trace(S_s)          (eq. cost function TH2)
    subject to Pi_i(x_s; A(rho_s), beta_s) <= -margin I          (eq. LMI Dircted), all i, s
               [[S_s, L'], [L, Y_s]] >= 0                        (epigraph, errata 4)
               -delta_s I <= Y_s - Y_{s+1} <= delta_s I          (the rate handle)
               Y_s >= y I

with w_s = 1 for the design point holding rho(0) (split gamma, 1 - gamma if rho(0) lies in
a window, eq. definitionY) and a small weight elsewhere.  By Lemma 1's interpolation
Y_gamma = gamma Y_s + (1 - gamma) Y_{s+1} (eq. definitionY), on window s

    d Y_rho^-1 / d rho = Y_gamma^-1 (Y_s - Y_{s+1}) Y_gamma^-1 / w_s,   Y_gamma >= y I,

so ||d Y^-1/d rho|| <= delta_s / (y^2 w_s) (eq. Smooth 2 with errata 5): delta_s bounds the
varrho of eq. (condition TH3) a priori.  ``delta_s = 0`` (equalities) is a common Y with
scheduled multipliers: q = 0.

The handle is searched along one scalar, delta_s = tau * delta_hat_s, with delta_hat_s
scaled on the per-point design so that window s's q would be about tau
(:func:`handle_scales`); every candidate's certificate is computed exactly as for any
design (:func:`lpv_core.design.theorem2_certificate`, after the corners are placed), and
the schedule carries the smallest certified bound among the candidates and the per-point
design it starts from, so it is never worse than that design.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize_scalar

from .acceptance import PI_FRACTION, lmi_certified
from .lmi import LMIData
from .progress import logger
from .schedule import Interpolation
from .solver import (
    MARGIN_EXTRA,
    STALL_RETRIES,
    PointSolution,
    _gap_tolerance,
    _svec_index,
    _sym_basis,
    initial_error_gram,
    template_cache,
    verify_point,
)

__all__ = ["JointSDP", "JointSteps", "handle_scales", "handle_varrho_bound", "joint_search",
           "first_order_test",
           "TAU_PROBE", "Y_FLOOR", "OTHER_WEIGHT", "MARGIN_EXTRA"]

_log = logger("design")

#: The first tau > 0 tried beside tau = 0: if neither it nor the per-point design beats the
#: common Y, the search stops there (two joint solves, run side by side).
TAU_PROBE = 0.01
#: The floor y of Y_s >= y I, as a fraction of the smallest lambda_min(Y_s) of the
#: per-point design (keeps the a priori bound finite; not active in practice).
Y_FLOOR = 0.5
#: Objective weight of the design points that do not hold rho(0) (keeps them well posed).
OTHER_WEIGHT = 1e-3
# MARGIN_EXTRA (lpv_core.solver): the joint SDP asks Pi_i <= -(1 + MARGIN_EXTRA) margin I,
# so that the solver's residual (a few 1e-8 on small problems, 1e-7 seen) leaves every
# verified Pi_i <= -margin I; a joint point is kept by the proof's own test
# (lpv_core.proof.lmi_certified, Pi_i <= -margin/2), as a per-point one is.
#: Objective evaluations of the bounded scalar search over tau in (0, 1] when it runs.
SEARCH_EVALS = 8


@dataclass
class JointSolution:
    """One solve of :class:`JointSDP`: status, decision vectors x_s, timings."""

    status: str
    xs: list[np.ndarray]
    seconds: float
    solve_seconds: float
    iterations: int
    objective: float = math.nan
    eq_duals: list[np.ndarray] | None = None


class JointSDP:
    """The LMIs of Theorem 1 at all design points as one Clarabel problem, with the handle.

    The blocks are the per-point SDP template of :mod:`lpv_core.solver` (compiled once per
    scenario, shared with the per-point design), stacked block-diagonally; the coupling is
    the rate handle on the Y entries.  Only the right-hand side depends on delta, so the
    constraint matrix is assembled once and every delta costs one Clarabel solve.

    Parameters
    ----------
    data : LMIData
    W : ndarray
        Gram matrix of the initial errors (:func:`lpv_core.solver.initial_error_gram`).
    margin : float
        Strictness margin of eq. (LMI Dircted), as in the per-point design.
    A_points : list of ndarray
        A(rho_s) at the design points.
    betas : list of float
        beta_s of eq. (designpoints).
    weights : sequence of float
        Objective weight w_s of each design point's Theorem 1 bound.
    y_floor : float
        y of Y_s >= y I.
    """

    def __init__(self, data: LMIData, W: np.ndarray, margin: float, A_points: list,
                 betas: list[float], weights: Any, y_floor: float) -> None:
        t0 = time.perf_counter()
        tpl, self.t_template = template_cache(data).get(data, W, margin, A_points)
        self.tpl, self.layout = tpl, data.layout
        M, nv, n = len(A_points), tpl.nvar, data.layout.n
        self.M, self.nv, self.n = M, nv, n
        self.y_floor = float(y_floor)
        blocks = sp.block_diag([tpl.matrices(A, b) for A, b in zip(A_points, betas)],
                               format="csc")
        ri, ci, scale = _svec_index(n)
        self._svec_I = np.where(ri == ci, 1.0, 0.0)  # svec(I)
        F = np.stack([E[ri, ci] * scale for E in _sym_basis(n)])  # svec of each Y basis
        nY, ln = F.shape

        def cone_rows(terms: list[tuple[int, float]]) -> sp.csc_matrix:
            # const + sum sign * Y_s >= 0 as A z + s = b: A = -sign svec(E_k) on Y_s's entries
            rows, cols, vals = [], [], []
            for s, sign in terms:
                k, r = np.nonzero(F)
                rows.append(r)
                cols.append(s * nv + k)
                vals.append(-sign * F[k, r])
            return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                         np.concatenate(cols))),
                                 shape=(ln, M * nv))

        box, eq = [], []
        for s in range(M - 1):
            # the rate handle -delta_s I <= Y_s - Y_{s+1} <= delta_s I (docs/theorem2-design.md)
            box.append(cone_rows([(s, -1.0), (s + 1, 1.0)]))  # delta I - (Y_s - Y_{s+1})
            box.append(cone_rows([(s, 1.0), (s + 1, -1.0)]))  # delta I + (Y_s - Y_{s+1})
            k = np.arange(nY)  # Y_s - Y_{s+1} = 0 entry by entry (delta = 0)
            eq.append(sp.csc_matrix((np.r_[np.ones(nY), -np.ones(nY)],
                                     (np.r_[k, k], np.r_[s * nv + k, (s + 1) * nv + k])),
                                    shape=(nY, M * nv)))
        # Y_s - y I >= 0, so Y_gamma >= y I on every window (eq. definitionY)
        floor = [cone_rows([(s, 1.0)]) for s in range(M)]
        self._A_box = sp.vstack([blocks, *box, *floor]).tocsc()
        self._A_eq = sp.vstack([blocks, *eq, *floor]).tocsc()
        b_block = tpl.rhs(MARGIN_EXTRA * margin)  # the -Pi_i - 2 margin I blocks
        self._b_blocks = np.concatenate([b_block] * M)
        self._ln, self._nY = ln, nY
        w = np.asarray(weights, dtype=float)
        self.q = np.concatenate([w[s] * tpl.q for s in range(M)])
        self.t_build = time.perf_counter() - t0

    def _cones(self, equal: bool) -> list:
        import clarabel

        cones = []
        for _ in range(self.M):
            if self.tpl.neq:
                cones.append(clarabel.ZeroConeT(self.tpl.neq))
            cones += [clarabel.PSDTriangleConeT(s_) for s_ in self.tpl.sizes]
        if self.M > 1:
            if equal:
                cones.append(clarabel.ZeroConeT(self._nY * (self.M - 1)))
            else:
                cones += [clarabel.PSDTriangleConeT(self.n)] * (2 * (self.M - 1))
        cones += [clarabel.PSDTriangleConeT(self.n)] * self.M
        return cones

    def solve(self, delta: np.ndarray | None, overrides: dict | None = None) -> JointSolution:
        """Solve with the handle delta_s (None or all zero: Y_s - Y_{s+1} = 0 exactly).

        ``overrides``: Clarabel settings to change (:data:`lpv_core.solver.STALL_RETRIES`).
        """
        import clarabel

        t0 = time.perf_counter()
        equal = delta is None or not np.any(np.asarray(delta) > 0)
        floor = np.tile(-self.y_floor * self._svec_I, self.M)  # const -y I
        if equal:
            A = self._A_eq
            b = np.concatenate([self._b_blocks, np.zeros(self._nY * (self.M - 1)), floor])
        else:
            A = self._A_box
            box = [d * self._svec_I for d in np.asarray(delta, dtype=float) for _ in (0, 1)]
            b = np.concatenate([self._b_blocks, *box, floor])  # const delta_s I
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = _gap_tolerance(
            self.M * len(self.tpl.sizes))
        for key, value in (overrides or {}).items():  # solver.STALL_RETRIES
            setattr(settings, key, value)
        n_var = self.M * self.nv
        solver = clarabel.DefaultSolver(sp.csc_matrix((n_var, n_var)), self.q, A, b,
                                        self._cones(equal), settings)
        sol = solver.solve()
        z = np.asarray(sol.x)
        size = self.layout.size
        xs = [z[s * self.nv: s * self.nv + size].copy() for s in range(self.M)]
        eq_duals = None
        if equal:  # one Y to rounding: make it one Y exactly (q = 0, Corollary 1's case)
            ybar = np.mean([x[: self._nY] for x in xs], axis=0)
            for x in xs:
                x[: self._nY] = ybar
        if equal and self.M > 1:
            zd = np.asarray(sol.z)[self._b_blocks.size: self._b_blocks.size
                                   + self._nY * (self.M - 1)]
            eq_duals = [zd[s * self._nY: (s + 1) * self._nY].copy() for s in range(self.M - 1)]
        return JointSolution(status=str(sol.status), xs=xs, seconds=time.perf_counter() - t0,
                             solve_seconds=float(sol.solve_time), iterations=int(sol.iterations),
                             objective=float(sol.obj_val), eq_duals=eq_duals)


def handle_scales(Ys: list[np.ndarray], cert: dict, condition: str) -> np.ndarray:
    """delta_hat_s: the handle of window s at which its q would be about 1.

    q_s of the per-point design (``cert['windows']``; pointwise: its ``q_pointwise``,
    uniform: sup|rho_dot| varrho_s / eta, eq. condition TH3) is about proportional to
    ||Y_s - Y_{s+1}||_2, so delta_hat_s = ||Y_s - Y_{s+1}||_2 / q_s; with delta_s =
    tau delta_hat_s every window's q is about tau (one scalar equalises the windows).
    A window that costs no q (rho(t) never crosses it) keeps ||Y_s - Y_{s+1}||_2.
    """
    out = []
    for s, win in enumerate(cert["windows"]):
        dn = float(np.linalg.norm(Ys[s] - Ys[s + 1], 2))
        if condition == "uniform":
            qs = cert["sup_rho_dot"] * win["varrho"] / cert["eta"] if cert["eta"] > 0 else 0.0
        else:
            qs = win["q_pointwise"]
        out.append(dn / qs if qs > 1e-12 else dn)  # q_s proportional to the handle, eq. (Smooth 2)
    return np.asarray(out)


def handle_varrho_bound(delta: np.ndarray, y: float, widths: list[float]) -> float:
    """A priori bound on varrho: max_s delta_s / (y^2 w_s) (eq. Smooth 2, errata 5).

    From Y_gamma >= y I and -delta_s I <= Y_s - Y_{s+1} <= delta_s I:
    ||Y_gamma^-1 (Y_s - Y_{s+1}) Y_gamma^-1|| <= ||Y_gamma^-1||^2 delta_s <= delta_s / y^2,
    divided by the window width w_s = bar rho_s - underline rho_{s+1} (d gamma / d rho).
    """
    if len(widths) == 0:
        return 0.0
    return float(max(d / (y * y * w) for d, w in zip(delta, widths)))


@dataclass(frozen=True)
class JointSteps:
    """What the search needs of the design (handed in by :func:`lpv_core.design.synthesize`).

    Attributes
    ----------
    certificate : callable
        ``certificate(design, check=False) -> dict`` (Theorem 2, no Upsilon grid).
    place_corners : callable
        ``place_corners(design) -> design``: the corners as ``design.corners`` says.
    """

    certificate: Callable[..., dict]
    place_corners: Callable[[Any], Any]


def _summary(cert: dict) -> dict:
    return {k: cert.get(k) for k in ("q", "bound", "guaranteed", "q_pointwise",
                                     "bound_pointwise", "q_uniform", "bound_uniform",
                                     "rho_dot_max", "varrho", "eta")}


def _value(bound: float | None) -> float:
    return math.inf if bound is None or not math.isfinite(bound) else float(bound)


def _dual_matrix(z: np.ndarray, n: int) -> np.ndarray:
    """Lambda with dp*/dD = Lambda for the equalities Y_s - Y_{s+1} = D (upper-triangle rows).

    Clarabel's optimal value moves as -z' db, and row k carries D_ab (a <= b) once, so
    Lambda_aa = -z_k and Lambda_ab = Lambda_ba = -z_k / 2.
    """
    Lam = np.zeros((n, n))
    Lam[np.triu_indices(n)] = -z
    return 0.5 * (Lam + Lam.T)  # the diagonal doubled and halved, off-diagonals halved


def _with_Y(d: Any, Ys: list[np.ndarray]) -> Any:
    """``d`` with the Y entries of every decision vector replaced (multipliers kept)."""
    L = d.lmi.layout
    iu = np.triu_indices(L.n)
    sols = []
    for sol, Y in zip(d.solutions, Ys):
        x = sol.x.copy()
        x[: L.nY] = Y[iu]
        sols.append(replace(sol, x=x, Y=Y))
    fixed = [tuple(cp) for cp in d.corner_choice.get("fixed_corners", d.corners)]
    return replace(d, solutions=sols, corners=list(fixed), certificate={}, corner_choice={},
                   interp=Interpolation(d.points, list(fixed), [s_.x for s_ in sols]))


def first_order_test(d0: Any, lams: list[np.ndarray], p0: float, scales: np.ndarray,
                     steps: JointSteps) -> dict:
    """Estimate d ln(bound)/d tau at tau = 0+ along delta = tau delta_hat (common-Y solve).

    The bound of eq. (cost function TH2) is base0 / (1 - q), so at tau = 0 (q = 0)
    d ln(bound)/d tau = d ln(base0)/d tau + dq/d tau.

    * d p*/d delta_s = -||Lambda_s||_* (nuclear norm): the best first-order gain of the
      objective over -delta_s I <= D_s <= delta_s I, attained at D_s = -delta_s sign(Lambda_s),
      with Lambda_s the multiplier of Y_s - Y_{s+1} = 0 (:func:`_dual_matrix`).
    * dq/d tau: the exact certificate of the common Y moved by those D_s, scaled down to
      first order (q is homogeneous of degree 1 in the D_s as they vanish, eq. Smooth 2).

    Non-negative: no small scheduling of Y lowers the bound (to first order); the search
    then stops at the common Y unless the per-point design is better.
    """
    # d p*/d tau = -sum_s delta_hat_s ||Lambda_s||_* (nuclear norm: the best <Lambda_s, D_s>)
    dp = -float(sum(sc_ * np.abs(np.linalg.eigvalsh(Lm)).sum()
                    for sc_, Lm in zip(scales, lams)))
    Y0 = d0.solutions[0].Y
    dirs = []
    for sc_, Lm in zip(scales, lams):
        w, U = np.linalg.eigh(Lm)
        dirs.append(-sc_ * (U * np.sign(w)) @ U.T)  # D_s = -delta_s sign(Lambda_s) per unit tau
    big = max([float(np.linalg.norm(Dd, 2)) for Dd in dirs] + [1e-300])
    eps = 1e-4 * float(np.linalg.eigvalsh(Y0).min()) / big
    Ys = [Y0]
    for Dd in dirs:
        Ys.append(Ys[-1] - eps * Dd)  # Y_s - Y_{s+1} = eps D_s
    shift = Ys[len(Ys) // 2] - Y0
    Ys = [Y - shift for Y in Ys]
    pert = steps.place_corners(_with_Y(d0, Ys))
    q = steps.certificate(pert, check=False)["q"]
    dq = float(q) / eps if q is not None and math.isfinite(q) else math.inf
    # bound = base0 / (1 - q), eq. (cost function TH2): at q = 0 the log-slopes add
    return {"dlnp_dtau": dp / p0 if p0 > 0 else 0.0, "dq_dtau": dq,
            "dlnbound_dtau": (dp / p0 if p0 > 0 else 0.0) + dq}


def _joint_point_solutions(res: JointSolution, tau: float, delta: np.ndarray, d_pp: Any,
                           data: LMIData, A_points: list, W: np.ndarray
                           ) -> tuple[dict, list[PointSolution]]:
    """A joint solve's candidate record and its points, each certified (all M or fewer)."""
    sc, M = d_pp.scenario, len(d_pp.points)
    c = {"tau": tau, "delta": delta.tolist(), "status": res.status, "feasible": False,
         "solve_seconds": res.solve_seconds, "iterations": res.iterations}
    sols: list[PointSolution] = []
    if res.status not in ("Solved", "AlmostSolved"):
        return c, sols
    for r, b, x, A in zip(d_pp.points, d_pp.beta, res.xs, A_points):
        worst, node, ari, gap = verify_point(data, x, A, b)
        Y = data.layout.Y(x)
        if not lmi_certified(worst, ari, float(np.linalg.eigvalsh(Y).min()),
                             sc.design.margin):
            c["note"] = (f"fails verification at rho = {r:.4g}: max eig Pi_{node} = "
                         f"{worst:.3e} (the proof needs <= "
                         f"-{PI_FRACTION * sc.design.margin:g})")
            break
        bound1 = d_pp.graphs.lambda_hat / d_pp.graphs.sigma ** 2 * float(
            np.trace(np.linalg.solve(Y, W)))  # eq. (cost function TH1)
        sols.append(PointSolution(
            rho=r, beta=b, status="optimal (joint)" if res.status == "Solved"
            else "optimal_inaccurate_verified (joint)", x=x, Y=Y, max_eig_pi=worst,
            max_eig_ari=ari, schur_mismatch=gap, bound_thm1=bound1,
            timings={"build": 0.0, "compile": 0.0, "solve": res.solve_seconds / M,
                     "verify": 0.0}, iterations=res.iterations, max_eig_node=node,
            solve_margin=(1.0 + MARGIN_EXTRA) * sc.design.margin))
    return c, sols


def joint_search(d_pp: Any, steps: JointSteps, workers: int = 2,
                 probe: bool | None = None) -> tuple[Any, dict]:
    """Search the rate handle for the smallest certified Theorem 2 bound (module docstring).

    Search: the common Y (tau = 0, equalities), then :func:`first_order_test`; if the bound
    would fall as tau leaves 0, or the per-point design beats the common Y, or the common Y
    is infeasible, a bounded scalar search over log10(tau) in [log10(TAU_PROBE), 0]
    (``SEARCH_EVALS`` solves) with the probe TAU_PROBE first.

    Parameters
    ----------
    d_pp : Design
        The per-point design (corners placed) the search starts from.
    steps : JointSteps
        The certificate and the corner placement of :mod:`lpv_core.design`.
    workers : int
        Joint solves run side by side where two are independent.
    probe : bool, optional
        Always solve the probe tau = TAU_PROBE (True), never (False), or as the search
        says (None).

    Returns
    -------
    (Design, dict)
        The design with the smallest certified bound (the per-point one if no candidate
        beats it) and the search record: candidates, per-point certificate, which one is
        carried.
    """
    t0 = time.perf_counter()
    sc, data = d_pp.scenario, d_pp.lmi
    cond = sc.design.rate_condition
    cert_pp = steps.certificate(d_pp, check=False)
    info: dict = {"rate_condition": cond, "per_point": _summary(cert_pp), "candidates": [],
                  "carried": "per_point", "tau_probe": TAU_PROBE}
    M = len(d_pp.points)
    W = initial_error_gram(sc.initial_errors())
    if M < 2 or not np.any(W):
        info["note"] = ("one design point: nothing to couple" if M < 2 else
                        "all initial errors are zero: the bound is 0 for any Y")
        info["seconds"] = time.perf_counter() - t0
        return d_pp, info
    Ys = [s_.Y for s_ in d_pp.solutions]
    scales = handle_scales(Ys, cert_pp, cond)
    y = Y_FLOOR * min(float(np.linalg.eigvalsh(Y).min()) for Y in Ys)
    rho0 = float(sc.rho.value(0.0))
    s0, g0 = d_pp.interp.weights(rho0)
    weights = np.full(M, OTHER_WEIGHT)
    weights[s0] += g0  # eq. (definitionY) at rho(0): gamma Y_s + (1 - gamma) Y_{s+1}
    if g0 < 1.0:
        weights[s0 + 1] += 1.0 - g0
    A_points = [sc.A(r) for r in d_pp.points]
    sdp = JointSDP(data, W, sc.design.margin, A_points, d_pp.beta, weights, y)
    info.update(delta_hat=scales.tolist(), y_floor=y, weights=weights.tolist(),
                build_seconds=sdp.t_build)
    designs: dict[float, Any] = {}
    cands: dict[float, dict] = {}
    duals: dict = {}

    def evaluate(tau: float) -> dict:
        tau = float(tau)
        if tau in cands:
            return cands[tau]
        t = time.perf_counter()
        delta = tau * scales
        for attempt, overrides in enumerate(({}, *STALL_RETRIES)):
            # a stalled or uncertified solve is tried again with other solver settings (as a
            # design point's, solver.STALL_RETRIES); the certificate decides what is kept
            res = sdp.solve(delta if tau > 0 else None, overrides)
            c, sols = _joint_point_solutions(res, tau, delta, d_pp, data, A_points, W)
            c["attempts"] = attempt + 1
            if len(sols) == M or res.status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
                break
        if len(sols) == M:
            fixed = [tuple(cp) for cp in d_pp.corner_choice.get("fixed_corners",
                                                                 d_pp.corners)]
            d = replace(d_pp, solutions=sols, corners=list(fixed),
                        interp=Interpolation(d_pp.points, list(fixed), [s_.x for s_ in sols]),
                        certificate={}, corner_choice={}, point_search={})
            d = steps.place_corners(d)
            cert = steps.certificate(d, check=False)
            widths = [b_ - a_ for a_, b_ in d.corners]
            c.update(feasible=True, **_summary(cert),
                     max_eig_pi=max(s_.max_eig_pi for s_ in sols),
                     max_dY=max(float(np.linalg.norm(Yd, 2)) for Yd in
                                (sols[s].Y - sols[s + 1].Y for s in range(M - 1))),
                     varrho_handle_bound=handle_varrho_bound(delta, y, widths) if tau > 0
                     else 0.0,
                     bound_thm1_at_rho0=cert["bound_thm1_at_rho0"])
            designs[tau] = d
            if tau == 0.0 and res.eq_duals is not None:
                duals["lams"] = [_dual_matrix(z, data.layout.n) for z in res.eq_duals]
                duals["p0"] = res.objective
        c["seconds"] = time.perf_counter() - t
        cands[tau] = c
        _log.info(f"theorem2 objective: tau = {tau:.4f}: " + (
            f"q = {c['q']:.4f}, "
            + ("no Theorem 2 guarantee" if c["bound"] is None else f"bound = {c['bound']:.4f}")
            if c["feasible"] else f"{res.status} {c.get('note', '')}")
            + f" ({c['seconds']:.2f} s)")
        return c

    if probe:  # both at once
        with ThreadPoolExecutor(max_workers=max(1, min(2, workers))) as pool:
            list(pool.map(evaluate, [0.0, TAU_PROBE]))
    else:
        evaluate(0.0)
    b_pp = _value(cert_pp["bound"])
    b0 = _value(cands[0.0].get("bound"))
    search = probe is not False and (b_pp < b0 or not cands[0.0]["feasible"])
    if 0.0 in designs and duals:
        test = first_order_test(designs[0.0], duals["lams"], duals["p0"], scales, steps)
        info["first_order"] = test
        _log.info(f"theorem2 objective: at the common Y, d ln(base0)/d tau = "
                  f"{test['dlnp_dtau']:.4g}, dq/d tau = {test['dq_dtau']:.4g}: the bound "
                  + ("falls" if test["dlnbound_dtau"] < 0 else "rises") + " as Y_s part")
        search = search or (probe is not False and test["dlnbound_dtau"] < 0)
    if search:
        evaluate(TAU_PROBE)
        lo = math.log10(TAU_PROBE)
        minimize_scalar(lambda u: min(_value(evaluate(10.0 ** u).get("bound")), 1e300),
                        bounds=(lo, 0.0), method="bounded",
                        options={"maxiter": SEARCH_EVALS, "xatol": 0.05})
    info["searched"] = bool(search)
    info["candidates"] = [cands[k] for k in sorted(cands)]
    best = min(designs, key=lambda k: _value(cands[k].get("bound")), default=None)
    chosen = d_pp
    if best is not None:
        info["joint"] = dict(cands[best])
        info["tau"] = best
        if _value(cands[best].get("bound")) < b_pp:
            chosen = designs[best]
            info["carried"] = "joint"
    scheduled = [k for k in designs if k > 0]
    if scheduled:  # the best candidate whose gain does vary with rho
        k = min(scheduled, key=lambda k: _value(cands[k].get("bound")))
        info["best_scheduled_gain"] = {"tau": k, **{key: cands[k].get(key) for key in
                                                    ("q", "bound", "bound_pointwise",
                                                     "bound_uniform", "max_dY")}}
    info["seconds"] = time.perf_counter() - t0
    return chosen, info

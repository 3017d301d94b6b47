# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Solving the LMIs of Theorem 1 at one design point: Clarabel directly, or through cvxpy.

The SDP at a design point rho_s is

    minimise   trace(S)                      (objective ``bound``, errata 4)
    subject to Pi_i(x; A(rho_s), beta_s) <= -margin I,   i = 1..N   (eq. LMI Dircted)
               Y >= margin I
               [[S, L'], [L, Y]] >= 0,  L L' = sum_i e_i(0) e_i(0)'

so that trace(S) >= sum_i e_i(0)' Y^{-1} e_i(0) and lambda_hat/sigma^2 * trace(S) is the
bound of eq. (cost function TH1).  With objective ``feasibility`` the last block and the
objective are dropped.

Two backends share the coefficients of :func:`lmi.affine_coefficients` (computed for
all nodes at once by :func:`lmi.affine_all`, the same floats):

* ``clarabel`` (default): the conic data (A x + s = b, s in K) is built directly with
  numpy/scipy and handed to Clarabel; no modelling layer, so the overhead above
  Clarabel's own solve time is the coefficient extraction and the sparse assembly.
* ``cvxpy``: the same LMIs written with cvxpy (symmetric by construction) and solved
  by Clarabel through cvxpy; the reference the tests compare against.

Every returned point is verified independently in float64 (:func:`verify_point`) and
kept only if it passes the proof's own test (:func:`lpv_core.proof.lmi_certified`,
Pi_i <= -margin/2): the solver's residual can leave a point asked for Pi_i <= -margin
I at max eig -3e-8 (tests/test_synth_proof.py), which the proof a schedule carries
would refuse.  Decision: such a point is solved once more asking
(1 + MARGIN_EXTRA) margin, as the joint SDP always does (:mod:`lpv_core.joint`); if that
point is still short of the proof's margin the design point is infeasible, in one line.
Asking the larger margin only on a retry keeps every other design (and its bound) as it
was.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .acceptance import PI_FRACTION, lmi_certified
from .errors import InfeasibleError
from .lmi import (
    LMIData,
    affine_all,
    ari_stack,
    pi_matrices,
    pi_max_eigs,
    schur_complement,
)

__all__ = ["PointSolution", "TemplateCache", "template_cache", "solve_point", "verify_point",
           "initial_error_gram", "MARGIN_EXTRA"]

_SQRT2 = np.sqrt(2.0)
#: A point short of the proof's margin is solved again asking Pi_i <= -(1 + MARGIN_EXTRA)
#: margin I (and the joint SDP always asks that): the solver's residual (a few 1e-8 on
#: small problems, ~1e-6 seen near the feasibility edge) then leaves Pi_i <= -margin/2.
MARGIN_EXTRA = 1.0

#: Clarabel settings tried, in order, when a design point's solve stalls
#: (InsufficientProgress, MaxIterations, ...): without equilibration, then with shorter
#: steps. Measured on tests/data/ring6_random.yaml at rho = -1, where the default stalls
#: after 15 iterations on some hosts: both reach Solved / AlmostSolved.
STALL_RETRIES: tuple[dict, ...] = ({"equilibrate_enable": False},
                                   {"max_step_fraction": 0.9})


@dataclass
class PointSolution:
    """A verified solution of the LMIs (LMI Dircted) at one design point."""

    rho: float
    beta: float
    status: str
    x: np.ndarray
    Y: np.ndarray
    max_eig_pi: float
    max_eig_ari: float
    schur_mismatch: float
    bound_thm1: float
    timings: dict = field(default_factory=dict)
    iterations: int = 0
    max_eig_node: int = 0
    #: The margin the kept point was solved with (the design's, or more on a retry).
    solve_margin: float = float("nan")

    def to_report(self) -> dict:
        """The per-design-point entry of report.json."""
        return {
            "rho": self.rho, "beta": self.beta, "status": self.status,
            "max_eig_pi": self.max_eig_pi, "max_eig_pi_node": self.max_eig_node,
            "max_eig_ari": self.max_eig_ari, "schur_mismatch": self.schur_mismatch,
            "bound_thm1": self.bound_thm1, "iterations": self.iterations,
            "solve_margin": self.solve_margin, "Y": self.Y.tolist(), "timings": self.timings,
        }


def initial_error_gram(e0: np.ndarray) -> np.ndarray:
    """W = sum_i e_i(0) e_i(0)', so that sum_i e_i(0)' Y^{-1} e_i(0) = trace(Y^{-1} W)."""
    return e0.T @ e0


def _gram_factor(W: np.ndarray) -> np.ndarray:
    """L (n x r, full column rank) with L L' = W.

    Rank-revealing, so that the epigraph [[S, L'], [L, Y]] >= 0 has no degenerate
    direction: with all initial velocities zero (a common case) W has rank 1, and a full
    n x n S would be pushed to a singular boundary, costing the solver its accuracy.
    """
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    keep = w > 1e-12 * max(w.max(), 1e-300)
    return V[:, keep] * np.sqrt(w[keep])


def _svec_index(s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clarabel's PSD-triangle order: upper triangle by columns, off-diagonals times sqrt 2."""
    r, c = np.tril_indices(s)
    rows, cols = c, r  # (i, j) with i <= j, ordered by column j then row i
    scale = np.where(rows == cols, 1.0, _SQRT2)
    return rows, cols, scale


def _sym_basis(n: int) -> list[np.ndarray]:
    """Basis of symmetric n x n matrices matching VarLayout.Y (upper triangle, row by row)."""
    out = []
    for a, b in zip(*np.triu_indices(n)):
        E = np.zeros((n, n))
        E[a, b] = E[b, a] = 1.0
        out.append(E)
    return out


class _ConeBuilder:
    """Accumulates A x + s = b rows for a list of PSD-triangle cones."""

    def __init__(self, nvar: int) -> None:
        self.nvar = nvar
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.b: list[np.ndarray] = []
        self.sizes: list[int] = []
        self.m = 0
        self._idx: dict[int, tuple] = {}

    def add_psd(self, const: np.ndarray, var_idx: list[int], coeffs: list[np.ndarray]) -> None:
        """Constrain const + sum_k x[var_idx[k]] coeffs[k] >= 0 (PSD)."""
        s = const.shape[0]
        if s not in self._idx:
            self._idx[s] = _svec_index(s)
        ri, ci, scale = self._idx[s]
        # s_cone = svec(const + sum x_k F_k) = b - A x  =>  b = svec(const), A = -svec(F_k)
        self.b.append(const[ri, ci] * scale)
        if var_idx:
            F = np.stack(coeffs)[:, ri, ci] * scale  # (nk, len)
            k, r = np.nonzero(np.abs(F) > 0)
            self.rows.append(self.m + r)
            self.cols.append(np.asarray(var_idx)[k])
            self.vals.append(-F[k, r])
        self.sizes.append(s)
        self.m += ri.size

    def matrices(self) -> tuple[sp.csc_matrix, np.ndarray]:
        rows = np.concatenate(self.rows) if self.rows else np.zeros(0, int)
        cols = np.concatenate(self.cols) if self.cols else np.zeros(0, int)
        vals = np.concatenate(self.vals) if self.vals else np.zeros(0)
        A = sp.csc_matrix((vals, (rows, cols)), shape=(self.m, self.nvar))
        return A, np.concatenate(self.b)


def _problem_terms(data: LMIData, A_rho: np.ndarray, beta: float, margin: float,
                   reduced: bool = False) -> list[tuple[np.ndarray, list[int], list[np.ndarray]]]:
    """Model build: the affine coefficients of every -Pi_i - margin I (a PSD block each)."""
    terms = []
    affine = affine_all(data, A_rho, beta, reduced)
    for i in range(1, data.gd.N + 1):
        M0, idx, coeffs = affine[i]
        terms.append((-M0 - margin * np.eye(M0.shape[0]), idx, [-F for F in coeffs]))
    return terms


def _gap_tolerance(n_cones: int) -> float:
    """Clarabel duality-gap tolerance: 1e-8, or 5e-9 per PSD cone when larger.

    The complementarity s'z sums one rounding error per cone, so with many cones the gap
    cannot reach 1e-8 in double precision and Clarabel would stop at AlmostSolved on a
    feasible point (bench/RESULTS.md).  Tying the gap tolerance to the cone count keeps
    1e-8 for the paper's example (22 cones) and asks 5e-6 at N = 1000; feasibility
    tolerances stay at 1e-8, and the certificate never rests on the solver: every point is
    re-verified in float64 (:func:`verify_point`).
    """
    return max(1e-8, 5e-9 * n_cones)


class ConicTemplate:
    """The SDP of Theorem 1 in Clarabel's form (A x + s = b, s in K), compiled once.

    Only Z_i depends on the design point: through A(rho) (the coefficients of the Y
    entries, A E_k + E_k A') and through beta^2 (the coefficient of 1/pi_i).  So the
    constraint matrix is A_0 + sum_ab A(rho)_ab G_ab + beta^2 G_beta with every piece
    assembled once per scenario; a design point costs a few sparse additions.

    Shared variables (the entries of Y and the leader multipliers 1/mu_0k, which enter
    every Pi_i) are *lifted*: each cone uses its own copy, tied to the shared variable by
    an equality, so that the KKT system has no dense columns (bench/RESULTS.md).
    """

    def __init__(self, data: LMIData, W: np.ndarray | None, margin: float,
                 A_ref: np.ndarray, free: set, t_slack: bool = False, lift: bool = True) -> None:
        L = data.layout
        n = L.n
        self.A_ref = np.array(A_ref, dtype=float)
        self.free = set(free)
        self.layout = L
        basis = _sym_basis(n)
        Lw = _gram_factor(W) if W is not None else None
        r = Lw.shape[1] if Lw is not None else 0
        basis_S = _sym_basis(r) if r else []
        self.nS = len(basis_S)
        self.t_index = L.size + self.nS if t_slack else None
        base = L.size + self.nS + (1 if t_slack else 0)
        N = data.gd.N
        self.nodes = N  # the first N PSD cones are the -Pi_i - margin I blocks
        shared = list(range(L.nY)) + sorted(L.b0.values())
        lift = lift and N > 1
        nvar = base + (len(shared) * N if lift else 0)
        self.nvar = nvar
        cb = _ConeBuilder(nvar)
        dcb = {ab: _ConeBuilder(nvar) for ab in sorted(self.free)}
        bcb = _ConeBuilder(nvar)
        eq: tuple[list, list, list] = ([], [], [])
        affine = affine_all(data, self.A_ref, 0.0)  # every Pi_i's coefficients, batched
        for k, i in enumerate(range(1, N + 1)):
            loc = self._lift(k, base, shared, eq) if lift else {}
            self._node_cones(data, i, affine[i], loc, margin, t_slack, basis, cb, dcb, bcb)
        if Lw is None or not lift:
            cb.add_psd(-margin * np.eye(n), list(range(L.nY)), basis)  # Y >= margin I
        q = self._epigraph(cb, Lw, basis, basis_S) if Lw is not None else np.zeros(nvar)
        # minimise the bound itself, lambda_hat/sigma^2 trace(S) (eq. cost function TH1):
        # scaled like the dual's constants, it takes Clarabel fewer iterations than trace(S)
        q *= data.gd.lambda_hat / data.gd.sigma ** 2
        if t_slack:
            q[:] = 0.0
            q[self.t_index] = 1.0
        self._assemble(cb, dcb, bcb, eq, t_slack, q)

    def _lift(self, k: int, base: int, shared: list, eq: tuple[list, list, list]) -> dict:
        """Per-cone copies of the shared variables of node k, tied by equalities."""
        off = base + k * len(shared)
        rows, cols, vals = eq
        for m, g in enumerate(shared):
            row = len(rows) // 2
            rows += [row, row]
            cols += [off + m, g]
            vals += [1.0, -1.0]
        return {g: off + m for m, g in enumerate(shared)}

    def _node_cones(self, data: LMIData, i: int, affine: tuple, loc: dict, margin: float,
                    t_slack: bool, basis: list, cb: _ConeBuilder, dcb: dict,
                    bcb: _ConeBuilder) -> None:
        """The cone -Pi_i - margin I >= 0 of node i and its A(rho) and beta^2 derivatives.

        ``affine``: Pi_i's :func:`lpv_core.lmi.affine_coefficients` at A_ref, beta = 0.
        """
        L, n = self.layout, self.layout.n
        M0, idx, coeffs = affine
        size = M0.shape[0]
        const = -M0 - margin * np.eye(size)
        coeffs = [-F for F in coeffs]
        cols = [loc.get(j, j) for j in idx]
        if t_slack:  # -Pi_i - margin I + t I >= 0  (diagnosis: minimise t)
            cols = cols + [self.t_index]
            coeffs = coeffs + [np.eye(size)]
        cb.add_psd(const, cols, coeffs)
        # d/dA_ab of -Z_i's Y terms: -(e_a e_b' E_k + E_k e_b e_a') for Y entry k
        for (a, b), builder in dcb.items():
            Eab = np.zeros((n, n))
            Eab[a, b] = 1.0
            dcoeffs = []
            for E in basis:
                F = np.zeros((size, size))
                F[:n, :n] = -(Eab @ E + E @ Eab.T)
                dcoeffs.append(F)
            builder.add_psd(np.zeros((size, size)),
                            [loc.get(j, j) for j in range(L.nY)], dcoeffs)
        # d/d(beta^2) of -Z_i: -(1/pi_i) I
        F = np.zeros((size, size))
        F[:n, :n] = -np.eye(n)
        bcb.add_psd(np.zeros((size, size)), [L.c[i]], [F])

    def _epigraph(self, cb: _ConeBuilder, Lw: np.ndarray, basis: list,
                  basis_S: list) -> np.ndarray:
        """[[S, L'], [L, Y]] >= 0, so trace(S) >= trace(Y^-1 W); returns q = d trace(S)."""
        L, n = self.layout, self.layout.n
        r = Lw.shape[1]
        G0 = np.zeros((r + n, r + n))
        G0[r:, :r] = Lw
        G0[:r, r:] = Lw.T
        ecoeffs, eidx = [], []
        for k, E in enumerate(basis_S):
            F = np.zeros((r + n, r + n))
            F[:r, :r] = E
            ecoeffs.append(F)
            eidx.append(L.size + k)
        for k, E in enumerate(basis):
            F = np.zeros((r + n, r + n))
            F[r:, r:] = E
            ecoeffs.append(F)
            eidx.append(k)
        cb.add_psd(G0, eidx, ecoeffs)
        q = np.zeros(self.nvar)
        for k, (a, b) in enumerate(zip(*np.triu_indices(r))):
            if a == b:
                q[L.size + k] = 1.0
        return q

    def _assemble(self, cb: _ConeBuilder, dcb: dict, bcb: _ConeBuilder,
                  eq: tuple[list, list, list], t_slack: bool, q: np.ndarray) -> None:
        """The constraint matrices A0, G_ab, G_beta, A_eq, b and the objective q."""
        nvar = self.nvar
        A0, bvec = cb.matrices()
        m = A0.shape[0]

        def pad(builder: _ConeBuilder) -> sp.csc_matrix:
            M, _ = builder.matrices()
            return sp.vstack([M, sp.csc_matrix((m - M.shape[0], nvar))]).tocsc()

        self.G = {ab: pad(bd) for ab, bd in dcb.items()}
        self.Gbeta = pad(bcb)
        self.sizes = list(cb.sizes)
        extra_rows, extra_b = [], []
        if t_slack:  # keep the diagnosis bounded: t >= -1
            extra_rows.append(sp.csc_matrix(([-1.0], ([0], [self.t_index])), shape=(1, nvar)))
            extra_b.append(np.array([1.0]))
        rows, cols, vals = eq
        self.neq = len(rows) // 2
        self.A0 = A0
        self.b = np.concatenate([np.zeros(self.neq), bvec, *extra_b])
        self.Aeq = sp.csc_matrix((vals, (rows, cols)), shape=(self.neq, nvar))
        self.extra = extra_rows
        self.q = q

    def rhs(self, extra_margin: float = 0.0) -> np.ndarray:
        """The vector b, every node cone asking -Pi_i - (margin + extra_margin) I >= 0.

        The margin enters b only (on the diagonal of the first ``nodes`` cones), so a
        larger margin needs no new template.
        """
        if not extra_margin:
            return self.b
        b = self.b.copy()
        off = self.neq
        for size in self.sizes[:self.nodes]:
            r_, c_, _ = _svec_index(size)
            b[off: off + r_.size] -= extra_margin * (r_ == c_)
            off += r_.size
        return b

    def supports(self, A_rho: np.ndarray) -> bool:
        """True if A(rho) differs from the reference only in the template's free entries."""
        diff = np.argwhere(np.asarray(A_rho) != self.A_ref)
        return all((int(a), int(b)) in self.free for a, b in diff)

    def matrices(self, A_rho: np.ndarray, beta: float) -> sp.csc_matrix:
        """The constraint matrix at a design point (rows: equalities, PSD cones, extras)."""
        M = self.A0 + beta ** 2 * self.Gbeta
        for (a, b), G in self.G.items():
            d = A_rho[a, b] - self.A_ref[a, b]
            if d != 0.0:
                M = M + d * G
        return sp.vstack([self.Aeq, M, *self.extra]).tocsc()

    def solve(self, A_rho: np.ndarray, beta: float, verbose: bool = False,
              extra_margin: float = 0.0,
              overrides: dict | None = None) -> tuple[str, np.ndarray, dict, int]:
        """Solve at a design point: (status, x, timings, iterations).

        ``verbose``: the solver's log; ``extra_margin``: ask Pi_i <= -(margin +
        extra_margin) I (:meth:`rhs`); ``overrides``: Clarabel settings to change
        (:data:`STALL_RETRIES`).
        """
        import clarabel

        t0 = time.perf_counter()
        Amat = self.matrices(A_rho, beta)
        cones = ([clarabel.ZeroConeT(self.neq)] if self.neq else []) + [
            clarabel.PSDTriangleConeT(s_) for s_ in self.sizes]
        if self.extra:
            cones.append(clarabel.NonnegativeConeT(1))
        settings = clarabel.DefaultSettings()
        settings.verbose = bool(verbose)
        tol = _gap_tolerance(len(self.sizes))
        settings.tol_gap_abs = settings.tol_gap_rel = tol
        for key, value in (overrides or {}).items():
            setattr(settings, key, value)
        P = sp.csc_matrix((self.nvar, self.nvar))
        solver = clarabel.DefaultSolver(P, self.q, Amat, self.rhs(extra_margin), cones,
                                        settings)
        t1 = time.perf_counter()
        sol = solver.solve()
        t2 = time.perf_counter()
        timings = {"compile": t1 - t0, "solve": float(sol.solve_time), "solve_wall": t2 - t1,
                   "gap_tol": tol}
        return str(sol.status), np.asarray(sol.x), timings, int(sol.iterations)


class TemplateCache:
    """The compiled SDPs of one :class:`~lpv_core.lmi.LMIData`: one per objective, margin, mode.

    Made and found by :func:`template_cache`.  A template's build time is handed out once,
    with its first use, so that a design counts it once however many points share it.
    """

    def __init__(self) -> None:
        self._templates: dict[tuple, ConicTemplate] = {}
        self._unreported: dict[tuple, float] = {}

    def get(self, data: LMIData, W: np.ndarray | None, margin: float, A_points: list,
            t_slack: bool = False) -> tuple[ConicTemplate, float]:
        """The template serving every A in ``A_points``, and its build seconds not yet counted.

        Entries of A that are equal at all of ``A_points`` are baked into the constant part
        (for the mass-spring-damper only -kbar(rho)/m varies); a cached template is rebuilt
        if asked for an A it cannot serve.
        """
        key = ("t" if t_slack else "p", margin, None if W is None else W.tobytes())
        tpl = self._templates.get(key)
        if tpl is None or not all(tpl.supports(A) for A in A_points):
            A_ref = tpl.A_ref if tpl is not None else np.asarray(A_points[0], dtype=float)
            free = set(tpl.free) if tpl is not None else set()
            for A in A_points:
                free |= {(int(a), int(b)) for a, b in np.argwhere(np.asarray(A) != A_ref)}
            t0 = time.perf_counter()
            tpl = ConicTemplate(data, W, margin, A_ref, free, t_slack=t_slack)
            self._templates[key] = tpl
            self._unreported[key] = time.perf_counter() - t0
        return tpl, self._unreported.pop(key, 0.0)


def template_cache(data: LMIData) -> TemplateCache:
    """The :class:`TemplateCache` of ``data``, made on first use.

    The solver owns the cache; it is kept in the data's ``solver_memo`` so that it lives
    as long as the data and travels with them (a worker process given the data gets the
    templates already compiled).
    """
    cache = data.solver_memo.get("templates")
    if cache is None:  # setdefault: two threads asking at once get the same cache
        cache = data.solver_memo.setdefault("templates", TemplateCache())
    return cache


def _solve_cvxpy(data: LMIData, terms: list, W: np.ndarray | None, margin: float,
                 verbose: bool = False) -> tuple[str, np.ndarray, dict, int]:
    import cvxpy as cp

    L = data.layout
    n = L.n
    t0 = time.perf_counter()
    x = cp.Variable(L.size)
    Y = cp.Variable((n, n), symmetric=True)
    cons = [x[k] == Y[a, b] for k, (a, b) in enumerate(zip(*np.triu_indices(n)))]
    for const, idx, coeffs in terms:
        # -Pi_i - margin I = const + sum_k x_k F_k >= 0 ; symmetrised explicitly
        expr = const + sum(x[k] * F for k, F in zip(idx, coeffs))
        cons.append((expr + expr.T) / 2 >> 0)
    cons.append(Y >> margin * np.eye(n))
    if W is not None:
        Lw = _gram_factor(W)
        S = cp.Variable((Lw.shape[1], Lw.shape[1]), symmetric=True)
        cons.append(cp.bmat([[S, Lw.T], [Lw, Y]]) >> 0)
        objective = cp.Minimize(cp.trace(S))
    else:
        objective = cp.Minimize(0)
    prob = cp.Problem(objective, cons)
    data_, chain, inverse = prob.get_problem_data(cp.CLARABEL)
    t1 = time.perf_counter()
    prob.solve(solver=cp.CLARABEL, verbose=verbose)
    t2 = time.perf_counter()
    stats = prob.solver_stats
    timings = {"compile": t1 - t0, "solve": float(stats.solve_time or 0.0), "solve_wall": t2 - t1}
    status = {"optimal": "Solved", "optimal_inaccurate": "AlmostSolved",
              "infeasible": "PrimalInfeasible"}.get(prob.status, prob.status)
    xv = np.asarray(x.value) if x.value is not None else np.full(L.size, np.nan)
    return status, xv, timings, int(stats.num_iters or 0)


def _top(values: np.ndarray) -> float:
    """The largest of ``values``, +inf if one is NaN (what cannot be checked fails)."""
    return float(np.where(np.isnan(values), np.inf, values).max())


def verify_point(data: LMIData, x: np.ndarray, A_rho: np.ndarray, beta: float,
                 reduced: bool = False) -> tuple[float, int, float, float]:
    """Independent float64 check of a point: max eig of every Pi_i, of every ARI, Schur gap.

    Returns
    -------
    max_eig_pi : float
        Largest eigenvalue over all Pi_i (must be < 0).
    node : int
        The node attaining it.
    max_eig_ari : float
        Largest eigenvalue over the Riccati forms (ARI) of all nodes (must be < 0).
    schur_mismatch : float
        max_i ||Schur(Pi_i) - ARI_i||_2 / max(1, ||ARI_i||_2): the two transcriptions agree.

    Every follower's Pi_i and ARI are built and checked, a group of followers of the same
    block structure at a time (:func:`lpv_core.lmi.pi_matrices`, batched eigenvalues): no
    node is skipped or sampled.  A node whose Pi_i has a non-positive multiplier on its
    diagonal has no ARI (the Schur complement needs D > 0): max_eig_ari is then +inf.
    """
    n = data.layout.n
    top = np.empty(data.gd.N)  # lambda_max(Pi_i), follower i at i - 1
    worst_ari, gap, all_ari = -np.inf, 0.0, True
    for g, M in pi_matrices(data, x, A_rho, beta, reduced):  # every follower, by group
        top[g.nodes - 1] = np.linalg.eigvalsh(M).max(axis=-1)
        ok = np.all(-np.diagonal(M, axis1=1, axis2=2)[:, n:] > 0, axis=1)
        all_ari = all_ari and bool(ok.all())
        if not ok.any():
            continue
        rows = np.nonzero(ok)[0]  # the ARI exists where every multiplier is positive
        ari = ari_stack(data, g.take(rows), x, A_rho, beta, reduced)
        worst_ari = max(worst_ari, _top(np.linalg.eigvalsh(ari).max(axis=-1)))
        sc = schur_complement(M[rows], n)
        gap = max(gap, _top(np.linalg.norm(sc - ari, 2, axis=(1, 2))
                            / np.maximum(1.0, np.linalg.norm(ari, 2, axis=(1, 2)))))
    if not all_ari:
        worst_ari = np.inf
    top = np.where(np.isnan(top), np.inf, top)  # an eigenvalue that is not a number fails
    k = int(np.argmax(top))  # the first follower attaining the largest eigenvalue
    worst, node = float(top[k]), k + 1
    return worst, node, worst_ari, gap


def solve_point(data: LMIData, A_rho: np.ndarray, beta: float, rho: float,
                W: np.ndarray | None, lambda_hat: float, sigma: float, margin: float = 1e-6,
                backend: str = "clarabel", diagnose: bool = True,
                verbose: bool = False) -> PointSolution:
    """Solve and verify the LMIs (LMI Dircted) of Theorem 1 at the design point rho.

    Parameters
    ----------
    data : LMIData
    A_rho : ndarray
        A(rho_s).
    beta : float
        beta_s of eq. (designpoints).
    rho : float
        The design point (for reports and errors).
    W : ndarray or None
        Gram matrix of the initial errors for the ``bound`` objective; None for
        plain feasibility.
    lambda_hat, sigma : float
        Constants of eq. (sigma.lambdahat) for the bound of eq. (cost function TH1).
    margin : float
        Strictness margin: Pi_i <= -margin I and Y >= margin I are asked; a point is kept
        at Pi_i <= -PI_FRACTION margin (the proof's test, :func:`lpv_core.proof.
        lmi_certified`), solved once more with (1 + MARGIN_EXTRA) margin if short of it.
    backend : {'clarabel', 'cvxpy'}
    diagnose : bool
        On infeasibility, find the most violated node and the largest feasible beta.
    verbose : bool
        Let Clarabel print its iteration log.

    Raises
    ------
    InfeasibleError
        Naming the design point, the node whose LMI is most violated and, where cheap,
        the largest beta for which the LMIs are feasible there; also when the point the
        solver gives misses the proof's margin after the retry.
    """
    status, x, timings, iters = _backend_solve(data, A_rho, beta, W, margin, backend,
                                               verbose, 0.0)
    if status not in ("Solved", "AlmostSolved"):
        # Near the edge the interior-point method can stall (InsufficientProgress) on a
        # problem that is feasible: what decides is the certificate, checked in float64
        # below, not the solver's word. Keep the stalled iterate if it certifies, else
        # the min-slack problem's point (feasibility only: its bound is that of its Y);
        # a point that certifies neither way is infeasible as the solver says.
        stalled = status
        status, x = _certified_fallback(data, A_rho, beta, W, margin, x, backend)
        if status is None:
            raise _infeasible(data, A_rho, beta, rho, margin, stalled, diagnose)
    t1 = time.perf_counter()
    x = x[: data.layout.size]
    worst, node, worst_ari, gap = verify_point(data, x, A_rho, beta)
    Y = data.layout.Y(x)
    timings["verify"] = time.perf_counter() - t1
    used = margin
    if worst < 0 and not lmi_certified(worst, worst_ari, float(np.linalg.eigvalsh(Y).min()),
                                       margin):
        # negative definite but short of the proof's margin (the solver's residual): ask
        # for more once, so that the point kept is one the proof accepts (module docstring)
        used = (1.0 + MARGIN_EXTRA) * margin
        st2, x2, tm2, it2 = _backend_solve(data, A_rho, beta, W, margin, backend, verbose,
                                           used - margin)
        for k in ("build", "compile", "solve"):
            timings[k] = timings.get(k, 0.0) + tm2.get(k, 0.0)
        iters += it2
        if st2 in ("Solved", "AlmostSolved"):
            t1 = time.perf_counter()
            x2 = x2[: data.layout.size]
            w2, n2, a2, g2 = verify_point(data, x2, A_rho, beta)
            timings["verify"] += time.perf_counter() - t1
            if w2 < worst:
                status, x, worst, node, worst_ari, gap = st2, x2, w2, n2, a2, g2
                Y = data.layout.Y(x)
    if not lmi_certified(worst, worst_ari, float(np.linalg.eigvalsh(Y).min()), margin):
        # near the feasibility edge the solver may stop on a point that fails the float64
        # check, or passes it short of the proof's margin even when asked for twice the
        # margin: no certificate the schedule's proof would accept, so this design point
        # counts as infeasible
        why = ("fails verification" if worst >= 0 else
               f"misses the proof's margin (Pi_i <= -{PI_FRACTION * margin:g}; asked "
               f"{used:g})")
        raise _infeasible(data, A_rho, beta, rho, margin,
                          f"{status}, but its point {why}: max eig Pi_{node} = {worst:.3e}",
                          diagnose)
    if W is not None:
        bound = lambda_hat / sigma ** 2 * float(np.trace(np.linalg.solve(Y, W)))
    else:
        bound = float("nan")
    kept = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate_verified",
            "Stalled": "stalled_verified", "MinSlack": "min_slack_verified"}
    return PointSolution(rho=rho, beta=beta, status=kept.get(status, f"{status}_verified"),
                         x=x, Y=Y, max_eig_pi=worst,
                         max_eig_ari=worst_ari, schur_mismatch=gap, bound_thm1=bound,
                         timings=timings, iterations=iters, max_eig_node=node,
                         solve_margin=used)


def _backend_solve(data: LMIData, A_rho: np.ndarray, beta: float, W: np.ndarray | None,
                   margin: float, backend: str, verbose: bool,
                   extra: float) -> tuple[str, np.ndarray, dict, int]:
    """One solve asking Pi_i <= -(margin + extra) I: (status, x, timings, iterations)."""
    t0 = time.perf_counter()
    if backend == "clarabel":
        # the template is built once per scenario: its build counts at its first use only
        tpl, t_build = template_cache(data).get(data, W, margin, [A_rho])
        status, x, timings, iters = tpl.solve(A_rho, beta, verbose, extra_margin=extra)
        timings["build"] = t_build
    elif backend == "cvxpy":
        terms = _problem_terms(data, A_rho, beta, margin + extra)
        t_build = time.perf_counter() - t0
        try:
            status, x, timings, iters = _solve_cvxpy(data, terms, W, margin, verbose)
        except Exception as exc:  # cvxpy raises SolverError where Clarabel gives up
            if type(exc).__name__ != "SolverError":
                raise
            status, x, timings, iters = "SolverError", np.full(data.layout.size, np.nan), {}, 0
        timings["build"] = t_build
    else:
        raise ValueError(f"unknown backend {backend!r} (expected 'clarabel' or 'cvxpy')")
    return status, x, timings, iters


def _certified_fallback(data: LMIData, A_rho: np.ndarray, beta: float,
                        W: np.ndarray | None, margin: float, x: np.ndarray,
                        backend: str) -> tuple[str | None, np.ndarray]:
    """A certified point after a solve that did not converge: (status, x), or (None, x).

    The stalled iterate ``x`` first, then (Clarabel) the same SDP with the settings of
    :data:`STALL_RETRIES`, last the point of the min-slack problem Pi_i <= (t - margin) I
    (feasible, but its gains are not the objective's); each is kept only if
    :func:`lpv_core.proof.lmi_certified` accepts it (the proof's own test).
    """
    tries: list = [("Stalled", x)]
    if backend == "clarabel":
        tries += [*STALL_RETRIES, ("MinSlack", None)]
    for item in tries:
        if isinstance(item, dict):  # the same SDP with other solver settings
            tpl, _ = template_cache(data).get(data, W, margin, [A_rho])
            status, cand, _, _ = tpl.solve(A_rho, beta, overrides=item)
            if status not in ("Solved", "AlmostSolved"):
                continue
            name = status
        else:
            name, cand = item
        if cand is None:
            t, cand = _min_violation(data, A_rho, beta, margin)
            if not np.isfinite(t):
                continue
        cand = np.asarray(cand, dtype=float)[: data.layout.size]
        if cand.size != data.layout.size or not np.all(np.isfinite(cand)):
            continue
        worst, _, worst_ari, _ = verify_point(data, cand, A_rho, beta)
        Y = data.layout.Y(cand)
        if lmi_certified(worst, worst_ari, float(np.linalg.eigvalsh(Y).min()), margin):
            return name, cand
    return None, x


def _min_violation(data: LMIData, A_rho: np.ndarray, beta: float, margin: float
                   ) -> tuple[float, np.ndarray]:
    """Min t s.t. Pi_i <= (t - margin) I: t < 0 iff the LMIs are feasible."""
    tpl, _ = template_cache(data).get(data, None, margin, [A_rho], t_slack=True)
    status, x, _, _ = tpl.solve(A_rho, beta)
    if status not in ("Solved", "AlmostSolved"):
        return float("inf"), x
    return float(x[tpl.t_index]), x[: data.layout.size]


def _infeasible(data: LMIData, A_rho: np.ndarray, beta: float, rho: float, margin: float,
                status: str, diagnose: bool) -> InfeasibleError:
    node, beta_ok = None, None
    msg = f"design point rho = {rho:.6g}: LMIs of Theorem 1 infeasible (solver: {status})"
    if diagnose:
        t, x = _min_violation(data, A_rho, beta, margin)
        if np.isfinite(t) and np.all(np.isfinite(x)):
            eigs = pi_max_eigs(data, x, A_rho, beta)
            node = int(np.argmax(eigs)) + 1
            msg += (f"; node {node}'s LMI Pi_{node} is the most violated (max eig "
                    f"{float(eigs.max()):.3g})")
        if data.gd.N <= 200:
            lo, hi = 0.0, beta
            if _min_violation(data, A_rho, 0.0, margin)[0] < 0:
                for _ in range(12):
                    mid = 0.5 * (lo + hi)
                    if _min_violation(data, A_rho, mid, margin)[0] < 0:
                        lo = mid
                    else:
                        hi = mid
                beta_ok = lo
                msg += f"; largest feasible beta there ~ {beta_ok:.4g} (asked {beta:.4g})"
            else:
                msg += "; infeasible even with beta = 0"
    return InfeasibleError(msg, rho=rho, node=node, beta_feasible=beta_ok)

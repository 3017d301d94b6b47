"""Solving the LMIs of Theorem 1 at one design point: Clarabel directly, or through cvxpy.

The SDP at a design point rho_s is

    minimise   trace(S)                      (objective ``bound``, errata 4)
    subject to Pi_i(x; A(rho_s), beta_s) <= -margin I,   i = 1..N   (eq. LMI Dircted)
               Y >= margin I
               [[S, L'], [L, Y]] >= 0,  L L' = sum_i e_i(0) e_i(0)'

so that trace(S) >= sum_i e_i(0)' Y^{-1} e_i(0) and lambda_hat/sigma^2 * trace(S) is the
bound of eq. (cost function TH1).  With objective ``feasibility`` the last block and the
objective are dropped.

Two backends share the coefficients of :func:`lmi.affine_coefficients`:

* ``clarabel`` (default): the conic data (A x + s = b, s in K) is built directly with
  numpy/scipy and handed to Clarabel; no modelling layer, so the overhead above
  Clarabel's own solve time is the coefficient extraction and the sparse assembly.
* ``cvxpy``: the same LMIs written with cvxpy (symmetric by construction) and solved
  by Clarabel through cvxpy; the reference the tests compare against.

Every returned point is verified independently in float64 (:func:`verify_point`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .errors import CertificateError, InfeasibleError
from .lmi import LMIData, affine_coefficients, ari_matrix, pi_matrix, schur_complement

__all__ = ["PointSolution", "solve_point", "verify_point", "initial_error_gram"]

_SQRT2 = np.sqrt(2.0)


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

    def to_report(self) -> dict:
        """The per-design-point entry of report.json."""
        return {
            "rho": self.rho, "beta": self.beta, "status": self.status,
            "max_eig_pi": self.max_eig_pi, "max_eig_pi_node": self.max_eig_node,
            "max_eig_ari": self.max_eig_ari, "schur_mismatch": self.schur_mismatch,
            "bound_thm1": self.bound_thm1, "iterations": self.iterations,
            "Y": self.Y.tolist(), "timings": self.timings,
        }


def initial_error_gram(e0: np.ndarray) -> np.ndarray:
    """W = sum_i e_i(0) e_i(0)', so that sum_i e_i(0)' Y^{-1} e_i(0) = trace(Y^{-1} W)."""
    return e0.T @ e0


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
    for i in range(1, data.gd.N + 1):
        M0, idx, coeffs = affine_coefficients(data, i, A_rho, beta, reduced)
        terms.append((-M0 - margin * np.eye(M0.shape[0]), idx, [-F for F in coeffs]))
    return terms


def _solve_clarabel(data: LMIData, terms: list, W: np.ndarray | None, margin: float,
                    t_slack: bool = False) -> tuple[str, np.ndarray, dict, int]:
    import clarabel

    L = data.layout
    n = L.n
    basis = _sym_basis(n)
    nS = len(basis) if W is not None else 0
    nvar = L.size + nS + (1 if t_slack else 0)
    t0 = time.perf_counter()
    cb = _ConeBuilder(nvar)
    yidx = list(range(L.nY))
    for const, idx, coeffs in terms:
        if t_slack:  # -Pi_i - margin I + t I >= 0  (diagnosis: minimise t)
            idx = list(idx) + [nvar - 1]
            coeffs = list(coeffs) + [np.eye(const.shape[0])]
        cb.add_psd(const, idx, coeffs)
    cb.add_psd(-margin * np.eye(n), yidx, basis)  # Y >= margin I
    q = np.zeros(nvar)
    if W is not None:
        w, V = np.linalg.eigh(W)
        Lw = V * np.sqrt(np.clip(w, 0, None))
        G0 = np.zeros((2 * n, 2 * n))
        G0[n:, :n] = Lw
        G0[:n, n:] = Lw.T
        coeffs, idx = [], []
        for k, E in enumerate(basis):  # S block (top-left)
            F = np.zeros((2 * n, 2 * n))
            F[:n, :n] = E
            coeffs.append(F)
            idx.append(L.size + k)
        for k, E in enumerate(basis):  # Y block (bottom-right)
            F = np.zeros((2 * n, 2 * n))
            F[n:, n:] = E
            coeffs.append(F)
            idx.append(k)
        cb.add_psd(G0, idx, coeffs)
        for k, (a, b) in enumerate(zip(*np.triu_indices(n))):
            if a == b:
                q[L.size + k] = 1.0  # trace(S)
    if t_slack:
        q[:] = 0.0
        q[nvar - 1] = 1.0
    Amat, bvec = cb.matrices()
    cones = [clarabel.PSDTriangleConeT(s) for s in cb.sizes]
    if t_slack:  # keep the diagnosis bounded: t >= -1
        Amat = sp.vstack([Amat, sp.csc_matrix(([-1.0], ([0], [nvar - 1])), shape=(1, nvar))])
        bvec = np.concatenate([bvec, [1.0]])
        cones.append(clarabel.NonnegativeConeT(1))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    P = sp.csc_matrix((nvar, nvar))
    solver = clarabel.DefaultSolver(P, q, Amat.tocsc(), bvec, cones, settings)
    t1 = time.perf_counter()
    sol = solver.solve()
    t2 = time.perf_counter()
    timings = {"compile": t1 - t0, "solve": float(sol.solve_time), "solve_wall": t2 - t1}
    return str(sol.status), np.asarray(sol.x), timings, int(sol.iterations)


def _solve_cvxpy(data: LMIData, terms: list, W: np.ndarray | None, margin: float
                 ) -> tuple[str, np.ndarray, dict, int]:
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
        w, V = np.linalg.eigh(W)
        Lw = V * np.sqrt(np.clip(w, 0, None))
        S = cp.Variable((n, n), symmetric=True)
        cons.append(cp.bmat([[S, Lw.T], [Lw, Y]]) >> 0)
        objective = cp.Minimize(cp.trace(S))
    else:
        objective = cp.Minimize(0)
    prob = cp.Problem(objective, cons)
    data_, chain, inverse = prob.get_problem_data(cp.CLARABEL)
    t1 = time.perf_counter()
    prob.solve(solver=cp.CLARABEL)
    t2 = time.perf_counter()
    stats = prob.solver_stats
    timings = {"compile": t1 - t0, "solve": float(stats.solve_time or 0.0), "solve_wall": t2 - t1}
    status = {"optimal": "Solved", "optimal_inaccurate": "AlmostSolved",
              "infeasible": "PrimalInfeasible"}.get(prob.status, prob.status)
    xv = np.asarray(x.value) if x.value is not None else np.full(L.size, np.nan)
    return status, xv, timings, int(stats.num_iters or 0)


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
    """
    n = data.layout.n
    worst, node, worst_ari, gap = -np.inf, 0, -np.inf, 0.0
    for i in range(1, data.gd.N + 1):
        M = pi_matrix(data, i, x, A_rho, beta, reduced)
        e = float(np.linalg.eigvalsh(M).max())
        if e > worst:
            worst, node = e, i
        diag = -np.diag(M)[n:]
        if np.all(diag > 0):
            ari = ari_matrix(data, i, x, A_rho, beta, reduced)
            worst_ari = max(worst_ari, float(np.linalg.eigvalsh(ari).max()))
            sc = schur_complement(M, n)
            gap = max(gap, float(np.linalg.norm(sc - ari, 2) / max(1.0, np.linalg.norm(ari, 2))))
        else:
            worst_ari = np.inf
    return worst, node, worst_ari, gap


def solve_point(data: LMIData, A_rho: np.ndarray, beta: float, rho: float,
                W: np.ndarray | None, lambda_hat: float, sigma: float, margin: float = 1e-6,
                backend: str = "clarabel", diagnose: bool = True) -> PointSolution:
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
        Strictness margin: Pi_i <= -margin I and Y >= margin I.
    backend : {'clarabel', 'cvxpy'}

    Raises
    ------
    InfeasibleError
        Naming the design point, the node whose LMI is most violated and, where cheap,
        the largest beta for which the LMIs are feasible there.
    CertificateError
        If the solver claims success but the point fails independent verification.
    """
    t0 = time.perf_counter()
    terms = _problem_terms(data, A_rho, beta, margin)
    t_build = time.perf_counter() - t0
    solve = _solve_clarabel if backend == "clarabel" else _solve_cvxpy
    status, x, timings, iters = solve(data, terms, W, margin)
    timings["build"] = t_build
    if status not in ("Solved", "AlmostSolved"):
        raise _infeasible(data, A_rho, beta, rho, margin, status, diagnose)
    t1 = time.perf_counter()
    x = x[: data.layout.size]
    worst, node, worst_ari, gap = verify_point(data, x, A_rho, beta)
    Y = data.layout.Y(x)
    timings["verify"] = time.perf_counter() - t1
    if not (worst < 0 and worst_ari < 0 and np.linalg.eigvalsh(Y).min() > 0):
        if status == "AlmostSolved":
            raise InfeasibleError(f"design point rho = {rho:.6g}: solver returned an inaccurate "
                                  f"point that fails verification (max eig Pi_{node} = "
                                  f"{worst:.3e})", rho=rho, node=node)
        raise CertificateError(f"design point rho = {rho:.6g}: solver reported success but "
                               f"max eig Pi_{node} = {worst:.3e} (ARI {worst_ari:.3e})")
    if W is not None:
        bound = lambda_hat / sigma ** 2 * float(np.trace(np.linalg.solve(Y, W)))
    else:
        bound = float("nan")
    return PointSolution(rho=rho, beta=beta, status="optimal" if status == "Solved"
                         else "optimal_inaccurate_verified", x=x, Y=Y, max_eig_pi=worst,
                         max_eig_ari=worst_ari, schur_mismatch=gap, bound_thm1=bound,
                         timings=timings, iterations=iters, max_eig_node=node)


def _min_violation(data: LMIData, A_rho: np.ndarray, beta: float, margin: float
                   ) -> tuple[float, np.ndarray]:
    """min t s.t. Pi_i <= (t - margin) I: t < 0 iff the LMIs are feasible."""
    terms = _problem_terms(data, A_rho, beta, margin)
    status, x, _, _ = _solve_clarabel(data, terms, None, margin, t_slack=True)
    if status not in ("Solved", "AlmostSolved"):
        return float("inf"), x
    return float(x[-1]), x[: data.layout.size]


def _infeasible(data: LMIData, A_rho: np.ndarray, beta: float, rho: float, margin: float,
                status: str, diagnose: bool) -> InfeasibleError:
    node, beta_ok = None, None
    msg = f"design point rho = {rho:.6g}: LMIs of Theorem 1 infeasible (solver: {status})"
    if diagnose:
        t, x = _min_violation(data, A_rho, beta, margin)
        if np.isfinite(t) and np.all(np.isfinite(x)):
            eigs = [float(np.linalg.eigvalsh(pi_matrix(data, i, x, A_rho, beta)).max())
                    for i in range(1, data.gd.N + 1)]
            node = int(np.argmax(eigs)) + 1
            msg += f"; node {node}'s LMI Pi_{node} is the most violated (max eig {max(eigs):.3g})"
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

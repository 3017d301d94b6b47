# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Theorem 1: the coupled LMIs Pi_i < 0 (all four cases), the reduced LMIs Upsilon_i, and the ARI.

Decision variables (errata 2).  Pi_i is linear in Y and in the *reciprocals* of the
multipliers, so those reciprocals are the variables of the SDP:

=============  =================================  ==========================================
variable       paper                               exists for
=============  =================================  ==========================================
``Y``          Y = Y' > 0 (n x n)                  always
``a[i, j]``    1 / nu_ij                           (j, i) in E0^phi
``b[i, j]``    1 / mu_ij                           (j, i) in E0^phi
``c[i]``       1 / pi_i                            every follower i
``a0[i]``      1 / nu_i0                           d_i = 1
``b0[i]``      1 / mu_0i                           dbar_i = 1
=============  =================================  ==========================================

Pi_i of eq. (Pi.d_i=1) is assembled block by block in the order
``[Z_i, Y Qbar^1/2, Y Chat_i', Y Cbar_i', Y | Y C_i0', Y C_0i']`` with the diagonal
``[Z_i, -I, -Phi_i, -Omega_i, -Lambda_i | -1/nu_i0 I, -1/(N mu_0i) I]``; Cases 2-4 drop
the leader columns whose multiplier is undefined (eqs. Pi.d_i=0, Pi.d_i=1.bar d_i=0,
Pi.d_i=0.bar d_i=0).  Every case carries the *minus* signs of Case 1: the paper's Case 2
prints Phi_i, Omega_i, Lambda_i without them (errata 1), which would contradict the
Riccati inequality (ARI) of the proof; the ARI is the ground truth and
:func:`ari_matrix` is an independent transcription of it used to verify every point.

The leader multipliers sum_k 1/mu_0k enter every Z_i and couple all N LMIs; the factor N
in -1/(N mu_0i) is kept.  Strict inequalities are imposed with a margin,
Pi_i <= -margin I, and every returned point is re-verified in float64 (errata 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from .graphs import GraphData

__all__ = [
    "VarLayout",
    "LMIData",
    "pi_matrix",
    "ari_matrix",
    "schur_complement",
    "affine_coefficients",
    "sym_sqrt",
]


def sym_sqrt(M: np.ndarray) -> np.ndarray:
    """Symmetric square root of a positive semidefinite matrix (Qbar^{1/2} in Pi_i)."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.clip(w, 0, None))) @ V.T


@dataclass
class VarLayout:
    """Positions of the decision variables in the vector x (see module docstring)."""

    n: int
    a: dict
    b: dict
    c: dict
    a0: dict
    b0: dict
    size: int

    @property
    def nY(self) -> int:
        """Number of free entries of the symmetric Y."""
        return self.n * (self.n + 1) // 2

    @staticmethod
    def build(gd: GraphData, n: int) -> VarLayout:
        """Lay out x for the graph: Y first, then per follower its multipliers."""
        k = n * (n + 1) // 2
        a, b, c, a0, b0 = {}, {}, {}, {}, {}
        for i in range(1, gd.N + 1):
            for j in gd.S_phi[i]:
                a[(i, j)] = k
                b[(i, j)] = k + 1
                k += 2
            c[i] = k
            k += 1
            if gd.d[i]:
                a0[i] = k
                k += 1
            if gd.dbar[i]:
                b0[i] = k
                k += 1
        return VarLayout(n=n, a=a, b=b, c=c, a0=a0, b0=b0, size=k)

    def Y(self, x: np.ndarray) -> np.ndarray:
        """Y from x: x[:nY] are the upper-triangle entries, row by row."""
        n = self.n
        Y = np.zeros((n, n))
        Y[_triu(n)] = x[: self.nY]
        return Y + np.triu(Y, 1).T

    def local(self, gd: GraphData, i: int) -> list[int]:
        """Indices of x that appear in Pi_i (Y, own multipliers, Omega_i's mu_ri, all 1/mu_0k)."""
        idx = list(range(self.nY))
        for j in gd.S_phi[i]:
            idx += [self.a[(i, j)], self.b[(i, j)]]
        for r in gd.out_phi[i]:
            idx.append(self.b[(r, i)])
        idx.append(self.c[i])
        if i in self.a0:
            idx.append(self.a0[i])
        idx += list(self.b0.values())
        return sorted(set(idx))


@lru_cache(maxsize=8)
def _triu(n: int) -> tuple[np.ndarray, np.ndarray]:
    """np.triu_indices(n), once per n (Y is rebuilt for every rho of a table check)."""
    return np.triu_indices(n)


@dataclass
class LMIData:
    """Constant data of the LMIs of one scenario: model matrices and the graph partition."""

    gd: GraphData
    layout: VarLayout
    B1: np.ndarray
    B2: np.ndarray
    Rinv: np.ndarray
    Qbar_half: np.ndarray
    Qbar: np.ndarray
    #: What the solver keeps with these data (its compiled SDPs, see
    #: :func:`lpv_core.solver.template_cache`), so that they go wherever the data go.
    solver_memo: dict = field(default_factory=dict, repr=False, compare=False)
    #: Static pieces of each Pi_i (:meth:`node`), filled on first use.
    _nodes: dict = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def build(gd: GraphData, B1: np.ndarray, B2: np.ndarray, Q: np.ndarray,
              R: np.ndarray) -> LMIData:
        """Constant data; Qbar = (sigma^2 / lambda_hat) Q (Section 3.1)."""
        # Qbar = (sigma^2 / lambda_hat) Q  (Section 3.1, before Case 1)
        Qbar = (gd.sigma ** 2 / gd.lambda_hat) * Q
        return LMIData(gd=gd, layout=VarLayout.build(gd, B1.shape[0]), B1=B1, B2=B2,
                       Rinv=np.linalg.inv(R), Qbar_half=sym_sqrt(Qbar), Qbar=Qbar)

    def node(self, i: int) -> dict:
        """Static pieces of Pi_i (cached): Chat_i, Cbar_i and the row counts of their blocks."""
        cache = self._nodes
        if i not in cache:
            gd = self.gd
            n = self.layout.n
            S, outs = gd.S_phi[i], gd.out_phi[i]
            cache[i] = {
                "Chat": np.vstack([gd.C[(i, j)] for j in S]) if S else np.zeros((0, n)),
                "qhat": [gd.C[(i, j)].shape[0] for j in S],
                "Cbar": np.vstack([gd.C[(r, i)] for r in outs]) if outs else np.zeros((0, n)),
                "qbar": [gd.C[(r, i)].shape[0] for r in outs],
            }
        return cache[i]

    @cached_property
    def B2B2(self) -> np.ndarray:
        """B2 B2' (cached)."""
        return self.B2 @ self.B2.T

    @cached_property
    def BRB(self) -> np.ndarray:
        """B1 R^-1 B1' (cached)."""
        return self.B1 @ self.Rinv @ self.B1.T

    def block_sizes(self, i: int, reduced: bool = False) -> list[int]:
        """Sizes of the diagonal blocks of Pi_i (or Upsilon_i when ``reduced``)."""
        gd, n = self.gd, self.layout.n
        sizes = [n, n,
                 sum(gd.C[(i, j)].shape[0] for j in gd.S_phi[i]),
                 sum(gd.C[(r, i)].shape[0] for r in gd.out_phi[i])]
        if not reduced:
            sizes.append(n)
        if gd.d[i]:
            sizes.append(gd.C[(i, 0)].shape[0])
        if gd.dbar[i]:
            sizes.append(gd.C[(0, i)].shape[0])
        return sizes


def pi_matrix(data: LMIData, i: int, x: np.ndarray, A: np.ndarray, beta: float,
              reduced: bool = False) -> np.ndarray:
    """Pi_i of eqs. (Pi.d_i=1)-(Pi.d_i=0.bar d_i=0), or Upsilon_i of eq. (LMI coupled with leader).

    Parameters
    ----------
    data : LMIData
    i : int
        Follower index, 1..N.
    x : ndarray
        Decision vector (see :class:`VarLayout`).
    A : ndarray
        A(rho) at the point of interest (A(rho_s) at a design point).
    beta : float
        beta_s of eq. (designpoints); ignored when ``reduced``.
    reduced : bool
        Build Upsilon_i: drop the fifth block row/column and the term (1/pi_i) beta^2 I
        of Z_i (Section 3.2, eq. LMI Dircted uncertain).

    Returns
    -------
    ndarray
        The symmetric matrix; Theorem 1 asks Pi_i < 0.
    """
    gd, L = data.gd, data.layout
    n = L.n
    Y = L.Y(x)
    nd = data.node(i)
    # Z_i, eq. (Z_i.d_i=1) / (Z_i.d_i=0): the d_i term 1/nu_i0 only when d_i = 1
    mult = sum(x[L.a[(i, j)]] + x[L.b[(i, j)]] for j in gd.S_phi[i])
    if gd.d[i]:
        mult += x[L.a0[i]]
    mult += sum(x[k] for k in L.b0.values())  # sum_{k: dbar_k = 1} 1/mu_0k couples all i
    Z = A @ Y + Y @ A.T - data.BRB + mult * data.B2B2
    if not reduced:
        Z = Z + x[L.c[i]] * beta ** 2 * np.eye(n)
    cols = [Y @ data.Qbar_half]                          # Y Qbar^{1/2}
    diags = [-np.eye(n)]                                 # -I
    if gd.S_phi[i]:
        cols.append(Y @ nd["Chat"].T)                    # Y Chat_i'
        diags.append(-np.diag(np.repeat(                 # -Phi_i, Phi_i = diag(1/nu_ij I)
            [x[L.a[(i, j)]] for j in gd.S_phi[i]], nd["qhat"])))
    if gd.out_phi[i]:
        cols.append(Y @ nd["Cbar"].T)                    # Y Cbar_i'
        diags.append(-np.diag(np.repeat(                 # -Omega_i, Omega_i = diag(1/mu_ri I)
            [x[L.b[(r, i)]] for r in gd.out_phi[i]], nd["qbar"])))
    if not reduced:
        cols.append(Y.copy())                            # Y
        diags.append(-x[L.c[i]] * np.eye(n))             # -Lambda_i = -(1/pi_i) I
    if gd.d[i]:
        Ci0 = gd.C[(i, 0)]
        cols.append(Y @ Ci0.T)                           # Y C_i0'
        diags.append(-x[L.a0[i]] * np.eye(Ci0.shape[0]))  # -(1/nu_i0) I
    if gd.dbar[i]:
        C0i = gd.C[(0, i)]
        cols.append(Y @ C0i.T)                           # Y C_0i'
        diags.append(-(x[L.b0[i]] / gd.N) * np.eye(C0i.shape[0]))  # -1/(N mu_0i) I
    sizes = [n] + [d.shape[0] for d in diags]
    size = sum(sizes)
    M = np.zeros((size, size))
    M[:n, :n] = Z
    off = n
    for col, dg in zip(cols, diags):
        k = dg.shape[0]
        M[:n, off:off + k] = col
        M[off:off + k, :n] = col.T
        M[off:off + k, off:off + k] = dg
        off += k
    return M


def schur_complement(M: np.ndarray, n: int) -> np.ndarray:
    """Z + U D^{-1} U' for M = [[Z, U], [U', -D]]: Pi_i < 0 iff D > 0 and this is < 0."""
    Z, U, D = M[:n, :n], M[:n, n:], -M[n:, n:]
    return Z + U @ np.linalg.solve(D, U.T)


def ari_matrix(data: LMIData, i: int, x: np.ndarray, A: np.ndarray, beta: float,
               reduced: bool = False) -> np.ndarray:
    """The Riccati inequality (ARI) of the proof of Theorem 1, written out term by term.

    An independent transcription of eq. (ARI) (or eq. riccati inequality with variation1
    when ``reduced``), in the multipliers nu, mu, pi themselves: the Schur complement of
    :func:`pi_matrix` must equal it for every case (errata 1).
    """
    gd, L = data.gd, data.layout
    Y = L.Y(x)
    n = L.n
    B2B2 = data.B2 @ data.B2.T
    nu = {j: 1.0 / x[L.a[(i, j)]] for j in gd.S_phi[i]}
    mu_in = {j: 1.0 / x[L.b[(i, j)]] for j in gd.S_phi[i]}
    mu_out = {r: 1.0 / x[L.b[(r, i)]] for r in gd.out_phi[i]}
    pi_i = 1.0 / x[L.c[i]]
    mu0 = {k: 1.0 / x[idx] for k, idx in L.b0.items()}
    scal = sum(1.0 / nu[j] + 1.0 / mu_in[j] for j in gd.S_phi[i])
    scal += sum(1.0 / v for v in mu0.values())
    out = A @ Y + Y @ A.T - data.B1 @ data.Rinv @ data.B1.T + scal * B2B2
    inner = data.Qbar.copy()
    for j in gd.S_phi[i]:
        inner += nu[j] * gd.C[(i, j)].T @ gd.C[(i, j)]
    for r in gd.out_phi[i]:
        inner += mu_out[r] * gd.C[(r, i)].T @ gd.C[(r, i)]
    if not reduced:
        out += (beta ** 2 / pi_i) * np.eye(n)
        inner += pi_i * np.eye(n)
    out += Y @ inner @ Y
    if gd.d[i]:  # present only if d_i = 1
        nu0 = 1.0 / x[L.a0[i]]
        out += B2B2 / nu0 + nu0 * Y @ gd.C[(i, 0)].T @ gd.C[(i, 0)] @ Y
    if gd.dbar[i]:  # present only if dbar_i = 1
        out += gd.N * mu0[i] * Y @ gd.C[(0, i)].T @ gd.C[(0, i)] @ Y
    return out


def affine_coefficients(data: LMIData, i: int, A: np.ndarray, beta: float,
                        reduced: bool = False) -> tuple[np.ndarray, list[int], list[np.ndarray]]:
    """Pi_i(x) = M0 + sum_k x_k M_k over the local variables of node i.

    Pi_i is affine in x (Lemma 1's observation), so the coefficients are exact differences
    of :func:`pi_matrix` evaluations; the solver backends use them, so the SDP and the
    verification are built from one transcription of the paper.
    """
    L = data.layout
    x = np.zeros(L.size)
    M0 = pi_matrix(data, i, x, A, beta, reduced)
    idx = L.local(data.gd, i)
    coeffs = []
    for k in idx:
        x[k] = 1.0
        coeffs.append(pi_matrix(data, i, x, A, beta, reduced) - M0)
        x[k] = 0.0
    return M0, idx, coeffs

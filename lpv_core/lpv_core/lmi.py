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
    "NodeGroup",
    "pi_matrix",
    "pi_stack",
    "pi_matrices",
    "pi_max_eigs",
    "ari_matrix",
    "ari_stack",
    "schur_complement",
    "affine_coefficients",
    "affine_all",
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
    #: The follower groups of :meth:`groups` and the single followers of :meth:`single`,
    #: filled on first use.
    _nodes: dict = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def build(gd: GraphData, B1: np.ndarray, B2: np.ndarray, Q: np.ndarray,
              R: np.ndarray) -> LMIData:
        """Constant data; Qbar = (sigma^2 / lambda_hat) Q (Section 3.1)."""
        # Qbar = (sigma^2 / lambda_hat) Q  (Section 3.1, before Case 1)
        Qbar = (gd.sigma ** 2 / gd.lambda_hat) * Q
        return LMIData(gd=gd, layout=VarLayout.build(gd, B1.shape[0]), B1=B1, B2=B2,
                       Rinv=np.linalg.inv(R), Qbar_half=sym_sqrt(Qbar), Qbar=Qbar)

    def groups(self) -> list[NodeGroup]:
        """The followers grouped by the block structure of Pi_i (cached), ids ascending."""
        cache = self._nodes
        if "groups" not in cache:
            cache["groups"] = NodeGroup.of(self)
        return cache["groups"]

    def single(self, i: int) -> NodeGroup:
        """Follower i alone as a :class:`NodeGroup` (cached): what :func:`pi_matrix` builds."""
        cache = self._nodes
        if i not in cache:
            if not 1 <= i <= self.gd.N:
                raise KeyError(f"follower {i} is not in 1..{self.gd.N}")
            for g in self.groups():
                pos = int(np.searchsorted(g.nodes, i))
                if pos < g.nodes.size and g.nodes[pos] == i:
                    cache[i] = g.take(np.array([pos]))
                    break
        return cache[i]

    def b0_sum(self, x: np.ndarray) -> float:
        """sum_{k: dbar_k = 1} 1/mu_0k, the leader multipliers every Z_i carries, in order."""
        return sum(x[k] for k in self.layout.b0.values())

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


@dataclass
class NodeGroup:
    """Followers whose Pi_i have the same block structure, their data stacked row by row.

    Pi_i (and the Riccati form) of all followers of a group are built at once as one
    (k, s, s) array (:func:`pi_matrices`), so checking N LMIs costs a few numpy calls per
    group, not a Python loop over the nodes.  Row r of every array is follower
    ``nodes[r]``; slot t of an in-neighbour array is the t-th of S^phi_i (ascending), of
    an out-neighbour array the t-th r with i in S^phi_r.
    """

    nodes: np.ndarray
    #: (k, |S^phi_i|) positions in x of 1/nu_ij and of 1/mu_ij.
    ia: np.ndarray
    ib: np.ndarray
    #: Per in-neighbour slot t, C_ij stacked: (k, q_t, n).
    C_in: list
    #: (k, |out|) positions of 1/mu_ri, and per slot C_ri stacked: (k, q_t, n).
    ob: np.ndarray
    C_out: list
    #: (k,) position of 1/pi_i.
    ic: np.ndarray
    #: d_i = 1: positions of 1/nu_i0 and C_i0 stacked; else None.
    ia0: np.ndarray | None
    C_i0: np.ndarray | None
    #: dbar_i = 1: positions of 1/mu_0i and C_0i stacked; else None.
    ib0: np.ndarray | None
    C_0i: np.ndarray | None

    @staticmethod
    def of(data: LMIData) -> list[NodeGroup]:
        """The groups of all followers 1..N (by the row counts of their C blocks)."""
        gd, L = data.gd, data.layout
        keys: dict[tuple, list[int]] = {}
        for i in range(1, gd.N + 1):
            key = (tuple(gd.C[(i, j)].shape[0] for j in gd.S_phi[i]),
                   tuple(gd.C[(r, i)].shape[0] for r in gd.out_phi[i]),
                   gd.C[(i, 0)].shape[0] if gd.d[i] else -1,
                   gd.C[(0, i)].shape[0] if gd.dbar[i] else -1)
            keys.setdefault(key, []).append(i)
        out = []
        for (qin, qout, r0, r0b), ids in sorted(keys.items(), key=lambda kv: kv[1][0]):
            def idx(rows: list, k: int = len(ids)) -> np.ndarray:
                return np.array(rows, dtype=np.intp).reshape(k, -1)

            out.append(NodeGroup(
                nodes=np.array(ids, dtype=np.intp),
                ia=idx([[L.a[(i, j)] for j in gd.S_phi[i]] for i in ids]),
                ib=idx([[L.b[(i, j)] for j in gd.S_phi[i]] for i in ids]),
                C_in=[np.stack([gd.C[(i, gd.S_phi[i][t])] for i in ids])
                      for t in range(len(qin))],
                ob=idx([[L.b[(r, i)] for r in gd.out_phi[i]] for i in ids]),
                C_out=[np.stack([gd.C[(gd.out_phi[i][t], i)] for i in ids])
                       for t in range(len(qout))],
                ic=np.array([L.c[i] for i in ids], dtype=np.intp),
                ia0=np.array([L.a0[i] for i in ids], dtype=np.intp) if r0 >= 0 else None,
                C_i0=np.stack([gd.C[(i, 0)] for i in ids]) if r0 >= 0 else None,
                ib0=np.array([L.b0[i] for i in ids], dtype=np.intp) if r0b >= 0 else None,
                C_0i=np.stack([gd.C[(0, i)] for i in ids]) if r0b >= 0 else None))
        return out

    def take(self, rows: np.ndarray) -> NodeGroup:
        """The group of the followers at ``rows`` (positions in :attr:`nodes`)."""
        def sub(a):
            return None if a is None else a[rows]

        return NodeGroup(nodes=self.nodes[rows], ia=self.ia[rows], ib=self.ib[rows],
                         C_in=[C[rows] for C in self.C_in], ob=self.ob[rows],
                         C_out=[C[rows] for C in self.C_out], ic=self.ic[rows],
                         ia0=sub(self.ia0), C_i0=sub(self.C_i0), ib0=sub(self.ib0),
                         C_0i=sub(self.C_0i))


def _T(C: np.ndarray) -> np.ndarray:
    """Each matrix of a stack transposed."""
    return np.swapaxes(C, -1, -2)


def _diag_blocks(values: np.ndarray, rows: list[int]) -> np.ndarray:
    """diag(v_t I_{rows_t}) for each row of ``values`` (k, T): a (k, sum rows, sum rows) stack."""
    v = np.repeat(values, rows, axis=1)
    D = np.zeros(v.shape + (v.shape[1],))
    r = np.arange(v.shape[1])
    D[:, r, r] = v
    return D


def _scaled_eye(v: np.ndarray, m: int) -> np.ndarray:
    """v_r I_m for each entry of ``v``: a (k, m, m) stack."""
    return v[:, None, None] * np.eye(m)


def pi_stack(data: LMIData, g: NodeGroup, x: np.ndarray, A: np.ndarray, beta: float,
             reduced: bool = False) -> np.ndarray:
    """Pi_i of every follower of ``g`` (eqs. Pi.d_i=1 to Pi.d_i=0.bar d_i=0), stacked.

    The one transcription of Pi_i (and Upsilon_i when ``reduced``): :func:`pi_matrix`
    is its single-follower case, so the SDP (through :func:`affine_coefficients`) and
    every check are built from it.  Block order and signs as in the module docstring.

    Returns
    -------
    ndarray, shape (k, s, s)
        Row r is Pi_i of follower ``g.nodes[r]``.
    """
    gd, L = data.gd, data.layout
    n = L.n
    k = g.nodes.size
    Y = L.Y(x)
    # Z_i, eq. (Z_i.d_i=1) / (Z_i.d_i=0): the d_i term 1/nu_i0 only when d_i = 1
    mult = np.zeros(k)
    for t in range(g.ia.shape[1]):                       # sum_{j in S^phi_i} 1/nu_ij + 1/mu_ij
        mult = mult + (x[g.ia[:, t]] + x[g.ib[:, t]])
    if g.ia0 is not None:
        mult = mult + x[g.ia0]
    mult = mult + data.b0_sum(x)  # sum_{k: dbar_k = 1} 1/mu_0k couples all i
    Z = (A @ Y + Y @ A.T - data.BRB) + mult[:, None, None] * data.B2B2
    if not reduced:
        Z = Z + _scaled_eye(x[g.ic] * beta ** 2, n)
    cols = [np.broadcast_to(Y @ data.Qbar_half, (k, n, n))]      # Y Qbar^{1/2}
    diags = [np.broadcast_to(-np.eye(n), (k, n, n))]             # -I
    if g.C_in:
        Chat = np.concatenate(g.C_in, axis=1)                    # Chat_i, rows C_ij
        cols.append(Y @ _T(Chat))                                # Y Chat_i'
        diags.append(-_diag_blocks(x[g.ia], [C.shape[1] for C in g.C_in]))  # -Phi_i
    if g.C_out:
        Cbar = np.concatenate(g.C_out, axis=1)                   # Cbar_i, rows C_ri
        cols.append(Y @ _T(Cbar))                                # Y Cbar_i'
        diags.append(-_diag_blocks(x[g.ob], [C.shape[1] for C in g.C_out]))  # -Omega_i
    if not reduced:
        cols.append(np.broadcast_to(Y, (k, n, n)))               # Y
        diags.append(_scaled_eye(-x[g.ic], n))                   # -Lambda_i = -(1/pi_i) I
    if g.C_i0 is not None:
        cols.append(Y @ _T(g.C_i0))                              # Y C_i0'
        diags.append(_scaled_eye(-x[g.ia0], g.C_i0.shape[1]))    # -(1/nu_i0) I
    if g.C_0i is not None:
        cols.append(Y @ _T(g.C_0i))                              # Y C_0i'
        diags.append(_scaled_eye(-(x[g.ib0] / gd.N), g.C_0i.shape[1]))  # -1/(N mu_0i) I
    size = n + sum(d.shape[1] for d in diags)
    M = np.zeros((k, size, size))
    M[:, :n, :n] = Z
    off = n
    for col, dg in zip(cols, diags):
        w = dg.shape[1]
        M[:, :n, off:off + w] = col
        M[:, off:off + w, :n] = _T(col)
        M[:, off:off + w, off:off + w] = dg
        off += w
    return M


def pi_matrices(data: LMIData, x: np.ndarray, A: np.ndarray, beta: float,
                reduced: bool = False) -> list[tuple[NodeGroup, np.ndarray]]:
    """Pi_i (or Upsilon_i) of every follower: ``(group, stack)`` per :class:`NodeGroup`."""
    return [(g, pi_stack(data, g, x, A, beta, reduced)) for g in data.groups()]


def pi_max_eigs(data: LMIData, x: np.ndarray, A: np.ndarray, beta: float,
                reduced: bool = False) -> np.ndarray:
    """lambda_max(Pi_i) (or of Upsilon_i) of every follower: shape (N,), follower i at i - 1.

    A NaN eigenvalue counts as +inf (a matrix that cannot be checked is not negative).
    """
    out = np.empty(data.gd.N)
    for g, M in pi_matrices(data, x, A, beta, reduced):
        out[g.nodes - 1] = np.linalg.eigvalsh(M).max(axis=-1)
    return np.where(np.isnan(out), np.inf, out)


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
        The symmetric matrix; Theorem 1 asks Pi_i < 0 (:func:`pi_stack` for follower i).
    """
    return pi_stack(data, data.single(i), x, A, beta, reduced)[0]


def schur_complement(M: np.ndarray, n: int) -> np.ndarray:
    """Z + U D^{-1} U' for M = [[Z, U], [U', -D]]: Pi_i < 0 iff D > 0 and this is < 0.

    ``M`` may be a stack (..., s, s): the complement of each matrix.
    """
    Z, U, D = M[..., :n, :n], M[..., :n, n:], -M[..., n:, n:]
    return Z + U @ np.linalg.solve(D, _T(U))


def ari_stack(data: LMIData, g: NodeGroup, x: np.ndarray, A: np.ndarray, beta: float,
              reduced: bool = False) -> np.ndarray:
    """The Riccati inequality (ARI) of the proof of Theorem 1 of every follower of ``g``.

    An independent transcription of eq. (ARI) (or eq. riccati inequality with variation1
    when ``reduced``), in the multipliers nu, mu, pi themselves, term by term: the Schur
    complement of :func:`pi_stack` must equal it for every case (errata 1).

    Returns
    -------
    ndarray, shape (k, n, n)
        Row r is the ARI of follower ``g.nodes[r]``.
    """
    gd, L = data.gd, data.layout
    Y = L.Y(x)
    n = L.n
    k = g.nodes.size
    B2B2 = data.B2 @ data.B2.T
    nu = [1.0 / x[g.ia[:, t]] for t in range(g.ia.shape[1])]       # nu_ij, j in S^phi_i
    mu_in = [1.0 / x[g.ib[:, t]] for t in range(g.ib.shape[1])]    # mu_ij
    mu_out = [1.0 / x[g.ob[:, t]] for t in range(g.ob.shape[1])]   # mu_ri, i in S^phi_r
    pi_i = 1.0 / x[g.ic]
    mu0 = {kk: 1.0 / x[idx] for kk, idx in L.b0.items()}            # mu_0k, dbar_k = 1
    scal = np.zeros(k)
    for nu_j, mu_j in zip(nu, mu_in):
        scal = scal + (1.0 / nu_j + 1.0 / mu_j)
    scal = scal + sum(1.0 / v for v in mu0.values())
    out = (A @ Y + Y @ A.T - data.B1 @ data.Rinv @ data.B1.T) + scal[:, None, None] * B2B2
    inner = np.repeat(data.Qbar[None], k, axis=0)
    for nu_j, C in zip(nu, g.C_in):
        inner += (nu_j[:, None, None] * _T(C)) @ C                # nu_ij C_ij' C_ij
    for mu_r, C in zip(mu_out, g.C_out):
        inner += (mu_r[:, None, None] * _T(C)) @ C                # mu_ri C_ri' C_ri
    if not reduced:
        out += _scaled_eye(beta ** 2 / pi_i, n)
        inner += _scaled_eye(pi_i, n)
    out += Y @ inner @ Y
    if g.C_i0 is not None:  # present only if d_i = 1
        nu0 = 1.0 / x[g.ia0]
        C = g.C_i0
        out += (B2B2 / nu0[:, None, None]
                + (((nu0[:, None, None] * Y) @ _T(C)) @ C) @ Y)
    if g.C_0i is not None:  # present only if dbar_i = 1
        mu0_i = 1.0 / x[g.ib0]
        C = g.C_0i
        out += ((((gd.N * mu0_i)[:, None, None] * Y) @ _T(C)) @ C) @ Y
    return out


def ari_matrix(data: LMIData, i: int, x: np.ndarray, A: np.ndarray, beta: float,
               reduced: bool = False) -> np.ndarray:
    """The Riccati inequality (ARI) of the proof of Theorem 1 of follower i (:func:`ari_stack`)."""
    return ari_stack(data, data.single(i), x, A, beta, reduced)[0]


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


def affine_all(data: LMIData, A: np.ndarray, beta: float, reduced: bool = False
               ) -> dict[int, tuple[np.ndarray, list[int], list[np.ndarray]]]:
    """:func:`affine_coefficients` of every follower, the same floats, a few stacks at a time.

    Pi_i reads x only at its local variables (:meth:`VarLayout.local`), so one evaluation
    of a group's stack at an x holding ones at a set P gives, for every follower r whose
    local variables meet P in its own target variable v_r alone, Pi_r(e_{v_r}) exactly.
    The followers are split greedily into such classes for each position c of their local
    lists (Y's entries and the leader multipliers are shared: one class serves all), so
    the N (1 + |local|) evaluations of :func:`affine_coefficients` become a few per group.

    Returns
    -------
    dict
        Follower i -> ``(M0, idx, coeffs)`` as :func:`affine_coefficients` gives it.
    """
    L = data.layout
    zero = np.zeros(L.size)
    out = {}
    for g in data.groups():
        M0 = pi_stack(data, g, zero, A, beta, reduced)
        locs = [L.local(data.gd, int(i)) for i in g.nodes]
        coeffs: list[list] = [[None] * len(loc) for loc in locs]
        for c in range(max(len(loc) for loc in locs)):
            classes: list[tuple[list[int], dict, dict]] = []  # (rows, targets, locals count)
            for r, loc in enumerate(locs):
                if c >= len(loc):
                    continue
                v = loc[c]
                # a class where no follower reads v unless it targets v, and where r reads
                # no other target; else a new class
                fit = next((k for k, (_, tgt, cnt) in enumerate(classes)
                            if cnt.get(v, 0) == tgt.get(v, 0)
                            and not any(u != v and u in tgt for u in loc)), None)
                if fit is None:
                    classes.append(([], {}, {}))
                rows, tgt, cnt = classes[-1 if fit is None else fit]
                rows.append(r)
                tgt[v] = tgt.get(v, 0) + 1
                for u in loc:
                    cnt[u] = cnt.get(u, 0) + 1
            for rows, tgt, _ in classes:
                x = np.zeros(L.size)
                x[list(tgt)] = 1.0
                S = pi_stack(data, g.take(np.array(rows)), x, A, beta, reduced)
                for pos, r in enumerate(rows):
                    coeffs[r][c] = S[pos] - M0[r]
        for r, i in enumerate(g.nodes.tolist()):
            out[i] = (M0[r], locs[r], coeffs[r])
    return out

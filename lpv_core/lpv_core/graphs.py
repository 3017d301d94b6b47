# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Coupling and communication graphs: partitions, Laplacian, Assumption 1, sigma, lambda_hat.

Section 2.1 of the paper: the coupling graph G^phi and the communication graph G^c on
nodes {0..N} (0 = leader); partitions of their adjacency matrices into (d, dbar, A0^phi)
and (g, A0^c); the Laplacian L0^c = P - A0^c; Assumption 1; and the constants of
eq. (sigma.lambdahat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GraphError
from .scenario import CouplingEdge, Scenario

__all__ = ["GraphData", "analyse_graphs", "check_assumption1", "topology_constants"]


@dataclass
class GraphData:
    """Everything the LMIs and the protocol need from the two graphs (indices are node ids).

    Attributes
    ----------
    N : int
        Number of followers.
    d, dbar : ndarray of int, shape (N+1,)
        d[i] = 1 iff (0, i) in E^phi (node i influenced by the leader); dbar[i] = 1 iff
        (i, 0) in E^phi (the leader influenced by i).  Entry 0 is unused (zero).
    S_phi : list of list of int
        S^phi_i: follower in-neighbours of i in G0^phi (j with (j, i) in E0^phi).
    out_phi : list of list of int
        Nodes r with (i, r) in E0^phi, i.e. the j with i in S^phi_j (Omega_i, Cbar_i).
    C : dict
        C[(i, j)] = C_ij of the edge (j, i) (node i influenced by node j).
    S_c : list of list of int
        S^c_i: communication in-neighbours of follower i.
    g : ndarray, shape (N+1,)
        Pinning g_i (entry 0 unused).
    L0c : ndarray, shape (N, N)
        Laplacian of G0^c.
    vartheta : ndarray, shape (N+1,)
        vartheta = (L0^c + G)^{-1} 1_N (entry 0 unused).
    sigma, lambda_hat, zeta : float
        eq. (sigma.lambdahat) and zeta of the proof of Theorem 2.
    """

    N: int
    d: np.ndarray
    dbar: np.ndarray
    S_phi: list
    out_phi: list
    C: dict
    S_c: list
    g: np.ndarray
    L0c: np.ndarray
    vartheta: np.ndarray
    sigma: float
    lambda_hat: float
    zeta: float

    def case(self, i: int) -> int:
        """The case (1..4) of Pi_i in Section 3.1 for follower i, from (d_i, dbar_i)."""
        return {(1, 1): 1, (0, 1): 2, (1, 0): 3, (0, 0): 4}[(int(self.d[i]), int(self.dbar[i]))]


def check_assumption1(N: int, comm_edges: list[tuple[int, int]], pinned: list[int]) -> None:
    """Assumption 1: G0^c contains a spanning tree whose root is a pinned node.

    Equivalently (for a directed graph) every follower is reachable from some pinned node
    along communication edges, *and* one pinned node reaches them all.  The paper states
    a single root; we check exactly that, in O(N + edges): searches from the pinned nodes
    in turn, sharing one visited set, leave as the only candidate the last pinned node that
    started a search (a pinned root reaching all would have left nothing for a later one),
    and one more search from it decides.

    Raises
    ------
    GraphError
        Naming the candidate root and the smallest follower it does not reach.
    """
    succ: dict[int, list[int]] = {i: [] for i in range(1, N + 1)}
    for j, i in comm_edges:
        succ[j].append(i)

    def reach(roots, seen):
        for r in roots:
            if r in seen:
                continue
            seen.add(r)
            stack = [r]
            while stack:
                u = stack.pop()
                for w in succ[u]:
                    if w not in seen:
                        seen.add(w)
                        stack.append(w)
        return seen

    candidate = None
    seen: set[int] = set()
    for r in pinned:
        if r not in seen:
            candidate = r
            reach([r], seen)
    reached = reach([candidate], set())
    if len(reached) == N:
        return
    missing = min(set(range(1, N + 1)) - reached)
    why = (f"follower {missing} is pinned itself: the graph has several pinned trees, and "
           "an edge from one into the other joins them" if missing in set(pinned) else
           f"no communication path leads from {candidate} to {missing}")
    raise GraphError(
        f"Assumption 1 violated: no pinned follower is the root of a spanning tree of the "
        f"communication graph (the paper's condition for the leader's state to reach every "
        f"follower through one pinned root; the design's Theta and sigma rest on it): the "
        f"best candidate, pinned follower {candidate}, reaches {len(reached)} of {N} "
        f"followers, not follower {missing} ({why})")


def topology_constants(L: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """vartheta, sigma, lambda_hat of eq. (sigma.lambdahat) and zeta (proof of Theorem 2).

    Parameters
    ----------
    L : ndarray, shape (N, N)
        L0^c + G.

    Returns
    -------
    vartheta : ndarray, shape (N,)
        (L0^c + G)^{-1} 1_N, all entries positive under Assumption 1.
    sigma : float
        (1/2) lambda_min(Theta^{-1} L + L' Theta^{-1}).
    lambda_hat : float
        lambda_max(L' Theta^{-2} L).
    zeta : float
        lambda_min(Theta L L' Theta).
    """
    N = L.shape[0]
    vartheta = np.linalg.solve(L, np.ones(N))
    if np.any(vartheta <= 0):
        raise GraphError("vartheta = (L0c + G)^-1 1 has a non-positive entry; "
                         "Assumption 1 must be violated")
    # Theta = diag(vartheta): its products scale rows or columns (the same floats as the
    # dense products with the diagonal matrix, without an N^3 multiplication each)
    ti = 1.0 / vartheta
    TiL = ti[:, None] * L                                # Theta^-1 L
    M = TiL + TiL.T                                      # Theta^-1 L + L' Theta^-1
    sigma = 0.5 * float(np.linalg.eigvalsh(0.5 * (M + M.T)).min())
    H = ((L.T * ti[None, :]) * ti[None, :]) @ L          # L' Theta^-2 L
    lambda_hat = float(np.linalg.eigvalsh(0.5 * (H + H.T)).max())
    TL = vartheta[:, None] * L                           # Theta L
    Zm = (TL @ L.T) * vartheta[None, :]                  # Theta L L' Theta
    zeta = float(np.linalg.eigvalsh(0.5 * (Zm + Zm.T)).min())
    if sigma <= 0:
        # The paper (citing Zhang 2012) claims Theta^-1 L + L' Theta^-1 > 0 under
        # Assumption 1; it fails for e.g. the star 1 -> k, k = 2..N, N >= 9, pinned at 1.
        # Theorem 1 needs sigma > 0, so such a graph is refused, naming the real reason.
        raise GraphError(
            f"sigma = {sigma:.3g} is not positive: Theta^-1 (L0c + G) + (L0c + G)' Theta^-1 "
            "is not positive definite for this communication graph, so Theorem 1 does not "
            "apply (pin more nodes or add communication edges)")
    return vartheta, sigma, lambda_hat, zeta


def analyse_graphs(sc: Scenario) -> GraphData:
    """Partition both graphs (Section 2.1) and compute the topology constants.

    Raises
    ------
    GraphError
        If Assumption 1 fails.
    """
    N = sc.N
    d = np.zeros(N + 1, dtype=int)
    dbar = np.zeros(N + 1, dtype=int)
    S_phi: list[list[int]] = [[] for _ in range(N + 1)]
    out_phi: list[list[int]] = [[] for _ in range(N + 1)]
    C: dict[tuple[int, int], np.ndarray] = {}
    e: CouplingEdge
    for e in sc.coupling:
        j, i = e.src, e.dst
        C[(i, j)] = e.C
        if j == 0:
            d[i] = 1
        elif i == 0:
            dbar[j] = 1
        else:
            S_phi[i].append(j)
            out_phi[j].append(i)
    for lst in S_phi + out_phi:
        lst.sort()
    try:
        check_assumption1(N, sc.comm_edges, sc.pinned)
    except GraphError as exc:  # named like every other scenario error: FILE: KEY: ...
        raise GraphError(f"{sc.source}: communication: {exc}") from None
    A0c = np.zeros((N, N))
    S_c: list[list[int]] = [[] for _ in range(N + 1)]
    for j, i in sc.comm_edges:
        A0c[i - 1, j - 1] = 1.0
        S_c[i].append(j)
    for lst in S_c:
        lst.sort()
    L0c = np.diag(A0c.sum(axis=1)) - A0c
    g = np.zeros(N + 1)
    g[sc.pinned] = 1.0
    try:
        vt, sigma, lambda_hat, zeta = topology_constants(L0c + np.diag(g[1:]))
    except GraphError as exc:
        raise GraphError(f"{sc.source}: communication: {exc}") from None
    vartheta = np.concatenate([[0.0], vt])
    return GraphData(N=N, d=d, dbar=dbar, S_phi=S_phi, out_phi=out_phi, C=C, S_c=S_c, g=g,
                     L0c=L0c, vartheta=vartheta, sigma=sigma, lambda_hat=lambda_hat, zeta=zeta)

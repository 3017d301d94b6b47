# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's step and its cost for many steps at once (no rclpy).

The live view sums J(t) from the states and controls it receives, step by step, as
:meth:`lpv_core.model.CoupledPlant.step` does (classical RK4 of eq. (all agents dymamic)
with the input held, the e'Qe part of eq. (cost function) integrated with the state by
the RK4 weights, the u'Ru part exact for the held input).  One step at a time that is a
few dozen small numpy calls, 0.1 ms or more; the steps of one drain are independent once
their x_k and u_k are known, so :class:`BatchStep` runs the same arithmetic for all of
them in one pass: A(rho) at the three RK4 stage times of every step in one call, the
agent-by-agent A(rho) x_i as one batched matrix product, the coupling G x of the step's
piece of Delta(t) as one matrix product over the batch.  The stages are the plant's,
so the result is the plant's to rounding (tests/test_live_view.py); a step in which
Delta(t) jumps (a random model's breakpoint inside it) is handed to the plant itself,
which splits it there.

:func:`reference_costs` is the sampled reference of ``lpv run``
(:func:`lpv_core.simulate.simulate_sampled`, zero-order hold, the agents' eq.
(controller) through :class:`lpv_core.model.ConsensusBatch`) stepped by :class:`BatchStep`
one step at a time, with J(t_k) after every step.
"""

from __future__ import annotations

import numpy as np

from lpv_core.model import ConsensusBatch, CoupledPlant, DeltaSchedule
from lpv_core.scenario import Scenario

__all__ = ["BatchStep", "reference_costs"]

#: Steps integrated together at most (bounds the temporaries: 4 stages of B (N+1) n).
CHUNK = 512


class BatchStep:
    """:meth:`CoupledPlant.step` for a batch of steps: the next states and the step costs.

    Parameters
    ----------
    plant : lpv_core.model.CoupledPlant
        The plant (scenario, Delta(t)); its coupling operator is reused.
    """

    def __init__(self, plant: CoupledPlant) -> None:
        self.plant = plant
        sc = plant.sc
        self.sc, self.N1, self.n = sc, sc.N + 1, sc.n
        self.Q = np.asarray(sc.Q, dtype=float)
        self.R = np.asarray(sc.R, dtype=float)
        self.B1T = np.ascontiguousarray(np.asarray(sc.B1, dtype=float).T)

    def __call__(self, t: np.ndarray, X: np.ndarray, U: np.ndarray, h: float,
                 states: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
        """Integrate every step [t_b, t_b + h] from X_b with U_b held.

        Parameters
        ----------
        t : numpy.ndarray
            Start times, shape (B,).
        X : numpy.ndarray
            States, shape (B, N+1, n).
        U : numpy.ndarray
            Inputs, shape (B, N+1, p); row 0 (the leader's) is ignored (u_0 = 0).
        h : float
            Step length [s].
        states : bool
            Whether to return the states at t_b + h (the last RK4 stage is needed only
            for them: the cost is complete without it).

        Returns
        -------
        tuple of numpy.ndarray
            The states at t_b + h, shape (B, N+1, n) (None without ``states``), and each
            step's cost, shape (B,).
        """
        t = np.asarray(t, dtype=float)
        B = len(t)
        Xn = np.empty((B, self.N1, self.n))
        dJ = np.empty(B)
        if B == 0:
            return Xn, dJ
        delta = self.plant.delta
        if delta.u["model"] != "random":  # time-invariant Delta: one piece, no jump
            if B <= CHUNK:
                return self._rk4(t, X, U, h, states)
            split = np.zeros(B, dtype=bool)
        else:
            split = np.array([bool(delta.breakpoints(tb, tb + h)) for tb in t.tolist()])
        for b in np.flatnonzero(split):  # Delta(t) jumps inside: the plant splits the step
            Xn[b], dJ[b] = self.plant.step(float(t[b]), X[b], U[b], h)
        rest = np.flatnonzero(~split)
        if rest.size:
            if delta.u["model"] == "random":
                keys = np.array([delta.key(tb + h / 2) for tb in t[rest].tolist()])
                groups = [rest[keys == key] for key in np.unique(keys)]
            else:  # time-invariant Delta: one piece
                groups = [rest]
            for idx in groups:  # one piece of Delta(t) per group: one coupling G
                for lo in range(0, idx.size, CHUNK):
                    sel = idx[lo:lo + CHUNK]
                    Xn[sel], dJ[sel] = self._rk4(t[sel], X[sel], U[sel], h)
        return Xn if states else None, dJ

    def _rk4(self, t: np.ndarray, X: np.ndarray, U: np.ndarray, h: float,
             states: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
        """Classical RK4 of eq. (all agents dymamic) for steps in one piece of Delta(t)."""
        sc, B = self.sc, len(t)
        # rho(t) at the RK4 stage times t, t + h/2, t + h of every step, A(rho) of each
        stage_t = t[:, None] + np.array([0.0, h / 2, h])
        A = sc.A(np.asarray(sc.rho.value(stage_t.ravel()), dtype=float)).reshape(
            B, 3, self.n, self.n)
        AT = A.transpose(0, 1, 3, 2)
        G = self.plant.coupling_matrix(float(t[0]) + h / 2)  # the steps' piece of Delta(t)
        bu = U @ self.B1T  # B1 u_i per agent (eq. all agents dymamic), u_0 = 0
        bu[:, 0] = 0.0
        shape, flat = X.shape, (B, X[0].size)
        if isinstance(G, np.ndarray):  # dense: z G' for the whole batch
            GT = G.T

            def couple(Z: np.ndarray) -> np.ndarray:
                return (Z.reshape(flat) @ GT).reshape(shape)
        else:  # sparse (CSR): G z' for the whole batch
            def couple(Z: np.ndarray) -> np.ndarray:
                return (G @ Z.reshape(flat).T).T.reshape(shape)

        def f(s: int, Z: np.ndarray) -> np.ndarray:  # M(t) z + b: (I (x) A) z + G z + b
            return np.matmul(Z, AT[:, s]) + couple(Z) + bu

        half = h / 2
        k1 = f(0, X)
        Z2 = X + half * k1
        k2 = f(1, Z2)
        Z3 = X + half * k2
        k3 = f(1, Z3)
        Z4 = X + h * k3
        Xn = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(2, Z4)) if states else None
        # e'Qe at the four stage states (e_i = x_0 - x_i), RK4 weights 1 2 2 1 (eq. cost
        # function); u'Ru exact for the held input
        S = np.stack((X, Z2, Z3, Z4), axis=1)
        E = S[:, :, :1, :] - S[:, :, 1:, :]
        stage = ((E @ self.Q) * E).sum(axis=(2, 3))
        Uf = U[:, 1:, :]
        uRu = ((Uf @ self.R) * Uf).sum(axis=(1, 2))
        dJ = h / 6 * (stage @ np.array([1.0, 2.0, 2.0, 1.0])) + h * uRu
        return Xn, dJ


def reference_costs(sc: Scenario, tables: dict, neighbors: dict, pinned: dict, h: float,
                    T: float, gains: str, delta: DeltaSchedule | None = None) -> np.ndarray:
    """Return the sampled reference's J(t_k), k = 0..K: J after each step, J[0] = 0.

    The closed loop of :func:`lpv_core.simulate.simulate_sampled` (u_k from the states at
    t_k by eq. (controller), held for h, ``delay`` 0), its J to rounding.  eq.
    (controller) is linear in the states for a given rho: u_i = -K_i(rho) z_i with the
    bracket z = L X, L the (N, N+1) matrix of sum_{j in S^c_i} (x_j - x_i) +
    g_i (x_0 - x_i); K_i(rho_k) (eq. final gain, :meth:`ConsensusBatch.gains`), rho and
    A(rho) at every stage time are computed for a block of steps at once, the loop only
    steps the state (RK4 of eq. all agents dymamic, as :class:`BatchStep`), and the step
    costs of the block are one :class:`BatchStep` call on its states and inputs.  Tables
    on different grids (no :class:`~lpv_core.model.ConsensusBatch`) take
    ``simulate_sampled`` itself, and its states and inputs the batched step cost.

    Parameters
    ----------
    sc : Scenario
    tables, neighbors, pinned : dict
        Follower id -> GainTable, S^c_i and g_i (as ``lpv_bringup.run_report.reference``).
    h, T : float
        Period and horizon [s].
    gains : str
        The gain mode.
    delta : DeltaSchedule, optional
        The run's Delta(t) (default: the scenario's).

    Returns
    -------
    numpy.ndarray
        Shape (K + 1,); inf from the step on which the reference diverges.
    """
    plant = CoupledPlant(sc, delta)
    stepper = BatchStep(plant)
    steps = int(round(T / h))
    J = np.zeros(steps + 1)
    N, N1, n, p = sc.N, sc.N + 1, sc.n, sc.p
    ids = list(range(1, N + 1))
    try:
        batch = ConsensusBatch([tables[i] for i in ids], ids,
                               [list(neighbors[i]) for i in ids],
                               [0 if pinned[i] else None for i in ids])
    except ValueError:  # tables on different grids: the library's loop, costs batched
        from lpv_core.simulate import simulate_sampled

        res = simulate_sampled(sc, tables, neighbors, pinned, period=h, horizon=T,
                               mode=gains, delta=plant.delta, record_every=1)
        K = min(steps, len(res.X) - 1)
        for lo in range(0, K, CHUNK):
            _, dJ = stepper(np.arange(lo, min(K, lo + CHUNK)) * h, res.X[lo:lo + CHUNK],
                            res.U[lo:lo + CHUNK], h)
            J[lo + 1:lo + 1 + dJ.size] = J[lo] + np.cumsum(dJ)
        J[K + 1:] = np.inf
        return J
    L = np.zeros((N, N1))  # the bracket of eq. (controller): z = L X
    for i in ids:
        for j in neighbors[i]:
            L[i - 1, j] += 1.0
            L[i - 1, i] -= 1.0
        if pinned[i]:
            L[i - 1, 0] += 1.0
            L[i - 1, i] -= 1.0
    B1T = stepper.B1T
    delta_ = plant.delta
    random = delta_.u["model"] == "random"
    X = np.array(sc.x0, dtype=float).reshape(N1, n)
    half = h / 2
    for lo in range(0, steps, CHUNK):
        ks = np.arange(lo, min(steps, lo + CHUNK))
        t = ks * h
        Kb = np.stack([batch.gains(float(r)) for r in np.atleast_1d(sc.rho.value(t))])
        stage_t = (t[:, None] + np.array([0.0, half, h])).ravel()
        A = sc.A(np.asarray(sc.rho.value(stage_t), dtype=float)).reshape(ks.size, 3, n, n)
        AT = np.ascontiguousarray(A.transpose(0, 1, 3, 2))
        Xs = np.empty((ks.size, N1, n))
        Us = np.zeros((ks.size, N1, p))
        for b, tk in enumerate(t.tolist()):
            Xs[b] = X
            z = L @ X
            U = Us[b]
            U[1:] = -(Kb[b] @ z[:, :, None])[:, :, 0]  # u_i = -K_i(rho_k) z_i
            if random and delta_.breakpoints(tk, tk + h):  # Delta(t) jumps: the plant
                X = plant.step(tk, X, U, h)[0]
            else:
                G = plant.coupling_matrix(tk + half)
                bu = U @ B1T
                bu[0] = 0.0  # u_0 = 0
                A0, A1, A2 = AT[b]
                k1 = X @ A0 + (G @ X.ravel()).reshape(N1, n) + bu
                Z = X + half * k1
                k2 = Z @ A1 + (G @ Z.ravel()).reshape(N1, n) + bu
                Z = X + half * k2
                k3 = Z @ A1 + (G @ Z.ravel()).reshape(N1, n) + bu
                Z = X + h * k3
                k4 = Z @ A2 + (G @ Z.ravel()).reshape(N1, n) + bu
                X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.abs(X).max() <= 1e6:  # diverged (or not finite): as simulate_sampled
                _, dJ = stepper(t[:b + 1], Xs[:b + 1], Us[:b + 1], h)
                J[lo + 1:lo + b + 2] = J[lo] + np.cumsum(dJ)
                J[lo + b + 1:] = np.inf
                return J
        _, dJ = stepper(t, Xs, Us, h)
        J[lo + 1:lo + 1 + ks.size] = J[lo] + np.cumsum(dJ)
    return J

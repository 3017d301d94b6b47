# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant: N+1 coupled LPV agents with uncertain Delta_ij(t), the protocol, one integrator.

The plant node (plant_sim) and the reference simulator both use :class:`CoupledPlant`
and :meth:`CoupledPlant.step`, so a lockstep live run and the sampled reference agree to
rounding.  The agent node uses :func:`consensus_control`, the protocol of eq. (controller).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

import numpy as np

from .scenario import Scenario

__all__ = ["DeltaSchedule", "CoupledPlant", "HeldStep", "ConsensusBatch",
           "consensus_control", "consensus_error"]


class DeltaSchedule:
    """Delta_ij(t) for every coupling edge, satisfying Delta' Delta <= I (eq. nb).

    Models (``uncertainty.model``): ``nominal`` (Delta = I, the coupling exactly as
    modelled: in Section 4 the springs k = 0.1 as simulated), ``constant`` (Delta =
    value * I), ``random`` (piecewise constant, a new draw every ``hold`` seconds from
    ``seed``).  Class ``unit_interval`` draws scalars in [0, 1] (physical springs,
    errata 11), ``unit_ball`` in [-1, 1]; a non-scalar Delta (m x q) is a draw of that
    scalar times a random matrix of unit spectral norm.  ``per: spring`` gives the edges
    of one group (both directions of a spring) the same Delta, ``per: edge`` draws each
    edge independently.
    """

    def __init__(self, sc: Scenario, model: str | None = None, seed: int | None = None,
                 value: float | None = None, overrides: dict | None = None) -> None:
        u = dict(sc.uncertainty)
        u.update({k: v for k, v in (overrides or {}).items() if v is not None})
        if model is not None:
            u["model"] = model
        if seed is not None:
            u["seed"] = seed
        if value is not None:
            u["value"] = value
        self.u = u
        self.m = sc.m
        self.qmax = max((e.C.shape[0] for e in sc.coupling), default=1)
        self.E = len(sc.coupling)
        self.q = np.array([e.C.shape[0] for e in sc.coupling], dtype=int)
        keys = [e.group if u["per"] == "spring" else f"{e.src}->{e.dst}" for e in sc.coupling]
        uniq = sorted(set(keys))
        self.key_index = np.array([uniq.index(k) for k in keys], dtype=int)
        self.n_keys = len(uniq)
        self.hold = float(u["hold"])
        self._cache: dict[int, np.ndarray] = {}

    @classmethod
    def for_run(cls, sc: Scenario, model: str | None = None,
                seed: int | None = None) -> DeltaSchedule:
        """Delta(t) of a run: the scenario's model, or ``model`` (with ``seed``) overriding it.

        The seed counts only with an overriding model (as the plant node and the bag
        replay apply a run's ``uncertainty``/``seed`` parameters).
        """
        if model:
            return cls(sc, model=model, seed=seed)
        return cls(sc)

    def _eye(self) -> np.ndarray:
        D = np.zeros((self.E, self.m, self.qmax))
        for e in range(self.E):
            k = min(self.m, self.q[e])
            D[e, np.arange(k), np.arange(k)] = 1.0
        return D

    def _draw(self, k: int) -> np.ndarray:
        if k in self._cache:
            return self._cache[k]
        rng = np.random.default_rng([self.u["seed"], k])
        lo = 0.0 if self.u["class"] == "unit_interval" else -1.0
        scal = rng.uniform(lo, 1.0, size=self.n_keys)
        D = np.zeros((self.E, self.m, self.qmax))
        mats = {}
        for e in range(self.E):
            key = self.key_index[e]
            q = self.q[e]
            if self.m == 1 and q == 1:
                D[e, 0, 0] = scal[key]
                continue
            if key not in mats:
                G = rng.standard_normal((self.m, q))
                if self.u["class"] == "unit_interval":
                    G = np.abs(G)
                mats[key] = G / np.linalg.norm(G, 2)
            D[e, :, :q] = scal[key] * mats[key]
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[k] = D
        return D

    def key(self, t: float) -> int:
        """Index of the piece of Delta(t) in force at t (0 for time-invariant models)."""
        if self.u["model"] != "random":
            return 0
        return int(np.floor(t / self.hold + 1e-12))

    def at(self, t: float) -> np.ndarray:
        """Delta_e(t) for every edge e, shape (E, m, qmax) (zero-padded columns)."""
        model = self.u["model"]
        if model == "random":
            return self._draw(self.key(t))
        if 0 not in self._cache:
            scale = 1.0 if model == "nominal" else self.u["value"]
            self._cache[0] = scale * self._eye()
        return self._cache[0]

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Times in (t0, t1) where Delta(t) jumps."""
        if self.u["model"] != "random":
            return []
        k0 = int(np.floor(t0 / self.hold + 1e-12)) + 1
        out = []
        k = k0
        while k * self.hold < t1 - 1e-12:
            if k * self.hold > t0 + 1e-12:
                out.append(k * self.hold)
            k += 1
        return out


def consensus_error(x_i: Sequence[float], neighbours: Sequence[Sequence[float]], pinned: bool,
                    x_leader: Sequence[float] | None) -> list[float]:
    """sum_{j in S^c_i} (x_j - x_i) + g_i (x_0 - x_i), the bracket of eq. (controller).

    Element by element in Python floats, in the order written (neighbours in the order
    given, the leader's term last): the same IEEE operations as the numpy expression
    ``zeros + (x_j - x_i) + ...``, without a numpy call per term.
    """
    z = [0.0] * len(x_i)
    for xj in neighbours:
        z = [a + (b - c) for a, b, c in zip(z, xj, x_i)]
    if pinned:
        z = [a + (b - c) for a, b, c in zip(z, x_leader, x_i)]
    return z


def consensus_control(K_i: Sequence[Sequence[float]], x_i: Sequence[float],
                      neighbours: Sequence[Sequence[float]], pinned: bool,
                      x_leader: Sequence[float] | None) -> tuple[float, ...]:
    """u_i = -K_i(rho) {sum_{j in S^c_i}(x_j - x_i) + g_i (x_0 - x_i)}  (eq. controller).

    Parameters
    ----------
    K_i : sequence of p rows of n floats
        K_i(rho): a (p, n) array or :meth:`lpv_core.gains.GainTable.K_rows`.
    x_i, x_leader : sequence of n floats
        The agent's and the leader's state (x_leader is used only if ``pinned``).
    neighbours : sequence of n-vectors
        x_j for j in S^c_i.
    pinned : bool
        g_i = 1.

    Returns
    -------
    tuple of p floats

    Notes
    -----
    Computed in Python floats, each row product summed left to right (no BLAS, no
    fused multiply-add): the agent node calls this once a step, where a dozen numpy calls
    on 2-vectors cost ~40 us of CPU in a loaded process (measured, lockstep 1/proc), and
    the sampled reference (:mod:`lpv_core.simulate`) calls the same function, so a
    lockstep live run reproduces the reference bit for bit.
    """
    z = consensus_error(x_i, neighbours, pinned, x_leader)
    u = []
    for row in K_i:
        acc = 0.0
        for k, e in zip(row, z):
            acc += k * e
        u.append(-acc)
    return tuple(u)



class ConsensusBatch:
    """eq. (controller) for several followers at once, bit for bit :func:`consensus_control`.

    The followers of one agent process answer the same step from the same inputs: their
    K_i(rho) are interpolated together and their brackets summed together, one numpy
    operation per term instead of a Python loop per follower.  Every operation is the
    elementwise IEEE operation :func:`consensus_control` and
    :meth:`lpv_core.gaintable.GainTable.K_rows` make, in the same order: the bisection and
    ``(1 - w) a + w b`` on the shared grid, ``z + (x_j - x_i)`` neighbour by neighbour
    then the leader's term, ``acc + k e`` left to right, so the sampled reference (which
    calls :func:`consensus_control`) is reproduced exactly.  A follower with fewer terms
    than the longest is padded with ``x_i - x_i`` (+0.0: the bracket, which starts at
    +0.0, never holds -0.0, so adding it changes nothing).

    Parameters
    ----------
    tables : sequence of lpv_core.gaintable.GainTable
        K_i(rho) of each follower, all on one grid (a ValueError otherwise).
    own : sequence of int
        Row of x_i in the state matrix, per follower.
    neighbours : sequence of sequences of int
        Rows of x_j, j in S^c_i, in the order the controller sums them, per follower.
    leaders : sequence of int or None
        Row of x_0 for a pinned follower (g_i = 1), None for g_i = 0.
    """

    def __init__(self, tables: Sequence, own: Sequence[int],
                 neighbours: Sequence[Sequence[int]],
                 leaders: Sequence[int | None]) -> None:
        if not tables:
            raise ValueError("no followers")
        grids = {tuple(float(g) for g in np.asarray(t.grid, dtype=float)) for t in tables}
        shapes = {(t.p, t.n) for t in tables}
        if len(grids) != 1 or len(shapes) != 1:
            raise ValueError("the followers' gain tables are not on one grid with one shape")
        (self._g,), ((self.p, self.n),) = [list(g) for g in grids], shapes
        stacked = np.stack([np.asarray(t.values, dtype=float).reshape(-1, self.p, self.n)
                            for t in tables], axis=1)  # (grid point, follower, p, n)
        self._T = [np.ascontiguousarray(v) for v in stacked]
        self._own = np.asarray(own, dtype=np.intp)
        slots = max(len(nb) for nb in neighbours)
        terms = [[*nb, *[o] * (slots - len(nb)), o if g is None else g]
                 for o, nb, g in zip(own, neighbours, leaders)]
        self._terms = [np.asarray(col, dtype=np.intp) for col in zip(*terms)]
        self.size = len(tables)

    def gains(self, rho: float) -> np.ndarray:
        """K_i(rho) of every follower, shape (followers, p, n): GainTable.K_rows's values."""
        g, T = self._g, self._T
        if len(g) < 2:
            return T[0]
        r = min(max(rho, g[0]), g[-1])
        k = min(max(bisect_right(g, r) - 1, 0), len(g) - 2)
        g0, g1 = g[k], g[k + 1]
        if g1 == g0:  # a switching point: the later entry (eq. switching protocol)
            return T[k + 1]
        w = (r - g0) / (g1 - g0)  # Lemma 1's interpolation, sampled (eq. final gain)
        return (1 - w) * T[k] + w * T[k + 1]

    def controls(self, rho: float, X: np.ndarray) -> np.ndarray:
        """u_i = -K_i(rho) {sum_j (x_j - x_i) + g_i (x_0 - x_i)} for every follower.

        Parameters
        ----------
        rho : float
            The scheduling parameter of the step.
        X : ndarray, shape (rows, n)
            The states the rows given at construction index.

        Returns
        -------
        ndarray, shape (followers, p)
        """
        K = self.gains(rho)
        xi = X[self._own]
        z = np.zeros_like(xi)
        for rows in self._terms:  # the bracket of eq. (controller), term by term
            z = z + (X[rows] - xi)
        acc = np.zeros((self.size, self.p))
        for k in range(self.n):  # the row products, left to right
            acc = acc + K[:, :, k] * z[:, None, k]
        return -acc

class CoupledPlant:
    """x_i' = A(rho(t)) x_i + B1 u_i + B2 sum_{j in N^phi_i} Delta_ij(t) C_ij (x_j - x_i).

    eq. (all agents dymamic) for i = 0..N with u_0 = 0 (the leader is uncontrolled,
    eq. leader dymamic).  States are arrays of shape (N+1, n), inputs (N+1, p).
    """

    def __init__(self, sc: Scenario, delta: DeltaSchedule | None = None) -> None:
        self.sc = sc
        self.delta = delta or DeltaSchedule(sc)
        self.src = np.array([e.src for e in sc.coupling], dtype=int)
        self.dst = np.array([e.dst for e in sc.coupling], dtype=int)
        qmax = self.delta.qmax
        self.C = np.zeros((len(sc.coupling), qmax, sc.n))
        for k, e in enumerate(sc.coupling):
            self.C[k, : e.C.shape[0]] = e.C
        self.Qe = sc.Q
        self._G: np.ndarray | None = None
        self._G_key: int | None = None
        # The step's precomputed operators on the row-major flattened X (length (N+1) n):
        # I_{N+1} (x) A_k for every coefficient of A(rho) = sum_k rho^k A_k, and the weight W
        # with x' W x = sum_i (x_0 - x_i)' Q (x_0 - x_i), the e'Qe part of eq. (cost function).
        N1, n = sc.N + 1, sc.n
        eye = np.eye(N1)
        self._KA = [np.kron(eye, Ak) for Ak in sc.A_coeffs]
        D = np.zeros((sc.N * n, N1 * n))  # e = D x, e_i = x_0 - x_i
        for i in range(sc.N):
            D[i * n:(i + 1) * n, :n] = np.eye(n)
            D[i * n:(i + 1) * n, (i + 1) * n:(i + 2) * n] = -np.eye(n)
        self._W = D.T @ np.kron(np.eye(sc.N), sc.Q) @ D
        self._rk4_weights = np.array([1.0, 2.0, 2.0, 1.0])
        self._base: np.ndarray | None = None
        self._base_key: int | None = None
        # The held step (held) runs on Z = [x | dx/du], (N+1) n by 1 + N p: Bz = [0 | B]
        # puts b = B1 u_i of each follower into its u columns (eq. all agents dymamic,
        # u_0 = 0); R_blk = I_N (x) R gives the u'Ru of eq. (cost function).
        m = sc.N * sc.p
        self._Bz = np.zeros((N1 * n, 1 + m))
        for i in range(1, sc.N + 1):
            self._Bz[i * n:(i + 1) * n, 1 + (i - 1) * sc.p:1 + i * sc.p] = sc.B1
        self._R_blk = np.kron(np.eye(sc.N), sc.R)
        self._w6 = self._rk4_weights[:, None, None] / 6.0

    def coupling_matrix(self, t: float) -> np.ndarray:
        """The linear map X -> B2 sum_j Delta_ij C_ij (x_j - x_i), on row-major flattened X.

        Built once per piece of Delta(t) (cached), so a step costs a few small mat-vecs.
        """
        key = self.delta.key(t)
        if self._G_key == key and self._G is not None:
            return self._G
        sc = self.sc
        N1, n = sc.N + 1, sc.n
        G = np.zeros((N1 * n, N1 * n))
        if self.src.size:
            D = self.delta.at(t)
            blocks = sc.B2 @ np.einsum("emq,eqn->emn", D, self.C)  # B2 Delta_ij C_ij, (E, n, n)
            for e, (j, i) in enumerate(zip(self.src, self.dst)):
                G[i * n:(i + 1) * n, j * n:(j + 1) * n] += blocks[e]
                G[i * n:(i + 1) * n, i * n:(i + 1) * n] -= blocks[e]
        self._G, self._G_key = G, key
        return G

    def rhs(self, t: float, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """State derivative at time t with inputs U (row 0, the leader's, is ignored)."""
        sc = self.sc
        A = sc.A(float(sc.rho.value(t)))
        BU = U @ sc.B1.T
        BU[0] = 0.0  # u_0 = 0: the leader is not controlled
        G = self.coupling_matrix(t)
        return X @ A.T + BU + (G @ X.ravel()).reshape(X.shape)

    def running_cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """sum_i (e_i' Q e_i + u_i' R u_i), the integrand of eq. (cost function)."""
        E = X[0][None, :] - X[1:]
        return float(np.einsum("in,nm,im->", E, self.Qe, E)
                     + np.einsum("ip,pq,iq->", U[1:], self.sc.R, U[1:]))

    def system_matrix(self, t: float, key: int) -> np.ndarray:
        """M(t) = I_{N+1} (x) A(rho(t)) + G: x' = M(t) x + b on the flattened state.

        eq. (all agents dymamic) with the coupling of piece ``key`` of Delta(t) (a piece is
        constant on a step's sub-interval, :meth:`step`).
        """
        return self._matrix_at(float(self.sc.rho.value(t)), key)

    def _matrix_at(self, rho: float, key: int) -> np.ndarray:
        if self._base_key != key:  # G + I (x) A_0, once per piece of Delta(t)
            t = key * self.delta.hold if self.delta.u["model"] == "random" else 0.0
            self._base = self.coupling_matrix(t) + self._KA[0]
            self._base_key = key
        M = self._base
        power = 1.0
        for KA in self._KA[1:]:
            power *= rho
            M = M + power * KA
        return M

    def step(self, t: float, X: np.ndarray, U: np.ndarray, h: float) -> tuple[np.ndarray, float]:
        """Integrate [t, t+h] with U held (zero-order hold): classical RK4, split at Delta jumps.

        Returns the state at t+h and the cost accumulated over the step (the e'Qe part
        integrated with the state, the u'Ru part exact for the held input).  The same as
        ``self.held(t, X, h).apply(U)``: the lockstep plant builds the :class:`HeldStep`
        while it waits for the controls and applies them when they are in; the sampled
        reference calls this.  Both run the same operations, so a lockstep run equals
        the reference bit for bit.
        """
        return self.held(t, X, h).apply(U)

    def held(self, t: float, X: np.ndarray, h: float) -> HeldStep:
        """The step [t, t+h] from X as a map of the input held over it (:class:`HeldStep`).

        Notes
        -----
        On each sub-interval [a, b] between jumps of Delta(t), the right-hand side of
        eq. (all agents dymamic) is linear, x' = M(t) x + b with b = B1 u held: RK4 takes
        M at a, (a+b)/2 and b (:meth:`system_matrix`, rho(t) exact at each stage) and the
        sub-interval's own piece of Delta.  Decision: at a jump the whole sub-interval
        uses the piece in force on it (the stage at its right end included).  RK4 is
        linear in (x, u): each stage state is x_s = v_s + G_s u, and the step is run on
        Z = [v | G] at once (the u-independent part v and the sensitivity G together),
        with the cost's stage values x_s' W x_s as the quadratic form sum_s w_s Z_s' W Z_s
        in [1, u].  Algebraically the classical RK4 of :meth:`step_held`, stage by stage
        (equal to rounding, tests/test_plant_step.py).
        """
        subs, rho = self._subintervals(t, ((None, h),))
        Z = np.zeros_like(self._Bz)
        Z[:, 0] = X.ravel()
        H = np.zeros((Z.shape[1], Z.shape[1]))
        matrix, Bz, W, w6 = self._matrix_at, self._Bz, self._W, self._w6
        for (a, dt, _j), (r1, r2, r3) in zip(subs, rho):
            key = self.delta.key(a + dt / 2)
            S, Z = _rk4_stages(matrix(r1, key), matrix(r2, key), matrix(r3, key), dt, Z, Bz)
            H += dt * (w6 * (S.transpose(0, 2, 1) @ (W @ S))).sum(axis=0)
        H[1:, 1:] += h * self._R_blk  # u'Ru, exact for the held u
        return HeldStep(t, X, Z, H)

    def _subintervals(self, t: float, pieces) -> tuple[list, list]:
        """Return the sub-intervals of ``pieces`` from t and rho at their stage times.

        Each piece is cut at the jumps of Delta(t) into (start, length, piece index);
        rho is taken at each one's three RK4 stage times in one call.
        """
        subs = []  # (start, length, piece)
        lo = t
        for j, (_U, dur) in enumerate(pieces):
            cuts = [lo, *self.delta.breakpoints(lo, lo + dur), lo + dur]
            subs.extend((a, b - a, j) for a, b in zip(cuts[:-1], cuts[1:]))
            lo += dur
        stage_t = [(a, a + dt / 2, a + dt) for a, dt, _j in subs]
        return subs, self.sc.rho.value(np.array(stage_t)).tolist()

    def step_held(self, t: float, X: np.ndarray,
                  pieces: Sequence[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
        """Integrate from t through ``pieces`` in turn: (U held, for that many seconds) each.

        The realtime plant's step is two pieces (the previous u until the controls
        arrive, the new one after, :class:`plant_sim.clocks.Realtime`) and so is the
        delayed reference (:func:`lpv_core.simulate.simulate_sampled`): both call this
        with the same pieces.  Each piece is split at the jumps of Delta(t) and every
        sub-interval is one classical RK4 step stage by stage (the Notes of :meth:`held`,
        on the state alone: the realtime plant knows its pieces only at the tick); what
        the sub-intervals share is computed once for all (rho at every stage time, B1 u
        and u'Ru of every piece), numpy calls being what a step costs.
        """
        sc = self.sc
        n1 = len(pieces)
        Us = np.array([U for U, _ in pieces])  # (pieces, N+1, p)
        B = Us @ sc.B1.T  # b = B1 u per piece, eq. (all agents dymamic)
        B[:, 0] = 0.0  # u_0 = 0: the leader is not controlled
        B = B.reshape(n1, -1)
        Uf = Us[:, 1:]
        uRu = ((Uf @ sc.R) * Uf).reshape(n1, -1).sum(axis=1).tolist()
        subs, rho = self._subintervals(t, pieces)
        x = X.ravel()
        dJ = 0.0
        matrix = self._matrix_at
        for (a, dt, j), (r1, r2, r3) in zip(subs, rho):
            key = self.delta.key(a + dt / 2)
            x, dq = self._rk4_linear(matrix(r1, key), matrix(r2, key), matrix(r3, key), dt,
                                     x, B[j])
            dJ += dq + uRu[j] * dt
        return x.reshape(X.shape), dJ

    def _rk4_linear(self, M1: np.ndarray, M2: np.ndarray, M3: np.ndarray, dt: float,
                    x: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
        """One classical RK4 step of x' = M(t) x + b over dt, with the cost quadrature.

        M1, M2, M3: M at the start, the middle and the end of the step.
        """
        S, x_end = _rk4_stages(M1, M2, M3, dt, x, b)
        c = ((S @ self._W) * S).sum(axis=1)  # x_s' W x_s = sum_i e_i' Q e_i at each stage
        return x_end, dt / 6 * float(self._rk4_weights @ c)


def _rk4_stages(M1: np.ndarray, M2: np.ndarray, M3: np.ndarray, dt: float, z: np.ndarray,
                b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of z' = M(t) z + b over dt: the four stage states and the end.

    M1, M2, M3: M at the start, the middle and the end of the step; z and b are a state
    and its input term, or (:meth:`CoupledPlant.held`) their columns side by side.
    """
    half = dt / 2
    k1 = M1 @ z + b
    z2 = z + half * k1
    k2 = M2 @ z2 + b
    z3 = z + half * k2
    k3 = M2 @ z3 + b
    z4 = z + dt * k3
    k4 = M3 @ z4 + b
    return np.array((z, z2, z3, z4)), z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class HeldStep:
    """One step of :class:`CoupledPlant` from a known state, as a map of the held input.

    Built by :meth:`CoupledPlant.held` before the step's controls are known (the lockstep
    plant builds it while it waits for them); :meth:`apply` is then two small products.

    Attributes
    ----------
    t : float
        Start of the step.
    X : ndarray, shape (N+1, n)
        The state it starts from (the very array: :class:`plant_sim.clocks.Lockstep`
        checks it is the one it integrates).
    """

    __slots__ = ("t", "X", "_Z", "_H")

    def __init__(self, t: float, X: np.ndarray, Z: np.ndarray, H: np.ndarray) -> None:
        self.t, self.X, self._Z, self._H = t, X, Z, H

    def apply(self, U: np.ndarray) -> tuple[np.ndarray, float]:
        """The state at t+h and the step's cost (eq. cost function) with U (N+1, p) held.

        Row 0 of U (the leader's) is ignored: u_0 = 0 (eq. leader dymamic).
        """
        z = np.empty(self._Z.shape[1])
        z[0] = 1.0
        z[1:] = U[1:].ravel()
        return (self._Z @ z).reshape(self.X.shape), float(z @ (self._H @ z))

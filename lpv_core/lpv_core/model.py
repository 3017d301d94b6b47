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

from ._kernels import (
    consensus_batch,
    csr_int32,
    poly_matrices,
    rk4_free_piece,
    rk4_held_piece,
    rk4_held_step,
    rk4_input_piece,
)
from .scenario import Scenario

__all__ = ["DeltaSchedule", "CoupledPlant", "HeldStep", "ConsensusBatch", "consensus_terms",
           "consensus_controls",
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
        self._own, self._terms = consensus_terms(own, neighbours, leaders)
        self.size = len(tables)
        # the compiled form's arrays (controls): the grid, every K_i, the terms' rows
        self._grid = np.asarray(self._g, dtype=float)
        self._T4 = np.ascontiguousarray(stacked)
        self._rows = np.ascontiguousarray(np.stack(self._terms), dtype=np.intp)
        #: rows the state matrix of :meth:`controls` needs at least
        self.rows = 1 + max(int(self._own.max()), *(int(t.max()) for t in self._terms))

    @property
    def operands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The compiled form's arrays: the grid, every K_i, the row of each x_i, the terms'.

        In ``lpv_core._kernels.consensus_batch``'s order (``serve_controls`` takes them
        too: a hub's controls and their messages in one call).
        """
        return self._grid, self._T4, self._own, self._rows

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

        Notes
        -----
        Compiled (``lpv_core._kernels.consensus_batch``): the operations of
        :meth:`gains` and :func:`consensus_controls` in their order, so their result bit
        for bit (tests/test_consensus_batch.py), in one call.
        """
        U = np.empty((self.size, self.p))
        consensus_batch(float(rho), self._grid, self._T4, np.ascontiguousarray(X, dtype=float),
                        self._own, self._rows, U)
        return U


def consensus_terms(own: Sequence[int], neighbours: Sequence[Sequence[int]],
                    leaders: Sequence[int | None]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The rows of eq. (controller)'s bracket for several followers, term by term.

    Returns ``(own, terms)``: the row of x_i per follower, and per term (neighbour by
    neighbour in the controller's order, then the leader's) the row of that term per
    follower, padded with x_i itself (see :class:`ConsensusBatch`).
    """
    slots = max(len(nb) for nb in neighbours)
    terms = [[*nb, *[o] * (slots - len(nb)), o if g is None else g]
             for o, nb, g in zip(own, neighbours, leaders)]
    return (np.asarray(own, dtype=np.intp),
            [np.asarray(col, dtype=np.intp) for col in zip(*terms)])


def consensus_controls(K: np.ndarray, X: np.ndarray, own: np.ndarray,
                       terms: list[np.ndarray]) -> np.ndarray:
    """u_i = -K_i {sum_j (x_j - x_i) + g_i (x_0 - x_i)} (eq. controller) for many followers.

    ``K`` of shape (followers, p, n); ``own`` and ``terms`` from :func:`consensus_terms`.
    The same IEEE operations in the same order as :func:`consensus_control`, elementwise.
    """
    xi = X[own]
    z = np.zeros_like(xi)
    for rows in terms:  # the bracket of eq. (controller), term by term
        z = z + (X[rows] - xi)
    acc = np.zeros(K.shape[:2])
    for k in range(K.shape[2]):  # the row products, left to right
        acc = acc + K[:, :, k] * z[:, None, k]
    return -acc

#: Flattened state sizes (N+1) n up to this keep the coupling as a dense matrix: a dense
#: mat-vec of this size costs less than scipy.sparse's per-call overhead (measured,
#: bench/RESULTS.md "The linear step"); above it the coupling is a CSR matrix.
DENSE_COUPLING_MAX = 96


def _one_call_form(sc: Scenario, delta: DeltaSchedule) -> tuple[int, np.ndarray] | None:
    """rho(t)'s form for ``rk4_held_step`` (kind, 4 constants), or None for the general step.

    One call needs a Delta(t) without jumps (every model but 'random') and a rho(t) in
    closed form (:meth:`lpv_core.scenario.RhoSignal.closed_form`); a table, or a random
    Delta, goes through the sub-intervals in Python.
    """
    form = sc.rho.closed_form()
    if delta.u["model"] == "random" or form is None:
        return None
    return form[0], np.array(form[1], dtype=float)


class CoupledPlant:
    """x_i' = A(rho(t)) x_i + B1 u_i + B2 sum_{j in N^phi_i} Delta_ij(t) C_ij (x_j - x_i).

    eq. (all agents dymamic) for i = 0..N with u_0 = 0 (the leader is uncontrolled,
    eq. leader dymamic).  States are arrays of shape (N+1, n), inputs (N+1, p).

    Every step costs O(N + E) (N followers, E coupling edges): A(rho) acts agent by agent
    (I_{N+1} (x) A(rho) is never formed), the coupling is the edge list's operator
    (:meth:`coupling_matrix`, sparse above :data:`DENSE_COUPLING_MAX`), and the cost's
    e'Qe is summed agent by agent.  No (N+1) n square matrix is built per step.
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
        self._G = None
        self._G_key: int | None = None
        self._dense = (sc.N + 1) * sc.n <= DENSE_COUPLING_MAX
        self._rk4_weights = np.array([1.0, 2.0, 2.0, 1.0])
        self._B1T = np.ascontiguousarray(sc.B1.T)
        # the compiled step's constants and scratch (step_held)
        self._B1 = np.ascontiguousarray(sc.B1, dtype=float)
        self._R = np.ascontiguousarray(sc.R, dtype=float)
        self._Q = np.ascontiguousarray(sc.Q, dtype=float)
        self._work: np.ndarray | None = None
        self._A_coeffs = np.ascontiguousarray(np.asarray(sc.A_coeffs, dtype=float))
        self._csr_key: int | None = None
        self._csr_arrays: tuple | None = None
        self._one_call = _one_call_form(sc, self.delta)
        self._As3 = np.empty((3, sc.n, sc.n))  # rk4_held_step's A(rho) at the stage times

    def warm(self, h: float) -> None:
        """Pay every first-call cost of a step now, before a run's clock starts.

        One lockstep step and one realtime split step from a zero state at t = 0, results
        discarded: the coupling operator of Delta's first piece is built (importing
        scipy.sparse above :data:`DENSE_COUPLING_MAX`), with its CSR form for the compiled
        step.  Measured: at N = 50 the realtime plant's first step imported scipy.sparse
        and collected garbage for 150+ ms, every control of the next steps came late and
        the loop diverged.  The caches hold what any step from t = 0 builds (the same
        values): a warmed plant's trajectory is bit for bit an unwarmed one's.
        """
        X = np.zeros((self.sc.N + 1, self.sc.n))
        U = np.zeros((self.sc.N + 1, self.sc.p))
        self.held(0.0, X, h).apply(U)
        self.step_held(0.0, X, ((U, h / 2), (U, h / 2)))

    def coupling_matrix(self, t: float):
        """The linear map x -> B2 sum_j Delta_ij C_ij (x_j - x_i), on row-major flattened X.

        Built once per piece of Delta(t) (cached) from the edge list: a CSR matrix with
        2 E blocks of n x n (a dense array for small networks, :data:`DENSE_COUPLING_MAX`);
        either supports ``G @ x``.
        """
        key = self.delta.key(t)
        if self._G_key == key and self._G is not None:
            return self._G
        sc = self.sc
        N1, n = sc.N + 1, sc.n
        size = N1 * n
        if self.src.size:
            D = self.delta.at(t)
            blocks = sc.B2 @ np.einsum("emq,eqn->emn", D, self.C)  # B2 Delta_ij C_ij, (E, n, n)
            r = np.arange(n)
            # block (i, j) += B_e and block (i, i) -= B_e for every edge e = (j -> i)
            rows = (self.dst[:, None, None] * n + r[None, :, None]) + 0 * r[None, None, :]
            cols_j = (self.src[:, None, None] * n + r[None, None, :]) + 0 * r[None, :, None]
            cols_i = (self.dst[:, None, None] * n + r[None, None, :]) + 0 * r[None, :, None]
            rr = np.concatenate([rows.ravel(), rows.ravel()])
            cc = np.concatenate([cols_j.ravel(), cols_i.ravel()])
            vv = np.concatenate([blocks.ravel(), -blocks.ravel()])
        else:
            rr = cc = np.zeros(0, dtype=int)
            vv = np.zeros(0)
        if self._dense:
            G = np.zeros((size, size))
            np.add.at(G, (rr, cc), vv)
        else:
            from scipy.sparse import coo_matrix

            G = coo_matrix((vv, (rr, cc)), shape=(size, size)).tocsr()  # duplicates summed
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
        """M(t) = I_{N+1} (x) A(rho(t)) + G as a dense matrix: x' = M(t) x + b.

        eq. (all agents dymamic) with the coupling of piece ``key`` of Delta(t).  For
        checks on small networks only: a step never forms it (:meth:`_operator`).
        """
        A, G = self._operator(float(self.sc.rho.value(t)), key)
        dense = G.toarray() if hasattr(G, "toarray") else np.asarray(G)
        return np.kron(np.eye(self.sc.N + 1), A) + dense

    def _operator(self, rho: float, key: int) -> tuple[np.ndarray, object]:
        """(A(rho), G) of x' = (I (x) A(rho)) x + G x for piece ``key`` of Delta(t)."""
        t = key * self.delta.hold if self.delta.u["model"] == "random" else 0.0
        return self.sc.A(rho), self.coupling_matrix(t)

    def _stage_cost(self, S: np.ndarray) -> np.ndarray:
        """sum_i e_i' Q e_i, e_i = x_0 - x_i, at each stage state (rows of S, flattened X)."""
        n = self.sc.n
        X = S.reshape(S.shape[0], -1, n)
        E = X[:, :1, :] - X[:, 1:, :]
        return np.einsum("sin,nm,sim->s", E, self.Qe, E)

    def _input_term(self, U: np.ndarray) -> np.ndarray:
        """Input term b = B1 u_i per agent, flattened, u_0 = 0 (eq. all agents dymamic)."""
        b = U @ self._B1T
        b[0] = 0.0  # u_0 = 0: the leader is not controlled
        return b.ravel()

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
        M at a, (a+b)/2 and b (rho(t) exact at each stage) and the sub-interval's own
        piece of Delta.  Decision: at a jump the whole sub-interval uses the piece in force
        on it (the stage at its right end included).  RK4 is linear in (x, u): every stage
        state is x_s = v_s + w_s, v_s from X with no input and w_s from a zero state with
        the input.  This runs the v part now (what needs only t and X: the lockstep plant
        does it while the agents compute) and :meth:`HeldStep.apply` the w part and the
        cost's stage values; both are O(N + E), compiled (``lpv_core._kernels``:
        ``rk4_free_piece``, ``rk4_input_piece``).  The sampled reference's :meth:`step` is
        the same two calls, so a lockstep run equals it bit for bit; :meth:`_step_numpy`
        keeps the numpy form (equal to rounding, tests/test_kernels.py).  Algebraically the
        classical RK4 of :meth:`step_held`, stage by stage (tests/test_plant_step.py).
        """
        subs, rho = self._subintervals(t, ((None, h),))
        size = X.size
        work = self._scratch(size)
        As = self._A_at(rho)  # A(rho) at every stage time
        v = np.ascontiguousarray(X, dtype=float).ravel()
        ops, stages = [], []
        for s, (a, dt, _j) in enumerate(subs):
            op = (As[3 * s], As[3 * s + 1], As[3 * s + 2],
                  *self._csr(self.delta.key(a + dt / 2)), dt)
            S, out = np.empty((4, size)), np.empty(size)
            rk4_free_piece(dt, *op[:6], v, S, out, work)  # compiled (lpv_core._kernels)
            ops.append(op)
            stages.append(S)
            v = out
        return HeldStep(self, t, X, h, ops, stages, v)

    def _A_at(self, rho: list) -> np.ndarray:
        """A(rho) (eq. all agents dymamic) at every rho of ``rho`` (a list of stage triples).

        Compiled (``lpv_core._kernels.poly_matrices``): each matrix is ``Scenario.A(r)``
        bit for bit, one call for the step's stage times (numpy's einsum for the stack took
        about 40 us after an idle gap, the kernel a few).
        """
        r = [x for tr in rho for x in tr]
        n = self._A_coeffs.shape[1]
        out = np.empty((len(r), n, n))
        poly_matrices(r, self._A_coeffs, out)
        return out

    def _scratch(self, size: int) -> np.ndarray:
        """The compiled steps' scratch space (11 states), allocated once per size."""
        if self._work is None or self._work.shape[0] < 11 * size:
            self._work = np.empty(11 * size)
        return self._work

    def _step_numpy(self, t: float, X: np.ndarray, U: np.ndarray,
                    h: float) -> tuple[np.ndarray, float]:
        """:meth:`step` in numpy (``held`` and ``apply`` in turn): the oracle of the tests."""
        subs, rho = self._subintervals(t, ((None, h),))
        v, b = X.ravel(), self._input_term(U)
        w = np.zeros_like(v)
        dJ = 0.0
        for (a, dt, _j), (r1, r2, r3) in zip(subs, rho):
            A1, G = self._operator(r1, self.delta.key(a + dt / 2))
            op = (A1, self.sc.A(r2), self.sc.A(r3), G, dt)
            V, v = _rk4_stages(op, v, None)
            W, w = _rk4_stages(op, w, b)
            dJ += dt / 6 * float(self._rk4_weights @ self._stage_cost(V + W))
        Uf = U[1:]
        dJ += h * float(((Uf @ self.sc.R) * Uf).sum())
        return (v + w).reshape(X.shape), dJ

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
        stage_t = [x for a, dt, _j in subs for x in (a, a + dt / 2, a + dt)]
        r = self.sc.rho.values(stage_t)  # floats, no numpy call (Scenario's RhoSignal)
        return subs, [r[i:i + 3] for i in range(0, len(r), 3)]

    def step_held(self, t: float, X: np.ndarray,
                  pieces: Sequence[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
        """Integrate from t through ``pieces`` in turn: (U held, for that many seconds) each.

        The realtime plant's step is two pieces (the previous u until the controls
        arrive, the new one after, :class:`plant_sim.clocks.Realtime`) and so is the
        delayed reference (:func:`lpv_core.simulate.simulate_sampled`): both call this
        with the same pieces.  Each piece is split at the jumps of Delta(t) and every
        sub-interval is one classical RK4 step stage by stage (the Notes of :meth:`held`,
        on the state alone: the realtime plant knows its pieces only at the tick), O(N + E)
        each.
        """
        one = self._one_call
        if one is not None and X.dtype == np.float64 and X.ndim == 2 and X.flags.c_contiguous:
            # Delta never jumps, rho(t) closed form: the whole step in one compiled call,
            # the operations of the path below (bit for bit, tests/test_kernels.py)
            out = np.empty_like(X)
            dJ = rk4_held_step(t, pieces, one[0], one[1], self._A_coeffs, *self._csr(0), X,
                               self._B1, self._R, self._Q, out, self._scratch(X.size),
                               self._As3)
            return out, dJ
        subs, rho = self._subintervals(t, pieces)
        size = X.size
        work = self._scratch(size)
        x = np.ascontiguousarray(X, dtype=float).ravel()
        Us = [np.ascontiguousarray(U, dtype=float) for U, _ in pieces]
        As = self._A_at(rho)  # A(rho) at every stage time, at once
        dJ = 0.0
        for s, ((a, dt, j), _r) in enumerate(zip(subs, rho)):
            key = self.delta.key(a + dt / 2)
            ptr, idx, val = self._csr(key)
            out = work[9 * size + (s % 2) * size:9 * size + (s % 2 + 1) * size]
            # the compiled RK4 sub-interval (lpv_core._kernels): the same step as
            # _step_held_numpy to rounding, the one the plant and the delayed reference run
            dJ += rk4_held_piece(dt, As[3 * s], As[3 * s + 1], As[3 * s + 2], ptr, idx, val,
                                 x, Us[j], self._B1, self._R, self._Q, out, work)
            x = out
        return x.reshape(X.shape).copy(), dJ

    def _csr(self, key: int) -> tuple:
        """The coupling of piece ``key`` of Delta(t) as int32 CSR arrays (cached per key)."""
        if self._csr_key != key or self._csr_arrays is None:
            _A, G = self._operator(0.0, key)  # the piece's G, as every step takes it
            self._csr_arrays, self._csr_key = csr_int32(G), key
        return self._csr_arrays

    def _step_held_numpy(self, t: float, X: np.ndarray,
                         pieces: Sequence[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
        """:meth:`step_held` in numpy, stage by stage: the oracle of tests/test_kernels.py."""
        sc = self.sc
        R = sc.R
        B = [self._input_term(U) for U, _ in pieces]
        uRu = [float(((U[1:] @ R) * U[1:]).sum()) for U, _ in pieces]
        subs, rho = self._subintervals(t, pieces)
        x = X.ravel()
        dJ = 0.0
        w = self._rk4_weights
        for (a, dt, j), (r1, r2, r3) in zip(subs, rho):
            key = self.delta.key(a + dt / 2)
            A1, G = self._operator(r1, key)
            S, x = _rk4_stages((A1, sc.A(r2), sc.A(r3), G, dt), x, B[j])
            dJ += dt / 6 * float(w @ self._stage_cost(S)) + uRu[j] * dt
        return x.reshape(X.shape), dJ


def _apply_op(A: np.ndarray, G, z: np.ndarray, n: int) -> np.ndarray:
    """M z = (I (x) A) z + G z on a flattened state, O(N + E): A agent by agent."""
    return (z.reshape(-1, n) @ A.T).ravel() + G @ z


def _rk4_stages(op: tuple, z: np.ndarray, b: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of z' = M(t) z + b over dt: the four stage states and the end.

    ``op`` = (A1, A2, A3, G, dt): A(rho) at the start, the middle and the end of the
    step, the coupling G of its piece of Delta(t).  ``b`` None is b = 0.
    """
    A1, A2, A3, G, dt = op
    n = A1.shape[0]
    half = dt / 2
    k1 = _apply_op(A1, G, z, n)
    if b is not None:
        k1 = k1 + b
    z2 = z + half * k1
    k2 = _apply_op(A2, G, z2, n)
    if b is not None:
        k2 = k2 + b
    z3 = z + half * k2
    k3 = _apply_op(A2, G, z3, n)
    if b is not None:
        k3 = k3 + b
    z4 = z + dt * k3
    k4 = _apply_op(A3, G, z4, n)
    if b is not None:
        k4 = k4 + b
    return np.array((z, z2, z3, z4)), z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class HeldStep:
    """One step of :class:`CoupledPlant` from a known state, as a map of the held input.

    Built by :meth:`CoupledPlant.held` before the step's controls are known (the lockstep
    plant builds it while it waits for them): the input-free part of every RK4 stage.
    :meth:`apply` adds the input's part (RK4 from a zero state, O(N + E)) and the cost.

    Attributes
    ----------
    t : float
        Start of the step.
    X : ndarray, shape (N+1, n)
        The state it starts from (the very array: :class:`plant_sim.clocks.Lockstep`
        checks it is the one it integrates).
    """

    __slots__ = ("t", "X", "_plant", "_h", "_ops", "_stages", "_v")

    def __init__(self, plant: CoupledPlant, t: float, X: np.ndarray, h: float, ops: list,
                 stages: list, v: np.ndarray) -> None:
        self.t, self.X, self._plant, self._h = t, X, plant, h
        self._ops, self._stages, self._v = ops, stages, v

    def apply(self, U: np.ndarray) -> tuple[np.ndarray, float]:
        """The state at t+h and the step's cost (eq. cost function) with U (N+1, p) held.

        Row 0 of U (the leader's) is ignored: u_0 = 0 (eq. leader dymamic).
        """
        plant = self._plant
        U = np.ascontiguousarray(U, dtype=float)
        b = plant._input_term(U)
        size = self._v.size
        w, work = np.zeros(size), plant._scratch(size)
        dJ = 0.0
        for op, V in zip(self._ops, self._stages):
            out = np.empty(size)
            # compiled (lpv_core._kernels): the input's RK4 part and e'Qe at V + W
            dJ += rk4_input_piece(op[6], *op[:6], w, b, V, plant._Q, out, work)
            w = out
        Uf = U[1:]
        dJ += self._h * float(((Uf @ plant.sc.R) * Uf).sum())  # u'Ru, exact for the held u
        return (self._v + w).reshape(self.X.shape), dJ

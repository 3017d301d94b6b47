# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Reference simulator: continuous-time and sampled (zero-order hold) closed loops.

* :func:`simulate_continuous`: u_i(t) = -K_i(rho(t)){...} (eq. controller) evaluated
  continuously with the exact K_i of eq. (final gain) (or the switching gains), adaptive
  RK45 restarted at every Delta(t) jump and at every gain breakpoint (corners for the
  interpolated schedule, switching points for the switching one, located as events).
* :func:`simulate_sampled`: u held over [t_k, t_k + h] (zero-order hold), computed from the
  gain *tables* exactly as the agent nodes do, integrated with
  :meth:`CoupledPlant.step`, the integrator of the plant node.
* :func:`open_loop`: u = 0 (the "without control forces" accelerations of Fig. acce).

J is eq. (cost function) over [0, horizon] (errata 12).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .gains import GainTable
from .model import (
    ConsensusBatch,
    CoupledPlant,
    DeltaSchedule,
    consensus_control,
    consensus_controls,
    consensus_terms,
)
from .scenario import Scenario

__all__ = ["SimResult", "simulate_continuous", "simulate_sampled", "open_loop",
           "controls_from", "summary", "cost_over", "tables_of", "crossing_times",
           "DeltaSchedule"]


@dataclass
class SimResult:
    """Trajectories on an output grid and the cost of one closed (or open) loop run.

    Row k of every array is time ``t[k]``; axis 1 is the agent, 0 the leader and 1..N the
    followers (follower i is ``X[:, i]``).  For the mass-spring-damper helper (n = 2,
    p = 1) a state is (alpha_i [m], alpha_i_dot [m/s]) and u_i is a force [N].

    Attributes
    ----------
    kind : str
        ``"continuous"``, ``"sampled"`` or ``"open_loop"``.
    mode : str
        The gains: ``"interpolated"``, ``"switching"`` (``"none"`` for the open loop).
    t : ndarray, shape (T,)
        Output times [s]: every ``out_dt`` (continuous), every period h (sampled).
    X : ndarray, shape (T, N+1, n)
        States x_i(t) of eq. (all agents dymamic).
    U : ndarray, shape (T, N+1, p)
        Controls u_i(t) of eq. (controller) (sampled: the value held from t[k]); row 0,
        the leader's, is zero.
    dX : ndarray, shape (T, N+1, n)
        State derivatives (accelerations [m/s^2] in column 1 for the MSD).
    J : float
        The cost of eq. (cost function) over [0, horizon] (inf if the loop diverged, NaN
        for the open loop); :func:`cost_over` gives it over a slice of time.
    period : float or None
        The sampling period h [s] of a sampled run.
    headway : float
        delta_x [m], the desired spacing in :attr:`rel_distance`.
    """

    kind: str
    mode: str
    t: np.ndarray
    X: np.ndarray      # (T, N+1, n)
    U: np.ndarray      # (T, N+1, p)
    dX: np.ndarray     # (T, N+1, n) state derivatives (accelerations for the MSD)
    J: float
    period: float | None = None
    headway: float = 1.0

    @property
    def rel_distance(self) -> np.ndarray:
        """alpha_i - alpha_{i-1} + delta_x for i = 1..N, shape (T, N) (state component 0)."""
        pos = self.X[:, :, 0]
        return pos[:, 1:] - pos[:, :-1] + self.headway

    @property
    def errors(self) -> np.ndarray:
        """e_i = x_0 - x_i, shape (T, N, n)."""
        return self.X[:, :1, :] - self.X[:, 1:, :]


def crossing_times(rho_fn, levels: list[float], horizon: float, samples: int = 20001
                   ) -> list[float]:
    """Times in (0, horizon) where rho(t) crosses one of ``levels`` (gain breakpoints)."""
    from scipy.optimize import brentq

    t = np.linspace(0.0, horizon, samples)
    r = np.asarray(rho_fn(t), dtype=float)
    out = []
    for lv in levels:
        d = r - lv
        for k in np.nonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)[0]:
            out.append(float(brentq(lambda tt, lv=lv: float(rho_fn(tt)) - lv, t[k],
                                    t[k + 1], xtol=1e-13)))
    return sorted(tt for tt in out if 0.0 < tt < horizon)


def controls_from(sc: Scenario, K_of: Callable[[int, float], np.ndarray], X: np.ndarray,
                  rho: float, S_c: list, g: np.ndarray) -> np.ndarray:
    """u_i for every follower from the protocol of eq. (controller); row 0 (leader) is zero."""
    U = np.zeros((sc.N + 1, sc.p))
    x = np.asarray(X, dtype=float).tolist()
    for i in range(1, sc.N + 1):
        U[i] = consensus_control(K_of(i, rho), x[i], [x[j] for j in S_c[i]], bool(g[i]), x[0])
    return U


def _finish(kind, mode, plant, sc, K_of, ts, Xs, J, S_c, g, period=None,
            controls=None) -> SimResult:
    if controls is None and K_of is not None:
        def controls(t, X):
            return controls_from(sc, K_of, X, float(sc.rho.value(t)), S_c, g)
    Us = np.array([controls(t, X) for t, X in zip(ts, Xs)]) if controls is not None \
        else np.zeros((len(ts), sc.N + 1, sc.p))
    dXs = np.array([plant.rhs(t, X, U) for t, X, U in zip(ts, Xs, Us)])
    return SimResult(kind, mode, np.asarray(ts), np.asarray(Xs), Us, dXs, float(J), period,
                     sc.simulation.headway)


def simulate_continuous(design, mode: str = "interpolated", delta: DeltaSchedule | None = None,
                        horizon: float | None = None, out_dt: float = 0.01,
                        rtol: float = 1e-8, atol: float = 1e-10) -> SimResult:
    """Continuous-time closed loop with exact gains; J by integrating the cost with the state.

    Parameters
    ----------
    design : Design
        The design (:func:`lpv_core.design.synthesize`).
    mode : str
        ``"interpolated"`` (Lemma 1, eq. final gain) or ``"switching"``.
    delta : DeltaSchedule, optional
        Delta(t) of the run (default: the scenario's ``uncertainty``), e.g.
        ``DeltaSchedule(sc, model="random", seed=3)`` or ``model="constant", value=0.5``.
    horizon : float, optional
        [s] (default the scenario's).
    out_dt : float
        Output grid step [s] of the :class:`SimResult`.
    """
    sc = design.scenario
    gd = design.graphs
    plant = CoupledPlant(sc, delta)
    horizon = horizon or sc.simulation.horizon
    N1, n = sc.N + 1, sc.n

    memo: dict = {}

    def K_of(i, rho):
        if memo.get("rho") != rho:  # one Y_rho inverse per evaluation, shared by all i
            memo["rho"], memo["K"] = rho, design.K_base(rho, mode)
        return memo["K"] / gd.vartheta[i]

    # eq. (controller) for every follower at once: K_i(rho) = K(rho) / vartheta_i
    # (eq. final gain), the bracket term by term as consensus_control sums it
    ids = range(1, sc.N + 1)
    own, terms = consensus_terms(list(ids), [list(gd.S_c[i]) for i in ids],
                                 [0 if gd.g[i] else None for i in ids])
    inv = np.asarray([gd.vartheta[i] for i in ids], dtype=float)[:, None, None]

    def controls(t, X):
        rho = float(sc.rho.value(t))
        if memo.get("rho") != rho:
            memo["rho"], memo["K"] = rho, design.K_base(rho, mode)
        U = np.zeros((N1, sc.p))
        U[1:] = consensus_controls(memo["K"][None] / inv, X, own, terms)
        return U

    def f(t, z):
        X = z[:-1].reshape(N1, n)
        U = controls(t, X)
        dz = np.empty_like(z)
        dz[:-1] = plant.rhs(t, X, U).ravel()
        dz[-1] = plant.running_cost(X, U)
        return dz

    if mode == "switching":
        levels = list(np.unique(design.tables("switching")[0][1:-1]))
    else:
        levels = [c for pair in design.corners for c in pair]
    t_out = np.arange(0.0, horizon + 1e-12, out_dt)
    z = np.concatenate([sc.x0.ravel(), [0.0]])
    cuts = sorted({0.0, horizon, *plant.delta.breakpoints(0.0, horizon),
                   *crossing_times(sc.rho.value, levels, horizon)})
    ts, zs = [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        tev = t_out[(t_out >= a) & (t_out <= b)]
        sol = solve_ivp(f, (a, b), z, method="RK45", rtol=rtol, atol=atol, t_eval=tev,
                        max_step=0.05, dense_output=True)
        if sol.status != 0:
            raise RuntimeError(f"integration failed on [{a:.4g}, {b:.4g}]: {sol.message}")
        if tev.size:  # a short segment between two cuts may hold no output time
            ts.extend(sol.t)
            zs.extend(np.asarray(sol.y).T)
        z = sol.sol(b)
    ts = np.array(ts)
    zs = np.array(zs)
    keep = np.concatenate([[True], np.diff(ts) > 1e-12])
    ts, zs = ts[keep], zs[keep]
    J = float(z[-1])
    Xs = zs[:, :-1].reshape(-1, N1, n)
    return _finish("continuous", mode, plant, sc, K_of, ts, Xs, J, gd.S_c, gd.g,
                   controls=controls)


def simulate_sampled(sc: Scenario, tables: dict, neighbors: dict, pinned: dict,
                     period: float | None = None, delta: DeltaSchedule | None = None,
                     horizon: float | None = None, mode: str = "interpolated",
                     record_every: int = 1, delay: float = 0.0) -> SimResult:
    """Sampled closed loop: u_i(t_k) from the tables (as the agents compute it), held for h.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    tables : dict
        follower id -> :class:`GainTable` of K_i.
    neighbors, pinned : dict
        follower id -> S^c_i and g_i (as carried by the gain schedule).
    period, horizon : float, optional
        h and the horizon [s] (default the scenario's).
    delta : DeltaSchedule, optional
        Delta(t) of the run (default: the scenario's ``uncertainty``).
    delay : float
        Actuation delay d >= 0 [s]: u(t_k), computed from the states sampled at t_k, acts
        from t_k + d until t_{k+1} + d (the previous input, zero before the first, holds
        until then).  0 (the default) is the plain zero-order hold the lockstep network
        reproduces; the realtime network is compared with the median delay it measured
        (``J_reference_delayed``).  The interval is split at t_k + (d mod h).
    """
    if not delay >= 0:
        raise ValueError(f"delay = {delay} must be >= 0")
    plant = CoupledPlant(sc, delta)
    h = period or sc.simulation.period
    horizon = horizon or sc.simulation.horizon
    steps = int(round(horizon / h))
    X = sc.x0.copy()
    J = 0.0
    ts, Xs, Us = [], [], []
    lag, rest = divmod(delay, h) if delay > 0 else (0.0, 0.0)
    lag = int(round(lag))
    if rest > h * (1 - 1e-9):  # rounding of divmod: a whole number of periods
        lag, rest = lag + 1, 0.0
    history = [np.zeros((sc.N + 1, sc.p))] * (lag + 1)  # U_{k-lag-1} .. U_{k-1}
    ids = list(range(1, sc.N + 1))
    try:  # every follower at once, bit for bit consensus_control (O(N) numpy, not Python)
        batch = ConsensusBatch([tables[i] for i in ids], ids, [list(neighbors[i]) for i in ids],
                               [0 if pinned[i] else None for i in ids])
    except ValueError:  # tables on different grids: one follower at a time
        batch = None
    for k in range(steps):
        t = k * h
        rho = float(sc.rho.value(t))
        U = np.zeros((sc.N + 1, sc.p))
        if batch is not None:
            U[1:] = batch.controls(rho, X)
        else:
            x = X.tolist()  # Python floats, as the agents decode them from the plant's states
            for i in ids:
                U[i] = consensus_control(tables[i].K_rows(rho), x[i],
                                         [x[j] for j in neighbors[i]], pinned[i], x[0])
        if k % record_every == 0:
            ts.append(t)
            Xs.append(X)
            Us.append(U)
        if delay > 0:
            history.append(U)
            U_old, U_new = history[-lag - 2], history[-lag - 1]
            history.pop(0)
            # the previous u until t_k + rest, the new one after: the realtime plant's pieces
            pieces = ((U_old, rest), (U_new, h - rest)) if rest > 0 else ((U_new, h),)
            X, dJ = plant.step_held(t, X, pieces)
        else:
            X, dJ = plant.step(t, X, U, h)
        J += dJ
        if not np.all(np.isfinite(X)) or np.abs(X).max() > 1e6:
            J = float("inf")
            break
    ts.append(steps * h)
    Xs.append(X)
    Us.append(Us[-1] if Us else np.zeros((sc.N + 1, sc.p)))
    Xa, Ua = np.array(Xs), np.array(Us)
    dX = np.array([plant.rhs(t, Xk, Uk) for t, Xk, Uk in zip(ts, Xa, Ua)])
    return SimResult("sampled", mode, np.array(ts), Xa, Ua, dX, J, h, sc.simulation.headway)


def tables_of(design, mode: str = "interpolated") -> tuple[dict, dict, dict]:
    """Per-follower GainTables, neighbours and pinning from a Design (as schedule.json has)."""
    sc, gd = design.scenario, design.graphs
    grid, values, _ = design.tables(mode)
    tabs = {i: GainTable(grid, values / gd.vartheta[i], sc.p, sc.n) for i in range(1, sc.N + 1)}
    return tabs, {i: list(gd.S_c[i]) for i in tabs}, {i: bool(gd.g[i]) for i in tabs}


def open_loop(sc: Scenario, delta: DeltaSchedule | None = None, horizon: float | None = None,
              out_dt: float = 0.01) -> SimResult:
    """The plant with u = 0 (accelerations without control forces, Fig. acce top)."""
    plant = CoupledPlant(sc, delta)
    horizon = horizon or sc.simulation.horizon
    N1, n = sc.N + 1, sc.n
    zero = np.zeros((N1, sc.p))
    t_out = np.arange(0.0, horizon + 1e-12, out_dt)
    sol = solve_ivp(lambda t, z: plant.rhs(t, z.reshape(N1, n), zero).ravel(), (0, horizon),
                    sc.x0.ravel(), t_eval=t_out, rtol=1e-8, atol=1e-10, max_step=0.05)
    Xs = sol.y.T.reshape(-1, N1, n)
    return _finish("open_loop", "none", plant, sc, None, sol.t, Xs, float("nan"),
                   [], np.zeros(N1))


def cost_over(res: SimResult, sc: Scenario, t0: float = 0.0, t1: float | None = None) -> float:
    """The cost of eq. (cost function) of a run over the slice [t0, t1] of its output grid.

    The integrand sum_i (e_i' Q e_i + u_i' R u_i), e_i = x_0 - x_i, at every output time
    in [t0, t1], integrated by the trapezoidal rule: a quadrature on the grid of ``res``
    (within a fraction of a percent of ``res.J`` over the whole horizon at the default
    grids), not the integral ``res.J`` is.

    Parameters
    ----------
    res : SimResult
        A run of the scenario ``sc``.
    sc : Scenario
        Its scenario (Q and R).
    t0, t1 : float, optional
        The slice [s] (default: the whole run).

    Returns
    -------
    float
        J over the slice; 0 if it holds fewer than two output times.
    """
    plant = CoupledPlant(sc)
    t1 = float(res.t[-1]) if t1 is None else t1
    k = np.nonzero((res.t >= t0 - 1e-12) & (res.t <= t1 + 1e-12))[0]
    if k.size < 2:
        return 0.0
    f = np.array([plant.running_cost(res.X[j], res.U[j]) for j in k])
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(res.t[k])))


def summary(res: SimResult) -> dict:
    """Scalar figures of a run (J, relative distance range, largest |u|)."""
    rd = res.rel_distance
    return {"J": res.J, "rel_distance_min": float(rd.min()), "rel_distance_max": float(rd.max()),
            "max_abs_u": float(np.abs(res.U).max()),
            "final_error_norm": float(np.linalg.norm(res.errors[-1]))}

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The live view's derived channels, computed from the messages as a run goes (no rclpy).

:class:`Derived` is fed every decoded state, control and rho with its DDS source time
(the writer's publication, on the system clock) and returns the JSON messages of

- ``/lpv/tracking_error``: once every state of step k is in, ||x_i - x_0|| per follower
  (lpv_core's error e_i = x_0 - x_i: the scenario's states are relative to the formation,
  which enters only the relative distances) and the relative distances of Fig. 7,
  x_{i,1} - x_{i-1,1} + headway, as the plant records them;
- ``/lpv/cost``: J(t_{k+1}), the step cost of :meth:`lpv_core.model.CoupledPlant.step`
  from x_k and u_k summed in step order (what ``lpv analyze`` replays from a bag: the
  live J to rounding in lockstep, the zero-order-hold approximation of the realtime
  plant's actuation split), beside the certified bound and the sampled reference's J at
  the same time (steps 0..K-1 of the horizon: the final state's step is not integrated);
- ``/lpv/timing``: per step, each follower's latency (its control's publication minus the
  plant's publication of the step, i.e. of rho_k), late controls (realtime: published
  after the step's deadline, one period after rho_k) and the age of every follower's u
  held at step k (k minus the newest step <= k whose u came: 0 when on time).

A step is summed when all its controls are in, or, if some never come (a follower down,
a message the best-effort reader lost), once the states of :data:`WINDOW` later steps
have arrived (judged by :meth:`Derived.settle`, once every queue is taken): its missing
inputs are then held from earlier steps (as the replay holds them) and the step counts
as ``held``.  A step whose states never all arrive cannot be integrated: it counts as
``skipped`` and J is from then on only approximate.
"""

from __future__ import annotations

import math

import numpy as np

from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import Scenario

__all__ = ["Derived", "WINDOW", "reference_costs", "TRACKING_SCHEMA", "COST_SCHEMA",
           "TIMING_SCHEMA", "LIVE_VIEW_SCHEMA"]

#: Steps after which a step still lacking inputs is summed with held inputs (or skipped).
WINDOW = 50


def _number_array(text: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "description": text}


def _object(title: str, props: dict) -> dict:
    return {"title": title, "type": "object", "properties": props}


_STEP = {"step": {"type": "integer", "description": "control step k"},
         "t": {"type": "number", "description": "sim time t_k [s]"}}
#: JSON schema of ``/lpv/tracking_error``.
TRACKING_SCHEMA = _object("lpv.TrackingError", {
    **_STEP,
    "error": _number_array("||x_i - x_0|| for followers 1..N"),
    "error_max": {"type": "number"},
    "distance": _number_array("x_{i,1} - x_{i-1,1} + headway for i = 1..N [m] (Fig. 7)"),
    "distance_min": {"type": "number"}, "distance_max": {"type": "number"}})
#: JSON schema of ``/lpv/cost``.
COST_SCHEMA = _object("lpv.Cost", {
    "step": {"type": "integer", "description": "J is summed over steps 0..step"},
    "t": {"type": "number", "description": "t_{step+1} [s]"},
    "J": {"type": "number", "description": "J(t), the plant's step cost summed"},
    "bound": {"type": ["number", "null"], "description": "certified bound (Theorem 2)"},
    "J_reference": {"type": ["number", "null"],
                    "description": "the sampled reference's J at the same time"},
    "held": {"type": "integer", "description": "steps summed with a held input"},
    "skipped": {"type": "integer", "description": "steps without all states (not summed)"},
    "complete": {"type": "boolean", "description": "every step so far summed exactly"}})
#: JSON schema of ``/lpv/timing``.
TIMING_SCHEMA = _object("lpv.Timing", {
    **_STEP,
    "latency_ms": _number_array("per follower: its u's publication minus rho_k's [ms]"),
    "latency_ms_max": {"type": ["number", "null"]},
    "latency_ms_p50": {"type": ["number", "null"]},
    "late": {"type": "integer", "description": "controls of this step late (realtime)"},
    "late_controls": {"type": "integer", "description": "late controls so far"},
    "late_fraction": {"type": "number"},
    "missing": {"type": "integer", "description": "controls of this step never seen"},
    "u_age_steps": _number_array("per follower: k minus the newest step <= k whose u "
                                 "came (0: this step's)"),
    "u_age_steps_max": {"type": "integer"}})
#: JSON schema of ``/lpv/live_view`` (the node's own state, about once a second).
LIVE_VIEW_SCHEMA = _object("lpv.LiveView", {
    "clients": {"type": "integer"},
    "subscriptions": {"type": "integer"},
    "forwarded": {"type": "integer", "description": "messages handed to the server"},
    "dds_lost": {"type": "integer",
                 "description": "per-step messages the view's readers never got"},
    "slow_clients": {"type": "integer",
                     "description": "clients whose outbox filled (the server dropped "
                                    "their oldest messages)"},
    "slow_client_events": {"type": "integer"},
    "J": {"type": ["number", "null"]}, "steps_summed": {"type": "integer"},
    "topics": {"type": "integer"}})


def reference_costs(sc: Scenario, tables: dict, neighbors: dict, pinned: dict, h: float,
                    T: float, gains: str, delta: DeltaSchedule | None = None) -> np.ndarray:
    """Return the sampled reference's J(t_k), k = 0..K: J after each step, J[0] = 0.

    :func:`lpv_core.simulate.simulate_sampled` gives the reference's x_k and u_k at every
    step; the same :meth:`~lpv_core.model.CoupledPlant.step` as the plant's sums them.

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
        Shape (K + 1,).
    """
    from lpv_core.simulate import simulate_sampled

    res = simulate_sampled(sc, tables, neighbors, pinned, period=h, horizon=T, mode=gains,
                           delta=delta, record_every=1)
    plant = CoupledPlant(sc, delta)
    steps = int(round(T / h))
    J = np.zeros(steps + 1)
    for k in range(min(steps, len(res.X) - 1)):
        J[k + 1] = J[k] + plant.step(k * h, res.X[k], res.U[k], h)[1]
    return J


class _Step:
    """What has arrived of one step: the states, the controls and their times."""

    __slots__ = ("X", "U", "have_x", "have_u", "u_src", "rho_src", "n_x", "n_u")

    def __init__(self, N: int, n: int, p: int) -> None:
        self.X = np.zeros((N + 1, n))
        self.U = np.zeros((N + 1, p))
        self.have_x = np.zeros(N + 1, dtype=bool)
        self.have_u = np.zeros(N + 1, dtype=bool)
        self.have_u[0] = True  # the leader has no control
        self.u_src = np.full(N + 1, np.nan)
        self.rho_src: int | None = None
        self.n_x = 0
        self.n_u = 1


class Derived:
    """Assemble the steps of a run from its messages and compute the derived channels.

    Parameters
    ----------
    sc : Scenario
        The run's scenario.
    h : float
        Control period [s].
    steps : int
        Steps of the horizon (for the late fraction).
    delta : DeltaSchedule, optional
        The run's Delta(t) (the plant's ``uncertainty``; default the scenario's).
    bound : float or None
        The certified bound of the schedule.
    reference : numpy.ndarray, optional
        The sampled reference's J(t_k) (:func:`reference_costs`).
    realtime : bool
        Whether the plant runs on the wall clock (late controls are judged only then).
    """

    def __init__(self, sc: Scenario, h: float, steps: int, delta: DeltaSchedule | None = None,
                 bound: float | None = None, reference: np.ndarray | None = None,
                 realtime: bool = False) -> None:
        self.sc, self.h, self.steps = sc, float(h), int(steps)
        self.N, self.n, self.p = sc.N, sc.n, sc.p
        self.plant = CoupledPlant(sc, delta)
        self.headway = float(sc.simulation.headway)
        self.bound = bound if bound is not None and math.isfinite(bound) else None
        self.reference = reference
        self.realtime = realtime
        self._open: dict[int, _Step] = {}
        self._U_held = np.zeros((self.N + 1, self.p))
        #: per follower, the newest step <= the one summed whose u came (the u held)
        self._held_step = np.full(self.N + 1, -1, dtype=np.int64)
        #: the next step to be summed into J, J so far, and how it was summed
        self.next_step = 0
        self.J = 0.0
        self.held = self.skipped = 0
        self.late_controls = 0
        self.newest_state_step = -1

    def _step(self, k: int) -> _Step | None:
        if k < self.next_step:
            return None  # summed already: a late duplicate
        s = self._open.get(k)
        if s is None:
            s = self._open[k] = _Step(self.N, self.n, self.p)
        return s

    # ------------------------------------------------------------------ input
    def rho(self, k: int, source_ns: int) -> list[tuple[str, dict]]:
        """rho_k was published at ``source_ns``: the step's publication time."""
        s = self._step(k)
        if s is not None and s.rho_src is None:
            s.rho_src = source_ns
        return []

    def state(self, i: int, k: int, x, source_ns: int) -> list[tuple[str, dict]]:
        """x_i of step k; returns the messages it completes, ``(channel, message)``."""
        s = self._step(k)
        out: list[tuple[str, dict]] = []
        if s is None or not 0 <= i <= self.N or s.have_x[i]:
            return out
        s.X[i] = x
        s.have_x[i] = True
        s.n_x += 1
        if s.n_x == self.N + 1:
            out.append(("/lpv/tracking_error", self._tracking(k, s.X)))
        if k > self.newest_state_step:
            self.newest_state_step = k
        return out + self._advance(False)

    def control(self, i: int, k: int, u, source_ns: int) -> list[tuple[str, dict]]:
        """u_i of step k, published at ``source_ns``; returns the messages it completes."""
        s = self._step(k)
        if s is None or not 1 <= i <= self.N or s.have_u[i]:
            return []
        s.U[i] = u
        s.have_u[i] = True
        s.u_src[i] = source_ns
        s.n_u += 1
        return self._advance(False)

    def settle(self) -> list[tuple[str, dict]]:
        """Sum the steps that cannot complete any more; call it once every queue is taken.

        A step still lacking inputs when the states of :data:`WINDOW` later steps are in
        is summed with held inputs (or skipped without its states).  Only here: within
        one take of every queue, topic after topic, a later step's state can come before
        an earlier step's other inputs.
        """
        return self._advance(True)

    # ------------------------------------------------------------------ output
    def _tracking(self, k: int, X: np.ndarray) -> dict:
        err = np.linalg.norm(X[1:] - X[0], axis=1)
        pos = X[:, 0]
        dist = pos[1:] - pos[:-1] + self.headway
        return {"step": k, "t": k * self.h, "error": err.tolist(),
                "error_max": float(err.max()) if err.size else 0.0,
                "distance": dist.tolist(),
                "distance_min": float(dist.min()) if dist.size else 0.0,
                "distance_max": float(dist.max()) if dist.size else 0.0}

    def _advance(self, settle: bool) -> list[tuple[str, dict]]:
        """Sum every step that is ready, in step order; their cost and timing messages."""
        out: list[tuple[str, dict]] = []
        while True:
            k = self.next_step
            s = self._open.get(k)
            stale = settle and self.newest_state_step - k >= WINDOW
            if s is None:
                if not stale:
                    return out
                self.skipped += 1  # nothing of it ever came
                self.next_step += 1
                continue
            complete = s.n_x == self.N + 1 and s.n_u == self.N + 1
            if not complete and not stale:
                return out
            del self._open[k]
            self.next_step += 1
            self._held_step[s.have_u] = k
            out.append(("/lpv/timing", self._timing(k, s)))
            if k >= self.steps:  # the final state: the horizon is integrated
                continue
            if s.n_x < self.N + 1:
                self.skipped += 1
                continue
            exact = s.n_u == self.N + 1
            if not exact:
                self.held += 1
            U = np.where(s.have_u[:, None], s.U, self._U_held)
            self._U_held = U
            self.J += self.plant.step(k * self.h, s.X, U, self.h)[1]
            out.append(("/lpv/cost", self._cost(k)))

    def _cost(self, k: int) -> dict:
        ref = self.reference
        J_ref = float(ref[k + 1]) if ref is not None and k + 1 < len(ref) else None
        return {"step": k, "t": (k + 1) * self.h, "J": self.J, "bound": self.bound,
                "J_reference": J_ref, "held": self.held, "skipped": self.skipped,
                "complete": not (self.held or self.skipped)}

    def _timing(self, k: int, s: _Step) -> dict:
        lat = np.full(self.N, np.nan)
        late = 0
        if s.rho_src is not None:
            lat = (s.u_src[1:] - s.rho_src) * 1e-6
            if self.realtime:
                late = int(np.count_nonzero(lat > 1e3 * self.h))
        missing = int(self.N + 1 - s.n_u)
        if self.realtime:
            late += missing  # not there by the deadline either
        self.late_controls += late
        known = lat[np.isfinite(lat)]
        age = k - self._held_step[1:]
        return {"step": k, "t": k * self.h,
                "latency_ms": [None if not math.isfinite(v) else float(v) for v in lat],
                "latency_ms_max": float(known.max()) if known.size else None,
                "latency_ms_p50": float(np.median(known)) if known.size else None,
                "late": late, "late_controls": self.late_controls,
                "late_fraction": self.late_controls / max(1, self.steps * self.N),
                "missing": missing, "u_age_steps": age.tolist(),
                "u_age_steps_max": int(age.max()) if age.size else 0}

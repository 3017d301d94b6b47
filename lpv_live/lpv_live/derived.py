# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The live view's derived channels, computed from the messages as a run goes (no rclpy).

:class:`Derived` is fed the states, controls and rho the node took since its last update
as arrays (decoded in one block per type, :mod:`lpv_ros.cdr`'s layouts), with their DDS
source times (the writer's publication, on the system clock); each
:meth:`Derived.advance` sums the steps that are complete, all of them together
(:class:`lpv_live.stepcost.BatchStep`), and returns at most one message per channel,
about the steps summed since the previous one:

- ``/lpv/tracking_error``: the newest summed step's ||x_i - x_0|| per follower (lpv_core's
  error e_i = x_0 - x_i: the scenario's states are relative to the formation, which enters
  only the relative distances) and relative distances of Fig. 7, x_{i,1} - x_{i-1,1} +
  headway, as the plant records them; ``error_max``, ``distance_min`` and
  ``distance_max`` over every step the message covers (``steps``), so that no extreme
  between two messages is lost;
- ``/lpv/cost``: J(t_{k+1}), the step cost of :meth:`lpv_core.model.CoupledPlant.step`
  from x_k and u_k summed in step order (what ``lpv analyze`` replays from a bag: the
  live J to rounding in lockstep, the zero-order-hold approximation of the realtime
  plant's actuation split), beside the certified bound and the sampled reference's J at
  the same time (steps 0..K-1 of the horizon: the final state's step is not integrated);
- ``/lpv/timing``: the newest step's latency per follower (its control's publication
  minus the plant's publication of the step, i.e. of rho_k) and u age (k minus the
  newest step <= k whose u came: 0 when on time); over the steps it covers, the largest
  and the median latency, the late controls (realtime: published after the step's
  deadline, one period after rho_k, or never) and the missing ones.

The node calls :meth:`Derived.advance` every
:data:`lpv_live.live_view_node.DERIVED_SECONDS` (10 Hz), not at the control rate: the
derived channels are decimated in what they send, never in what they sum.  ``lost``
counts the per-step messages of the summed steps that never came (rho, N+1 states, N
controls per step but the final one's).

A step is summed when all its controls are in, or, if some never come (a follower down,
a message the best-effort reader lost), once the states of :data:`WINDOW` later steps
have arrived (``advance(settle=True)``, once every queue is taken): its missing inputs
are then held from earlier steps (as the replay holds them) and the step counts as
``held``.  A step whose states never all arrive cannot be integrated: it counts as
``skipped`` and J is from then on only approximate.

The steps not yet summed live in a ring of :data:`RING` slots (step k in slot k mod
RING): a message of a step RING or more ahead of the next one to sum is refused
(``overflow``); the node's queues (1000 samples) never bring one.
"""

from __future__ import annotations

import math

import numpy as np

from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import Scenario

from .stepcost import BatchStep, reference_costs

__all__ = ["Derived", "WINDOW", "RING", "reference_costs", "TRACKING_SCHEMA",
           "COST_SCHEMA", "TIMING_SCHEMA", "LIVE_VIEW_SCHEMA"]

#: Steps after which a step still lacking inputs is summed with held inputs (or skipped).
WINDOW = 50
#: Steps held open at most (a power of two).
RING = 2048


def _number_array(text: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "description": text}


def _object(title: str, props: dict) -> dict:
    return {"title": title, "type": "object", "properties": props}


_STEP = {"step": {"type": "integer", "description": "control step k (the newest covered)"},
         "t": {"type": "number", "description": "sim time t_k [s]"},
         "steps": {"type": "integer", "description": "steps this message covers"}}
#: JSON schema of ``/lpv/tracking_error``.
TRACKING_SCHEMA = _object("lpv.TrackingError", {
    **_STEP,
    "error": _number_array("||x_i - x_0|| for followers 1..N at step k"),
    "error_max": {"type": "number", "description": "largest error over the steps covered"},
    "distance": _number_array("x_{i,1} - x_{i-1,1} + headway for i = 1..N [m] (Fig. 7)"),
    "distance_min": {"type": "number", "description": "over the steps covered"},
    "distance_max": {"type": "number", "description": "over the steps covered"}})
#: JSON schema of ``/lpv/cost``.
COST_SCHEMA = _object("lpv.Cost", {
    "step": {"type": "integer", "description": "J is summed over steps 0..step"},
    "t": {"type": "number", "description": "t_{step+1} [s]"},
    "steps": {"type": "integer", "description": "steps summed since the last message"},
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
    "latency_ms": _number_array("per follower at step k: its u's publication minus "
                                "rho_k's [ms]"),
    "latency_ms_max": {"type": ["number", "null"], "description": "over the steps covered"},
    "latency_ms_p50": {"type": ["number", "null"], "description": "over the steps covered"},
    "late": {"type": "integer", "description": "controls late in the steps covered "
                                               "(realtime)"},
    "late_controls": {"type": "integer", "description": "late controls so far"},
    "late_fraction": {"type": "number"},
    "missing": {"type": "integer", "description": "controls never seen in the steps covered"},
    "u_age_steps": _number_array("per follower: k minus the newest step <= k whose u "
                                 "came (0: this step's)"),
    "u_age_steps_max": {"type": "integer", "description": "over the steps covered"}})
#: JSON schema of ``/lpv/live_view`` (the node's own state, about once a second).
LIVE_VIEW_SCHEMA = _object("lpv.LiveView", {
    "clients": {"type": "integer"},
    "subscriptions": {"type": "integer"},
    "forwarded": {"type": "integer", "description": "messages handed to the server"},
    "dds_lost": {"type": "integer",
                 "description": "per-step messages the view's readers never got"},
    "slow_clients": {"type": "integer",
                     "description": "clients that had messages dropped"},
    "dropped": {"type": "integer", "description": "messages dropped, every client"},
    "slow_client_events": {"type": "integer",
                           "description": "times a client's queue closed, or the SDK's "
                                          "outbox filled"},
    "per_client": {"type": "array", "description": "each client seen: id, address, "
                                                   "connected, queued_bytes, dropped, "
                                                   "dropped_bytes, closed, sdk_full",
                   "items": {"type": "object"}},
    "J": {"type": ["number", "null"]}, "steps_summed": {"type": "integer"},
    "topics": {"type": "integer"}})


def _median(values: np.ndarray) -> float | None:
    """The median of a 1-D array (None if empty): np.median's value, without its overhead."""
    if values.size == 0:
        return None
    v = np.sort(values)
    m = v.size // 2
    return float(v[m]) if v.size % 2 else float((v[m - 1] + v[m]) / 2)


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
        self.stepper = BatchStep(self.plant)
        self.headway = float(sc.simulation.headway)
        self.bound = bound if bound is not None and math.isfinite(bound) else None
        self.reference = reference
        self.realtime = realtime
        #: whether to compute ``/lpv/tracking_error`` (the node: while a client wants it)
        self.tracking = True
        N1 = self.N + 1
        self._slot_step = np.full(RING, -1, dtype=np.int64)
        self._X = np.zeros((RING, N1, self.n))
        self._U = np.zeros((RING, N1, self.p))
        self._have_x = np.zeros((RING, N1), dtype=bool)
        self._have_u = np.zeros((RING, N1), dtype=bool)
        self._u_src = np.zeros((RING, N1), dtype=np.int64)
        self._rho_src = np.full(RING, -1, dtype=np.int64)
        self._U_held = np.zeros((N1, self.p))
        #: per agent, the newest step <= the one summed whose u came (the u held)
        self._held_step = np.full(N1, -1, dtype=np.int64)
        #: the next step to be summed into J, J so far, and how it was summed
        self.next_step = 0
        self.J = 0.0
        self.held = self.skipped = 0
        self.late_controls = 0
        self.overflow = 0
        #: per-step messages (rho, states, controls) of the summed steps that never came
        self.lost = 0
        self.newest_state_step = -1
        self._newest = -1
        self._first = np.iinfo(np.int64).max  # the first step of any message

    # ------------------------------------------------------------------ input
    def feed(self, rho: tuple | None = None, states: tuple | None = None,
             controls: tuple | None = None) -> None:
        """One drain's per-step messages: :meth:`rho`, :meth:`states`, :meth:`controls`.

        Their steps are made open once, together.
        """
        parts = [a[0] for a in (rho, states, controls) if a is not None and len(a[0])]
        if not parts:
            return
        steps = np.concatenate(parts) if len(parts) > 1 else parts[0]
        self._claim(np.asarray(steps, dtype=np.int64))
        if rho is not None:
            self.rho(*rho, claimed=True)
        if states is not None:
            self.states(*states, claimed=True)
        if controls is not None:
            self.controls(*controls, claimed=True)

    def _claim(self, steps: np.ndarray) -> None:
        """Make the slots of the open ``steps`` theirs (a new step empties its slot)."""
        steps = steps[steps < self.next_step + RING]
        if steps.size == 0:
            return
        lo, hi = int(steps.min()), int(steps.max())
        lo = max(lo, self.next_step)
        hi = min(hi, self.next_step + RING - 1)
        if hi < lo:
            return
        ks = np.arange(lo, hi + 1, dtype=np.int64)  # the range: a drain's steps are one
        slot = ks & (RING - 1)
        fresh = self._slot_step[slot] != ks
        if fresh.any():  # a new step in a slot: empty it
            fs = slot[fresh]
            self._slot_step[fs] = ks[fresh]
            self._have_x[fs] = False
            self._have_u[fs] = False
            self._have_u[fs, 0] = True  # the leader has no control
            self._rho_src[fs] = -1
        if hi > self._newest:
            self._newest = hi
        if lo < self._first:
            self._first = lo

    def _open(self, steps: np.ndarray, claimed: bool) -> np.ndarray:
        """The mask of ``steps`` that are open (claimed now unless ``claimed``)."""
        if not claimed:
            self._claim(steps)
        ok = (steps >= self.next_step) & (steps < self.next_step + RING)
        if not ok.all():
            self.overflow += int(np.count_nonzero(steps >= self.next_step + RING))
        return ok

    def rho(self, steps: np.ndarray, source_ns: np.ndarray, claimed: bool = False) -> None:
        """rho_k of ``steps`` was published at ``source_ns``: the steps' publication times."""
        steps = np.asarray(steps, dtype=np.int64)
        ok = self._open(steps, claimed)
        slot = steps[ok] & (RING - 1)
        src = np.asarray(source_ns, dtype=np.int64)[ok]
        first = self._rho_src[slot] < 0
        self._rho_src[slot[first]] = src[first]

    def states(self, steps: np.ndarray, ids: np.ndarray, X: np.ndarray,
               claimed: bool = False) -> None:
        """x_i of step k for every (k, i, x) of the arrays (shape (m,), (m,), (m, n))."""
        steps = np.asarray(steps, dtype=np.int64)
        ids = np.asarray(ids, dtype=np.int64)
        ok = (ids >= 0) & (ids <= self.N) & self._open(steps, claimed)
        s = steps[ok]
        if s.size == 0:
            return
        slot, i = s & (RING - 1), ids[ok]
        self._X[slot, i] = X[ok]
        self._have_x[slot, i] = True
        top = int(s.max())
        if top > self.newest_state_step:
            self.newest_state_step = top

    def controls(self, steps: np.ndarray, ids: np.ndarray, U: np.ndarray,
                 source_ns: np.ndarray, claimed: bool = False) -> None:
        """u_i of step k, published at t, for every (k, i, u, t) of the arrays."""
        steps = np.asarray(steps, dtype=np.int64)
        ids = np.asarray(ids, dtype=np.int64)
        ok = (ids >= 1) & (ids <= self.N) & self._open(steps, claimed)
        s = steps[ok]
        if s.size == 0:
            return
        slot, i = s & (RING - 1), ids[ok]
        self._U[slot, i] = U[ok]
        self._have_u[slot, i] = True
        self._u_src[slot, i] = np.asarray(source_ns, dtype=np.int64)[ok]

    # ------------------------------------------------------------------ output
    def advance(self, settle: bool = False) -> list[tuple[str, dict]]:
        """Sum every step that is ready, in step order; one message per derived channel.

        ``settle``: also the steps that cannot complete any more (a step still lacking
        inputs when the states of :data:`WINDOW` later steps are in is summed with held
        inputs, or skipped without its states).  Only once every queue is taken: within
        one take of every queue, topic after topic, a later step's state can come before
        an earlier step's other inputs.

        Returns
        -------
        list of (str, dict)
            ``(channel, message)``: tracking error, cost and timing of the steps summed
            (those that have any).
        """
        lo, hi = self.next_step, self._newest
        if settle:
            hi = max(hi, self.newest_state_step - WINDOW)
        if hi < lo:
            return []
        ks = np.arange(lo, hi + 1, dtype=np.int64)
        sl = ks & (RING - 1)
        present = self._slot_step[sl] == ks
        cx = present & self._have_x[sl].all(axis=1)
        # the final state's step (k = K) has no controls to wait for
        cu = present & (self._have_u[sl].all(axis=1) | (ks >= self.steps))
        ready = cx & cu
        if settle:
            ready |= (self.newest_state_step - ks) >= WINDOW
        r = ks.size if ready.all() else int(np.argmin(ready))
        if r == 0:
            return []
        ks, sl, present, cx, cu = ks[:r], sl[:r], present[:r], cx[:r], cu[:r]
        self.next_step += r
        have_u = self._have_u[sl] & present[:, None]
        # what never came of these steps: rho, N+1 states, N controls (none at k = K)
        missing = np.where(ks < self.steps, self.N - have_u[:, 1:].sum(axis=1), 0)
        seen = ks >= self._first  # counted from the first message the view got
        self.lost += int(np.count_nonzero(seen) * (self.N + 1)
                         - np.count_nonzero(self._have_x[sl] & (present & seen)[:, None])
                         + missing[seen].sum()
                         + np.count_nonzero(seen & (~present | (self._rho_src[sl] < 0))))
        out = []
        if cx.any() and self.tracking:
            out.append(("/lpv/tracking_error", self._tracking(ks[cx], self._X[sl[cx]])))
        timing = self._timing(ks, sl, present, have_u, missing)
        summed = cx & (ks < self.steps)  # the final state's step is not integrated
        self.skipped += int(np.count_nonzero(~cx & (ks < self.steps)))
        if summed.any():
            self.held += int(np.count_nonzero(summed & ~cu))
            self._sum(ks[summed], sl[summed], have_u[summed])
            out.append(("/lpv/cost", self._cost(int(ks[summed][-1]), int(summed.sum()))))
        out.append(("/lpv/timing", timing))
        return out

    def _sum(self, ks: np.ndarray, sl: np.ndarray, have_u: np.ndarray) -> None:
        """Add the step costs of steps ``ks`` (all states in) to J, in step order."""
        X, U = self._X[sl], self._U[sl]
        # an input that never came is held from the newest earlier step that had it
        rows = np.arange(ks.size)[:, None]
        last = np.maximum.accumulate(np.where(have_u, rows, -1), axis=0)
        agents = np.arange(self.N + 1)
        U = np.where((last >= 0)[:, :, None], U[np.maximum(last, 0), agents],
                     self._U_held[None])
        self._U_held = U[-1]
        _, dJ = self.stepper(ks * self.h, X, U, self.h, states=False)
        J = self.J
        for v in dJ.tolist():  # summed in step order, as the plant sums them
            J += v
        self.J = J

    def _tracking(self, ks: np.ndarray, X: np.ndarray) -> dict:
        e = X[:, 1:] - X[:, :1]
        err = np.sqrt((e * e).sum(axis=2))  # ||x_i - x_0||
        pos = X[:, :, 0]
        dist = pos[:, 1:] - pos[:, :-1] + self.headway
        k = int(ks[-1])
        return {"step": k, "t": k * self.h, "steps": int(ks.size), "error": err[-1].tolist(),
                "error_max": float(err.max()) if err.size else 0.0,
                "distance": dist[-1].tolist(),
                "distance_min": float(dist.min()) if dist.size else 0.0,
                "distance_max": float(dist.max()) if dist.size else 0.0}

    def _cost(self, k: int, count: int) -> dict:
        ref = self.reference
        J_ref = float(ref[k + 1]) if ref is not None and k + 1 < len(ref) else None
        return {"step": k, "t": (k + 1) * self.h, "steps": count, "J": self.J,
                "bound": self.bound, "J_reference": J_ref, "held": self.held,
                "skipped": self.skipped, "complete": not (self.held or self.skipped)}

    def _timing(self, ks: np.ndarray, sl: np.ndarray, present: np.ndarray,
                have_u: np.ndarray, missing: np.ndarray) -> dict:
        N = self.N
        hu = have_u[:, 1:]
        rho_src = self._rho_src[sl]
        valid = hu & (present & (rho_src >= 0))[:, None]
        lat = np.where(valid, (self._u_src[sl, 1:] - rho_src[:, None]) * 1e-6, np.nan)
        late = 0
        if self.realtime:  # late: after the deadline, or not there by it either
            late = int(np.count_nonzero(valid & (lat > 1e3 * self.h)) + missing.sum())
        self.late_controls += late
        # u age: k minus the newest step <= k whose u came, per follower
        newest = np.maximum(np.maximum.accumulate(np.where(have_u, ks[:, None], -1), axis=0),
                            self._held_step)
        self._held_step = newest[-1]
        age = ks[:, None] - newest[:, 1:]
        known = lat[valid]
        k = int(ks[-1])
        return {"step": k, "t": k * self.h, "steps": int(ks.size),
                "latency_ms": [None if not math.isfinite(v) else v for v in lat[-1].tolist()],
                "latency_ms_max": float(known.max()) if known.size else None,
                "latency_ms_p50": _median(known),
                "late": late, "late_controls": self.late_controls,
                "late_fraction": self.late_controls / max(1, self.steps * N),
                "missing": int(missing.sum()), "u_age_steps": age[-1].tolist(),
                "u_age_steps_max": int(age.max()) if age.size else 0}

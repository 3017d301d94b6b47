# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's loop without ROS: take the controls, integrate a step, judge the state.

The node (:mod:`plant_sim.plant_sim_node`) reads the controls off DDS and publishes what
this loop computes; the loop holds the coupled plant of eq. (all agents dymamic), its
state, the clock of the timing mode (:mod:`plant_sim.clocks`) and the run record
(:mod:`plant_sim.run_record`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np

from lpv_core._kernels import adjacent_range, take_controls, tracking_error
from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import Scenario
from lpv_core.settings import late_over_limit

from .clocks import ACCEPT, IGNORE, make_clock
from .run_record import GapEvent, RunRecord

__all__ = ["PlantLoop", "Ended", "IGNORE", "CONFLICT", "TAKEN", "COMPLETE"]

#: What :meth:`PlantLoop.take` says of a control besides the clock's IGNORE.
CONFLICT, TAKEN, COMPLETE = "conflict", "taken", "complete"
#: The compiled batch reads little-endian CDR as this host's doubles (x86-64, aarch64);
#: elsewhere every control goes one by one (:meth:`PlantLoop.take`).
_BATCH = sys.byteorder == "little"


class Ended(Exception):
    """The run must end: ``status`` ('diverged', 'done', 'degraded') and the reason."""

    def __init__(self, status: str, reason: str | None = None) -> None:
        super().__init__(reason or status)
        self.status, self.reason = status, reason


class PlantLoop:
    """N+1 coupled agents stepped by a clock, with the limits of the scenario's simulation.

    Parameters
    ----------
    sc : Scenario
    delta : DeltaSchedule
        Delta_ij(t) of the run (eq. nb).
    timing : str
        'lockstep' or 'realtime'.
    h : float
        Control period [s].
    steps : int
        Steps of the horizon.
    """

    def __init__(self, sc: Scenario, delta: DeltaSchedule, timing: str, h: float,
                 steps: int) -> None:
        sim = sc.simulation
        self.sc, self.N, self.n, self.p = sc, sc.N, sc.n, sc.p
        self.h, self.steps = h, steps
        self.max_error = float(sim.max_tracking_error)
        self.max_control = float(sim.max_control)
        self.max_late_fraction = float(sim.max_late_fraction)
        self.on_missing = sim.on_missing_control
        self.headway = float(sim.headway)
        self.plant = CoupledPlant(sc, delta)
        self.plant.warm(h)  # no first-call cost (an import, a garbage collection) in step 0
        self.clock = make_clock(timing, sc.N, h, sc.p)
        self.record = RunRecord(steps, sc.N, h, int(sim.gap_steps))
        self.k = 0
        self.X = np.array(sc.x0, dtype=float)
        self._U = np.zeros((sc.N + 1, sc.p))  # the newest u of every agent (row 0: u_0 = 0)
        self._old = np.empty(sc.N + 1, dtype=np.int64)  # take_controls' scratch
        self.J = 0.0
        self.conflicts = 0
        self.overruns = 0
        self.rd_min, self.rd_max = math.inf, -math.inf
        self.record_distances()

    # ---------------------------------------------------------------- read
    def take(self, i: int, step: int, u: Sequence[float], arrival: float) -> str:
        """Offer u_i of ``step`` (arrived at wall time ``arrival``).

        Returns IGNORE (stale, early or a re-send), CONFLICT (a second, different value
        for a step already taken), TAKEN, or COMPLETE (lockstep: the step's last control).
        Raises :class:`Ended` ('diverged') for a control that is not finite or beyond
        ``simulation.max_control``.
        """
        k = self.k
        verdict = self.clock.admit(i, step, k)
        if verdict != ACCEPT:
            if verdict == IGNORE or tuple(self._U[i].tolist()) == tuple(u):
                return IGNORE
            self.conflicts += 1
            return CONFLICT
        lim = self.max_control
        for v in u:
            if not -lim <= v <= lim:  # also false for NaN
                finite = all(map(math.isfinite, u))
                raise Ended("diverged", f"step {step}: control of agent_{i} is "
                                        f"{'not finite' if not finite else 'beyond'}"
                                        f" max_control = {lim:g} ({list(u)}): "
                                        "refusing to step")
        self._U[i] = u
        self.record.control(step, i, arrival, step == k)
        return COMPLETE if self.clock.taken(i, step, k) else TAKEN

    def take_batch(self, batch: list[tuple[int, bytes, int]]) -> str | None:
        """Offer a wake's controls at once: ``(i, cdr_bytes, received_ns)`` as taken off DDS.

        One compiled call (``lpv_core._kernels.take_controls``) takes them all as
        :meth:`take` takes each in turn (the same u, record and clock) if every one is a
        well-formed ControlInput of follower i's topic, of the open step, new, and within
        ``simulation.max_control``.  Otherwise nothing is taken and None returned: the
        caller offers them one by one (:meth:`take` judges, counts and raises).  Returns
        TAKEN or COMPLETE as :meth:`take` returns for the batch's last control.
        """
        k, rec = self.k, self.record
        if not (_BATCH and batch) or rec.open_step != k:
            return None
        m = take_controls(batch, k, self.clock.latest_step, self.max_control, self.p,
                          self._U, *rec.open_row(), self._old)
        if m < 0:
            return None
        return COMPLETE if self.clock.counted(m) else TAKEN

    def close_step(self) -> list[GapEvent]:
        """Realtime, at the deadline: what has not arrived is late; ages and gaps.

        A follower without a fresh u for ``simulation.gap_steps`` steps (a dead process, a
        cut link) keeps its last u (``on_missing_control: hold``, the default) or gets
        u = 0 (``zero``) while the gap lasts.
        """
        k = self.k
        events = self.record.close(k, self.clock.latest_step)
        if self.on_missing == "zero":
            for i in self.record.in_gap():
                self._U[i] = 0.0
        return events

    @property
    def U(self) -> np.ndarray:
        """The newest u of every agent, shape (N+1, p) (row 0, the leader's, is zero)."""
        return self._U.copy()

    # ---------------------------------------------------------------- update
    def advance(self) -> None:
        """Integrate [t_k, t_k + h] as the clock applies u, then k <- k + 1.

        Raises :class:`Ended`: 'diverged' for a non-finite state or a tracking error
        beyond ``simulation.max_tracking_error``; 'done' or 'degraded' (realtime: more
        late controls than ``simulation.max_late_fraction``) at the end of the horizon.
        """
        k = self.k
        self.record.flush()
        # the loop's own U: each clock reads it within the call and keeps a copy at most
        X, dJ = self.clock.integrate(self.plant, k * self.h, self.X, self._U, self.record, k)
        # one reduction checks both: a finite max_i |x_i - x_0| <= the limit means every
        # x_i is finite (x_0 = +-inf or NaN makes every difference NaN or infinite);
        # compiled (np.abs(X[1:] - X[0]).max() in one call)
        err = tracking_error(X) if self.N else 0.0
        if not (err <= self.max_error and math.isfinite(err + dJ)) or not self.N:
            self._check_state(k, X, dJ, err)
        self.X, self.J, self.k = X, self.J + dJ, k + 1

    def settle(self) -> None:
        """Do what the step just published need not wait for, while its controls come.

        The relative distances of Fig. 7 and what the next integration can do before its
        controls are in (:meth:`plant_sim.clocks.Lockstep.prepare`).
        """
        self.record_distances()
        if self.k < self.steps:
            self.clock.prepare(self.plant, self.k * self.h, self.X)

    def _check_state(self, k: int, X: np.ndarray, dJ: float, err: float) -> None:
        """Raise :class:`Ended` ('diverged') for a state that is not finite or too far off."""
        if not (np.isfinite(X).all() and math.isfinite(dJ)):
            raise Ended("diverged", f"step {k}: the state is not finite after integrating "
                                    "[t_k, t_k + h]: refusing to go on")
        if err > self.max_error:
            raise Ended("diverged", f"step {k + 1}: tracking error max_i |x_i - x_0| = "
                                    f"{err:.4g} beyond max_tracking_error = "
                                    f"{self.max_error:g}: the plant stops")

    def end_of_horizon(self) -> Ended | None:
        """Return the run's end once the last step is integrated (None before)."""
        if self.k < self.steps:
            return None
        late = int(self.record.missed.sum())
        frac = late / max(1, self.steps * self.N)
        if self.clock.realtime and late_over_limit(late, self.steps * self.N,
                                                   self.max_late_fraction):
            return Ended("degraded", f"{late} of {self.steps * self.N} controls late "
                                     f"({100 * frac:.3f} % > max_late_fraction "
                                     f"{100 * self.max_late_fraction:g} %)")
        return Ended("done")

    def record_distances(self) -> None:
        """Range of the relative distances x_{i,1} - x_{i-1,1} + headway (Fig. 7)."""
        if self.N:  # compiled: the min and max of pos[1:] - pos[:-1] in one call
            lo, hi = adjacent_range(self.X, 0)
            self.rd_min = min(self.rd_min, lo + self.headway)
            self.rd_max = max(self.rd_max, hi + self.headway)

    def progress_line(self) -> str:
        """Return steps, late controls and latency p99 so far (the result's are exact)."""
        late, frac, p99 = self.record.progress(self.k)
        p99 = f"{p99:.2f} ms" if math.isfinite(p99) else "n/a"
        return (f"progress: step {self.k}/{self.steps}, late {late} "
                f"({100 * frac:.2f} %), latency p99 {p99}")

    # ---------------------------------------------------------------- write
    def step_message(self) -> tuple[int, float, float, np.ndarray]:
        """Return what step k publishes: k, rho(t_k), rho'(t_k) and the states x_0..x_N.

        The states are the loop's own (N+1, n) array: read it, do not keep it.
        """
        t = self.k * self.h
        rho = self.sc.rho
        return self.k, float(rho.value(t)), float(rho.derivative(t)), self.X

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's two clocks: when a step is complete, when it is due, how u acts over it.

The plant loop is the same in both modes (read the controls, update the plant, write the
next step); only the clock differs, chosen once at construction (:func:`make_clock`).
No ROS here.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from lpv_core.model import CoupledPlant, HeldStep

from .run_record import RunRecord

__all__ = ["Clock", "Lockstep", "Realtime", "TIMINGS", "make_clock", "ACCEPT", "IGNORE",
           "DUPLICATE"]

#: The two ways the plant advances time.
TIMINGS = ("lockstep", "realtime")
#: What :meth:`Clock.admit` says of a control: take it, drop it, or a second value for a
#: step already taken (equal: a re-send; different: a conflict).
ACCEPT, IGNORE, DUPLICATE = "accept", "ignore", "duplicate"


class Clock(Protocol):
    """A timing mode of the plant (see :class:`Lockstep`, :class:`Realtime`)."""

    name: str
    realtime: bool

    def start(self, mono0: float) -> None:
        """Step 0 goes out at monotonic time ``mono0``."""

    def resume(self, mono: float, k: int) -> None:
        """The run goes on at monotonic time ``mono`` after a pause, step k open."""

    def deadline(self, k: int) -> float:
        """Monotonic time step k closes whatever arrived (inf: only when complete)."""

    def admit(self, i: int, step: int, k: int) -> str:
        """Judge u_i of ``step`` while step k is open."""

    def taken(self, i: int, step: int, k: int) -> bool:
        """u_i of ``step`` was accepted; return True when step k is complete."""

    latest_step: np.ndarray
    """The newest step of u_i taken, i = 0..N (-1: none), int64: what :meth:`admit` reads
    and a plain batch (``lpv_core._kernels.take_controls``) reads and writes."""

    def counted(self, m: int) -> bool:
        """``m`` more controls of the open step were taken at once; True when it is complete."""

    def integrate(self, plant: CoupledPlant, t: float, X: np.ndarray, U: np.ndarray,
                  record: RunRecord, k: int) -> tuple[np.ndarray, float]:
        """Integrate [t_k, t_k + h] with the controls as they act; the state and dJ."""

    def prepare(self, plant: CoupledPlant, t: float, X: np.ndarray) -> None:
        """Do what the step from (t, X) can do before its controls are in (or nothing)."""


class Lockstep:
    """Step k+1 goes out once every follower's u of step k is in; u held over [t_k, t_{k+1}].

    Exactly the sampled reference's zero-order hold (:func:`lpv_core.simulate.
    simulate_sampled`), so J_live = J_reference.
    """

    name = "lockstep"
    realtime = False

    def __init__(self, N: int, h: float) -> None:
        self.N, self.h = N, h
        self.latest_step = np.full(N + 1, -1, dtype=np.int64)  # as Realtime's
        self.n_got = 0  # controls of the open step taken
        self._held: HeldStep | None = None  # the open step, prepared (prepare)

    def start(self, mono0: float) -> None:
        """Nothing is due at a time in lockstep."""

    def resume(self, mono: float, k: int) -> None:
        """Nothing is due at a time in lockstep (simulated time stood still meanwhile)."""

    def deadline(self, k: int) -> float:
        """Never: a lockstep step waits for its controls (the watchdog bounds the wait)."""
        return math.inf

    def admit(self, i: int, step: int, k: int) -> str:
        """Admit the open step's control only, once."""
        if step != k:
            return IGNORE  # stale, or not yet published
        return DUPLICATE if self.latest_step[i] == k else ACCEPT

    def taken(self, i: int, step: int, k: int) -> bool:
        """Count u_i; complete when all N are in (the count starts again)."""
        self.latest_step[i] = step
        return self.counted(1)

    def counted(self, m: int) -> bool:
        """Add ``m`` controls to the step's count; True (and start again) when complete."""
        self.n_got += m
        if self.n_got < self.N:
            return False
        self.n_got = 0
        return True

    def missing(self, k: int) -> list[int]:
        """Followers whose u of the open step k has not arrived."""
        return (np.flatnonzero(self.latest_step[1:] < k) + 1).tolist()

    def awaited(self, hint: int, k: int) -> int:
        """Return the follower whose u the plant waits for: ``hint`` while it is missing.

        ``hint`` is the follower that completed the previous step (the slowest then, so
        likely the last again); once its u is in, the highest id still missing from the
        open step k.  The plant's wait set holds that one subscription: it wakes about
        once a step, not once per arriving control, and takes every queued control when
        it wakes.
        """
        if 1 <= hint <= self.N and self.latest_step[hint] < k:
            return hint
        missing = self.missing(k)
        return missing[-1] if missing else self.N

    def prepare(self, plant: CoupledPlant, t: float, X: np.ndarray) -> None:
        """Build the step from (t, X) as a map of its controls while they are computed.

        :meth:`CoupledPlant.held`: the step's RK4 operators need only t and X, so the
        plant builds them while it waits; when the last control is in, integrating is
        :meth:`~lpv_core.model.HeldStep.apply` (two small products).
        """
        self._held = plant.held(t, X, self.h)

    def integrate(self, plant: CoupledPlant, t: float, X: np.ndarray, U: np.ndarray,
                  record: RunRecord, k: int) -> tuple[np.ndarray, float]:
        """Zero-order hold of U over the whole step: :meth:`CoupledPlant.step`'s operations.

        With the step prepared from this very (t, X), its operators; else
        :meth:`CoupledPlant.step` now.  Either way the same operations as the sampled
        reference's, bit for bit.
        """
        held, self._held = self._held, None
        if held is None or held.t != t or held.X is not X:
            return plant.step(t, X, U, self.h)
        return held.apply(U)


class Realtime:
    """Steps on absolute monotonic deadlines t_wall(0) + (k+1) h, whatever has arrived.

    A u_i takes effect when it arrives, as a real actuator's would: [t_k, t_k + h] is split
    once at the step's median arrival delay d (the previous u before it, the new one after;
    decision: one split per step, not one per follower).  The newest u_i is taken; a late
    one is held from the previous step and applied from the split of the step it arrives in.
    """

    name = "realtime"
    realtime = True

    def __init__(self, N: int, h: float, p: int) -> None:
        self.N, self.h = N, h
        self.mono0 = math.nan
        self.latest_step = np.full(N + 1, -1, dtype=np.int64)
        self.U_applied = np.zeros((N + 1, p))  # u in effect at the start of the step

    def start(self, mono0: float) -> None:
        """Deadlines count from ``mono0`` (no drift: a late tick is caught up at once)."""
        self.mono0 = mono0

    def resume(self, mono: float, k: int) -> None:
        """Count the deadlines again so that step k closes at ``mono + h``.

        A pause (the node deactivated) is not a late tick: simulated time stood still,
        so the open step gets its whole period from the resumption, and nothing is
        caught up.
        """
        self.mono0 = mono - k * self.h

    def deadline(self, k: int) -> float:
        """Monotonic time step k closes."""
        return self.mono0 + (k + 1) * self.h

    def admit(self, i: int, step: int, k: int) -> str:
        """Admit the newest u_i of a step already published; drop an older one."""
        last = self.latest_step[i]
        if step > k or step < last:
            return IGNORE
        return DUPLICATE if step == last else ACCEPT

    def taken(self, i: int, step: int, k: int) -> bool:
        """Remember the newest step of u_i; a realtime step completes at its deadline."""
        self.latest_step[i] = step
        return False

    def counted(self, m: int) -> bool:
        """Never complete: a realtime step closes at its deadline."""
        return False

    def integrate(self, plant: CoupledPlant, t: float, X: np.ndarray, U: np.ndarray,
                  record: RunRecord, k: int) -> tuple[np.ndarray, float]:
        """Apply the previous u over [t_k, t_k + d], the newest over [t_k + d, t_{k+1}]."""
        d = min(max(record.median_delay(k), 0.0), self.h)
        pieces = [(self.U_applied, d)] if d > 0 else []
        if d < self.h:
            pieces.append((U, self.h - d))
        X, dJ = plant.step_held(t, X, pieces)  # as the delayed reference integrates
        self.U_applied[:] = U
        return X, dJ

    def prepare(self, plant: CoupledPlant, t: float, X: np.ndarray) -> None:
        """Nothing: the step's pieces are known only at its tick."""


def make_clock(timing: str, N: int, h: float, p: int) -> Lockstep | Realtime:
    """Return the clock of ``timing`` ('lockstep' or 'realtime')."""
    if timing == "lockstep":
        return Lockstep(N, h)
    if timing == "realtime":
        return Realtime(N, h, p)
    raise ValueError(f"timing {timing!r} is not one of {', '.join(TIMINGS)}")

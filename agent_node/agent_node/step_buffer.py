# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The inputs of the recent steps of one or more followers, and which steps are due: no ROS.

Every step k the plant publishes rho_k and the states x_j(k).  A :class:`StepBuffer` holds
them in a ring (step k in slot k % ring), one column per input (rho in column 0, each
state read by some follower in a column of its own), for one follower or for every
follower of a process sharing one subscription per topic.  Each follower is a
:class:`Reader`: the columns it needs and the last step it answered.

After the inputs at hand are stored (:meth:`StepBuffer.put_rho`, :meth:`~StepBuffer.put_state`),
:meth:`~StepBuffer.due` says which follower answers which step: the newest step whose
inputs it holds completely, if newer than the last it answered.  A step older than that
one is never answered (it is counted in :attr:`Reader.skipped`): a follower that fell
behind answers the newest state, not the backlog.

What is not a plain value goes to a listener (:class:`BufferListener`): a second,
different value for a step (a conflict), an input too old to hold, a new run (rho of
step 0 after a later step), a follower's own state of the step it answered last again
(the lockstep plant sent it again: the follower's control did not reach it), and a state
lagging rho by more than ``stale_steps`` (and fresh again).

A new run is told by rho alone, the plant's step clock: one writer, whose samples a
reliable reader takes in the order they were written, so its step 0 after a later step
is a new run (or a new plant).  A state of step 0 after a later step may be a late copy
of the run's own step 0 (the lockstep plant sends step 0 again until every follower has
answered it, and the copies on one topic may still be in flight when another topic
brings step 1): it is compared with the step 0 held, or dropped as stale.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

from agent_node.step_due import DueSteps

__all__ = ["RING", "STALE_STEPS", "Reader", "BufferListener", "StepBuffer"]

#: Steps held while their inputs arrive (step k lives in slot k % RING).
RING = 64
#: Steps an input may lag behind rho before it is reported stale.
STALE_STEPS = 10

_isfinite = math.isfinite
_isnan = math.isnan


class Reader:
    """One follower reading a :class:`StepBuffer`.

    Attributes
    ----------
    agent_id : int
        Follower id i.
    own, leader : int or None
        Columns of x_i and (if pinned) x_0.
    neighbors : list of int
        Columns of x_j for j in S^c_i, in the order the controller sums them.
    mask : int
        Bit c set for every column c the follower needs (rho's bit 0 included).
    rho_range : tuple of float
        The schedule's Gamma: a rho outside it makes the step bad.
    last_step : int
        The last step answered (-1: none yet).
    skipped : int
        Complete steps never answered because a newer one was complete too.
    owner : object
        Whatever the caller ties to the reader (the agent node), None by default.
    """

    __slots__ = ("agent_id", "own", "neighbors", "leader", "mask", "columns", "rho_range",
                 "last_step", "skipped", "owner")

    def __init__(self, agent_id: int, own: int, neighbors: list[int], leader: int | None,
                 rho_range: tuple[float, float]) -> None:
        self.agent_id, self.own, self.neighbors, self.leader = agent_id, own, neighbors, leader
        self.columns = sorted({own, *neighbors, *([] if leader is None else [leader])})
        self.mask = 1 | sum(1 << c for c in self.columns)
        self.rho_range = rho_range
        self.last_step = -1
        self.skipped = 0
        self.owner = None


class BufferListener(Protocol):
    """What a :class:`StepBuffer` reports besides values (``key``: an input's key)."""

    def conflict(self, key, step: int) -> None:
        """Handle a second, different value of ``key`` for ``step`` (refused)."""

    def stale_step(self, key, step: int) -> None:
        """Handle an input of a step too old to hold (answered by all, or out of the ring)."""

    def new_run(self, last_step: int) -> None:
        """Handle step 0 after ``last_step`` > 0: the buffer starts over."""

    def repeated(self, reader: Reader, step: int) -> None:
        """Handle the own state of ``reader``'s last answered step again, the same value."""

    def stale_input(self, key, lag: int, seen: int, step: int) -> None:
        """Handle state ``key`` lagging rho (at ``step``) by ``lag`` steps (newest: ``seen``)."""

    def fresh_again(self, key, step: int) -> None:
        """Handle state ``key``, reported stale, fresh again at ``step``."""


class StepBuffer(DueSteps):
    """The ring of recent steps for the readers added (see the module).

    Storing is here; which step is due to whom (:meth:`due`, :meth:`expects`,
    :meth:`answered`) is its base :class:`agent_node.step_due.DueSteps`.

    Parameters
    ----------
    listener : BufferListener
        Told about conflicts, stale inputs, new runs and repeated steps.
    rho_key : object
        The key under which rho is named to the listener (e.g. ``"rho"``).
    ring : int
        Steps held.
    stale_steps : int
        Lag of a state behind rho that is reported as stale.
    """

    def __init__(self, listener: BufferListener, rho_key: object = "rho", ring: int = RING,
                 stale_steps: int = STALE_STEPS) -> None:
        self._listener = listener
        self.rho_key = rho_key
        self.ring, self.stale_steps = ring, stale_steps
        #: column -> input key (column 0: rho), and back
        self.keys: list = [rho_key]
        self.column: dict = {}
        self.readers: list[Reader] = []
        self._step = [-1] * ring  # the step each slot holds
        self._got = [0] * ring  # bit c: the value of column c is in
        self._bad = [0] * ring  # bit c: that value is bad (the reason in _why)
        self._val: list[list] = [[None] for _ in range(ring)]  # rho, then x_j tuples
        self._stamp: list[list] = [[None] for _ in range(ring)]  # (sec, nsec) of x_j
        self._why: list[list] = [[None] for _ in range(ring)]
        self._later: list = [None] * ring  # a plain step's values, made when first needed
        self._seen = [-1]  # newest step of each column
        self._stale: set[int] = set()
        self._own_of: dict[int, list[Reader]] = {}  # column -> the readers it is own to
        self._newest = -1  # newest step stored
        self.floor = -1  # every reader answered up to here
        self._top = -1  # some reader answered up to here

    # ---------------------------------------------------------------- set-up
    def add_reader(self, agent_id: int, neighbors: Sequence[int], pinned: bool,
                   rho_range: tuple[float, float]) -> Reader:
        """Add follower ``agent_id`` (its own state, S^c_i, x_0 if pinned, rho); return it."""
        needed = sorted({agent_id, *neighbors, *([0] if pinned else [])})
        col = {j: self._column(j) for j in needed}
        reader = Reader(agent_id, col[agent_id], [col[j] for j in neighbors],
                        col[0] if pinned else None, rho_range)
        self.readers.append(reader)
        self._own_of.setdefault(reader.own, []).append(reader)
        self.floor = min(r.last_step for r in self.readers)
        return reader

    def _column(self, key) -> int:
        c = self.column.get(key)
        if c is None:
            c = self.column[key] = len(self.keys)
            self.keys.append(key)
            self._seen.append(-1)
            for rows in (self._val, self._stamp, self._why):
                for row in rows:
                    row.append(None)
        return c

    def newest(self, key) -> int:
        """Return the newest step of input ``key`` stored so far (-1: none, or no input)."""
        c = 0 if key == self.rho_key else self.column.get(key)
        return -1 if c is None else self._seen[c]

    def state_keys(self, reader: Reader) -> list:
        """Return the keys (agent ids) of the states ``reader`` needs."""
        return [self.keys[c] for c in reader.columns]

    def readers_of(self, key) -> list[Reader]:
        """Return the readers that need input ``key``."""
        if key == self.rho_key:
            return list(self.readers)
        c = self.column.get(key)
        return [r for r in self.readers if c in r.columns]

    # ---------------------------------------------------------------- storing
    def _claim(self, slot: int, step: int, key) -> bool:
        """Make ``slot`` hold ``step``; False for a stale input.

        Called for a step the slot does not hold, and for every step 0 (a new run when rho
        of step 0 comes after a later step was answered).  Stale: every reader answered
        ``step`` or later, or the slot holds a newer step.
        """
        if step == 0 and self._top > 0 and key == self.rho_key:  # a new run: follow it
            self._listener.new_run(self._top)
            for r in self.readers:
                r.last_step = -1
            self._step = [-1] * self.ring
            self._later = [None] * self.ring
            self._newest = self.floor = self._top = -1
        elif self._step[slot] == step:
            return True
        elif step <= self.floor or self._step[slot] > step:
            self._listener.stale_step(key, step)
            return False
        self._step[slot] = step
        self._got[slot] = self._bad[slot] = 0
        self._later[slot] = None
        return True

    def put_state(self, j: int, step: int, ident: int, sec: int, nsec: int,
                  x: tuple[float, ...]) -> None:
        """Store x_j of ``step`` (from a message stamped (sec, nsec) carrying id ``ident``)."""
        c = self.column[j]
        slot = step % self.ring
        if (self._step[slot] != step or not step) and not self._claim(slot, step, j):
            return
        got = self._got[slot]
        bit = 1 << c
        if got & bit:
            if self._later[slot] is not None:  # a plain step's, deferred: made now
                self._fill(slot)
            if self._val[slot][c] != x:
                self._listener.conflict(j, step)
            else:  # sent again: the follower it is own to answers it again
                for r in self._own_of.get(c, ()):
                    if r.last_step == step:
                        self._listener.repeated(r, step)
            return
        self._val[slot][c] = x
        self._stamp[slot][c] = (sec, nsec)
        self._got[slot] = got | bit
        self._seen[c] = step
        if ident != j:
            self._mark_bad(slot, c, f"agent_{j}/state carries id {ident}")
        elif not all(map(_isfinite, x)):
            self._mark_bad(slot, c, f"state of agent {j} is not finite: {list(map(float, x))}")
        if step > self._newest:
            self._newest = step

    def _mark_bad(self, slot: int, c: int, why: str) -> None:
        self._bad[slot] |= 1 << c
        self._why[slot][c] = why

    def put_rho(self, step: int, rho: float) -> None:
        """Store rho of ``step``: the step clock (stale states are judged against it)."""
        slot = step % self.ring
        if (self._step[slot] != step or not step) and not self._claim(slot, step, self.rho_key):
            return
        got = self._got[slot]
        if got & 1:
            old = self._val[slot][0]
            if old != rho and not (_isnan(old) and _isnan(rho)):
                self._listener.conflict(self.rho_key, step)
            return
        self._val[slot][0] = rho
        self._got[slot] = got | 1
        seen = self._seen
        seen[0] = step
        if self._stale or step - min(seen) > self.stale_steps:
            self._check_stale(step)
        if step > self._newest:
            self._newest = step

    def put_step(self, step: int, rho: float, values: Callable[[], tuple[list, list]]) -> bool:
        """Store every input of ``step`` at once, checked by the caller; False: not plain.

        The plain step (:mod:`agent_node.plain_step`): ``values()`` returns
        ``(xs, stamps)``, called only when first needed (a re-sent step, a reader added
        later): a value and its (sec, nsec) for every state column (1..), in column
        order, each id checked and finite, rho inside every reader's range.  Stored as
        :meth:`put_state` and :meth:`put_rho` store them (a re-sent step is recognised
        as one), but only if ``step`` is newer than every input stored and no state is
        reported stale: a backlog, a new run or a stale episode take the general path.
        """
        if step <= self._newest or self._stale:
            return False
        slot = step % self.ring
        self._step[slot] = step
        self._got[slot] = (1 << len(self.keys)) - 1
        self._bad[slot] = 0
        self._val[slot][0] = rho
        self._later[slot] = values
        self._seen = [step] * len(self.keys)
        self._newest = step
        return True

    def _fill(self, slot: int) -> None:
        """Write the deferred states and stamps of a plain step into its slot."""
        (xs, stamps), self._later[slot] = self._later[slot](), None
        end = len(xs) + 1  # the columns at the time of the step (a reader may add more)
        self._val[slot][1:end] = xs
        self._stamp[slot][1:end] = stamps

    def _check_stale(self, step: int) -> None:
        """Report (once per episode) a state lagging ``stale_steps`` behind rho, and its return."""
        for c in range(1, len(self.keys)):
            lag = step - self._seen[c]
            if lag > self.stale_steps and c not in self._stale:
                self._stale.add(c)
                self._listener.stale_input(self.keys[c], lag, self._seen[c], step)
            elif lag <= 1 and c in self._stale:
                self._stale.discard(c)
                self._listener.fresh_again(self.keys[c], step)

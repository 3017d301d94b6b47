# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Which steps of a :class:`agent_node.step_buffer.StepBuffer` are due, and to whom: no ROS.

:class:`DueSteps` is the answering side of the buffer: after the inputs at hand are
stored, :meth:`DueSteps.due` marks and returns, for each follower (a
:class:`~agent_node.step_buffer.Reader`), the newest step it holds completely if newer
than the last it answered (a step older than that one is never answered: it is counted
in :attr:`~agent_node.step_buffer.Reader.skipped`); :meth:`DueSteps.expects` says whether
an input still flowing may complete a step; :meth:`DueSteps.answered` marks a plain step
(:mod:`agent_node.plain_step`) answered by all.  The buffer's storage (its ring, slots and
columns) is :class:`~agent_node.step_buffer.StepBuffer`'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agent_node.step_buffer import Reader

__all__ = ["DueSteps"]


class DueSteps:
    """The answering side of a :class:`agent_node.step_buffer.StepBuffer` (its base)."""

    def answered(self, step: int) -> None:
        """Mark ``step`` answered by every reader (after :meth:`put_step`, instead of :meth:`due`).

        Nothing complete lies between a reader's last answer and a plain step (every
        complete step was due when it was stored), so no step is skipped.
        """
        for r in self.readers:
            r.last_step = step
        self.floor = self._top = step


    def due(self) -> list[tuple[Reader, int, list, tuple | None, str | None]]:
        """Mark and return the steps to answer now: ``(reader, step, values, stamp, bad)``.

        For each reader the newest step it holds completely, if newer than its last
        answer; ``values`` is that step's row (rho at 0, x_j tuples by column), ``stamp``
        its own state's (sec, nsec), ``bad`` None or why the step gets no control.
        """
        newest, ring = self._newest, self.ring
        out: list = []
        if newest < 0:
            return out
        steps, got, bad, val = self._step, self._got, self._bad, self._val
        floor, top = newest, self._top
        for r in self.readers:
            last = s = r.last_step
            if newest > last:
                mask, s = r.mask, newest
                lo = max(last, newest - ring)
                while s > lo and not (steps[s % ring] == s and got[s % ring] & mask == mask):
                    s -= 1
                if s > lo:
                    if s > last + 1:
                        r.skipped += self._complete_between(r, last, s)
                    r.last_step = last = s
                    slot = s % ring
                    if self._later[slot] is not None:  # a plain step (a reader added since)
                        self._fill(slot)
                    row = val[slot]
                    rlo, rhi = r.rho_range
                    why = (self._why_bad(r, slot) if bad[slot] & mask or not rlo <= row[0] <= rhi
                           else None)
                    out.append((r, s, row, self._stamp[slot][r.own], why))
            if last < floor:
                floor = last
            if last > top:
                top = last
        self.floor, self._top = floor, top
        return out

    def expects(self, step: int) -> bool:
        """Whether a reader that has not answered ``step`` lacks an input that is flowing.

        Flowing: it delivered the step before (``step`` - 1) but not ``step`` yet, so its
        value of ``step`` may still come.  An input that is silent (a reader created
        late, a stale neighbour) or already past ``step`` (its value was lost) is not
        waited for.
        """
        if self.floor >= step:
            return False
        slot = step % self.ring
        got = self._got[slot] if self._step[slot] == step else 0
        seen = self._seen
        for r in self.readers:
            if r.last_step >= step:
                continue
            missing, c = r.mask & ~got, 0
            while missing:
                if missing & 1 and seen[c] == step - 1:
                    return True
                missing >>= 1
                c += 1
        return False

    def _complete_between(self, r: Reader, lo: int, hi: int) -> int:
        """Count the steps in (lo, hi) that ``r`` holds completely."""
        ring, mask = self.ring, r.mask
        return sum(1 for s in range(max(lo + 1, hi - ring + 1), hi)
                   if self._step[s % ring] == s and self._got[s % ring] & mask == mask)

    def _why_bad(self, r: Reader, slot: int) -> str | None:
        bad = self._bad[slot] & r.mask
        if bad:
            return next(self._why[slot][c] for c in r.columns if bad >> c & 1)
        rho = self._val[slot][0]
        lo, hi = r.rho_range
        if not lo <= rho <= hi:  # also catches NaN
            return f"rho = {rho!r} is outside the schedule's range [{lo:g}, {hi:g}]"
        return None

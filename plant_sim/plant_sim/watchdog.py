# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Lockstep: a step whose controls do not all come goes again, and in the end times out.

A lockstep step waits for every follower's control.  Every :data:`REPUBLISH_SECONDS`
without all of them, the step goes again to the followers whose controls are missing
(a reader that matched its writer late, or a lost sample; identical content: an agent
that has it answers again with the same control); after ``timeout`` seconds (step 0:
what is left of ``start_timeout``, if more) the run ends with status 'timeout', naming
them.  A timer of the node, beside the step loop, never in it.
"""

from __future__ import annotations

import math
import time

from lpv_core.scenario import Scenario

__all__ = ["Watchdog", "states_read", "REPUBLISH_SECONDS"]

#: Lockstep: seconds without every control of a step before the step is sent again (an
#: agent that answered it already sends its control again: it may have been lost to a
#: reader that matched late).
REPUBLISH_SECONDS = 1.0


def _names(ids) -> str:
    return ", ".join(f"agent_{i}" for i in ids)


def states_read(sc: Scenario) -> list[list[int]]:
    """The states follower i reads: its own, x_j for j in S^c_i, x_0 if pinned (index i)."""
    reads = [set() for _ in range(sc.N + 1)]
    for i in range(1, sc.N + 1):
        reads[i].add(i)
    for j, i in sc.comm_edges:
        reads[i].add(j)
    for i in sc.pinned:
        reads[i].add(0)
    return [sorted(r) for r in reads]


class Watchdog:
    """The lockstep run's wait for the controls of its open step.

    Parameters
    ----------
    stepping : plant_sim.stepping.StepLoop
        The step loop it watches (its loop, record, clock, endpoints, queued controls).
    timeout : float
        Seconds to wait for the controls of a step.
    first_timeout : float
        Seconds step 0 may wait (at least ``timeout``).

    Attributes
    ----------
    republished : int
        Steps sent again (to the followers whose controls were missing).
    timeout_step_wall : float
        Wall time (system clock) the step it timed out on went out (NaN: none).
    """

    def __init__(self, stepping, timeout: float, first_timeout: float) -> None:
        self.stepping, self.loop = stepping, stepping.loop
        self.timeout, self.first_timeout = timeout, first_timeout
        self._send = stepping.io.send_step
        self._reads = states_read(self.loop.sc)
        self.republished = 0
        self.timeout_step_wall = math.nan
        self._again = (-1, 0.0)  # (step, seconds into it) it was last sent again
        self.timer = stepping.node.create_timer(min(0.1, timeout / 4), self._callback)

    def states_read_by(self, followers: list[int]) -> list[int]:
        """The states the ``followers`` read (their own, S^c_i's, x_0 if pinned), sorted."""
        return sorted({j for i in followers for j in self._reads[i]})

    def resend(self, k: int, waited: float = 0.0) -> None:
        """Send step k again to the followers whose controls are missing (if any)."""
        self._again = (k, waited)
        missing = self.loop.clock.missing(k)
        if missing:
            self.republished += 1
            self._send(self.states_read_by(missing))

    def _callback(self) -> None:
        """Send the step again after REPUBLISH_SECONDS; end the run after the timeout."""
        run = self.stepping
        if not run.running:
            return
        if run.io.inputs is not None:  # controls queued behind the awaited one count
            run.take_controls()
            if not run.running:
                return
        loop, record = self.loop, self.loop.record
        k = loop.k
        waited = time.time_ns() * 1e-9 - record.pub_wall[k]
        missing = loop.clock.missing(k)
        limit = self.first_timeout if k == 0 else self.timeout
        again = self._again[1] if self._again[0] == k else 0.0
        if waited > again + REPUBLISH_SECONDS and waited < limit:
            # a reader that matched its writer late, or a lost sample: send step k again
            # (identical content: agents that have it ignore it, the others complete it)
            run.log.warning(
                f"step {k}: no control from {_names(missing)} after {waited:.1f} s: "
                f"publishing step {k} again to them", throttle_duration_sec=2.0)
            self.resend(k, waited)
        elif waited > limit:
            record.time_out(k, missing)
            # when the step it waited for first went out (the timeout counts from it)
            self.timeout_step_wall = float(record.pub_wall[k])
            run.finish("timeout", f"step {k}: no control from {_names(missing)} after "
                                  f"{limit:.1f} s")

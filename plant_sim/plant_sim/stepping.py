# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's run once started: publish step k, take the controls, integrate, publish k+1.

:class:`StepLoop` is the hot path of the plant node (:mod:`plant_sim.plant_sim_node`):
the controls come in (a callback each, or drained together), :class:`PlantLoop` judges
and integrates, :class:`PlantEndpoints` sends the next step.  The node starts it at
step 0, pauses and resumes it with its lifecycle (*deactivate*, *activate*) and ends
it; no lifecycle state is looked at per message: a paused loop is simply not
``running``, which every entry point looks at already.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from lpv_core.stats import memory_mb
from lpv_ros.cdr import CdrError

from .endpoints import PlantEndpoints
from .plant_loop import COMPLETE, CONFLICT, Ended, PlantLoop
from .watchdog import Watchdog

__all__ = ["StepLoop", "StartHandshake", "IDLE", "PROGRESS_SECONDS", "START_GRACE_SECONDS"]

#: Seconds between two progress lines while running.
PROGRESS_SECONDS = 1.0
#: Realtime: the steps of the start handshake, each closed once answered (StartHandshake).
START_STEPS = 20
#: Realtime: the longest a step of the start handshake waits for its controls before the
#: clock starts anyway.
START_GRACE_SECONDS = 1.0
#: Realtime: how often a step of the handshake looks for its controls [s].
HANDSHAKE_POLL_SECONDS = 0.0005
#: Seconds between two lines of a recurring complaint (an ill-formed control).
REJECT_LOG_SECONDS = 2.0
_NO_SUBS: list = []  # wake_subscriptions when not running: one list object, never mutated


class _Idle:
    """The step loop of a plant with no run (unconfigured): nothing due, nothing to wake."""

    running = False

    def deadline(self) -> float:
        return math.inf

    def tick(self) -> None:
        """Nothing to close."""

    def wake_subscriptions(self) -> list:
        return _NO_SUBS

    def wake_timeout(self) -> float:
        return math.inf

    def on_wake(self, ready) -> None:
        """Nothing to take."""


#: The node's step loop before *configure* and after *cleanup*.
IDLE = _Idle()


class StartHandshake:
    """Realtime: the first :data:`START_STEPS` steps close once answered, then the clock starts.

    Decision: every writer, reader and code path of the network has then run a few
    times, and what those first exchanges cost (first samples, cold caches, the first
    calls of each path) is no step's lateness.  Measured (ring_chain:40, 200 Hz, 3
    alternated pairs): step 0 took up to ~50 ms and, the deadlines counting from its
    publication, steps 0-11 were late in 3 of 3 runs; with the clock started after step
    0, in none of those, but later at N = 30 step 1 (3 of 3 runs) and steps 1-6 (1 of
    3) still were: so the handshake covers the first :data:`START_STEPS` steps (0.1 s at
    200 Hz).  Each is published when the one before is answered and closes when its
    last control is in; the clock then starts so that the last of them closes then.
    A step of the handshake unanswered after :data:`START_GRACE_SECONDS` ends it: the
    clock starts and its missing controls are late.  Latencies count from each step's
    publication, as always.
    """

    def __init__(self) -> None:
        self.until = math.inf  # monotonic time the open step gives up (inf: none)
        self.poll_at = math.inf  # the next look for its controls (inf: no handshake)
        #: seconds from step 0's publication to the clock's start (None: no handshake)
        self.seconds: float | None = None
        #: the steps the handshake closed (the clock counts from the last one's close)
        self.steps: int | None = None

    def begin(self, mono0: float) -> None:
        """Step 0 went out at monotonic time ``mono0``: look for its controls from now."""
        self.until, self.poll_at = mono0 + START_GRACE_SECONDS, time.monotonic()

    def resume(self, now: float) -> None:
        """Paused in the handshake: it goes on, with its whole grace from ``now``."""
        if math.isfinite(self.until):
            self.until, self.poll_at = now + START_GRACE_SECONDS, now

    def waits(self, run: StepLoop) -> bool:
        """Take the open step's controls; True while it still waits for some.

        False: the step closes now (``deadline(k)`` is now).  The handshake goes on with
        the next step while :data:`START_STEPS` have not closed and this one was
        answered; else the clock starts.
        """
        run.take_controls()
        now, k = time.monotonic(), run.loop.k
        answered = run.record.all_in(k)
        if run.running and not answered and now < self.until:
            self.poll_at = now + HANDSHAKE_POLL_SECONDS
            return True
        run.clock.start(now - (k + 1) * run.h)
        if answered and k + 1 < START_STEPS:  # the next step is published now
            self.until, self.poll_at = now + START_GRACE_SECONDS, now
            return False
        self.poll_at = self.until = math.inf
        self.seconds, self.steps = now - run.mono0 - run.paused_seconds, k + 1
        run.log.info(f"realtime clock started: steps 0-{k} answered in "
                     f"{1e3 * self.seconds:.1f} ms (the start handshake)")
        return False


class StepLoop:
    """Step a configured run: the controls in, the plant integrated, the next step out.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (its logger; its timer for the lockstep watchdog).
    loop : PlantLoop
    io : PlantEndpoints
        The run's endpoints; the control readers are created here, with this loop's
        :meth:`control_callback`.
    timeout : float
        Lockstep: seconds to wait for the controls of a step before the run times out.
    finish : callable
        ``finish(status, reason)``: the node ends the run.
    conflict : callable
        ``conflict(i, step)``: a second, different control of agent i for ``step``.
    """

    def __init__(self, node, loop: PlantLoop, io: PlantEndpoints, timeout: float,
                 finish: Callable[[str, str | None], None],
                 conflict: Callable[[int, int], None]) -> None:
        self.node, self.log = node, node.get_logger()
        self.loop, self.clock, self.record = loop, loop.clock, loop.record
        self.h, self.steps, self.timeout = loop.h, loop.steps, timeout
        self.io, self.finish, self._conflict = io, finish, conflict
        io.subscribe_controls(self.control_callback)
        self._inputs, self._wake_one = io.inputs, io.wake_one
        self._cdec, self._send = io.cdec, io.send_step
        self.running = False
        self.rejected = self.plain_batches = self.published_steps = 0
        self._last_in = loop.N
        self.wall0 = self.wall_end = self.mono0 = math.nan
        #: seconds the run stood paused (the node inactive) between step 0 and its end
        self.paused_seconds = 0.0
        self._paused_at: float | None = None  # monotonic start of the pause now
        self._next_progress = math.inf
        self.rss_last_step = math.nan
        #: lockstep, once started: the wait for the open step's controls
        self.watchdog: Watchdog | None = None
        self.handshake = StartHandshake()  # realtime: the clock starts after the first steps

    # ------------------------------------------------------------------ start, pause, end
    def start(self, budget: float | None) -> None:
        """Publish step 0 now; ``budget``: seconds step 0 may wait at least (start-up's left)."""
        self.running = True
        self.wall0, self.mono0 = time.perf_counter(), time.monotonic()
        self.clock.start(self.mono0)
        self._next_progress = self.mono0 + PROGRESS_SECONDS
        self._publish_step()
        self.loop.settle()
        if self.clock.realtime:
            self.handshake.begin(self.mono0)
        else:
            first = self.timeout if budget is None else max(self.timeout, budget)
            self.watchdog = Watchdog(self, self.timeout, first)

    def pause(self) -> None:
        """Stop stepping: nothing is taken, integrated or published until :meth:`resume`."""
        self.running = False
        if self._paused_at is None:
            self._paused_at = time.monotonic()
        if self.watchdog is not None:
            self.watchdog.timer.cancel()

    def resume(self) -> None:
        """Go on with the step that was open; the pause counts as no one's delay.

        What arrived meanwhile is taken first, at its DDS receive time (drained readers;
        a callback reader dropped it).  If the step is still open, it counts again from
        now (:meth:`RunRecord.reopen`, :meth:`Clock.resume`: realtime, it closes one
        period from now; lockstep, its timeout starts again) and, lockstep, goes again to
        the followers whose controls are missing.
        """
        now = time.monotonic()
        if self._paused_at is not None:
            self.paused_seconds += now - self._paused_at
            self._paused_at = None
        self.running, k = True, self.loop.k
        if self._inputs is not None:
            self.take_controls()
        if not self.running or self.loop.k != k:
            return  # the controls taken ended the run, or completed the step
        self.record.reopen(k, time.time_ns() * 1e-9)
        self.clock.resume(now, k)
        self.handshake.resume(now)
        self._next_progress = now + PROGRESS_SECONDS
        if self.watchdog is not None:
            self.watchdog.resend(k)
            self.watchdog.timer.reset()

    def end(self) -> None:
        """The run is over: stop stepping and note its end (wall time, memory)."""
        self.wall_end = time.perf_counter()
        self.rss_last_step = memory_mb()[0]  # before the summary's temporaries
        if self._paused_at is not None:  # ended while paused (cleanup, shutdown, a signal)
            self.paused_seconds += time.monotonic() - self._paused_at
            self._paused_at = None
        self.running = False
        if self.watchdog is not None:
            self.watchdog.timer.cancel()

    # ------------------------------------------------------------------ write
    def _publish_step(self) -> None:
        """Publish step k (:meth:`PlantEndpoints.send_step`) and open it in the record.

        Latencies are measured from the wall time (system clock, as DDS stamps arrivals)
        when the step's first message went out.
        """
        self.record.published(self.loop.k, time.time_ns() * 1e-9)
        self._send()
        self.published_steps += 1

    # ------------------------------------------------------------------ read
    def control_callback(self, i: int, data: bytes, received_ns: int | None = None) -> None:
        """Offer u_i to the loop (lockstep: the open step's; realtime: the newest).

        ``received_ns`` is the DDS receive time (system clock) of a drained message; a
        callback's arrival is now.
        """
        if not self.running:
            return
        try:
            step, ident, u, _ssec, _snsec = self._cdec.decode(data)
        except CdrError as exc:
            self._reject(i, str(exc))
            return
        if ident != i:
            self._reject(i, f"id {ident}")
            return
        arrival = (time.time_ns() if received_ns is None else received_ns) * 1e-9
        try:
            verdict = self.loop.take(i, step, u, arrival)
        except Ended as end:
            self.finish(end.status, end.reason)
            return
        if verdict == COMPLETE:
            self._last_in = i
            self._update()
        elif verdict == CONFLICT:
            self._conflict(i, step)

    def take_controls(self) -> None:
        """Take every queued control: a plain batch at once, else one by one.

        Plain: all well formed with the ids of their topics, all of the open step, each
        new and within the limits (:meth:`PlantLoop.take_batch`, one compiled call);
        anything else goes through :meth:`control_callback` one by one, which judges and
        reports it.
        """
        batch = self._inputs.take(received=True)
        if batch and self.running:
            verdict = self.loop.take_batch(batch)
            if verdict is not None:
                self.plain_batches += 1
                if verdict == COMPLETE:
                    self._last_in = batch[-1][0]
                    self._update()
                return
        for i, data, received_ns in batch:
            self.control_callback(i, data, received_ns)

    def _reject(self, i: int, why: str) -> None:
        self.rejected += 1
        self.log.warning(
            f"ignored a control on agent_{i}/control: {why} (expected id {i}, "
            f"p = {self.loop.p})", throttle_duration_sec=REJECT_LOG_SECONDS)

    # ------------------------------------------------------------------ update
    def _update(self) -> None:
        """Integrate the open step, then publish the next one (or finish)."""
        try:
            self.loop.advance()
        except Ended as end:
            self.finish(end.status, end.reason)
            return
        self._publish_step()  # the final state too, for observers
        self.loop.settle()
        end = self.loop.end_of_horizon()
        if end is not None:
            self.finish(end.status, end.reason)

    def deadline(self) -> float:
        """Monotonic time of the next realtime tick (inf when not stepping in realtime).

        In the start handshake, the next look for the open step's controls.
        """
        if not self.running:
            return math.inf
        if self.handshake.poll_at < math.inf:
            return self.handshake.poll_at
        return self.clock.deadline(self.loop.k)

    def tick(self) -> None:
        """Realtime: close step k at its deadline with the controls that have arrived."""
        if not self.running:
            return
        if self.handshake.poll_at < math.inf and self.handshake.waits(self):
            return
        self.take_controls()
        if not self.running:
            return  # a control beyond the limits ended the run
        for ev in self.loop.close_step():  # gaps opened and closed
            line = ev.words(self.record.gap_steps, self.loop.on_missing)
            if ev.opened:  # one call site per severity (rclpy's logger requires it)
                self.log.warning(line)
            else:
                self.log.info(line)
        if time.monotonic() > self.deadline() + self.h:
            self.loop.overruns += 1
        self._update()
        if self.running and time.monotonic() >= self._next_progress:
            self._next_progress += PROGRESS_SECONDS
            self.log.info(self.loop.progress_line())

    # ------------------------------------------------------------------ WakeSource
    def wake_subscriptions(self) -> list:
        """Return the awaited follower's control reader (lockstep, drained), once running."""
        if not self.running or self.clock.realtime or self._inputs is None:
            return _NO_SUBS
        return self._wake_one[self.clock.awaited(self._last_in, self.loop.k)]

    def wake_timeout(self) -> float:
        """Return inf: the plant needs no call without data (its watchdog is a timer)."""
        return math.inf

    def on_wake(self, ready: set[int] | None) -> None:
        """Take every queued control (the awaited one woke the loop, or it polls)."""
        if self.running and not self.clock.realtime and self._inputs is not None:
            self.take_controls()  # all: the wait set holds one

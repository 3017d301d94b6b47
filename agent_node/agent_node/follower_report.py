# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What a follower says: integrity events once, bad inputs throttled, its summary.

:class:`FollowerReport` is the part of a follower (:class:`agent_node.follower.Follower`)
that counts and tells: every integrity event (a second publisher, a refused schedule, a
conflicting value, a stale neighbour) is recorded and logged once per key
(:class:`lpv_ros.node_base.Once`), an error about bad inputs at most every
:data:`ERROR_THROTTLE_SECONDS`, and at the end the counts go to the ``report_file``
(:meth:`FollowerReport.summary`, :func:`lpv_ros.node_base.write_report`) and, while
running, to ``/diagnostics`` (:meth:`FollowerReport.diagnostics_stats`).  Every line is
logged without rclpy's caller lookup (:func:`lpv_ros.rclpy_private.log_line`): events
come in bursts exactly when a step is late.
"""

from __future__ import annotations

import math
import time

from rclpy.logging import LoggingSeverity

from lpv_ros import spin
from lpv_ros.diagnostics import AgentStats
from lpv_ros.node_base import Once, write_report
from lpv_ros.rclpy_private import log_line
from lpv_ros.topics import RHO

__all__ = ["FollowerReport", "CheapLog", "ERROR_THROTTLE_SECONDS"]

#: Seconds between two error lines about bad inputs.
ERROR_THROTTLE_SECONDS = 2.0

_LEVELS = {"info": LoggingSeverity.INFO, "warning": LoggingSeverity.WARN,
           "error": LoggingSeverity.ERROR}


class CheapLog:
    """A logger for :class:`lpv_ros.node_base.Once` without rclpy's caller lookup.

    Its ``info``, ``warning`` and ``error`` log a line as logger ``name`` (rclpy's own
    logger looks up its caller's source line, about a millisecond a call).
    """

    def __init__(self, name: str) -> None:
        self.name = name

    def __getattr__(self, level: str):
        severity = _LEVELS.get(level)
        if severity is None:
            raise AttributeError(level)
        return lambda text: log_line(severity, self.name, text, "AgentNode", __file__)


class FollowerReport:
    """Counts, integrity events and the summary of a follower (a mixin of its node).

    Attributes
    ----------
    events : list of dict
        Integrity events (``kind``, ``topic``, ``detail``, ``wall_time``), each logged once.
    controls_published, bad_steps, conflicts, stale, schedules_refused, stale_inputs, resent
        Controls sent, steps without a control for bad inputs, second values refused,
        inputs too old to hold, schedules refused, stale episodes, controls sent again.
    """

    def _init_report(self) -> None:
        self._log_name = self.get_logger().name
        self.once = Once(CheapLog(self._log_name))  # what is said once, by key
        self.events: list[dict] = []
        self.controls_published = self.bad_steps = self.conflicts = self.stale = 0
        self.schedules_refused = self.stale_inputs = self.resent = 0
        self.schedules_received = 0  # every gain_schedule message delivered, kept or not
        self._next_error: dict[str, float] = {}  # kind -> when its next line may go out

    def log(self, severity: LoggingSeverity, text: str) -> None:
        """Log one line under this node's name, without rclpy's caller lookup."""
        log_line(severity, self._log_name, text, "AgentNode", __file__)

    def fail(self, reason: str) -> None:
        """Log ``reason`` as an error and keep it as :attr:`error` (not controlling)."""
        self.get_logger().error(reason)
        self.error = reason  # after the log line: watchers may read the log once it is set

    def event(self, kind: str, topic: str, detail: str, key=None) -> bool:
        """Record and log an integrity event once per ``key``; True if it was new."""
        key = key if key is not None else (kind, topic)
        if key in self.once:
            return False
        self.events.append({"kind": kind, "topic": topic, "detail": detail,
                            "wall_time": time.time()})
        return self.once(key, f"{kind} on {topic}: {detail}")

    def bad_input(self, topic: str, exc: Exception) -> None:
        """Count and log (throttled) a message that is not the expected layout."""
        self.bad_steps += 1
        self._error_throttled("bad_input", f"{topic}: {exc}")

    def _error_throttled(self, kind: str, text: str) -> None:
        """Log an error line of ``kind`` at most every :data:`ERROR_THROTTLE_SECONDS`."""
        now = time.monotonic()
        if now >= self._next_error.get(kind, 0.0):
            self._next_error[kind] = now + ERROR_THROTTLE_SECONDS
            self.log(LoggingSeverity.ERROR, text)

    def conflict(self, topic: str, step: int) -> None:
        """Count a second, different value for ``step`` (refused); log the first one."""
        self.conflicts += 1
        self.event("conflicting_value", topic, f"a second, different value for step {step} "
                   "was refused (and every later one is counted, not logged)")

    def stale_input(self, topic: str, lag: int, seen: int, step: int) -> None:
        """Report (once per episode) an input lagging rho: no control until it is back.

        While a state is stale its steps never complete, so the agent publishes nothing
        and the plant holds this agent's last u (the documented behaviour).
        """
        self.stale_inputs += 1
        self.event("stale_input", topic,
                   f"no value for {lag} steps (last step {seen}, rho at {step}): no control "
                   "until it is back, the plant holds the last u", key=("stale", topic, step))

    # ------------------------------------------------------------------ the end
    def summary(self) -> dict:
        """Return the counts and integrity events of this agent (the ``report_file`` content)."""
        reader, inputs = self._reader, self.inputs
        return {
            "agent_id": self.agent_id, "error": self.error, "configured": self.configured,
            "scenario_hash": self.scenario_hash, "digest": self.digest,
            "proof_checked": bool(self.schedule and self.schedule.proof_checked),
            "controls_published": self.controls_published, "last_step": self.last_step,
            "bad_steps": self.bad_steps, "conflicts": self.conflicts, "stale": self.stale,
            "schedules_refused": self.schedules_refused, "stale_inputs": self.stale_inputs,
            "resent": self.resent,
            "skipped_steps": reader.skipped if reader is not None else 0,
            "late_states": (inputs.steps.late_states
                            if inputs is not None and self.hub is None else 0),
            # wakes of its inputs (its own, or its hub's) that were one plain step
            "plain_steps": inputs.plain_steps if inputs is not None else 0,
            "events": self.events,
            # process and main-thread CPU seconds per served step (first to last step)
            "cpu_seconds_per_step": self._cpu_per_step(0),
            "main_thread_cpu_seconds_per_step": self._cpu_per_step(1),
            "scheduling": spin.scheduling_policy(),
        }

    def diagnostics_stats(self, now: float, hw: str, restarts: int | None) -> AgentStats:
        """Return the follower's figures at monotonic time ``now``, for ``agent_<i>: controller``.

        Attribute reads only (lpv_ros.diagnostics): the achieved period is the wall time
        per step answered since the previous call; ``hw`` and ``restarts`` are the
        process's.
        """
        last, sched, reader = self.last_step, self.schedule, self._reader
        prev = getattr(self, "_diag_prev", None)
        self._diag_prev = (now, last)
        period = ((now - prev[0]) / (last - prev[1]) if prev is not None and last > prev[1]
                  else math.nan)
        return AgentStats(
            self.get_name(), hw, self.configured, self.error,
            sched.digest if sched else "", sched.bound if sched else math.nan,
            sched.mode if sched else "", bool(sched and sched.proof_checked), last,
            self.controls_published, period, reader.skipped if reader is not None else 0,
            self.inputs.newest(RHO) if self.inputs is not None else -1, self.stale_inputs,
            self.bad_steps, self.conflicts, self.schedules_refused, self.resent,
            len(self.events), restarts)

    def write_report(self) -> None:
        """Write :meth:`summary` to ``report_file`` (if set); errors are logged, not raised."""
        if not self.report_file:
            return
        try:
            write_report(self.report_file, self.summary())
        except OSError as exc:
            self.get_logger().error(f"could not write report_file {self.report_file}: {exc}")

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A follower's control writer: u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)}.

:class:`ControlWriter` is the part of a follower (:class:`agent_node.follower.Follower`)
that answers a step: its inputs (:class:`agent_node.agent_inputs.AgentInputs`) call
:meth:`ControlWriter.serve` with the step's values, or :meth:`~ControlWriter.publish_encoded`
with a control computed together with the other followers of a hub; it publishes u_i(t_k)
(eq. controller, :func:`lpv_core.model.consensus_control`) with the step number and its
own state's stamp, already CDR-encoded (:class:`lpv_ros.cdr.ControlEncoder`), through the
writer's C call (:func:`lpv_ros.rclpy_private.raw_publisher`).  The writer exists from
the first accepted schedule to cleanup; a follower on its own also reports on
``_matched`` what its writer has matched (a hub reports for its followers).
"""

from __future__ import annotations

import time

from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks

from lpv_core.model import consensus_control
from lpv_msgs.msg import ControlInput
from lpv_ros.cdr import ControlEncoder
from lpv_ros.matches import MatchReporter
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import raw_publisher
from lpv_ros.topics import DATA_WRITER_QOS, control_topic

__all__ = ["ControlWriter", "CPU_SAMPLE_STEPS", "MATCH_CHECK_SECONDS"]

#: The CPU clocks are read every this many served steps (for ``cpu_seconds_per_step``).
CPU_SAMPLE_STEPS = 64
#: Seconds between two counts of a control writer's matched readers (its reports).
MATCH_CHECK_SECONDS = 0.25

_NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)


class ControlWriter:
    """The control writer of a follower and what it sends (a mixin of its node)."""

    def _init_control(self) -> None:
        self._control_pub = None
        self._publish = None
        self._last_control: bytes | None = None
        self._cpu_first: tuple[float, float, int] | None = None
        self._cpu_last = (0.0, 0.0, 0)
        self._served = 0  # steps served (a control, or none for bad inputs)

    def open_control(self) -> None:
        """Advertise ``agent_<i>/control`` (u_i) for this follower's ``p`` inputs."""
        self._control_pub = self.create_publisher(
            ControlInput, control_topic(self.agent_id), profile(DATA_WRITER_QOS),
            event_callbacks=_NO_PUB_EVENTS)
        self._encode = ControlEncoder(self.agent_id, self.p).encode
        # the writer's C handle: Publisher.publish adds a type check and a handle guard
        # (about 1 us a call) that a single-threaded agent does not need
        self._publish = raw_publisher(self._control_pub)

    def close_control(self) -> None:
        """Withdraw the control writer and its match reports (cleanup)."""
        reporter = getattr(self, "_reporter", None)
        if reporter is not None:
            self.destroy_timer(self._match_timer)
            self.destroy_publisher(reporter.publisher)
            del self._reporter
        if self._control_pub is not None:
            self.destroy_publisher(self._control_pub)
        self._control_pub = self._publish = self._last_control = None

    # ------------------------------------------------------------------ per step
    def serve(self, step: int, values: list, stamp: tuple[int, int],
              bad: str | None) -> None:
        """Answer ``step``: u_i from its inputs (``values`` by column), unless ``bad``."""
        if bad is not None:
            self._count_served()
            self.bad_steps += 1
            self._error_throttled("bad_step", f"step {step}: no control: {bad}")
            return
        pinned = self._pinned
        self.publish_control(step, consensus_control(
            self._gains(values[0]), values[self._own], [values[c] for c in self._nb], pinned,
            values[self._leader] if pinned else None), stamp)

    def publish_control(self, step: int, u, stamp: tuple[int, int]) -> None:
        """Publish u_i(t_k) of ``step`` (p floats), made from the state stamped ``stamp``."""
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        self.publish_encoded(self._encode(step, sec, nsec, u, *stamp))

    def publish_encoded(self, data: bytes) -> None:
        """Publish a control of this agent already encoded (the hub encodes them together)."""
        served = self._served  # _count_served, inline: twenty calls a step in a hub
        self._served = served + 1
        if not served % CPU_SAMPLE_STEPS:
            self._sample_cpu(served)
        self._last_control = data
        self._publish(data)
        self.controls_published += 1

    def _count_served(self) -> None:
        served = self._served
        self._served = served + 1
        if not served % CPU_SAMPLE_STEPS:
            self._sample_cpu(served)

    def _sample_cpu(self, served: int) -> None:
        """Read the process's and this thread's CPU clocks (every few steps: not free)."""
        cpu = (time.process_time(), time.thread_time(), served)
        if self._cpu_first is None:
            self._cpu_first = cpu
        self._cpu_last = cpu

    def _cpu_per_step(self, which: int) -> float | None:
        if self._cpu_first is None:
            return None
        steps = self._cpu_last[2] - self._cpu_first[2]
        if steps < 1:
            return None
        return (self._cpu_last[which] - self._cpu_first[which]) / steps

    def answer_again(self, step: int) -> None:
        """Send the control of the last answered step again, unchanged.

        The lockstep plant sends a step again after 1 s without every control: ours may
        have gone out before the plant's reader matched our writer.
        """
        if self._last_control is not None:
            self._publish(self._last_control)
            self.resent += 1

    def flush(self, until: float) -> None:
        """Wait (until monotonic time ``until``) for readers to acknowledge our controls."""
        left = until - time.monotonic()
        if self._control_pub is None or left <= 0:
            return
        try:
            self._control_pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass

    # ------------------------------------------------------------------ matches
    def start_reports(self) -> None:
        """Report its control writer's matches on ``_matched`` from now on (every change).

        For a plant started by hand, which waits for them with a recorder
        (:mod:`lpv_ros.matches`); a follower of a hub is reported by the hub
        (``AgentHub._match_callback``).  Started with the control writer: a follower
        that never takes a schedule advertises nothing.
        """
        self._reporter = MatchReporter(self)
        self._match_timer = self.create_timer(MATCH_CHECK_SECONDS, self.report_matches)
        self.report_matches()

    def report_matches(self) -> None:
        """Report on ``_matched`` the readers its control writer has matched (once a change)."""
        pub = self._control_pub
        self._reporter.report(followers=[self.agent_id] if pub is not None else [],
                              control_readers_min=pub.get_subscription_count()
                              if pub is not None else 0)

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A process's ``/diagnostics``: one DiagnosticArray a second from one node's timer.

The statuses come from a callable (:mod:`lpv_ros.diagnostics` builds them from the
nodes' stats) and go out as CDR bytes (:func:`lpv_ros.diagnostics.encode_array`), one
writer per process whatever it hosts: an agent process of a thousand followers has one
DDS endpoint for its diagnostics, not a thousand.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node

from lpv_ros.diagnostics import PERIOD_SECONDS, Status, encode_array, message_class
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import raw_publisher
from lpv_ros.topics import DIAGNOSTICS, DIAGNOSTICS_QOS

__all__ = ["DiagnosticsPublisher"]

#: Seconds between two error lines of a failing status callable.
_ERROR_THROTTLE_SECONDS = 10.0


class DiagnosticsPublisher:
    """Publish ``statuses()`` on ``/diagnostics`` every ``period`` seconds from ``node``.

    A timer of ``node`` (run by its executor beside the slow entities, never in the
    per-step wait) builds and sends the array.  Without the ``diagnostic_msgs`` package
    the node says so once and publishes nothing (the control loop is not its business).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the writer and the timer (an agent process's hub, or its
        first follower; the plant).
    statuses : callable
        Returns the :class:`lpv_ros.diagnostics.Status` list of the process now.
    period : float, optional
        Seconds between two arrays (default :data:`lpv_ros.diagnostics.PERIOD_SECONDS`).

    Attributes
    ----------
    publisher : rclpy.publisher.Publisher or None
        The writer (None without diagnostic_msgs).
    published : int
        Arrays sent so far.
    last_seconds : float
        Wall seconds the last array took to build and send (NaN before the first).
    """

    def __init__(self, node: Node, statuses: Callable[[], list[Status]],
                 period: float = PERIOD_SECONDS) -> None:
        self.node, self._statuses = node, statuses
        self.publisher = self.timer = None
        self.published = 0
        self.last_seconds = math.nan
        self._next_error = 0.0
        cls = message_class()
        if cls is None:
            node.get_logger().warning("diagnostic_msgs is not installed: no /diagnostics "
                                      "(pip install ros-jazzy-diagnostic-msgs)")
            return
        # no QoS-event handlers: each is one more waitable in every executor wait
        self.publisher = node.create_publisher(
            cls, DIAGNOSTICS, profile(DIAGNOSTICS_QOS),
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._send = raw_publisher(self.publisher)
        self.timer = node.create_timer(period, self.publish)

    def publish(self) -> None:
        """Build the statuses and send them now (the timer's callback; also at a run's end)."""
        if self.publisher is None:
            return
        t0 = time.perf_counter()
        try:
            statuses = self._statuses()
        except Exception as exc:  # noqa: BLE001 - a status bug must not stop the node
            if t0 >= self._next_error:
                self._next_error = t0 + _ERROR_THROTTLE_SECONDS
                self.node.get_logger().error(f"/diagnostics not published: "
                                             f"{type(exc).__name__}: {exc}")
            return
        self._send(encode_array(statuses, self.node.get_clock().now().nanoseconds))
        self.published += 1
        self.last_seconds = time.perf_counter() - t0

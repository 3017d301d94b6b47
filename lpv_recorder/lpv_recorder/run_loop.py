# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The recorder's main loop: drain every topic until a signal, drain until quiet, finalize.

SIGINT/SIGTERM are only counted (:class:`lpv_ros.spin.Stopper`): the first asks for a
drained stop (:func:`drain_until_quiet`), the second for an at-once one.  Every topic is
taken by the recorder's drain every ``DRAIN_SECONDS``; the executor (the parameter
services) is served every :data:`lpv_ros.spin.COLD_SECONDS` (:func:`cold_server`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy

from lpv_ros import spin

__all__ = ["cold_server", "record_until_stopped", "drain_until_quiet", "finish"]


def cold_server(executor) -> Callable[[], None]:
    """A callable serving the executor's (parameter) work at most every COLD_SECONDS."""
    cold = spin.WaitLoop(executor, tuple)
    next_cold = 0.0

    def serve_cold() -> None:
        nonlocal next_cold
        if time.monotonic() >= next_cold:
            next_cold = time.monotonic() + spin.COLD_SECONDS
            cold.service()

    return serve_cold


def record_until_stopped(node, stop: spin.Stopper, serve_cold, period: float) -> None:
    """The main loop: drain and housekeep every ``period`` seconds until a signal."""
    while not stop.count and rclpy.ok():
        time.sleep(period)
        node.housekeeping()
        serve_cold()


def drain_until_quiet(node, stop: spin.Stopper, serve_cold) -> None:
    """Take what is queued or still in flight until quiet (or the bound, or a 2nd signal)."""
    start = last_change = time.monotonic()
    seen = node.messages
    while stop.count < 2 and rclpy.ok():
        time.sleep(0.02)
        node.drain()
        serve_cold()
        now = time.monotonic()
        if node.messages != seen:
            seen, last_change = node.messages, now
        if now - last_change >= node.drain_time or now - start >= node.drain_max:
            break


def finish(node, executor, stop: spin.Stopper) -> None:
    """Finalize the bag, tear down the executor, node and context, restore the handlers."""
    if node is not None:
        counts = node.close()
        node.get_logger().info(f"bag {node.path} closed: {sum(counts.values())} messages "
                               f"on {sum(1 for c in counts.values() if c)} topics")
    if executor is not None:
        executor.shutdown()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    stop.restore()

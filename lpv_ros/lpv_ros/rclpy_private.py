# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Every use of rclpy's private layer, each behind one named function with its reason.

rclpy's public API wraps its C extension (``rclpy.impl.implementation_singleton``) in
Python: a publisher's ``publish`` checks the message type and serializes it, a
subscription is read by an executor that rebuilds its wait set over every entity at
each wait, the logger looks up its caller's source line at every call.  On the per-step
path (a few messages per step and agent, 200 steps a second) the project calls the C
layer itself: the messages are CDR bytes already (:mod:`lpv_ros.cdr`), the per-step
subscriptions are taken by the node (:mod:`lpv_ros.drain`) after one rcl wait set over
just the ones that wake it (:class:`lpv_ros.spin.WaitLoop`).

These calls are written here and nowhere else (``tests/test_layers.py`` fails naming
the file and line of one written elsewhere), so a new rclpy release is checked in one
module.  What a caller calls per message (:func:`raw_publisher`, :func:`raw_taker`) is
returned as the bound C method itself: no Python frame of this module per message.
Checked with rclpy 7.1.6 (ROS 2 Jazzy).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

__all__ = ["raw_publisher", "raw_taker", "subscription_pointer", "subscription_handle",
           "wait_set", "wait_ready", "log_line", "guard_change_state"]

#: A raw take: ``take(msg_type, True)`` -> ``(cdr_bytes, info)`` or None once empty;
#: ``info["received_timestamp"]`` is the DDS receive time [ns, system clock].
RawTake = Callable[[type, bool], "tuple[bytes, dict[str, Any]] | None"]


def raw_publisher(publisher: Any) -> Callable[[bytes], None]:
    """Return the writer's C ``publish_raw``; keep ``publisher`` alive while calling it.

    Reason: CDR bytes sent as they are, without publish's type check and serialization.
    """
    return publisher.handle.publish_raw


def raw_taker(subscription: Any) -> RawTake:
    """Return the reader's C ``take_message`` (see :data:`RawTake`).

    Reason: rclpy takes a message only in an executor's callback; the node takes its own.
    """
    return subscription.handle.take_message


def subscription_pointer(subscription: Any) -> int:
    """Return the reader's rcl pointer, the key :func:`wait_ready` reports it ready by.

    Reason: rclpy has no public way to tell which subscriptions of a wait set are ready.
    """
    return subscription.handle.pointer


def subscription_handle(subscription: Any) -> Any:
    """Return the reader's C object, what :func:`wait_ready` adds to a wait set.

    Reason: a wait set built by hand (:func:`wait_set`) takes the C objects, not rclpy's.
    """
    return subscription.handle


def wait_set(size: int, context: Any) -> Any:
    """Return an rcl wait set for ``size`` subscriptions of ``context`` and nothing else.

    Reason: rclpy's executor waits on every entity of its nodes, rebuilt at each wait.
    """
    return _rclpy.WaitSet(size, 0, 0, 0, 0, 0, context.handle)


def wait_ready(ws: Any, handles: Iterable, timeout_ns: int) -> set[int]:
    """Wait on ``handles`` in ``ws`` at most ``timeout_ns``; return the ready pointers.

    Reason: a hand-built wait set's calls have no public rclpy form (one frame a wait).
    """
    ws.clear_entities()
    for handle in handles:
        ws.add_subscription(handle)
    ws.wait(timeout_ns)
    return set(ws.get_ready_entities("subscription"))


def log_line(severity: Any, name: str, text: str, function: str, file: str) -> None:
    """Log ``text`` as logger ``name`` at ``severity`` (if enabled) from ``function``, ``file``.

    Reason: rclpy's logger looks up its caller's source line at every call (about 1 ms).
    """
    if _rclpy.rclpy_logging_logger_is_enabled_for(name, severity):
        _rclpy.rclpy_logging_rcutils_log(severity, name, text, function, file, 0)


def guard_change_state(cls: type) -> type:
    """Make ``cls``'s lifecycle service answer an invalid transition id with success=False.

    Reason: rclpy's ``change_state`` service raises on a transition id the current state
    does not have (one given by label is answered False), and the exception ends the
    node's executor: a wrong ``ros2 lifecycle set`` would stop the node.
    """
    from rclpy.lifecycle.node import LifecycleNodeMixin

    original = LifecycleNodeMixin._LifecycleNodeMixin__on_change_state

    def on_change_state(self, req, resp):
        try:
            return original(self, req, resp)
        except _rclpy.RCLError:
            resp.success = False
            return resp

    cls._LifecycleNodeMixin__on_change_state = on_change_state
    return cls

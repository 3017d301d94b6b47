# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Subscriptions read by *take* when the node decides, not by one executor wake each.

An agent needs, per step, rho and two to four states; with a callback per message its
process is woken three to five times a step, and on 2 cores with 22 processes each wake
(futex, context switch, executor dispatch) costs several times the Python work of the
step.  The plant publishes a step's states first and rho last, so an agent subscribes to
rho with a callback (one wake a step) and to its states through a :class:`DrainedInputs`:
a second node that no executor spins, whose subscriptions DDS fills in the background
and the agent empties with ``take`` when rho arrives.  The realtime plant likewise
drains every control at its tick.  Each message's DDS receive time comes with it.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

__all__ = ["DrainedInputs"]


def _never(_data) -> None:  # pragma: no cover - no executor ever calls it
    pass


class DrainedInputs:
    """Raw subscriptions on a node of their own that no executor spins.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node they belong to (its context and namespace are used).
    name : str
        The inputs node's name (e.g. ``agents_<i>_<i>_in``: the plant counts it as agent i
        reading, see :func:`lpv_ros.topics.readers_by_agent`).
    """

    def __init__(self, owner: Node, name: str) -> None:
        self.node = Node(name, context=owner.context, namespace=owner.get_namespace())
        self.subs: list[tuple[object, object, type]] = []
        self._events = SubscriptionEventCallbacks(use_default_callbacks=False)

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw) to ``topic``; messages are returned with ``key`` by drain."""
        sub = self.node.create_subscription(msg_type, topic, _never, qos, raw=True,
                                            event_callbacks=self._events)
        self.subs.append((key, sub, msg_type))
        return sub

    def drain(self, handler: Callable[[object, bytes, int], None]) -> int:
        """Take every queued message: ``handler(key, cdr_bytes, received_ns)``; count them."""
        n = 0
        for key, sub, msg_type in self.subs:
            take = sub.handle.take_message
            while True:
                got = take(msg_type, True)
                if got is None:
                    break
                handler(key, got[0], got[1]["received_timestamp"])
                n += 1
        return n

    def destroy(self) -> None:
        """Destroy the inputs node (and with it its subscriptions)."""
        self.node.destroy_node()

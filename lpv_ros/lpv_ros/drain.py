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

import math
import time
from collections.abc import Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

__all__ = ["DrainedInputs", "StepInputs", "RETRY_SECONDS", "RETRY_FOR", "SWEEP_SECONDS"]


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
        # no parameter services and no rosout: 14 fewer DDS endpoints per node to discover
        self.node = Node(name, context=owner.context, namespace=owner.get_namespace(),
                         start_parameter_services=False, enable_rosout=False)
        #: per subscription: key, handle pointer (as a wait set reports it), bound take
        self._entries: list[tuple[object, int, Callable, type]] = []
        #: no default QoS-event handlers (each would be an extra waitable per wait)
        self.event_callbacks = SubscriptionEventCallbacks(use_default_callbacks=False)

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw) to ``topic``; messages are returned with ``key`` by drain."""
        sub = self.node.create_subscription(msg_type, topic, _never, qos, raw=True,
                                            event_callbacks=self.event_callbacks)
        self._entries.append((key, sub.handle.pointer, sub.handle.take_message, msg_type))
        return sub

    def drain(self, handler: Callable[[object, bytes, int], None],
              ready: set[int] | None = None) -> int:
        """Take every queued message: ``handler(key, cdr_bytes, received_ns)``; count them.

        ``ready``: only the subscriptions whose handle pointers it holds (a wait set's).
        """
        n = 0
        for key, ptr, take, msg_type in self._entries:  # a lockstep plant: 20 per wake
            if ready is not None and ptr not in ready:
                continue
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


#: Period of the retry that takes a state which arrived after its rho [s], and how long.
RETRY_SECONDS = 0.0005
RETRY_FOR = 0.5
#: Period of the slow sweep that takes a rho no executor delivered and the states of a
#: still incomplete step [s] (``events``/``single``; the wait loop polls every 10 ms).
SWEEP_SECONDS = 0.02


class StepInputs:
    """One step's inputs for an agent or a hub: rho wakes the owner, states are drained.

    The plant publishes a step's states before its rho.  When rho arrives every queued
    state is taken first (``on_state(key, data)``), then ``on_rho(data)`` handles rho and
    returns its step (None for an undecodable message); if ``complete(step)`` is still
    false (DDS does not order across topics) the states are taken again as they come,
    for at most :data:`RETRY_FOR` seconds.

    With ``waitset`` the rho subscription lives on the inputs node too and the object is
    a :class:`lpv_ros.spin.WakeSource` (rho wakes the loop; while a step waits for its
    states, they do too).  With an executor, rho is a callback of ``owner`` and two
    timers do the retry (every :data:`RETRY_SECONDS`) and a sweep (every
    :data:`SWEEP_SECONDS`: a rho the executor did not deliver, states of an incomplete
    step; rclpy 7.1.6's EventsExecutor was seen, about once in 20 runs of 17 processes,
    never to call a subscription created inside a callback).
    """

    def __init__(self, owner: Node, name: str, rho_type: type, topic: str, qos,
                 on_rho: Callable[[bytes], int | None],
                 on_state: Callable[[object, bytes], None],
                 complete: Callable[[int], bool], waitset: bool) -> None:
        self.inputs = DrainedInputs(owner, name)
        self._rho_type = rho_type
        self._on_rho, self._on_state, self._complete = on_rho, on_state, complete
        self._waiting: tuple[int, float] | None = None
        self._state_subs: list = []
        self.waitset = waitset
        #: steps whose states were not all queued when their rho arrived
        self.late_states = 0
        # waitset: rho on the inputs node, taken by the wait loop; else a callback of owner
        node, callback = (self.inputs.node, _never) if waitset else (owner, self._rho)
        self.rho_sub = node.create_subscription(rho_type, topic, callback, qos, raw=True,
                                                event_callbacks=self.inputs.event_callbacks)
        if not waitset:
            self._retry = owner.create_timer(RETRY_SECONDS, self._retry_callback)
            self._retry.cancel()
            self._sweep = owner.create_timer(SWEEP_SECONDS, self._sweep_callback)
        self._rho_ptr = self.rho_sub.handle.pointer
        self._wake = [self.rho_sub]

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw, drained) to a state topic; its messages come with ``key``."""
        sub = self.inputs.subscribe(msg_type, topic, qos, key)
        self._state_subs.append(sub)
        return sub

    @property
    def subscriptions(self) -> list:
        """Return the subscriptions: rho's and the states'."""
        return [self.rho_sub, *self._state_subs]

    def _drained(self, key, data: bytes, _received_ns: int) -> None:
        self._on_state(key, data)

    def _rho(self, data: bytes) -> None:
        self.inputs.drain(self._drained)
        step = self._on_rho(data)
        if step is not None and not self._complete(step):
            self.late_states += 1
            self._waiting = (step, time.monotonic() + RETRY_FOR)
            if self.waitset:
                self._wake = [self.rho_sub, *self._state_subs]
            else:
                self._retry.reset()

    def _take_rho(self) -> None:
        take = self.rho_sub.handle.take_message
        while (got := take(self._rho_type, True)) is not None:
            self._rho(got[0])

    def _still_waiting(self) -> bool:
        """Take the states again if a step waits for them; False once it no longer does."""
        if self._waiting is None:
            return False
        self.inputs.drain(self._drained)
        step, until = self._waiting
        if self._complete(step) or time.monotonic() > until:
            self._waiting = None
            self._wake = [self.rho_sub]
            return False
        return True

    # executor path
    def _retry_callback(self) -> None:
        if not self._still_waiting():
            self._retry.cancel()

    def _sweep_callback(self) -> None:
        self._take_rho()
        self._still_waiting()

    # lpv_ros.spin.WakeSource
    def wake_subscriptions(self) -> list:
        """Return rho's subscription, and the states' while a step waits for them."""
        return self._wake

    def wake_timeout(self) -> float:
        """Return the seconds until the wait for a step's states gives up (inf: none waits)."""
        return math.inf if self._waiting is None else self._waiting[1] - time.monotonic()

    def on_wake(self, ready: set[int] | None) -> None:
        """Take rho (if ready, or when polled) and the states a waiting step needs."""
        if ready is None or self._rho_ptr in ready:
            self._take_rho()
        self._still_waiting()

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Subscriptions read by *take* when the node decides, not by one executor wake each.

An agent needs, per step, rho and two to four states; with a callback per message its
process is woken three to five times a step, and on 2 cores with 22 processes each wake
(futex, context switch, executor dispatch) costs several times the Python work of the
step.  The plant publishes a step's inputs in a fixed order (rho, then the states by
agent id: :func:`lpv_ros.topics.publication_rank`), so an agent is woken once a step, by
the last of its inputs in that order, and takes the others, already queued, from a
:class:`DrainedInputs`: a second node that no executor spins, whose subscriptions DDS
fills in the background.  The realtime plant likewise drains every control at its tick.
Each message's DDS receive time comes with it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from lpv_ros.topics import publication_rank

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

    def sort(self, key: Callable[[object], object]) -> None:
        """Drain the subscriptions in the order of ``key(their key)`` from now on."""
        self._entries.sort(key=lambda entry: key(entry[0]))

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


#: Period of the retry that takes an input that arrived after the wake input [s], and
#: for how long.
RETRY_SECONDS = 0.0005
RETRY_FOR = 0.5
#: Period of the slow sweep that takes a wake no executor delivered and the inputs of a
#: still incomplete step [s] (``events``/``single``; the wait loop polls every 0.2 s).
SWEEP_SECONDS = 0.02


class StepInputs:
    """One step's inputs for an agent or a hub: the last one published wakes the owner.

    Every input is a drained subscription (``subscribe``, keyed; rho's key is
    :data:`lpv_ros.topics.RHO`, a state's its agent id).  The one of highest
    :func:`lpv_ros.topics.publication_rank` is the *wake input*: when it arrives, every
    queued input is taken (``on_input(key, data)``, which returns the message's step or
    None); if ``complete(step)`` is still false for the wake input's step (DDS does not
    order across topics), the inputs are taken again as they come, for at most
    :data:`RETRY_FOR` seconds.  The wake input changes when one of higher rank is
    subscribed (a hub attaching another agent).

    With ``waitset`` the object is a :class:`lpv_ros.spin.WakeSource`: the wait loop
    waits on the wake input's subscription (on all of them while a step waits).  With an
    executor, a callback subscription of ``owner`` to the wake topic only signals the
    wake (its data is taken from the drained subscription of the same topic), and two
    timers do the retry (every :data:`RETRY_SECONDS`) and a sweep (every
    :data:`SWEEP_SECONDS`: a wake the executor did not deliver, inputs of an incomplete
    step; rclpy 7.1.6's EventsExecutor was seen, about once in 20 runs of 17 processes,
    never to call a subscription created inside a callback).
    """

    def __init__(self, owner: Node, name: str,
                 on_input: Callable[[object, bytes], int | None],
                 complete: Callable[[int], bool], waitset: bool) -> None:
        self.inputs = DrainedInputs(owner, name)
        self._owner = owner
        self._on_input, self._complete = on_input, complete
        self._waiting: tuple[int, float] | None = None
        self._subs: list = []
        self.waitset = waitset
        #: steps whose other inputs were not all queued when their wake input arrived
        self.late_states = 0
        self.wake_key: object = None
        self.wake_sub = None
        self._wake_rank = -1
        self._signal = None  # executor: the owner's callback subscription to the wake topic
        self._woke: int | None = None
        self._wake: list = []
        self._wake_ptr = None
        if not waitset:
            self._retry = owner.create_timer(RETRY_SECONDS, self._retry_callback)
            self._retry.cancel()
            self._sweep = owner.create_timer(SWEEP_SECONDS, self._sweep_callback)

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw, drained) to an input; its messages come with ``key``.

        The input becomes the wake input if its publication rank is the highest so far.
        """
        sub = self.inputs.subscribe(msg_type, topic, qos, key)
        self._subs.append(sub)
        # taken in the reverse order of publication: the states before rho, the owner's
        # step clock (a state is judged stale against the newest rho)
        self.inputs.sort(lambda k: -publication_rank(k))
        rank = publication_rank(key)
        if rank > self._wake_rank:
            self._wake_rank, self.wake_key, self.wake_sub = rank, key, sub
            self._wake_ptr = sub.handle.pointer
            self._wake = [sub]  # a new list: the wait loop collects its handles again
            if not self.waitset:
                if self._signal is not None:
                    self._owner.destroy_subscription(self._signal)
                self._signal = self._owner.create_subscription(
                    msg_type, topic, self._signal_callback, qos, raw=True,
                    event_callbacks=self.inputs.event_callbacks)
        return sub

    @property
    def subscriptions(self) -> list:
        """Return the drained subscriptions of every input."""
        return list(self._subs)

    def _drained(self, key, data: bytes, _received_ns: int) -> None:
        step = self._on_input(key, data)
        if key == self.wake_key and step is not None:
            self._woke = step if self._woke is None else max(self._woke, step)

    def _take_all(self) -> None:
        """Take every queued input; a step whose wake input came but not all else waits.

        A waiting step ends when it is complete or after :data:`RETRY_FOR` seconds (then
        it gets no control: its inputs are stale or lost).
        """
        self._woke = None
        self.inputs.drain(self._drained)
        if self._waiting is not None:
            step, until = self._waiting
            if self._complete(step) or time.monotonic() > until:
                self._waiting = None
                self._wake = [self.wake_sub]
        step = self._woke
        if step is not None and not self._complete(step) and (
                self._waiting is None or self._waiting[0] < step):
            self.late_states += 1
            self._waiting = (step, time.monotonic() + RETRY_FOR)
            self._wake = list(self._subs)
            if not self.waitset:
                self._retry.reset()

    # executor path
    def _signal_callback(self, _data: bytes) -> None:
        self._take_all()

    def _retry_callback(self) -> None:
        self._take_all()
        if self._waiting is None:
            self._retry.cancel()

    def _sweep_callback(self) -> None:
        self._take_all()

    # lpv_ros.spin.WakeSource
    def wake_subscriptions(self) -> list:
        """Return the wake input's subscription, and every input's while a step waits."""
        return self._wake

    def wake_timeout(self) -> float:
        """Return the seconds until the wait for a step's inputs gives up (inf: none waits)."""
        return math.inf if self._waiting is None else self._waiting[1] - time.monotonic()

    def on_wake(self, ready: set[int] | None) -> None:
        """Take every queued input if the wake input (or, while a step waits, any) is ready.

        ``ready`` None (the loop polls): take them in any case.
        """
        if ready is not None and self._waiting is None and self._wake_ptr not in ready:
            return
        self._take_all()

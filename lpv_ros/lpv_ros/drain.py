# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Subscriptions read by *take* when the node decides, not by one executor wake each.

An agent needs, per step, rho and two to four states; with a callback per message its
process is woken three to five times a step, and on 2 cores each wake (futex, context
switch, executor dispatch) costs several times the Python work of the step.  The plant
publishes a step's inputs in a fixed order (rho, then the states by agent id:
:func:`lpv_ros.topics.publication_rank`), so an agent is woken once a step, by the last
of its inputs in that order, and takes the others, already queued.  Such subscriptions
belong to the node itself, in a callback group that no executor ever runs
(:class:`DrainedInputs`): DDS fills them in the background, the node takes them when it
decides (``drain``, ``take``), and the ROS graph shows the node as their reader.  The
realtime plant likewise drains every control at its tick, the recorder every topic; with
``drain`` each message's DDS receive time comes with it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from lpv_ros.rclpy_private import raw_taker, subscription_pointer
from lpv_ros.shards import shards_of
from lpv_ros.topics import publication_rank

__all__ = ["DrainedInputs", "StepHandler", "StepInputs", "RETRY_FOR"]


class _NeverRun(CallbackGroup):
    """A callback group no executor runs: its subscriptions are only taken by hand."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def _never(_data) -> None:  # pragma: no cover - no executor ever calls it
    pass


#: No default QoS-event handlers on the per-step topics (each is a waitable per wait).
NO_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


class DrainedInputs:
    """Raw subscriptions of a node that its executor never runs; taken by :meth:`drain`.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node they belong to: the ROS graph shows it as their subscriber.
    """

    def __init__(self, owner: Node) -> None:
        self.node = owner
        #: the participants of the owner's process that host its readers (lpv_ros.shards)
        self.shards = shards_of(owner)
        self._group = _NeverRun()
        #: per subscription: key, handle pointer (as a wait set reports it), bound take
        self._entries: list[tuple[object, int, Callable, type]] = []
        self._subs: list = []
        self._sub_nodes: list[Node] = []  # the node each reader was created on

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw) to ``topic``; messages are returned with ``key`` by drain.

        The reader goes to the owner's participant or, beyond the first
        :data:`lpv_ros.shards.SHARD_ENDPOINTS`, to one of :attr:`shards`.
        """
        node = self.shards.node_for(len(self._subs))
        sub = node.create_subscription(msg_type, self.shards.topic_for(node, topic), _never,
                                       qos, raw=True, callback_group=self._group,
                                       event_callbacks=NO_EVENTS)
        self._entries.append((key, subscription_pointer(sub), raw_taker(sub), msg_type))
        self._subs.append(sub)
        self._sub_nodes.append(node)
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

    def take(self, received: bool = False) -> list[tuple]:
        """Take every queued message: ``(key, cdr_bytes)`` in :meth:`order`.

        ``received``: ``(key, cdr_bytes, received_ns)``, with each message's DDS receive
        time (system clock).
        """
        batch = []
        for key, _ptr, take, msg_type in self._entries:  # a plant: 20 per wake
            got = take(msg_type, True)
            while got is not None:
                batch.append((key, got[0], got[1]["received_timestamp"]) if received
                             else (key, got[0]))
                got = take(msg_type, True)
        return batch

    def order(self) -> list:
        """Return the keys in the order :meth:`take` and :meth:`drain` take them."""
        return [entry[0] for entry in self._entries]

    def destroy(self) -> None:
        """Destroy the subscriptions (the owner node and its shards stay)."""
        for node, sub in zip(self._sub_nodes, self._subs):
            node.destroy_subscription(sub)  # nothing if a shard's node is gone already
        self._subs.clear()
        self._sub_nodes.clear()
        self._entries.clear()


#: Longest a step whose wake input came waits for its other inputs [s].
RETRY_FOR = 0.5


class StepHandler(Protocol):
    """What :class:`StepInputs` feeds: one input at a time, then the end of a batch."""

    def input(self, key, data: bytes) -> int | None:
        """Store one input (CDR bytes); return its step, or None if it was refused."""

    def inputs(self, batch: list[tuple[object, bytes]]) -> None:
        """Store the inputs taken at one wake, ``(key, CDR bytes)`` in take order."""

    def drained(self) -> None:
        """Every input at hand is stored: answer what is due."""

    def expects(self, step: int) -> bool:
        """Whether an input of ``step`` that is still needed may yet come."""

    def newest(self, key) -> int:
        """Return the newest step of input ``key`` stored so far (-1: none)."""


class StepInputs:
    """One step's inputs for an agent or a hub: the last one published wakes the owner.

    Every input is a subscription of ``owner`` (``subscribe``, keyed; rho's key is
    :data:`lpv_ros.topics.RHO`, a state's its agent id).

    With ``waitset`` (the default) they are :class:`DrainedInputs` and this object is a
    :class:`lpv_ros.spin.WakeSource`: the wait loop waits on the *wake input*, and then
    every queued input is taken (``handler.input``) and the batch closed
    (``handler.drained``).  The wake input is the input of highest
    :func:`lpv_ros.topics.publication_rank` that has delivered a message: a reader
    created later (a hub attaching another agent) receives nothing until the remote
    writer has matched it, so it takes over only once its first message is in (until
    any input has delivered, every input wakes the loop).  If ``handler.expects`` the
    wake input's step still (DDS does not order across topics), the loop waits on every
    input until it does not, for at most :data:`RETRY_FOR` seconds.

    Without it (the ``single`` executor, a baseline) each input is an ordinary callback
    subscription: every message is handled, and its batch closed, as it comes.
    """

    def __init__(self, owner: Node, handler: StepHandler, waitset: bool = True) -> None:
        self._owner = owner
        self._handler = handler
        self.waitset = waitset
        self.inputs = DrainedInputs(owner)
        self._subs: list = []
        self._sub_of: dict = {}  # key -> subscription
        self._rank: dict = {}  # key -> publication rank
        self._candidates: set = set()  # keys ranked above the wake input, silent so far
        self._waiting: tuple[int, float] | None = None
        #: steps whose other inputs were not all queued when their wake input arrived
        self.late_states = 0
        self.wake_key: object = None
        self.wake_sub = None
        self._wake_rank = -1
        self._wake: list = []
        self._wake_ptr = None

    def subscribe(self, msg_type: type, topic: str, qos, key) -> object:
        """Subscribe (raw) to an input; its messages come with ``key``.

        With ``waitset`` the input becomes the wake input once it has delivered, if its
        publication rank is the highest so far.
        """
        if not self.waitset:
            sub = self._owner.create_subscription(
                msg_type, topic, lambda data, key=key: self._one(key, data), qos, raw=True,
                event_callbacks=NO_EVENTS)
            self._subs.append(sub)
            return sub
        sub = self.inputs.subscribe(msg_type, topic, qos, key)
        self._subs.append(sub)
        self._sub_of[key], self._rank[key] = sub, publication_rank(key)
        # taken in the reverse order of publication: the states before rho, the owner's
        # step clock (a state is judged stale against the newest rho)
        self.inputs.sort(lambda k: -publication_rank(k))
        if self._rank[key] > self._wake_rank:
            self._candidates.add(key)
        if self.wake_sub is None or self._waiting is not None:
            self._wake = list(self._subs)  # a new list: the loop collects its handles again
        return sub

    @property
    def subscriptions(self) -> list:
        """Return the subscriptions of every input."""
        return list(self._subs)

    def destroy(self) -> None:
        """Destroy every input's subscription."""
        if not self.waitset:
            for sub in self._subs:
                self._owner.destroy_subscription(sub)
        self.inputs.destroy()
        self._subs.clear()
        self._wake = []

    def _one(self, key, data: bytes) -> None:
        self._handler.input(key, data)
        self._handler.drained()

    def _promote(self) -> None:
        """Make the highest-ranked input that has delivered (if above it) the wake input."""
        newest = self._handler.newest
        delivered = [k for k in self._candidates if newest(k) >= 0]
        if not delivered:
            return
        key = max(delivered, key=self._rank.__getitem__)
        rank = self._rank[key]
        self._wake_rank, self.wake_key, self.wake_sub = rank, key, self._sub_of[key]
        self._wake_ptr = subscription_pointer(self.wake_sub)
        self._candidates = {k for k in self._candidates if self._rank[k] > rank}
        if self._waiting is None:
            self._wake = [self.wake_sub]

    def _take_all(self) -> None:
        """Take every queued input; a step whose wake input came but not all else waits.

        A waiting step ends when nothing it needs may still come or after
        :data:`RETRY_FOR` seconds (then it gets no control: its inputs are stale or lost).
        """
        handler = self._handler
        wake = self.wake_key
        before = handler.newest(wake) if wake is not None else -1
        handler.inputs(self.inputs.take())
        if self._candidates:
            self._promote()
        handler.drained()
        # the wake input's step, if it delivered in this batch
        step = handler.newest(self.wake_key) if self.wake_key is not None else -1
        if self.wake_key == wake and step <= before:
            step = -1
        if self._waiting is not None:
            waited, until = self._waiting
            if not handler.expects(waited) or time.monotonic() > until:
                self._waiting = None
                self._wake = [self.wake_sub] if self.wake_sub is not None else list(self._subs)
        if step >= 0 and (self._waiting is None or self._waiting[0] < step) and \
                handler.expects(step):
            self.late_states += 1
            self._waiting = (step, time.monotonic() + RETRY_FOR)
            self._wake = list(self._subs)

    # lpv_ros.spin.WakeSource
    def wake_subscriptions(self) -> list:
        """Return the wake input's subscription, or every input's.

        Every input's: while none has delivered yet, or while a step waits.
        """
        return self._wake

    def wake_timeout(self) -> float:
        """Return the seconds until the wait for a step's inputs gives up (inf: none waits)."""
        return math.inf if self._waiting is None else self._waiting[1] - time.monotonic()

    def on_wake(self, ready: set[int] | None) -> None:
        """Take every queued input if one this source waits on is ready.

        ``ready`` None (the loop polls): take them in any case.
        """
        if (ready is not None and self._waiting is None and self.wake_sub is not None
                and self._wake_ptr not in ready):
            return
        self._take_all()

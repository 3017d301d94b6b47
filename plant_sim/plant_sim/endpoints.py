# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's endpoints: its writers of clock, rho and the states, its readers of the controls.

Messages are built in place (:mod:`lpv_ros.cdr`) and sent as bytes straight to each
writer (the node outlives its writers, so rclpy's guarded wrapper is not needed).  The
per-step topics go without rclpy's default QoS-event handlers (incompatible QoS / type
warnings): each is an extra waitable in every executor wait.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock

from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
from lpv_ros.cdr import ClockEncoder, ControlDecoder, RhoEncoder
from lpv_ros.cdr_block import StateBlockEncoder
from lpv_ros.drain import DrainedInputs
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import raw_publisher
from lpv_ros.shards import shards_of
from lpv_ros.topics import (
    CLOCK,
    CLOCK_QOS,
    DATA_QOS,
    DATA_WRITER_QOS,
    RHO,
    control_topic,
    state_topic,
)

from .plant_loop import PlantLoop

__all__ = ["PlantEndpoints"]

_NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
_NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)


class PlantEndpoints:
    """The writers and readers of one run, and the encoders of its messages.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (it owns every endpoint).
    loop : PlantLoop
        The run's loop: :meth:`send_step` publishes its step message.
    drained : bool
        Take the controls when the plant decides (:class:`lpv_ros.drain.DrainedInputs`:
        realtime at the tick, with their DDS receive times; lockstep under the
        ``waitset`` executor, when they wake the plant's wait loop), not in callbacks.

    Attributes
    ----------
    inputs : DrainedInputs or None
        The drained control readers (None: a callback per control).
    control_subs : list
        The readers of u_1..u_N (index 0 unused), once :meth:`subscribe_controls` ran.
    wake_one : list
        Lockstep: per follower, a one-element list of its control reader (the wait set
        holds the awaited follower's; each list is kept, as
        :class:`lpv_ros.spin.WaitLoop` caches wait sets by identity).
    republished_states : dict
        State j -> its copies sent again (a step is sent again to its missing followers).
    """

    def __init__(self, node, loop: PlantLoop, drained: bool) -> None:
        N, self._node = loop.N, node
        wqos = profile(DATA_WRITER_QOS)
        self.rho_pub = node.create_publisher(SchedulingParameter, RHO, wqos,
                                             event_callbacks=_NO_PUB_EVENTS)
        self.clock_pub = node.create_publisher(Clock, CLOCK, profile(CLOCK_QOS))
        # beyond SHARD_ENDPOINTS the writers go to further participants (lpv_ros.shards:
        # a participant's shared-memory segment holds 512 samples at once)
        self._shards = shards = shards_of(node)
        self._on = [shards.node_for(i) for i in range(N + 1)]  # the node of each writer
        self.state_pubs = [on.create_publisher(
            AgentState, shards.topic_for(on, state_topic(i)), wqos,
            event_callbacks=_NO_PUB_EVENTS) for i, on in enumerate(self._on)]
        self.inputs = DrainedInputs(node) if drained else None
        self.control_subs: list = [None]
        self.wake_one: list = [None]
        self._send_states = [raw_publisher(pub) for pub in self.state_pubs]
        self._send_rho = raw_publisher(self.rho_pub)
        self._send_clock = raw_publisher(self.clock_pub)
        self._states = StateBlockEncoder(range(N + 1), loop.n)  # x_0..x_N of a step at once
        self.cdec = ControlDecoder(loop.p)
        self._rho_enc = RhoEncoder()
        self._clock_enc = ClockEncoder()
        self._step_message, self._h = loop.step_message, loop.h
        self.republished_states: dict[int, int] = {}

    def subscribe_controls(self, callback: Callable[[int, bytes], None]) -> None:
        """Read u_1..u_N: drained, or ``callback(i, cdr_bytes)`` per control."""
        node, qos, N = self._node, profile(DATA_QOS), len(self.state_pubs) - 1
        if self.inputs is not None:
            subs = [self.inputs.subscribe(ControlInput, control_topic(i), qos, i)
                    for i in range(1, N + 1)]
        else:
            subs = [node.create_subscription(
                ControlInput, control_topic(i), lambda data, i=i: callback(i, data), qos,
                raw=True, event_callbacks=_NO_SUB_EVENTS) for i in range(1, N + 1)]
        self.control_subs = [None, *subs]
        self.wake_one = [None] + [[sub] for sub in subs]

    def send_step(self, states: list[int] | None = None) -> None:
        """Publish clock, rho and the states of step k (identical messages when sent again).

        The order is :func:`lpv_ros.topics.publication_rank`'s: an agent is woken by the
        last of its inputs in it and takes the others, already queued, in the same wake
        (lpv_ros.drain); in a chain, follower i can answer while x_{i+1}.. still go out.
        ``states``: only these (a step sent again to the followers that did not answer
        it: what they read, and their own state, by which each knows to answer again;
        at N = 1000 sending every state again, with every follower answering it again,
        was the traffic that held the late ones back).
        """
        k, rho, rho_dot, X = self._step_message()
        t_ns = round(k * self._h * 1e9)
        sec, nsec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        self._send_clock(self._clock_enc.encode(sec, nsec))
        self._send_rho(self._rho_enc.encode(k, sec, nsec, rho, rho_dot))
        datas = self._states.encode(k, sec, nsec, X)
        if states is None:
            for send, data in zip(self._send_states, datas):
                send(data)
            return
        counts = self.republished_states
        for j in states:
            self._send_states[j](datas[j])
            counts[j] = counts.get(j, 0) + 1

    def flush(self, more: list, seconds: float = 2.0) -> None:
        """Wait (``seconds`` at most) until every reader acknowledged what was sent.

        ``more``: other writers of the node to wait for (its diagnostics).
        """
        until = time.monotonic() + seconds
        for pub in [*self.state_pubs, self.rho_pub, self.clock_pub, *more]:
            left = until - time.monotonic()
            if left <= 0:
                break
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - best effort at shutdown
                break

    @property
    def nodes(self) -> list:
        """Every node hosting the plant's endpoints: its own and its shards' (lpv_ros.shards)."""
        return list({id(n): n for n in [self._node, *self._on]}.values())

    @property
    def participants(self) -> int:
        """The DDS participants of the plant's process (its own and its shards')."""
        return self._shards.participants

    def destroy(self) -> None:
        """Destroy the drained readers and the writers on shard nodes (the node, the rest)."""
        if self.inputs is not None:
            self.inputs.destroy()
        for on, pub in zip(self._on, self.state_pubs):
            if on is not self._node:
                on.destroy_publisher(pub)

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The shared inputs of several followers in one process: one subscription per topic.

When ``agent_group`` hosts followers lo..hi, agents j and j+1 both read ``agent_j/state``
and all of them read ``rho``: with a subscription per agent, every message of a step is
delivered (and paid for: a DDS delivery and an executor dispatch, ~35 us each here) two to
twenty times in the same process.  The hub subscribes once per topic, decodes once and
hands the values to every attached agent (:meth:`AgentNode.state_input`,
:meth:`AgentNode.rho_input`); the agents keep their own nodes, schedules and control
publishers.

The hub's node is named ``agents_<lo>_<hi>`` (:func:`lpv_ros.topics.hub_node_name`): the
plant counts it as a reader on behalf of agents lo..hi when it checks, by node name, that
every agent reads what it needs before step 0.
"""

from __future__ import annotations

import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from lpv_msgs.msg import AgentState, SchedulingParameter
from lpv_ros.cdr import CdrError, decode_rho, decode_state
from lpv_ros.drain import DrainedInputs
from lpv_ros.qos import profile
from lpv_ros.topics import DATA_QOS, RHO, state_topic

__all__ = ["AgentHub"]

#: Seconds between two looks at the ROS graph for extra publishers.
GRAPH_CHECK_SECONDS = 1.0
#: Period of the retry that takes a state which arrived after its rho [s], and how long.
RETRY_SECONDS = 0.0005
RETRY_FOR = 0.5
#: Period of the slow sweep that takes a state of a still incomplete step [s].
SWEEP_SECONDS = 0.02


class AgentHub(Node):
    """One subscription per input topic for the agents of a process (see the module).

    Parameters
    ----------
    node_name : str
        ``agents_<lo>_<hi>`` for a contiguous range of follower ids.
    **kwargs
        Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        # states through a node no executor spins, taken when rho arrives (lpv_ros.drain):
        # one wake a step for the whole process
        self._inputs = DrainedInputs(self, node_name + "_in")
        self._retry = self.create_timer(RETRY_SECONDS, self._retry_callback)
        self._retry.cancel()
        self._waiting: tuple[int, float] | None = None
        self._sweep = self.create_timer(SWEEP_SECONDS, self._sweep_callback)
        self._state_readers: dict[int, list] = {}
        self._rho_readers: list = []
        self._subs: dict[str, object] = {}
        self._events = SubscriptionEventCallbacks(use_default_callbacks=False)
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)

    def attach(self, agent, required: list[int]) -> None:
        """Feed ``agent`` the states of ``required`` and rho from now on."""
        n = agent.n
        qos = profile(DATA_QOS)
        for j in required:
            readers = self._state_readers.setdefault(j, [])
            readers.append(agent)
            if state_topic(j) not in self._subs:
                self._n = n
                self._subs[state_topic(j)] = self._inputs.subscribe(AgentState, state_topic(j),
                                                                    qos, j)
        self._rho_readers.append(agent)
        if RHO not in self._subs:
            self._subs[RHO] = self.create_subscription(
                SchedulingParameter, RHO, self._rho, qos, raw=True,
                event_callbacks=self._events)

    def _state(self, j: int, n: int, data: bytes) -> None:
        readers = self._state_readers[j]
        try:
            step, ident, sec, nsec, x = decode_state(data, n)
        except CdrError as exc:
            for agent in readers:
                agent.bad_input(state_topic(j), exc)
            return
        for agent in readers:
            agent.state_input(j, step, ident, sec, nsec, x)

    def _drained(self, j: int, data: bytes, _received_ns: int) -> None:
        self._state(j, self._n, data)

    def _rho(self, data: bytes) -> None:
        self._inputs.drain(self._drained)
        try:
            step, rho, _rho_dot, _sec, _nsec = decode_rho(data)
        except CdrError as exc:
            for agent in self._rho_readers:
                agent.bad_input(RHO, exc)
            return
        for agent in self._rho_readers:
            agent.rho_input(step, rho)
        if any(agent.last_step < step for agent in self._rho_readers):
            self._waiting = (step, time.monotonic() + RETRY_FOR)
            self._retry.reset()

    def _retry_callback(self) -> None:
        """Take states that arrived after their rho (DDS does not order across topics)."""
        self._inputs.drain(self._drained)
        step, until = self._waiting
        if all(a.last_step >= step for a in self._rho_readers) or time.monotonic() > until:
            self._retry.cancel()

    def _sweep_callback(self) -> None:
        """Take rho the executor did not deliver, and states of a still incomplete step.

        See :meth:`AgentNode._sweep_callback`.
        """
        rho = self._subs.get(RHO)
        if rho is not None:
            while (got := rho.handle.take_message(SchedulingParameter, True)) is not None:
                self._rho(got[0])
        if self._waiting is not None and any(
                a.last_step < self._waiting[0] for a in self._rho_readers):
            self._inputs.drain(self._drained)

    def destroy_node(self) -> None:
        """Destroy the hub and its inputs node."""
        self._inputs.destroy()
        super().destroy_node()

    def _graph_callback(self) -> None:
        """Report more than one publisher on a shared topic to every agent reading it."""
        for topic, sub in self._subs.items():
            if sub.get_publisher_count() > 1:
                infos = self.get_publishers_info_by_topic(sub.topic_name)
                names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
                readers = (self._rho_readers if topic == RHO
                           else self._state_readers[int(topic.split("_")[1].split("/")[0])])
                for agent in readers:
                    agent.event("multiple_publishers", sub.topic_name,
                                f"{len(infos)} publishers ({', '.join(names)}): a second "
                                "value for a step is refused")

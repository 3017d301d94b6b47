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

from rclpy.node import Node

from lpv_msgs.msg import AgentState, SchedulingParameter
from lpv_ros.cdr import CdrError, StateDecoder, decode_rho
from lpv_ros.drain import StepInputs
from lpv_ros.qos import profile
from lpv_ros.topics import DATA_QOS, RHO, state_topic

__all__ = ["AgentHub"]

#: Seconds between two looks at the ROS graph for extra publishers.
GRAPH_CHECK_SECONDS = 1.0
class AgentHub(Node):
    """One subscription per input topic for the agents of a process (see the module).

    Parameters
    ----------
    node_name : str
        ``agents_<lo>_<hi>`` for a contiguous range of follower ids.
    **kwargs
        Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, node_name: str, waitset: bool = True, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._waitset = waitset
        self._inputs: StepInputs | None = None
        self._state_readers: dict[int, list] = {}
        self._rho_readers: list = []
        self._subs: dict[str, object] = {}
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)

    def attach(self, agent, required: list[int]) -> None:
        """Feed ``agent`` the states of ``required`` and rho from now on."""
        qos = profile(DATA_QOS)
        if self._inputs is None:
            self._decoder = StateDecoder(agent.n)
            # the last input the plant publishes wakes the whole process once a step; the
            # others come through a node no executor spins and are taken then (lpv_ros.drain)
            self._inputs = StepInputs(self, self.get_name() + "_in", self._input,
                                      self._complete, waitset=self._waitset)
            self._subs[RHO] = self._inputs.subscribe(SchedulingParameter, RHO, qos, RHO)
        for j in required:
            readers = self._state_readers.setdefault(j, [])
            readers.append(agent)
            if state_topic(j) not in self._subs:
                self._subs[state_topic(j)] = self._inputs.subscribe(
                    AgentState, state_topic(j), qos, j)
        self._rho_readers.append(agent)

    def wake_sources(self) -> list:
        """Return the hub's :class:`lpv_ros.spin.WakeSource` (waitset), if attached."""
        return [self._inputs] if self._inputs is not None and self._waitset else []

    def _complete(self, step: int) -> bool:
        return all(agent.last_step >= step for agent in self._rho_readers)

    def _input(self, key, data: bytes) -> int | None:
        return self._rho(data) if key == RHO else self._state(key, data)

    def _state(self, j: int, data: bytes) -> int | None:
        readers = self._state_readers[j]
        try:
            step, ident, sec, nsec, x = self._decoder.decode(data)
        except CdrError as exc:
            for agent in readers:
                agent.bad_input(state_topic(j), exc)
            return None
        for agent in readers:
            agent.state_input(j, step, ident, sec, nsec, x)
        return step

    def _rho(self, data: bytes) -> int | None:
        try:
            step, rho, _rho_dot, _sec, _nsec = decode_rho(data)
        except CdrError as exc:
            for agent in self._rho_readers:
                agent.bad_input(RHO, exc)
            return None
        for agent in self._rho_readers:
            agent.rho_input(step, rho)
        return step

    def destroy_node(self) -> None:
        """Destroy the hub and its inputs node."""
        if self._inputs is not None:
            self._inputs.inputs.destroy()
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

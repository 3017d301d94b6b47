# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The hub of an ``agent_group --shared-inputs`` process: its followers' inputs and manager.

When ``agent_group`` hosts followers lo..hi, agents j and j+1 both read ``agent_j/state``
and all read ``rho``: one :class:`AgentHub` holds the inputs of all of them
(:class:`agent_node.agent_inputs.AgentInputs`), so every message of a step is delivered
(and paid for) once per process, not two to twenty times; the followers keep their own
nodes, schedules and control publishers.  The hub is also the process's managed node
(:class:`agent_node.manager.FollowerManager`): its lifecycle transitions drive every
follower.

The hub's node is hidden, ``_agents_<lo>_<hi>`` (:func:`lpv_ros.topics.hub_node_name`):
``ros2 node list`` shows one node per follower, and the plant counts the hub as the
reader on behalf of agents lo..hi when it checks, by node name, that every agent reads
what it needs before step 0 (:func:`lpv_ros.topics.readers_by_agent`).
"""

from __future__ import annotations

from pathlib import Path

from agent_node.agent_inputs import BATCH_MIN, AgentInputs
from agent_node.follower import Follower
from agent_node.follower_control import MATCH_CHECK_SECONDS
from agent_node.follower_schedule import GRAPH_CHECK_SECONDS
from agent_node.manager import FollowerManager
from lpv_core.jsondata import write_json_atomic
from lpv_msgs.msg import GainSchedule
from lpv_ros.matches import MatchReporter
from lpv_ros.qos import profile
from lpv_ros.topics import GAIN_SCHEDULE, SCHEDULE_QOS, hub_node_name, publisher_nodes

__all__ = ["AgentInputs", "AgentHub", "GRAPH_CHECK_SECONDS", "BATCH_MIN", "MATCH_CHECK_SECONDS",
           "hub_ready_file"]


def hub_ready_file(folder, lo: int, hi: int) -> Path:
    """``<folder>/_agents_<lo>_<hi>.ready``: what the hub of followers lo..hi matched."""
    return Path(folder) / f"{hub_node_name(lo, hi)}.ready"


class AgentHub(FollowerManager):
    """A hidden managed node that holds the :class:`AgentInputs` of a process's followers.

    It also holds the process's one ``gain_schedule`` subscription
    (:meth:`schedule_subscription`): the latched schedule (its size grows with N) is
    delivered, stored and deserialized once per process and handed to every configured
    follower's ``schedule_callback``, not once per follower (at N = 1000, a thousand
    readers each holding a copy of a message that lists a thousand agents).  Its timer
    looks, once a second, for extra publishers on the schedule topic and the inputs (one
    timer per process, not one per follower).  Its transitions drive its followers
    (:class:`agent_node.manager.FollowerManager`); inactive, the inputs are still taken
    and stored, and at activation the step pending is answered.

    With ``ready_file`` it also says, in that file, what its side of the network has
    matched (:meth:`matches`, written when it changes): a match is made on each side of a
    topic by its own participant, and the plant sees only its own side.  Before step 0
    ``lpv run`` waits until every hub's readers have matched their writers and every
    follower's control writer its readers (lpv_bringup.readiness.StartGate): a sample sent
    to a reader that has not matched its writer yet is lost to it (a volatile reader never
    asks for it), and a reliable writer then heartbeats it every period for ever.

    Parameters
    ----------
    node_name : str
        ``_agents_<lo>_<hi>`` for a contiguous range of follower ids.
    waitset : bool
        Inputs taken in the wait loop (the ``waitset`` executor), else a callback each.
    ready_file : str or pathlib.Path, optional
        Where to write :meth:`matches` (JSON, atomically) whenever it changes.
    **kwargs
        Passed to :class:`agent_node.manager.FollowerManager` (``context``, ...).
    """

    def __init__(self, node_name: str, waitset: bool = True, ready_file=None,
                 **kwargs) -> None:
        # no parameter services and no log of its own: fewer DDS endpoints and entities
        super().__init__(node_name, start_now=False, **kwargs)
        self._waitset = waitset
        self.inputs = AgentInputs(self, waitset)
        #: the followers holding the hub's schedule subscription (configured), in order
        self.agents: list = []
        self._schedule_sub = None
        self._last_schedule: GainSchedule | None = None  # the newest, for a late follower
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        self.ready_file = Path(ready_file) if ready_file else None
        self._matches: dict | None = None  # as last written
        # its control writers' matches on _matched, for a plant started by hand (a
        # recorder must be matched by every one before step 0: lpv_ros.matches)
        self.reporter = MatchReporter(self)
        self._match_timer = self.create_timer(MATCH_CHECK_SECONDS, self._match_callback)
        self.autostart()

    def matches(self) -> dict:
        """What this process's side of the network has matched, from DDS counts (no graph).

        ``agents`` and ``configured``: followers adopted and holding their schedule;
        ``inputs`` and ``inputs_unmatched``: the hub's subscriptions, and those with no
        matched writer yet; ``control_readers_min``: the fewest readers a configured
        follower's control writer has matched (-1: no control writer yet).
        """
        subs = self.inputs.subscriptions
        pubs = [p for p in (getattr(a, "_control_pub", None) for a in self.agents)
                if p is not None]
        return {"agents": len(self.agents),
                "configured": sum(1 for a in self.agents if getattr(a, "configured", False)),
                "inputs": len(subs),
                "inputs_unmatched": sum(1 for sub in subs if sub.get_publisher_count() < 1),
                "control_readers_min": min((pub.get_subscription_count() for pub in pubs),
                                           default=-1)}

    def _match_callback(self) -> None:
        now = self.matches()
        held = [a.agent_id for a in self.agents if getattr(a, "_control_pub", None) is not None]
        self.reporter.report(followers=held, control_readers_min=now["control_readers_min"])
        if self.ready_file is not None and now != self._matches:
            try:
                write_json_atomic(self.ready_file, now)
            except OSError as exc:
                self.get_logger().error(f"could not write {self.ready_file}: {exc}")
                return
            self._matches = now

    # ------------------------------------------------------------ the schedule
    def schedule_subscription(self):
        """Return the process's ``gain_schedule`` subscription (created on first use).

        Every schedule it receives goes to the ``schedule_callback`` of each adopted
        follower (:meth:`adopt`), in the order adopted.
        """
        if self._schedule_sub is None:
            self._schedule_sub = self.create_subscription(
                GainSchedule, GAIN_SCHEDULE, self._schedule_callback, profile(SCHEDULE_QOS))
        return self._schedule_sub

    def _schedule_callback(self, msg: GainSchedule) -> None:
        self._last_schedule = msg
        for agent in self.agents:
            agent.schedule_callback(msg)

    def adopt(self, agent) -> None:
        """Hand ``agent`` every schedule (it is configured); check its schedule topic.

        A follower adopted after the latched schedule came gets that one at once (the
        subscription's sample went to the followers adopted then).
        """
        self.agents.append(agent)
        if self._last_schedule is not None and agent._schedule_sub is self._schedule_sub:
            agent.schedule_callback(self._last_schedule)

    def disown(self, agent) -> None:
        """Hand ``agent`` no more schedules (its cleanup)."""
        if agent in self.agents:
            self.agents.remove(agent)

    def _graph_callback(self) -> None:
        """Look once for extra publishers on the process's inputs and its schedule topic.

        The followers share the hub's subscriptions, so one matched count per
        subscription (and the graph's list of writers only for two or more) serves all
        of them: a look costs the same for one follower as for a thousand.
        """
        self.inputs.check_publishers()
        sub = self._schedule_sub
        if sub is None or sub.get_publisher_count() < 2:
            return
        names = publisher_nodes(self.get_publishers_info_by_topic(sub.topic_name))
        if len(names) > 1:  # a restarted gain server's old writer is the same node
            for agent in self.agents:
                agent.multiple_schedule_publishers(names)

    # ------------------------------------------------------------ lifecycle
    def activate_inputs(self) -> None:
        """Answer steps from the shared inputs (the one pending first), after the followers."""
        self.inputs.activate()

    def deactivate_inputs(self) -> None:
        """Answer no step from the shared inputs."""
        self.inputs.deactivate()

    def release(self) -> None:
        """Drop the shared inputs and the schedule subscription (the followers released theirs)."""
        self.inputs.destroy()
        self.inputs = AgentInputs(self, self._waitset)
        if self._schedule_sub is not None:
            self.destroy_subscription(self._schedule_sub)
        self._schedule_sub = self._last_schedule = None
        self.agents.clear()
        Follower.changes += 1

    def wake_sources(self) -> list:
        """Return the hub's :class:`lpv_ros.spin.WakeSource`, once an agent is attached."""
        return self.inputs.wake_sources()

    def destroy_node(self) -> None:
        """Destroy the inputs and the node."""
        self.inputs.destroy()
        super().destroy_node()

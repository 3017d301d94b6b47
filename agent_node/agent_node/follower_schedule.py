# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A follower's gain schedule: subscribed at configure, checked, its own entry taken.

:class:`ScheduleHolder` is the part of a follower (:class:`agent_node.follower.Follower`)
that holds its schedule.  Configured, it reads ``gain_schedule`` (latched: a schedule
published before comes at once), on its own node or through its hub's one subscription
for the process (:meth:`agent_node.agent_hub.AgentHub.schedule_subscription`).  Each
schedule is checked by :func:`agent_node.schedule.accept_schedule`; from the first one
accepted the follower learns S^c_i, g_i and K_i(rho) and connects its inputs and control
writer (:meth:`agent_node.follower.Follower.connect`).

Before the first accepted schedule a refusal is one error line and :attr:`error` holds
it; afterwards a refused schedule is logged once (per digest) and the follower keeps its
table.  The same schedule again (a restarted gain server) is taken silently; a different
one of the same shape replaces the table, as an integrity event.  More than one
publisher on ``gain_schedule`` is logged once and listed in :attr:`events`.
"""

from __future__ import annotations

import math

from agent_node.schedule import AgentTable, ShapeChanged, accept_schedule
from lpv_core.errors import LPVError
from lpv_msgs.msg import GainSchedule
from lpv_ros.qos import profile
from lpv_ros.topics import GAIN_SCHEDULE, SCHEDULE_QOS, publisher_nodes

__all__ = ["ScheduleHolder", "GRAPH_CHECK_SECONDS"]

#: Seconds between two looks at the ROS graph for extra publishers.
GRAPH_CHECK_SECONDS = 1.0


class ScheduleHolder:
    """The schedule of a follower and its checks (a mixin of its node)."""

    schedule: AgentTable | None

    def open_schedule(self) -> None:
        """Read ``gain_schedule`` from now on (the hub's reader if grouped, else its own)."""
        hub = self.hub
        if hub is not None:
            self._schedule_sub = hub.schedule_subscription()
        else:
            self._schedule_sub = self.create_subscription(
                GainSchedule, GAIN_SCHEDULE, self.schedule_callback, profile(SCHEDULE_QOS))
            self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        self.get_logger().info(f"agent {self.agent_id}: waiting for the gain schedule on "
                               f"{self._schedule_sub.topic_name}"
                               f"{' (signed schedules only)' if self._acceptance.key else ''}")
        if hub is not None:
            hub.adopt(self)  # the schedule the hub holds already comes at once

    def close_schedule(self) -> None:
        """Stop reading ``gain_schedule`` and forget the schedule (cleanup)."""
        if self.hub is not None:
            self.hub.disown(self)
        elif self._schedule_sub is not None:
            self.destroy_timer(self._graph_timer)
            self.destroy_subscription(self._schedule_sub)
        self._schedule_sub = None
        self.schedule = None

    # ------------------------------------------------------------------ schedule fields
    @property
    def neighbors(self) -> list[int]:
        """S^c_i (empty before the schedule)."""
        return self.schedule.neighbors if self.schedule else []

    @property
    def pinned(self) -> bool:
        """g_i = 1."""
        return self.schedule.pinned if self.schedule else False

    @property
    def table(self):
        """K_i(rho) (:class:`lpv_core.gains.GainTable`), None before the schedule."""
        return self.schedule.table if self.schedule else None

    @property
    def digest(self) -> str:
        """Digest of the schedule in use ('' before it)."""
        return self.schedule.digest if self.schedule else ""

    @property
    def scenario_hash(self) -> str:
        """Scenario hash of the schedule in use ('' before it)."""
        return self.schedule.scenario_hash if self.schedule else ""

    @property
    def rho_range(self) -> tuple[float, float]:
        """The schedule's Gamma (unbounded before it)."""
        return self.schedule.rho_range if self.schedule else (-math.inf, math.inf)

    @property
    def n(self) -> int:
        """State dimension (0 before the schedule)."""
        return self.schedule.n if self.schedule else 0

    @property
    def p(self) -> int:
        """Input dimension (0 before the schedule)."""
        return self.schedule.p if self.schedule else 0

    # ------------------------------------------------------------------ schedule
    def schedule_callback(self, msg: GainSchedule) -> None:
        """Check a gain schedule; take this agent's entry and set up the data topics."""
        self.schedules_received += 1
        try:
            new = accept_schedule(msg, self._acceptance, self.schedule)
        except ShapeChanged as exc:
            self.event("schedule_refused", GAIN_SCHEDULE, str(exc),
                       key=("shape", str(msg.digest)))
            return
        except LPVError as exc:
            self._refused(msg, exc)
            return
        if new is None:
            return  # the same schedule again (a restarted gain server): nothing to do
        first = self.schedule is None
        self.schedule = new
        if not first:
            self._reader.rho_range, self._gains = new.rho_range, new.table.K_rows
            self.inputs.tables_changed()
            # never silently: a second schedule mid-run is an integrity event
            self.event("schedule_changed", GAIN_SCHEDULE,
                       f"gain table updated mid-run (scenario {new.scenario}, hash "
                       f"{new.scenario_hash[:12]}, digest {new.digest[:12]}, proof "
                       f"{'checked' if new.proof_checked else 'NOT checked'})",
                       key=("schedule_changed", new.digest))
            return
        self.error = None
        self.connect()
        self.get_logger().info(
            f"agent {self.agent_id}: scenario {new.scenario} (hash {new.scenario_hash[:12]}, "
            f"digest {new.digest[:12]}{', signed' if self._acceptance.key else ''}, "
            f"{'proof checked' if new.proof_checked else 'proof NOT checked'}), mode {new.mode}, "
            f"neighbours {new.neighbors}, pinned {new.pinned}, "
            f"{new.table.grid.size} grid points")

    def _refused(self, msg: GainSchedule, exc: LPVError) -> None:
        self.schedules_refused += 1
        if self.configured:
            self.event("schedule_refused", GAIN_SCHEDULE,
                       f"{exc}; keeping the current table (digest {self.digest[:12]})",
                       key=("schedule_refused", str(msg.digest), str(exc)))
        elif ("refused", str(exc)) not in self.once:
            self.once.said.add(("refused", str(exc)))
            self.fail(str(exc))

    # ------------------------------------------------------------------ graph
    def _graph_callback(self) -> None:
        self.check_schedule_publishers()
        if self.inputs is not None:
            self.inputs.check_publishers()

    def check_schedule_publishers(self) -> None:
        """Report (once) more than one publisher on ``gain_schedule``."""
        sub = self._schedule_sub
        if sub is None or sub.get_publisher_count() < 2:
            return
        names = publisher_nodes(self.get_publishers_info_by_topic(sub.topic_name))
        if len(names) > 1:  # a restarted gain server's old writer is the same node
            self.multiple_schedule_publishers(names)

    def multiple_schedule_publishers(self, names: list[str]) -> None:
        """Report (once) the publishers ``names`` (two or more) of ``gain_schedule``."""
        sub = self._schedule_sub
        self.event("multiple_publishers", sub.topic_name if sub is not None else GAIN_SCHEDULE,
                   f"{len(names)} publishers ({', '.join(names)}): a schedule from "
                   "either is checked as every schedule is")

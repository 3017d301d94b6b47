# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Follower i of the leader-follower network, whatever node it runs on: its lifecycle.

:class:`Follower` is what every follower node is made of, a follower on its own
(:class:`agent_node.agent_node.AgentNode`, a managed node) and one of an ``agent_group``
process (:class:`agent_node.agent_group.GroupedFollower`, driven by the process's
:class:`agent_node.manager.FollowerManager`).  Its parameters are one table
(:data:`PARAMETERS`); its steps through the lifecycle:

* *configure* (:meth:`Follower.follower_configure`): the key loaded, the acceptance
  parameters set, ``gain_schedule`` subscribed.  The schedule may come later: from the
  first accepted one (:mod:`agent_node.follower_schedule`) the follower subscribes to
  exactly the states it needs and rho (:class:`agent_node.agent_inputs.AgentInputs`,
  its own or its hub's) and advertises ``agent_<i>/control`` (:meth:`Follower.connect`);
* *activate*: it answers steps (u_i, :mod:`agent_node.follower_control`), first the newest
  step whose inputs came while it was inactive; *deactivate*: it publishes no control
  (its inputs are still taken and stored);
* *cleanup* / *shutdown*: its endpoints and schedule are released (its counts are kept
  for its report).

Its counts, integrity events and summary are :mod:`agent_node.follower_report`.
"""

from __future__ import annotations

from agent_node.agent_inputs import AgentInputs
from agent_node.follower_control import ControlWriter
from agent_node.follower_report import FollowerReport
from agent_node.follower_schedule import ScheduleHolder
from agent_node.schedule import AcceptanceParams
from lpv_core.errors import LPVError
from lpv_core.integrity import load_key
from lpv_core.wire import MODES
from lpv_ros import spin
from lpv_ros.node_base import AUTOSTART
from lpv_ros.params import Param

__all__ = ["Follower", "PARAMETERS", "UNSET_ID"]

#: The ROS parameters of a follower (read-only after start), for declare, --help and
#: ``config/agent_node.yaml``.
PARAMETERS = (
    Param("agent_id", 0, "follower id i in 1..N (0: unset)", low=1, unset_ok=0),
    Param("mode", "interpolated", "schedule mode to accept ('' accepts any)",
          choices=(*MODES, "")),
    Param("expected_hash", "", "if set, the scenario hash the schedule must carry"),
    Param("expected_digest", "", "if set, the digest the schedule must have"),
    Param("key_file", "", "if set, the shared key the schedule must be signed with"),
    Param("report_file", "", "JSON summary written at shutdown"),
    Param("executor", spin.DEFAULT_EXECUTOR, "'waitset': the per-step inputs in one wait "
          "set; 'single': a callback per message", choices=spin.EXECUTORS),
    Param("allow_unproven_gains", False, "act on a schedule that carries no proof of its "
          "gains (gives up the check that they are Theorem 1's)"),
    AUTOSTART,
)
#: Why a follower whose ``agent_id`` is left at 0 does not start.
UNSET_ID = ("parameter agent_id = 0 is unset or invalid: set the follower id, e.g. "
            "--ros-args -p agent_id:=3")


class _SilentWriter:
    """What a lean follower's node has for its ``/parameter_events`` writer: it sends nothing."""

    def __init__(self, topic: str) -> None:
        self.topic_name = topic

    def publish(self, _msg) -> None:
        """Send nothing (no parameter of a lean follower changes after its declaration)."""


class Follower(ScheduleHolder, ControlWriter, FollowerReport):
    """Follower i (eq. controller of the paper): the part common to every follower node.

    A node class combines it with an rclpy node class, sets :attr:`params` (the table's
    values, None if refused) and :attr:`error`, and calls :meth:`_init_follower`.

    Attributes
    ----------
    hub : agent_node.agent_hub.AgentHub or None
        The hub whose inputs and schedule subscription it shares (grouped followers).
    configured : bool
        It holds an accepted schedule and its data topics are set up.
    active : bool
        It answers steps.
    error : str or None
        One-line reason the agent is not (or no longer) controlling.
    """

    #: Incremented whenever a follower of the process changes its wake sources or its
    #: state (a schedule taken, activated, deactivated, cleaned up): the process's wait
    #: loop then collects them again (one integer compared a turn).
    changes = 0

    def _init_follower(self, hub) -> None:
        """Set the follower up from :attr:`params` (refuse an unset id): no endpoint yet."""
        self.hub = hub
        self._init_report()
        self._init_control()
        self.configured = self.active = False
        self.schedule = None
        self.inputs: AgentInputs | None = None  # its own, or the hub's
        self._reader = None
        self._schedule_sub = None
        self._acceptance: AcceptanceParams | None = None
        values = self.params or {p.name: p.default for p in PARAMETERS}
        (self.agent_id, self.mode, self.expected_hash, self.expected_digest, self.key_file,
         self.report_file, self.executor_kind, self.allow_unproven) = (
            int(values["agent_id"]), *(values[p.name] for p in PARAMETERS[1:-1]))
        if self.params is not None and self.agent_id == 0:
            self.params = None
            self.fail(UNSET_ID)

    def create_publisher(self, msg_type, topic, *args, **kwargs):
        """:meth:`rclpy.node.Node.create_publisher`; no ``/parameter_events`` writer if lean.

        A grouped follower without parameter services (``agent_group``'s lean nodes) has
        read-only parameters that never change after they are declared: its
        ``/parameter_events`` writer would only announce them once, and is one more DDS
        endpoint per follower for every participant to discover (a thousand in one
        process at N = 1000).  It gets a writer that sends nothing instead.
        """
        if getattr(self, "_no_parameter_events", False) and topic == "/parameter_events":
            return _SilentWriter(topic)
        return super().create_publisher(msg_type, topic, *args, **kwargs)

    @property
    def last_step(self) -> int:
        """The last step answered (-1: none yet)."""
        return self._reader.last_step if self._reader is not None else -1

    # ------------------------------------------------------------------ lifecycle
    def follower_configure(self) -> None:
        """Load the key, set what a schedule must satisfy, subscribe to ``gain_schedule``.

        Raises
        ------
        lpv_core.errors.LPVError
            One line: a parameter refused at start, or the key file unreadable.
        """
        if self.params is None:
            raise LPVError(self.error or "its parameters were refused")
        key = load_key(self.key_file) if self.key_file else None
        self._acceptance = AcceptanceParams(self.agent_id, self.mode, self.expected_hash,
                                            self.expected_digest, key,
                                            bool(self.allow_unproven))
        self.error = None
        self.open_schedule()

    def follower_activate(self) -> None:
        """Answer steps from now on, first the newest one stored while inactive."""
        self.active = True
        Follower.changes += 1
        if self.inputs is not None and self.hub is None:
            self.inputs.activate()

    def follower_deactivate(self) -> None:
        """Publish no control from now on (the inputs are still stored)."""
        self.active = False
        Follower.changes += 1
        if self.inputs is not None and self.hub is None:
            self.inputs.deactivate()

    def follower_cleanup(self) -> None:
        """Release the control writer, the inputs it owns and the schedule (any state)."""
        self.active = False
        self.close_control()
        if self.inputs is not None and self.hub is None:
            self.inputs.destroy()
        self.inputs = self._reader = None
        self.close_schedule()
        self.configured = False
        Follower.changes += 1

    def connect(self) -> None:
        """Subscribe to exactly the states this agent needs and to rho; advertise u_i."""
        if self.hub is not None:
            self.inputs = self.hub.inputs
        else:
            self.inputs = AgentInputs(self, waitset=self.executor_kind == "waitset",
                                      active=self.active)
        self._reader = r = self.inputs.attach(self, self.n)
        self._own, self._nb, self._leader = r.own, r.neighbors, r.leader
        self._pinned, self._gains = self.pinned, self.table.K_rows
        self.open_control()
        if self.hub is None:
            self.start_reports()
        self.configured = True
        Follower.changes += 1

    def wake_sources(self) -> list:
        """Return the :class:`lpv_ros.spin.WakeSource` of the inputs it owns, if any."""
        return self.inputs.wake_sources() if self.inputs is not None and self.hub is None \
            else []

    def destroy_node(self) -> None:
        """Destroy the inputs it owns and the node."""
        if self.inputs is not None and self.hub is None:
            self.inputs.destroy()
        super().destroy_node()

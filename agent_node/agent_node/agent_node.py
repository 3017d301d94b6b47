# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Follower agent i: the protocol u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)}."""

from __future__ import annotations

import array
import re
import sys

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Only the light part of the core: no scipy or solver in an agent process.
from lpv_core.errors import LPVError
from lpv_core.gains import GainTable
from lpv_core.model import consensus_control
from lpv_core.wire import MODES, agent_from_wire
from lpv_msgs.msg import AgentState, ControlInput, GainSchedule, SchedulingParameter

__all__ = ["AgentNode", "SCHEDULE_QOS", "DATA_QOS", "main"]

#: QoS of ``gain_schedule`` (matches the gain server's): latched, one message.
SCHEDULE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: QoS of the per-step topics (states, rho, control).
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Steps kept waiting for missing inputs before the oldest is dropped.
MAX_PENDING_STEPS = 64
#: Seconds between two error lines about bad inputs.
ERROR_THROTTLE_SECONDS = 2.0


class _Pending:
    """Inputs of one control step collected so far."""

    __slots__ = ("rho", "states", "stamp", "bad")

    def __init__(self) -> None:
        self.rho: float | None = None
        self.states: dict[int, np.ndarray] = {}
        self.stamp = None
        self.bad: str | None = None


def _vector(values) -> np.ndarray:
    """View a message's float64[] (an array.array('d')) as a numpy vector."""
    if isinstance(values, array.array):
        return np.frombuffer(values, dtype=np.float64)
    return np.asarray(values, dtype=np.float64)


class AgentNode(Node):
    """Follower i of the leader-follower network (eq. controller of the paper).

    The node first subscribes only to ``gain_schedule``.  From its entry in the schedule
    it learns its communication in-neighbours S^c_i, g_i and its gain table K_i(rho);
    only then does it subscribe to ``agent_<i>/state``, ``agent_<j>/state`` for j in
    S^c_i, ``agent_0/state`` if g_i = 1, and ``rho``, and advertise ``agent_<i>/control``.
    For every step k it waits until rho_k and every one of these states of step k have
    arrived, then publishes u_i(t_k) with the step number and its own state's stamp.

    ROS parameters (read-only after start):

    ``agent_id`` (int, 0)
        Follower id i in 1..N; 0 (unset) is an error.
    ``mode`` (str, 'interpolated')
        The schedule mode the agent accepts: 'interpolated', 'switching', or '' (any).
    ``expected_hash`` (str, '')
        If set, the schedule's scenario hash must equal it.

    Parameters
    ----------
    node_name : str
        Name of the node (``agent_<i>`` keeps node names unique in a network).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Notes
    -----
    A schedule that does not fit (unknown agent id, hash or mode mismatch, a malformed
    table) is logged as one error line and the node publishes nothing; :attr:`error`
    holds the reason.  Bad inputs of a step (a state of the wrong length or with NaN/inf,
    rho outside [rho_min, rho_max] of the schedule) are logged, throttled, and that step
    gets no control.
    """

    def __init__(self, node_name: str = "agent_node", **kwargs) -> None:
        super().__init__(node_name, **kwargs)

        def declare(name, default, text):
            descriptor = ParameterDescriptor(description=text, read_only=True)
            return self.declare_parameter(name, default, descriptor).value

        self.agent_id = int(declare("agent_id", 0, "follower id i in 1..N (0: unset)"))
        self.mode = declare("mode", "interpolated", "schedule mode to accept: "
                            "'interpolated', 'switching' or '' (any)")
        self.expected_hash = declare("expected_hash", "", "if set, the scenario hash the "
                                     "schedule must carry")

        #: One-line reason the agent is not (or no longer) controlling, or None.
        self.error: str | None = None
        #: True once the schedule is accepted and the data topics are set up.
        self.configured = False
        self.neighbors: list[int] = []
        self.pinned = False
        self.table: GainTable | None = None
        self.scenario_hash = ""
        self.rho_range = (-np.inf, np.inf)
        self.n = 0
        self.p = 0
        #: Controls published and steps skipped because of bad inputs.
        self.controls_published = 0
        self.bad_steps = 0
        self.last_step = -1
        self._required: frozenset[int] = frozenset()
        self._pending: dict[int, _Pending] = {}
        self._control_pub = None

        if self.agent_id < 1:
            self._fail(f"parameter agent_id = {self.agent_id} is unset or invalid: "
                       "set the follower id, e.g. --ros-args -p agent_id:=3")
            return
        if self.mode not in (*MODES, ""):
            self._fail(f"parameter mode = {self.mode!r} is not one of "
                       f"{', '.join(MODES)} or '' (any)")
            return
        self._schedule_sub = self.create_subscription(
            GainSchedule, "gain_schedule", self.schedule_callback, SCHEDULE_QOS)
        self.get_logger().info(f"agent {self.agent_id}: waiting for the gain schedule on "
                               f"{self._schedule_sub.topic_name}")

    # ------------------------------------------------------------------ schedule
    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.error = reason  # after the log line: watchers may read the log once it is set

    def schedule_callback(self, msg: GainSchedule) -> None:
        """Take this agent's entry of a gain schedule and set up the data topics."""
        try:
            neighbors, pinned, table = self._accept(msg)
        except LPVError as exc:
            if self.configured:
                self.get_logger().error(f"new gain schedule ignored, keeping the previous "
                                        f"one: {exc}")
            else:
                self._fail(str(exc))
            return
        if self.configured:
            if (neighbors, pinned, int(msg.n), int(msg.p)) != (self.neighbors, self.pinned,
                                                               self.n, self.p):
                self.get_logger().error(
                    "new gain schedule ignored: it changes this agent's neighbours, pinning "
                    "or dimensions (restart the agent to follow it)")
                return
            self.table, self.scenario_hash = table, msg.scenario_hash
            self.rho_range = (msg.rho_min, msg.rho_max)
            self.get_logger().info(f"gain table updated (scenario {msg.scenario}, hash "
                                   f"{msg.scenario_hash[:12]})")
            return
        i = self.agent_id
        self.neighbors, self.pinned, self.table = neighbors, pinned, table
        self.n, self.p = int(msg.n), int(msg.p)
        self.scenario_hash = msg.scenario_hash
        self.rho_range = (msg.rho_min, msg.rho_max)
        self._required = frozenset([i, *neighbors, *([0] if pinned else [])])
        self.error = None
        self._connect()
        self.configured = True
        self.get_logger().info(
            f"agent {i}: scenario {msg.scenario} (hash {msg.scenario_hash[:12]}), mode "
            f"{msg.mode}, neighbours {neighbors}, pinned {pinned}, "
            f"{table.grid.size} grid points")

    def _accept(self, msg: GainSchedule) -> tuple[list[int], bool, GainTable]:
        """Check a schedule against this agent's parameters and decode its entry.

        Raises
        ------
        LPVError
            Unknown agent id, hash or mode mismatch, or a malformed entry.
        """
        i = self.agent_id
        entry = next((a for a in msg.agents if a.id == i), None)
        if entry is None:
            raise LPVError(f"agent_id {i} not in schedule for scenario {msg.scenario} "
                           f"(followers 1..{msg.num_followers})")
        if self.expected_hash and msg.scenario_hash != self.expected_hash:
            raise LPVError(f"schedule for scenario {msg.scenario} has hash "
                           f"{msg.scenario_hash}, expected_hash is {self.expected_hash}")
        if self.mode and msg.mode != self.mode:
            raise LPVError(f"schedule mode is {msg.mode!r}, this agent is set to mode "
                           f"{self.mode!r}")
        if not msg.rho_min <= msg.rho_max:
            raise LPVError(f"schedule has an empty rho range [{msg.rho_min}, {msg.rho_max}]")
        try:
            return agent_from_wire(i, entry.neighbors, entry.pinned, entry.rho_grid,
                                   entry.gains, msg.n, msg.p, msg.num_followers)
        except LPVError as exc:
            raise LPVError(f"schedule for scenario {msg.scenario}: {exc}") from None

    def _connect(self) -> None:
        """Subscribe to exactly the states this agent needs and to rho; advertise u_i."""
        i = self.agent_id
        self._state_subs = []
        # The per-step topics go without rclpy's default QoS-event handlers (incompatible
        # QoS / type warnings): each is an extra waitable in every executor wait, and in a
        # one-process network they cost ~40% of the step rate.  The QoS here is fixed.
        for j in sorted(self._required):
            self._state_subs.append(self.create_subscription(
                AgentState, f"agent_{j}/state",
                lambda msg, j=j: self.state_callback(j, msg), DATA_QOS,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False)))
        self._rho_sub = self.create_subscription(
            SchedulingParameter, "rho", self.rho_callback, DATA_QOS,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._control_pub = self.create_publisher(
            ControlInput, f"agent_{i}/control", DATA_QOS,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._control_msg = ControlInput(id=i)

    # ------------------------------------------------------------------ per step
    def _entry(self, step: int) -> _Pending | None:
        if step == self.last_step:
            return None  # a step already served (or skipped): repeated data
        if step < self.last_step:
            # Every writer's messages arrive in order and a step is served only once all
            # its inputs are in, so an older step number means the plant started a new
            # run (its steps count from 0 again): follow it.
            self.get_logger().info(f"step {step} after step {self.last_step}: a new run")
            self.last_step = -1
            self._pending.clear()
        entry = self._pending.get(step)
        if entry is None:
            if len(self._pending) >= MAX_PENDING_STEPS:
                del self._pending[min(self._pending)]
            entry = self._pending[step] = _Pending()
        return entry

    def state_callback(self, j: int, msg: AgentState) -> None:
        """Store x_j of one step; serve the step when it is complete."""
        entry = self._entry(msg.step)
        if entry is None:
            return
        x = _vector(msg.x)
        if msg.id != j:
            entry.bad = f"agent_{j}/state carries id {msg.id}"
        elif x.size != self.n:
            entry.bad = f"state of agent {j} has length {x.size}, expected n = {self.n}"
        elif not np.isfinite(x).all():
            entry.bad = f"state of agent {j} is not finite: {x.tolist()}"
        entry.states[j] = x
        if j == self.agent_id:
            entry.stamp = msg.stamp
        self._serve(msg.step, entry)

    def rho_callback(self, msg: SchedulingParameter) -> None:
        """Store rho of one step; serve the step when it is complete."""
        entry = self._entry(msg.step)
        if entry is None:
            return
        rho = float(msg.rho)
        lo, hi = self.rho_range
        if not lo <= rho <= hi:  # also catches NaN
            entry.bad = f"rho = {rho!r} is outside the schedule's range [{lo:g}, {hi:g}]"
        entry.rho = rho
        self._serve(msg.step, entry)

    def _serve(self, step: int, entry: _Pending) -> None:
        if entry.rho is None or len(entry.states) < len(self._required):
            return
        # Step k is complete: it and everything older leaves the buffer.
        self.last_step = step
        for k in [k for k in self._pending if k <= step]:
            del self._pending[k]
        if entry.bad is not None:
            self.bad_steps += 1
            self.get_logger().error(f"step {step}: no control: {entry.bad}",
                                    throttle_duration_sec=ERROR_THROTTLE_SECONDS)
            return
        states = entry.states
        u = consensus_control(self.table.K(entry.rho), states[self.agent_id],
                              [states[j] for j in self.neighbors], self.pinned,
                              states.get(0))
        out = self._control_msg  # reused: publish() serializes it at once
        out.stamp = self.get_clock().now().to_msg()
        out.u = array.array("d", np.ascontiguousarray(u, dtype=np.float64).tobytes())
        out.step = step
        out.state_stamp = entry.stamp  # set: the agent's own state is always required
        self._control_pub.publish(out)
        self.controls_published += 1


_AGENT_ID_ARG = re.compile(r"agent_id:=(\d+)")


def default_node_name(argv: list[str]) -> str:
    """Return ``agent_<i>`` if ``argv`` sets ``-p agent_id:=<i>``, else ``agent_node``.

    Keeps node names unique when agents are started by hand; a ``-r __node:=<name>``
    remap on the command line still takes precedence.
    """
    for flag, value in zip(argv, argv[1:]):
        if flag in ("-p", "--param"):
            m = _AGENT_ID_ARG.fullmatch(value)
            if m:
                return f"agent_{int(m.group(1))}"
    return "agent_node"


def main(args: list[str] | None = None) -> int:
    """Run one follower until shut down; exit status 1 if agent_id/mode are invalid."""
    argv = sys.argv if args is None else args
    rclpy.init(args=args)
    executor = node = None
    try:
        # The executor first: a Ctrl-C right after the node's first log line must not
        # land in the middle of constructing it.
        executor = SingleThreadedExecutor()
        node = AgentNode(default_node_name(argv))
        if node.error is not None:
            return 1
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

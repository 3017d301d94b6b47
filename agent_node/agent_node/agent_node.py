# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Follower agent i: the protocol u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)}."""

from __future__ import annotations

import json
import math
import re
import sys
import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

# Only the light part of the core: no scipy or solver in an agent process.
from lpv_core.errors import LPVError
from lpv_core.gains import GainTable
from lpv_core.integrity import load_key, verify_wire
from lpv_core.model import consensus_control
from lpv_core.wire import MODES, agent_from_wire, fields_from_message
from lpv_msgs.msg import AgentState, ControlInput, GainSchedule, SchedulingParameter
from lpv_ros import spin
from lpv_ros.cdr import CdrError, ControlEncoder, StateDecoder, decode_rho
from lpv_ros.drain import StepInputs
from lpv_ros.qos import profile
from lpv_ros.topics import (
    DATA_QOS,
    DATA_WRITER_QOS,
    GAIN_SCHEDULE,
    RHO,
    SCHEDULE_QOS,
    control_topic,
    hub_node_name,
    state_topic,
)

__all__ = ["AgentNode", "main"]

#: Steps buffered while their inputs arrive (a ring: step k lives in slot k % RING).
RING = 64
#: Seconds between two error lines about bad inputs.
ERROR_THROTTLE_SECONDS = 2.0
#: Seconds between two looks at the ROS graph for extra publishers.
GRAPH_CHECK_SECONDS = 1.0
#: Seconds at most that a stopping agent waits for its last controls to be acknowledged.
ACK_SECONDS = 0.5
#: Steps an input may lag behind the agent's own state before it is reported stale.
STALE_STEPS = 10
#: The CPU clocks are read every this many served steps (for ``cpu_seconds_per_step``).
CPU_SAMPLE_STEPS = 16

_NO_EVENTS = {"event_callbacks": SubscriptionEventCallbacks(use_default_callbacks=False)}


class AgentNode(Node):
    """Follower i of the leader-follower network (eq. controller of the paper).

    The node first subscribes only to ``gain_schedule``.  From its entry in the schedule
    it learns its communication in-neighbours S^c_i, g_i and its gain table K_i(rho);
    only then does it subscribe to ``agent_<i>/state``, ``agent_<j>/state`` for j in
    S^c_i, ``agent_0/state`` if g_i = 1, and ``rho``, and advertise ``agent_<i>/control``.
    For every step k it waits until rho_k and every one of these states of step k have
    arrived, then publishes u_i(t_k) with the step number and its own state's stamp.

    The per-step topics are read as CDR bytes (``raw=True``) and decoded (:mod:`lpv_ros.cdr`)
    into a ring of preallocated slots of Python floats; u_i goes out as bytes of a
    preallocated buffer: no message object per step.

    ROS parameters (read-only after start):

    ``agent_id`` (int, 0)
        Follower id i in 1..N; 0 (unset) is an error.
    ``mode`` (str, 'interpolated')
        The schedule mode the agent accepts: 'interpolated', 'switching', or '' (any).
    ``expected_hash`` (str, '')
        If set, a schedule's scenario hash must equal it.
    ``expected_digest`` (str, '')
        If set, a schedule's digest must equal it (this exact schedule only).
    ``key_file`` (str, '')
        If set, the shared key: only schedules signed with it are accepted.
    ``report_file`` (str, '')
        If set, a JSON summary (counts and integrity events) written at shutdown.
    ``executor`` (str, 'events')
        'events' (rclpy's C++ EventsExecutor) or 'single' (SingleThreadedExecutor).

    Parameters
    ----------
    node_name : str
        Name of the node (``agent_<i>`` keeps node names unique in a network).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Notes
    -----
    Every received schedule is checked: its digest against its content, its scenario hash
    (and digest) against the expected ones, its signature against the key, its mode, and
    this agent's entry.  Before the first accepted schedule a refusal is logged as one
    error line and :attr:`error` holds it; afterwards a refused schedule is logged once
    (per digest) and the agent keeps its table.  The same schedule again (a restarted gain
    server) is accepted silently.  Bad inputs of a step (a state of the wrong length or
    with NaN/inf, rho outside the schedule's Gamma) are logged, throttled, and that step
    gets no control.  A second, different value for a step already received is refused
    and counted (:attr:`conflicts`); more than one publisher on an input topic is logged
    once and listed in :attr:`events`.
    """

    def __init__(self, node_name: str = "agent_node", hub=None, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        #: An :class:`agent_node.agent_hub.AgentHub` that subscribes once per topic for all
        #: agents of a process and feeds this agent's inputs, or None (own subscriptions).
        self.hub = hub

        def declare(name, default, text):
            descriptor = ParameterDescriptor(description=text, read_only=True)
            return self.declare_parameter(name, default, descriptor).value

        self.agent_id = int(declare("agent_id", 0, "follower id i in 1..N (0: unset)"))
        self.mode = declare("mode", "interpolated", "schedule mode to accept: "
                            "'interpolated', 'switching' or '' (any)")
        self.expected_hash = declare("expected_hash", "", "if set, the scenario hash the "
                                     "schedule must carry")
        self.expected_digest = declare("expected_digest", "", "if set, the digest the "
                                       "schedule must have")
        self.key_file = declare("key_file", "", "if set, the shared key the schedule must "
                                "be signed with")
        self.report_file = declare("report_file", "", "JSON summary written at shutdown")
        self.executor_kind = declare("executor", spin.DEFAULT_EXECUTOR,
                                     "'waitset' (per-step inputs in a wait set), "
                                     "'events' (C++ EventsExecutor) or 'single'")

        #: One-line reason the agent is not (or no longer) controlling, or None.
        self.error: str | None = None
        #: True once the schedule is accepted and the data topics are set up.
        self.configured = False
        self.neighbors: list[int] = []
        self.pinned = False
        self.table: GainTable | None = None
        self.scenario_hash = ""
        self.digest = ""
        self.rho_range = (-math.inf, math.inf)
        self.n = 0
        self.p = 0
        #: Controls published, steps skipped for bad inputs, second values refused.
        self.controls_published = 0
        self.bad_steps = 0
        self.conflicts = 0
        self.stale = 0
        self.schedules_refused = 0
        self.stale_inputs = 0
        self.last_step = -1
        #: Integrity events (dicts with ``kind``, ``topic``, ``detail``), each logged once.
        self.events: list[dict] = []
        self._said: set = set()
        self._control_pub = None
        self._key = None
        self._cpu_first: tuple[float, float, int] | None = None
        self._last_control: bytes | None = None
        #: controls sent again for a step the plant sent again
        self.resent = 0
        self._cpu_last = (0.0, 0.0, 0)
        self._served = 0  # steps served (a control, or none for bad inputs)

        if self.agent_id < 1:
            self._fail(f"parameter agent_id = {self.agent_id} is unset or invalid: "
                       "set the follower id, e.g. --ros-args -p agent_id:=3")
            return
        if self.mode not in (*MODES, ""):
            self._fail(f"parameter mode = {self.mode!r} is not one of "
                       f"{', '.join(MODES)} or '' (any)")
            return
        if self.executor_kind not in spin.EXECUTORS:
            self._fail(f"parameter executor = {self.executor_kind!r} is not one of "
                       f"{', '.join(spin.EXECUTORS)}")
            return
        if self.key_file:
            try:
                self._key = load_key(self.key_file)
            except LPVError as exc:
                self._fail(str(exc))
                return
        self._schedule_sub = self.create_subscription(
            GainSchedule, GAIN_SCHEDULE, self.schedule_callback, profile(SCHEDULE_QOS))
        self._watch = [self._schedule_sub]
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        self.get_logger().info(f"agent {self.agent_id}: waiting for the gain schedule on "
                               f"{self._schedule_sub.topic_name}"
                               f"{' (signed schedules only)' if self._key else ''}")

    # ------------------------------------------------------------------ events
    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.error = reason  # after the log line: watchers may read the log once it is set

    def event(self, kind: str, topic: str, detail: str, key=None) -> bool:
        """Record and log an integrity event once per ``key``; True if it was new."""
        key = key if key is not None else (kind, topic)
        if key in self._said:
            return False
        self._said.add(key)
        self.events.append({"kind": kind, "topic": topic, "detail": detail,
                            "wall_time": time.time()})
        self.get_logger().warning(f"{kind} on {topic}: {detail}")
        return True

    def _graph_callback(self) -> None:
        """Report (once per topic) an input topic with more than one publisher."""
        for sub in self._watch:
            if sub.get_publisher_count() > 1:
                infos = self.get_publishers_info_by_topic(sub.topic_name)
                names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
                self.event("multiple_publishers", sub.topic_name,
                            f"{len(infos)} publishers ({', '.join(names)}): a second value "
                            "for a step is refused")

    # ------------------------------------------------------------------ schedule
    def schedule_callback(self, msg: GainSchedule) -> None:
        """Check a gain schedule; take this agent's entry and set up the data topics."""
        try:
            digest, neighbors, pinned, table = self._accept(msg)
        except LPVError as exc:
            self.schedules_refused += 1
            if self.configured:
                self.event("schedule_refused", GAIN_SCHEDULE,
                            f"{exc}; keeping the current table (digest {self.digest[:12]})",
                            key=("schedule_refused", str(msg.digest), str(exc)))
            elif ("refused", str(exc)) not in self._said:
                self._said.add(("refused", str(exc)))
                self._fail(str(exc))
            return
        if self.configured:
            if digest == self.digest:
                return  # the same schedule again (a restarted gain server): nothing to do
            if (neighbors, pinned, int(msg.n), int(msg.p)) != (self.neighbors, self.pinned,
                                                               self.n, self.p):
                self.event("schedule_refused", GAIN_SCHEDULE,
                            "it changes this agent's neighbours, pinning or dimensions "
                            "(restart the agent to follow it)", key=("shape", digest))
                return
            self.table, self.scenario_hash, self.digest = table, msg.scenario_hash, digest
            self.rho_range = (msg.rho_min, msg.rho_max)
            self.get_logger().info(f"gain table updated (scenario {msg.scenario}, hash "
                                   f"{msg.scenario_hash[:12]}, digest {digest[:12]})")
            return
        i = self.agent_id
        self.neighbors, self.pinned, self.table = neighbors, pinned, table
        self.n, self.p = int(msg.n), int(msg.p)
        self.scenario_hash, self.digest = msg.scenario_hash, digest
        self.rho_range = (msg.rho_min, msg.rho_max)
        self.error = None
        self._connect()
        self.configured = True
        self.get_logger().info(
            f"agent {i}: scenario {msg.scenario} (hash {msg.scenario_hash[:12]}, digest "
            f"{digest[:12]}{', signed' if self._key else ''}), mode {msg.mode}, neighbours "
            f"{neighbors}, pinned {pinned}, {table.grid.size} grid points")

    def _accept(self, msg: GainSchedule) -> tuple[str, list[int], bool, GainTable]:
        """Check a schedule against its digest and this agent's parameters; decode it.

        Raises
        ------
        LPVError
            Bad digest or signature, hash, digest or mode mismatch, unknown agent id, or a
            malformed entry.
        """
        i = self.agent_id
        digest = verify_wire(fields_from_message(msg), msg.digest, msg.signature,
                             key=self._key, expected_hash=self.expected_hash,
                             expected_digest=self.expected_digest)
        if self.mode and msg.mode != self.mode:
            raise LPVError(f"schedule mode is {msg.mode!r}, this agent is set to mode "
                           f"{self.mode!r}")
        entry = next((a for a in msg.agents if a.id == i), None)
        if entry is None:
            raise LPVError(f"agent_id {i} not in schedule for scenario {msg.scenario} "
                           f"(followers 1..{msg.num_followers})")
        if not msg.rho_min <= msg.rho_max:
            raise LPVError(f"schedule has an empty rho range [{msg.rho_min}, {msg.rho_max}]")
        try:
            nb, pinned, table = agent_from_wire(i, entry.neighbors, entry.pinned,
                                                entry.rho_grid, entry.gains, msg.n, msg.p,
                                                msg.num_followers)
        except LPVError as exc:
            raise LPVError(f"schedule for scenario {msg.scenario}: {exc}") from None
        return digest, nb, pinned, table

    def _connect(self) -> None:
        """Subscribe to exactly the states this agent needs and to rho; advertise u_i."""
        i, n = self.agent_id, self.n
        required = sorted({i, *self.neighbors, *([0] if self.pinned else [])})
        #: column of agent j's state in the per-step buffer
        self._col = {j: c for c, j in enumerate(required)}
        m = len(required)
        self._rho_bit = 1 << m
        self._full = (1 << (m + 1)) - 1
        self._X: list[list] = [[None] * m for _ in range(RING)]  # x_j as tuples of floats
        self._rho = [math.nan] * RING
        self._slot_step = [-1] * RING
        self._got = [0] * RING
        self._bad: list[str | None] = [None] * RING
        self._stamp = [(0, 0)] * RING
        self._own = self._col[i]
        self._names = {c: state_topic(j) for j, c in self._col.items()}
        self._names[m] = RHO
        self._last_seen = [-1] * (m + 1)  # newest step of each input (rho last)
        self._stale: set[int] = set()
        self._nb_cols = [self._col[j] for j in self.neighbors]
        self._leader_col = self._col.get(0)
        # The per-step topics go without rclpy's default QoS-event handlers (incompatible
        # QoS / type warnings): each is an extra waitable in every executor wait.
        qos = profile(DATA_QOS)
        if self.hub is not None:  # the process's hub subscribes once per topic for all
            self.hub.attach(self, required)
        else:
            # one wake a step: the last of its inputs the plant publishes (rho first, then
            # the states by id: x_i in a chain) wakes the agent, the others are taken then
            # from a node no executor spins (lpv_ros.drain)
            self._inputs = StepInputs(self, hub_node_name(i, i) + "_in", self.input,
                                      lambda step: self.last_step >= step,
                                      waitset=self.executor_kind == "waitset")
            self._inputs.subscribe(SchedulingParameter, RHO, qos, RHO)
            for j in required:
                self._inputs.subscribe(AgentState, state_topic(j), qos, j)
            self._watch = [self._schedule_sub, *self._inputs.subscriptions]
        self._control_pub = self.create_publisher(
            ControlInput, control_topic(i), profile(DATA_WRITER_QOS),
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._encoder = ControlEncoder(i, self.p)
        self._decoder = StateDecoder(n)

    # ------------------------------------------------------------------ per step
    def _slot(self, step: int, topic: str) -> int | None:
        """Return the buffer slot of a step (reset for a new step), or None for a stale step."""
        if step <= self.last_step:
            if step == 0 and self.last_step > 0:
                # the plant started a new run (its steps count from 0 again): follow it
                self.get_logger().info(f"step 0 after step {self.last_step}: a new run")
                self.last_step = -1
                self._slot_step = [-1] * RING
            elif self._slot_step[step % RING] != step:
                self.stale += 1
                return None
        slot = step % RING
        if self._slot_step[slot] != step:
            self._slot_step[slot] = step
            self._got[slot] = 0
            self._bad[slot] = None
        return slot

    def _conflict(self, step: int, topic: str) -> None:
        self.conflicts += 1
        self.event("conflicting_value", topic, f"a second, different value for step {step} "
                    "was refused (and every later one is counted, not logged)")

    def input(self, key, data: bytes) -> int | None:
        """Store one input (CDR bytes): rho (``key`` RHO) or x_j (``key`` j); its step."""
        return self.rho_callback(data) if key == RHO else self.state_callback(key, data)

    def state_callback(self, j: int, data: bytes) -> int | None:
        """Store x_j of one step (CDR bytes), serve the step if complete; return the step."""
        try:
            step, ident, sec, nsec, x = self._decoder.decode(data)
        except CdrError as exc:
            self.bad_input(state_topic(j), exc)
            return None
        self.state_input(j, step, ident, sec, nsec, x)
        return step

    def bad_input(self, topic: str, exc: Exception) -> None:
        """Count and log (throttled) a message that is not the expected layout."""
        self.bad_steps += 1
        self.get_logger().error(f"{topic}: {exc}", throttle_duration_sec=ERROR_THROTTLE_SECONDS)

    def state_input(self, j: int, step: int, ident: int, sec: int, nsec: int,
                    x) -> None:
        """Store a decoded x_j (n floats) of one step; serve the step when it is complete."""
        c = self._col[j]
        slot = self._slot(step, self._names[c])
        if slot is None:
            return
        bit = 1 << c
        if self._got[slot] & bit:
            if self._X[slot][c] != x:
                self._conflict(step, self._names[c])
            return
        self._X[slot][c] = x
        self._got[slot] |= bit
        self._last_seen[c] = step
        if ident != j:
            self._bad[slot] = f"agent_{j}/state carries id {ident}"
        elif not all(map(math.isfinite, x)):
            self._bad[slot] = f"state of agent {j} is not finite: {list(map(float, x))}"
        if c == self._own:
            self._stamp[slot] = (sec, nsec)
        if self._got[slot] == self._full:
            self._serve(step, slot)

    def rho_callback(self, data: bytes) -> int | None:
        """Store rho of one step (CDR bytes), serve the step if complete; return the step.

        The agent's :class:`lpv_ros.drain.StepInputs` takes every queued input when the
        last one the plant publishes arrives, and again while the step is incomplete
        (DDS does not order across topics).
        """
        try:
            step, rho, _rho_dot, _sec, _nsec = decode_rho(data)
        except CdrError as exc:
            self.bad_input(RHO, exc)
            return None
        self.rho_input(step, rho)
        return step

    def wake_sources(self) -> list:
        """Return the :class:`lpv_ros.spin.WakeSource` of this agent (its inputs), if any."""
        inputs = getattr(self, "_inputs", None)
        return [inputs] if inputs is not None and inputs.waitset else []

    def rho_input(self, step: int, rho: float) -> None:
        """Store a decoded rho of one step; serve the step when it is complete."""
        slot = self._slot(step, RHO)
        if slot is None:
            return
        if self._got[slot] & self._rho_bit:
            old = self._rho[slot]
            if old != rho and not (math.isnan(old) and math.isnan(rho)):
                self._conflict(step, RHO)
            elif step == self.last_step and self._last_control is not None:
                # the plant sent this step again (lockstep, after 1 s without every
                # control): our u may have gone out before the plant's reader matched our
                # writer (discovery is not symmetric), so it is sent again, unchanged
                self._control_pub.publish(self._last_control)
                self.resent += 1
            return
        self._rho[slot] = rho
        self._got[slot] |= self._rho_bit
        self._last_seen[-1] = step
        self._check_stale(step)
        lo, hi = self.rho_range
        if not lo <= rho <= hi:  # also catches NaN
            self._bad[slot] = f"rho = {rho!r} is outside the schedule's range [{lo:g}, {hi:g}]"
        if self._got[slot] == self._full:
            self._serve(step, slot)

    def _check_stale(self, step: int) -> None:
        """Report (once per episode) a state lagging STALE_STEPS behind rho.

        rho is the agent's step clock (published first every step, taken last at the
        agent's wake, after the states): a state whose newest step lags it is stale.
        While a state is stale its steps never complete, so the agent publishes nothing
        and the plant holds this agent's last u (the documented behaviour); the agent
        logs when the input stops and when it is fresh again.
        """
        for c, seen in enumerate(self._last_seen[:-1]):
            lag = step - seen
            if lag > STALE_STEPS and c not in self._stale:
                self._stale.add(c)
                self.stale_inputs += 1
                self.event("stale_input", self._names[c],
                           f"no value for {lag} steps (last step {seen}, rho at {step}): "
                           "no control until it is back, the plant holds the last u",
                           key=("stale", c, step))
            elif lag <= 1 and c in self._stale:
                self._stale.discard(c)
                self.get_logger().info(f"{self._names[c]} is fresh again at step {step}")

    def _serve(self, step: int, slot: int) -> None:
        if step <= self.last_step:
            return  # completed again by a duplicate after a new-run reset: served already
        self.last_step = step
        # CPU of the process and of this thread from the first served step to the last
        # one sampled (every CPU_SAMPLE_STEPS: two clock reads a step are not free)
        served = self._served
        self._served += 1
        if served % CPU_SAMPLE_STEPS == 0:
            cpu = (time.process_time(), time.thread_time(), served)
            if self._cpu_first is None:
                self._cpu_first = cpu
            self._cpu_last = cpu
        bad = self._bad[slot]
        if bad is not None:
            self.bad_steps += 1
            self.get_logger().error(f"step {step}: no control: {bad}",
                                    throttle_duration_sec=ERROR_THROTTLE_SECONDS)
            return
        X = self._X[slot]
        u = consensus_control(self.table.K_rows(self._rho[slot]), X[self._own],
                              [X[c] for c in self._nb_cols], self.pinned,
                              X[self._leader_col] if self.pinned else None)
        now = time.time_ns()
        ssec, snsec = self._stamp[slot]
        self._last_control = self._encoder.encode(step, now // 1_000_000_000,
                                                  now % 1_000_000_000, u, ssec, snsec)
        self._control_pub.publish(self._last_control)
        self.controls_published += 1

    # ------------------------------------------------------------------ the end
    def summary(self) -> dict:
        """Return the counts and integrity events of this agent (the ``report_file`` content)."""
        return {
            "agent_id": self.agent_id, "error": self.error, "configured": self.configured,
            "scenario_hash": self.scenario_hash, "digest": self.digest,
            "controls_published": self.controls_published, "last_step": self.last_step,
            "bad_steps": self.bad_steps, "conflicts": self.conflicts, "stale": self.stale,
            "schedules_refused": self.schedules_refused, "stale_inputs": self.stale_inputs,
            "resent": self.resent,
            "late_states": (self._inputs.late_states if getattr(self, "_inputs", None)
                            else 0),
            "events": self.events,
            # process and main-thread CPU seconds per served step (first to last step)
            "cpu_seconds_per_step": self._cpu_per_step(0),
            "main_thread_cpu_seconds_per_step": self._cpu_per_step(1),
            "scheduling": spin.scheduling_policy(),
        }

    def _cpu_per_step(self, which: int) -> float | None:
        if self._cpu_first is None:
            return None
        steps = self._cpu_last[2] - self._cpu_first[2]
        if steps < 1:
            return None
        return (self._cpu_last[which] - self._cpu_first[which]) / steps

    def destroy_node(self) -> None:
        """Destroy the node and its inputs node."""
        inputs = getattr(self, "_inputs", None)
        if inputs is not None:
            inputs.inputs.destroy()
        super().destroy_node()

    def flush(self, until: float) -> None:
        """Wait (until monotonic time ``until``) for readers to acknowledge our controls."""
        left = until - time.monotonic()
        if self._control_pub is None or left <= 0:
            return
        try:
            self._control_pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass

    def write_report(self) -> None:
        """Write :meth:`summary` to ``report_file`` (if set); errors are logged, not raised."""
        if not self.report_file:
            return
        try:
            path = Path(self.report_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.summary(), indent=1) + "\n")
        except OSError as exc:
            self.get_logger().error(f"could not write report_file {self.report_file}: {exc}")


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


def run_agents(nodes: list, stopper: spin.Stopper, kind: str) -> None:
    """Spin the agents (and a hub) with one executor until a signal; write their reports."""
    executor = spin.make_executor(kind)
    try:
        for node in nodes:
            executor.add_node(node)
        if kind == "waitset":
            spin.spin_waitset(executor, stopper,
                              lambda: [src for n in nodes for src in n.wake_sources()])
        else:
            spin.spin_until(executor, stopper)
    finally:
        agents = [n for n in nodes if isinstance(n, AgentNode)]
        until = time.monotonic() + ACK_SECONDS
        for node in agents:  # the last controls reach their readers (plant, recorder)
            node.flush(until)
        for node in agents:
            node.write_report()
        spin.shutdown(executor, nodes)


def main(args: list[str] | None = None) -> int:
    """Run one follower until SIGINT/SIGTERM; exit status 1 if its parameters are invalid."""
    argv = sys.argv if args is None else args
    stopper = spin.init(args)
    node = AgentNode(default_node_name(argv))
    if node.error is not None:
        spin.shutdown(None, [node])
        return 1
    run_agents([node], stopper, node.executor_kind)
    return 0


if __name__ == "__main__":
    sys.exit(main())

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Follower agent i: the protocol u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)}."""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from agent_node.agent_hub import GRAPH_CHECK_SECONDS, MATCH_CHECK_SECONDS, AgentInputs
from agent_node.schedule import AcceptanceParams, AgentTable, ShapeChanged, accept_schedule

# Only the light part of the core: no scipy or solver in an agent process.
from lpv_core.errors import LPVError
from lpv_core.integrity import load_key
from lpv_core.jsondata import write_text_atomic
from lpv_core.model import consensus_control
from lpv_core.wire import MODES
from lpv_msgs.msg import ControlInput, GainSchedule
from lpv_ros import spin
from lpv_ros.cdr import ControlEncoder
from lpv_ros.diagnostics import AgentStats, agent_status, hardware_id, restarts_known
from lpv_ros.diagnostics_publisher import DiagnosticsPublisher
from lpv_ros.matches import MatchReporter
from lpv_ros.node_help import help_requested, parameters_help
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import log_line, raw_publisher
from lpv_ros.topics import (
    DATA_WRITER_QOS,
    GAIN_SCHEDULE,
    HEARTBEAT_MAX_SECONDS,
    RHO,
    SCHEDULE_QOS,
    agent_node_name,
    control_topic,
    publisher_nodes,
)

__all__ = ["AgentNode", "default_node_name", "run_agents", "executor_nodes",
           "process_diagnostics", "main"]

#: Seconds between two error lines about bad inputs.
ERROR_THROTTLE_SECONDS = 2.0
#: Seconds at most that a stopping agent waits for its last controls to be acknowledged:
#: a reader acknowledges when heartbeated, and a sample lost on the way is sent again on
#: the next heartbeat, so two of the longest heartbeat periods of a run
#: (lpv_ros.topics.heartbeat_seconds) and a margin (it returns as soon as all are in).
ACK_SECONDS = 0.5 + 2 * HEARTBEAT_MAX_SECONDS
#: The CPU clocks are read every this many served steps (for ``cpu_seconds_per_step``).
CPU_SAMPLE_STEPS = 64
#: ``waitset``: seconds between two services of the executor once every agent of the
#: process holds its schedule (schedule updates, graph checks, parameter services).
AGENT_COLD_SECONDS = 1.0

_NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
_PARAMETERS = (
    ("agent_id", 0, "follower id i in 1..N (0: unset)"),
    ("mode", "interpolated", "schedule mode to accept: 'interpolated', 'switching' or '' "
                             "(any)"),
    ("expected_hash", "", "if set, the scenario hash the schedule must carry"),
    ("expected_digest", "", "if set, the digest the schedule must have"),
    ("key_file", "", "if set, the shared key the schedule must be signed with"),
    ("report_file", "", "JSON summary written at shutdown"),
    ("executor", spin.DEFAULT_EXECUTOR, "'waitset' (per-step inputs in a wait set) or "
                                        "'single' (a callback per message)"),
    ("allow_unproven_gains", False, "act on a schedule that carries no proof of its gains "
                                    "(gives up the check that they are Theorem 1's)"),
)


class _SilentWriter:
    """What a lean follower's node has for its ``/parameter_events`` writer: it sends nothing."""

    def __init__(self, topic: str) -> None:
        self.topic_name = topic

    def publish(self, _msg) -> None:
        """Send nothing (no parameter of a lean follower changes after its declaration)."""


class AgentNode(Node):
    """Follower i of the leader-follower network (eq. controller of the paper).

    The node first subscribes only to ``gain_schedule``.  From its entry in the schedule
    (accepted by :func:`agent_node.schedule.accept_schedule`) it learns its communication
    in-neighbours S^c_i, g_i and its gain table K_i(rho); only then does it subscribe to
    ``agent_<i>/state``, ``agent_<j>/state`` for j in S^c_i, ``agent_0/state`` if
    g_i = 1, and ``rho``, and advertise ``agent_<i>/control``.  Its inputs
    (:class:`agent_node.agent_hub.AgentInputs`, its own or a hub's shared by the
    followers of a process) call :meth:`serve` with the newest step whose rho and states
    have all arrived; it publishes u_i(t_k) with the step number and its own state's
    stamp.  A step older than the newest complete one is never answered.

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
    ``executor`` (str, 'waitset')
        'waitset' (per-step inputs taken in one rcl wait set) or 'single' (the
        SingleThreadedExecutor, a callback per message).

    Parameters
    ----------
    node_name : str
        Name of the node (``agent_<i>`` keeps node names unique in a network).
    hub : agent_node.agent_hub.AgentHub, optional
        The hub whose inputs this agent shares (followers grouped in one process).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Notes
    -----
    Before the first accepted schedule a refusal is logged as one error line and
    :attr:`error` holds it; afterwards a refused schedule is logged once (per digest)
    and the agent keeps its table.  The same schedule again (a restarted gain server) is
    accepted silently.  Bad inputs of a step (a state of the wrong length or with
    NaN/inf, rho outside the schedule's Gamma) are logged, throttled, and that step gets
    no control.  A second, different value for a step already received is refused and
    counted (:attr:`conflicts`); more than one publisher on an input topic is logged once
    and listed in :attr:`events`.
    """

    def __init__(self, node_name: str = "agent_node", hub=None, **kwargs) -> None:
        # before Node.__init__, which creates the /parameter_events writer (create_publisher)
        self._no_parameter_events = hub is not None and not kwargs.get(
            "start_parameter_services", True)
        super().__init__(node_name, **kwargs)
        self.hub = hub
        self._log_name = self.get_logger().name
        self._declare_parameters()
        #: One-line reason the agent is not (or no longer) controlling, or None.
        self.error: str | None = None
        #: True once the schedule is accepted and the data topics are set up.
        self.configured = False
        self.schedule: AgentTable | None = None
        self.inputs: AgentInputs | None = None  # its own, or the hub's
        self._reader = None
        #: Controls published, steps skipped for bad inputs, second values refused, ...
        self.controls_published = self.bad_steps = self.conflicts = self.stale = 0
        self.schedules_refused = self.stale_inputs = self.resent = 0
        self.schedules_received = 0  # every gain_schedule message delivered, kept or not
        #: Integrity events (dicts with ``kind``, ``topic``, ``detail``), each logged once.
        self.events: list[dict] = []
        self._said: set = set()
        self._next_error: dict[str, float] = {}  # kind -> when its next line may go out
        self._control_pub = None
        self._last_control: bytes | None = None
        self._cpu_first: tuple[float, float, int] | None = None
        self._cpu_last = (0.0, 0.0, 0)
        self._served = 0  # steps served (a control, or none for bad inputs)
        self._key = None
        reason = self._check_parameters()
        if reason is not None:
            self._fail(reason)
            return
        # grouped: the hub's one subscription for the process hands every schedule on
        self._schedule_sub = hub.schedule_subscription() if hub is not None else \
            self.create_subscription(GainSchedule, GAIN_SCHEDULE, self.schedule_callback,
                                     profile(SCHEDULE_QOS))
        if hub is None:
            self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        else:
            hub.adopt(self)
        self.get_logger().info(f"agent {self.agent_id}: waiting for the gain schedule on "
                               f"{self._schedule_sub.topic_name}"
                               f"{' (signed schedules only)' if self._key else ''}")

    def create_publisher(self, msg_type, topic, *args, **kwargs):
        """:meth:`rclpy.node.Node.create_publisher`; no ``/parameter_events`` writer if lean.

        A grouped follower without parameter services (``agent_group``'s lean nodes) has
        read-only parameters that never change after they are declared: its
        ``/parameter_events`` writer would only announce them once, and is one more DDS
        endpoint per follower for every participant to discover (a thousand in one
        process at N = 1000).  It gets a writer that sends nothing instead.
        """
        if self._no_parameter_events and topic == "/parameter_events":
            return _SilentWriter(topic)
        return super().create_publisher(msg_type, topic, *args, **kwargs)

    def _declare_parameters(self) -> None:
        values = [self.declare_parameter(name, default, ParameterDescriptor(
            description=text, read_only=True)).value for name, default, text in _PARAMETERS]
        (agent_id, self.mode, self.expected_hash, self.expected_digest, self.key_file,
         self.report_file, self.executor_kind, self.allow_unproven) = values
        self.agent_id = int(agent_id)

    def _check_parameters(self) -> str | None:
        """Return why the parameters are invalid (and load the key), or None."""
        if self.agent_id < 1:
            return (f"parameter agent_id = {self.agent_id} is unset or invalid: "
                    "set the follower id, e.g. --ros-args -p agent_id:=3")
        if self.mode not in (*MODES, ""):
            return f"parameter mode = {self.mode!r} is not one of {', '.join(MODES)} or '' (any)"
        if self.executor_kind not in spin.EXECUTORS:
            return (f"parameter executor = {self.executor_kind!r} is not one of "
                    f"{', '.join(spin.EXECUTORS)}")
        if self.key_file:
            try:
                self._key = load_key(self.key_file)
            except LPVError as exc:
                return str(exc)
        self._params = AcceptanceParams(self.agent_id, self.mode, self.expected_hash,
                                        self.expected_digest, self._key,
                                        bool(self.allow_unproven))
        return None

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

    @property
    def last_step(self) -> int:
        """The last step answered (-1: none yet)."""
        return self._reader.last_step if self._reader is not None else -1

    # ------------------------------------------------------------------ events
    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.error = reason  # after the log line: watchers may read the log once it is set

    def log(self, severity: LoggingSeverity, text: str) -> None:
        """Log one line under this node's name, without rclpy's caller lookup.

        rclpy's logger looks up its caller's source line at every call (about a
        millisecond): events come in bursts exactly when a step is late (a stalled
        process sees every input lag), so they are logged the cheap way.
        """
        log_line(severity, self._log_name, text, "AgentNode", __file__)

    def event(self, kind: str, topic: str, detail: str, key=None) -> bool:
        """Record and log an integrity event once per ``key``; True if it was new."""
        key = key if key is not None else (kind, topic)
        if key in self._said:
            return False
        self._said.add(key)
        self.events.append({"kind": kind, "topic": topic, "detail": detail,
                            "wall_time": time.time()})
        self.log(LoggingSeverity.WARN, f"{kind} on {topic}: {detail}")
        return True

    def _graph_callback(self) -> None:
        self.check_schedule_publishers()
        if self.inputs is not None:
            self.inputs.check_publishers()

    def check_schedule_publishers(self) -> None:
        """Report (once) more than one publisher on ``gain_schedule``."""
        sub = self._schedule_sub
        if sub.get_publisher_count() < 2:
            return
        names = publisher_nodes(self.get_publishers_info_by_topic(sub.topic_name))
        if len(names) > 1:  # a restarted gain server's old writer is the same node
            self.multiple_schedule_publishers(names)

    def multiple_schedule_publishers(self, names: list[str]) -> None:
        """Report (once) the publishers ``names`` (two or more) of ``gain_schedule``."""
        self.event("multiple_publishers", self._schedule_sub.topic_name,
                   f"{len(names)} publishers ({', '.join(names)}): a schedule from "
                   "either is checked as every schedule is")

    # ------------------------------------------------------------------ schedule
    def schedule_callback(self, msg: GainSchedule) -> None:
        """Check a gain schedule; take this agent's entry and set up the data topics."""
        self.schedules_received += 1
        try:
            new = accept_schedule(msg, self._params, self.schedule)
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
        self._connect()
        self.configured = True
        self.get_logger().info(
            f"agent {self.agent_id}: scenario {new.scenario} (hash {new.scenario_hash[:12]}, "
            f"digest {new.digest[:12]}{', signed' if self._key else ''}, "
            f"{'proof checked' if new.proof_checked else 'proof NOT checked'}), mode {new.mode}, "
            f"neighbours {new.neighbors}, pinned {new.pinned}, "
            f"{new.table.grid.size} grid points")

    def _refused(self, msg: GainSchedule, exc: LPVError) -> None:
        self.schedules_refused += 1
        if self.configured:
            self.event("schedule_refused", GAIN_SCHEDULE,
                       f"{exc}; keeping the current table (digest {self.digest[:12]})",
                       key=("schedule_refused", str(msg.digest), str(exc)))
        elif ("refused", str(exc)) not in self._said:
            self._said.add(("refused", str(exc)))
            self._fail(str(exc))

    def start_reports(self) -> None:
        """Report its control writer's matches on ``_matched`` from now on (every change).

        For a plant started by hand, which waits for them with a recorder
        (:mod:`lpv_ros.matches`); a follower of a hub is reported by the hub
        (``AgentHub._match_callback``).  Started with the control writer: a follower
        that never configures advertises nothing.
        """
        self._reporter = MatchReporter(self)
        self._match_timer = self.create_timer(MATCH_CHECK_SECONDS, self.report_matches)
        self.report_matches()

    def report_matches(self) -> None:
        """Report on ``_matched`` the readers its control writer has matched (once a change)."""
        pub = self._control_pub
        self._reporter.report(followers=[self.agent_id] if pub is not None else [],
                              control_readers_min=pub.get_subscription_count()
                              if pub is not None else 0)

    def _connect(self) -> None:
        """Subscribe to exactly the states this agent needs and to rho; advertise u_i."""
        if self.hub is not None:
            self.inputs = self.hub.inputs
        else:
            self.inputs = AgentInputs(self, waitset=self.executor_kind == "waitset")
        self._reader = r = self.inputs.attach(self, self.n)
        self._own, self._nb, self._leader = r.own, r.neighbors, r.leader
        self._pinned, self._gains = self.pinned, self.table.K_rows
        self._control_pub = self.create_publisher(
            ControlInput, control_topic(self.agent_id), profile(DATA_WRITER_QOS),
            event_callbacks=_NO_PUB_EVENTS)
        self._encode = ControlEncoder(self.agent_id, self.p).encode
        # the writer's C handle: Publisher.publish adds a type check and a handle guard
        # (about 1 us a call) that a single-threaded agent does not need
        self._publish = raw_publisher(self._control_pub)
        if self.hub is None:
            self.start_reports()

    def wake_sources(self) -> list:
        """Return the :class:`lpv_ros.spin.WakeSource` of the inputs it owns, if any."""
        return self.inputs.wake_sources() if self.inputs is not None and self.hub is None \
            else []

    # ------------------------------------------------------------------ per step
    def serve(self, step: int, values: list, stamp: tuple[int, int],
              bad: str | None) -> None:
        """Answer ``step``: u_i from its inputs (``values`` by column), unless ``bad``."""
        if bad is not None:
            self._count_served()
            self.bad_steps += 1
            self._error_throttled("bad_step", f"step {step}: no control: {bad}")
            return
        pinned = self._pinned
        self.publish_control(step, consensus_control(
            self._gains(values[0]), values[self._own], [values[c] for c in self._nb], pinned,
            values[self._leader] if pinned else None), stamp)

    def publish_control(self, step: int, u, stamp: tuple[int, int]) -> None:
        """Publish u_i(t_k) of ``step`` (p floats), made from the state stamped ``stamp``."""
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        self.publish_encoded(self._encode(step, sec, nsec, u, *stamp))

    def publish_encoded(self, data: bytes) -> None:
        """Publish a control of this agent already encoded (the hub encodes them together)."""
        served = self._served  # _count_served, inline: twenty calls a step in a hub
        self._served = served + 1
        if not served % CPU_SAMPLE_STEPS:
            self._sample_cpu(served)
        self._last_control = data
        self._publish(data)
        self.controls_published += 1

    def _count_served(self) -> None:
        served = self._served
        self._served = served + 1
        if not served % CPU_SAMPLE_STEPS:
            self._sample_cpu(served)

    def _sample_cpu(self, served: int) -> None:
        """Read the process's and this thread's CPU clocks (every few steps: not free)."""
        cpu = (time.process_time(), time.thread_time(), served)
        if self._cpu_first is None:
            self._cpu_first = cpu
        self._cpu_last = cpu

    def answer_again(self, step: int) -> None:
        """Send the control of the last answered step again, unchanged.

        The lockstep plant sends a step again after 1 s without every control: ours may
        have gone out before the plant's reader matched our writer.
        """
        if self._last_control is not None:
            self._publish(self._last_control)
            self.resent += 1

    def bad_input(self, topic: str, exc: Exception) -> None:
        """Count and log (throttled) a message that is not the expected layout."""
        self.bad_steps += 1
        self._error_throttled("bad_input", f"{topic}: {exc}")

    def _error_throttled(self, kind: str, text: str) -> None:
        """Log an error line of ``kind`` at most every :data:`ERROR_THROTTLE_SECONDS`."""
        now = time.monotonic()
        if now >= self._next_error.get(kind, 0.0):
            self._next_error[kind] = now + ERROR_THROTTLE_SECONDS
            self.log(LoggingSeverity.ERROR, text)

    def conflict(self, topic: str, step: int) -> None:
        """Count a second, different value for ``step`` (refused); log the first one."""
        self.conflicts += 1
        self.event("conflicting_value", topic, f"a second, different value for step {step} "
                   "was refused (and every later one is counted, not logged)")

    def stale_input(self, topic: str, lag: int, seen: int, step: int) -> None:
        """Report (once per episode) an input lagging rho: no control until it is back.

        While a state is stale its steps never complete, so the agent publishes nothing
        and the plant holds this agent's last u (the documented behaviour).
        """
        self.stale_inputs += 1
        self.event("stale_input", topic,
                   f"no value for {lag} steps (last step {seen}, rho at {step}): no control "
                   "until it is back, the plant holds the last u", key=("stale", topic, step))

    # ------------------------------------------------------------------ the end
    def summary(self) -> dict:
        """Return the counts and integrity events of this agent (the ``report_file`` content)."""
        reader = self._reader
        return {
            "agent_id": self.agent_id, "error": self.error, "configured": self.configured,
            "scenario_hash": self.scenario_hash, "digest": self.digest,
            "proof_checked": bool(self.schedule and self.schedule.proof_checked),
            "controls_published": self.controls_published, "last_step": self.last_step,
            "bad_steps": self.bad_steps, "conflicts": self.conflicts, "stale": self.stale,
            "schedules_refused": self.schedules_refused, "stale_inputs": self.stale_inputs,
            "resent": self.resent,
            "skipped_steps": reader.skipped if reader is not None else 0,
            "late_states": (self.inputs.steps.late_states
                            if self.inputs is not None and self.hub is None else 0),
            # wakes of its inputs (its own, or its hub's) that were one plain step
            "plain_steps": self.inputs.plain_steps if self.inputs is not None else 0,
            "events": self.events,
            # process and main-thread CPU seconds per served step (first to last step)
            "cpu_seconds_per_step": self._cpu_per_step(0),
            "main_thread_cpu_seconds_per_step": self._cpu_per_step(1),
            "scheduling": spin.scheduling_policy(),
        }

    def diagnostics_stats(self, now: float, hw: str, restarts: int | None) -> AgentStats:
        """Return the follower's figures at monotonic time ``now``, for ``agent_<i>: controller``.

        Attribute reads only (lpv_ros.diagnostics): the achieved period is the wall time
        per step answered since the previous call; ``hw`` and ``restarts`` are the
        process's.
        """
        last, sched, reader = self.last_step, self.schedule, self._reader
        prev = getattr(self, "_diag_prev", None)
        self._diag_prev = (now, last)
        period = ((now - prev[0]) / (last - prev[1]) if prev is not None and last > prev[1]
                  else math.nan)
        return AgentStats(
            self.get_name(), hw, self.configured, self.error,
            sched.digest if sched else "", sched.bound if sched else math.nan,
            sched.mode if sched else "", bool(sched and sched.proof_checked), last,
            self.controls_published, period, reader.skipped if reader is not None else 0,
            self.inputs.newest(RHO) if self.inputs is not None else -1, self.stale_inputs,
            self.bad_steps, self.conflicts, self.schedules_refused, self.resent,
            len(self.events), restarts)

    def _cpu_per_step(self, which: int) -> float | None:
        if self._cpu_first is None:
            return None
        steps = self._cpu_last[2] - self._cpu_first[2]
        if steps < 1:
            return None
        return (self._cpu_last[which] - self._cpu_first[which]) / steps

    def destroy_node(self) -> None:
        """Destroy the inputs it owns and the node."""
        if self.inputs is not None and self.hub is None:
            self.inputs.destroy()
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
            write_text_atomic(self.report_file, json.dumps(self.summary(), indent=1) + "\n")
        except OSError as exc:
            self.get_logger().error(f"could not write report_file {self.report_file}: {exc}")


def _ros_args(argv: list[str]) -> list[str]:
    """Return the arguments inside the ``--ros-args`` ... ``--`` sections of ``argv``."""
    out, inside = [], False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif arg == "--" and inside:
            inside = False
        elif inside:
            out.append(arg)
    return out


def default_node_name(argv: list[str]) -> str:
    """Return ``agent_<i>`` if ``argv`` sets ``-p agent_id:=<i>``, else ``agent_node``.

    Keeps node names unique when agents are started by hand; a ``-r __node:=<name>``
    remap on the command line still takes precedence.
    """
    ap = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    ap.add_argument("-p", "--param", action="append", default=[])
    params, _rest = ap.parse_known_args(_ros_args(argv))
    name = "agent_node"
    for item in params.param:
        key, sep, value = item.partition(":=")
        if sep and key == "agent_id" and value.isdigit():
            name = agent_node_name(int(value))
    return name


def process_diagnostics(nodes: list) -> DiagnosticsPublisher | None:
    """The process's one ``/diagnostics`` writer: a status per follower of ``nodes``.

    On the followers' hub if they share one, else on the first follower: one DDS endpoint
    and one timer per process, however many followers it hosts.
    """
    agents = [n for n in nodes if isinstance(n, AgentNode)]
    if not agents:
        return None
    hw, restarts = hardware_id(), restarts_known()

    def statuses() -> list:
        now = time.monotonic()
        return [agent_status(a.diagnostics_stats(now, hw, restarts)) for a in agents]

    return DiagnosticsPublisher(agents[0].hub or agents[0], statuses)


def executor_nodes(nodes: list) -> list:
    """The nodes of ``nodes`` that have callbacks for an executor: all but hubbed followers.

    A follower served by a hub has no subscription, timer or service of its own (its
    schedule and inputs are the hub's, its parameter services are off): only writers.
    rclpy's executor gathers every entity of every node it holds at each wait, so a
    thousand such nodes in it cost a thousand nodes' look-ups a wait for nothing.
    """
    return [n for n in nodes if getattr(n, "hub", None) is None]


def run_agents(nodes: list, stopper: spin.Stopper, kind: str) -> None:
    """Spin the agents (and a hub) with one executor until a signal; write their reports."""
    executor = spin.make_executor(kind)
    agents = [n for n in nodes if isinstance(n, AgentNode)]
    process_diagnostics(nodes)  # its timer lives as long as its node
    try:
        for node in executor_nodes(nodes):
            executor.add_node(node)
        if kind == "waitset":
            _wait_loop(executor, stopper, nodes, agents)
        else:
            spin.spin_until(executor, stopper)
    finally:
        until = time.monotonic() + ACK_SECONDS
        for node in agents:  # the last controls reach their readers (plant, recorder)
            node.flush(until)
        for node in agents:
            node.write_report()
        spin.shutdown(executor, nodes)


def _wait_loop(executor, stopper: spin.Stopper, nodes: list, agents: list) -> None:
    """Turn the agents' wait loop; service the executor less once all are configured."""
    sources: list = []
    settled = False

    def done() -> bool:
        # an agent attaches its inputs when its schedule comes: collect the wake sources
        # again until every agent has
        nonlocal settled
        if not settled:
            sources[:] = [src for node in nodes for src in node.wake_sources()]
            if all(a.configured for a in agents):
                settled = True
                loop.defer_service(AGENT_COLD_SECONDS)
                # the schedule and what it configured (a thousand followers' tables and
                # endpoints) leave the collector's generations too, as set-up did
                # (spin.spin_loop): a full collection no longer scans them
                gc.collect()
                gc.freeze()
        return False

    loop = spin.WaitLoop(executor, lambda: sources)
    spin.spin_loop(loop, stopper, done)


def main(args: list[str] | None = None) -> int:
    """Run one follower until SIGINT/SIGTERM; exit status 1 if its parameters are invalid."""
    argv = sys.argv if args is None else args
    if help_requested(argv[1:]):
        print(parameters_help("ros2 run agent_node agent_node", _PARAMETERS,
                              "Follower i: u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)} "
                              "(eq. controller)."))
        return 0
    stopper = spin.init(args)
    node = AgentNode(default_node_name(argv))
    if node.error is not None:
        spin.shutdown(None, [node])
        return 1
    run_agents([node], stopper, node.executor_kind)
    return 0


if __name__ == "__main__":
    sys.exit(main())

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant node: reads the controls, steps :class:`PlantLoop`, writes the next step."""

from __future__ import annotations

import gc
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from lpv_core.errors import LPVError
from lpv_core.jsondata import json_number, write_text_atomic
from lpv_core.model import DeltaSchedule
from lpv_core.scenario import load_scenario
from lpv_core.stats import memory_mb
from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
from lpv_ros import spin
from lpv_ros.cdr import (
    CdrError,
    ClockEncoder,
    ControlBlockDecoder,
    ControlDecoder,
    RhoEncoder,
    StateBlockEncoder,
)
from lpv_ros.diagnostics import PlantStats, hardware_id, plant_status, restarts_known
from lpv_ros.diagnostics_publisher import DiagnosticsPublisher
from lpv_ros.drain import DrainedInputs
from lpv_ros.node_help import help_requested, parameters_help
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import raw_publisher
from lpv_ros.topics import (
    CLOCK,
    CLOCK_QOS,
    DATA_QOS,
    DATA_WRITER_QOS,
    RHO,
    control_topic,
    state_topic,
)

from .clocks import TIMINGS
from .plant_loop import COMPLETE, CONFLICT, Ended, PlantLoop
from .readiness import DISCOVERY_WAIT, ForeignWatch, NetworkGate, write_ready_file

__all__ = ["PlantSim", "TIMINGS", "main"]

_UNCERTAINTY_MODELS = ("nominal", "constant", "random")
#: Seconds between two progress lines while waiting for the network (and while running).
WAIT_LOG_SECONDS = 2.0
#: Controls of one wake from which they are decoded and taken together (numpy pays off).
PLAIN_MIN = 4
PROGRESS_SECONDS = 1.0
WAIT_POLL_SECONDS = 0.05
#: Lockstep: seconds without every control of a step before the step is sent again (an
#: agent that answered it already sends its control again: it may have been lost to a
#: reader that matched late).
REPUBLISH_SECONDS = 1.0
#: Seconds between two looks at the ROS graph for foreign writers on the run's topics
#: (also looked at just before step 0 and at the end).
GRAPH_CHECK_SECONDS = 1.0
_NO_SUBS: list = []  # wake_subscriptions before the run: one list object, never mutated

_NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
_NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)

#: The node's parameters: name, default (its type is the parameter's), description.
PARAMETERS = (
    ("scenario", "paper_example", "scenario name or YAML path"),
    ("timing", "lockstep", "'lockstep' or 'realtime'"),
    ("period", 0.0, "control period h [s]; 0: the scenario's"),
    ("horizon", 0.0, "simulated time [s]; 0: the scenario's"),
    ("uncertainty", "", "Delta(t) model; '': the scenario's, else 'nominal', 'constant' "
                        "or 'random'"),
    ("seed", 0, "seed of the random Delta(t) (used with `uncertainty`)"),
    ("timeout", 5.0, "lockstep: seconds to wait for the controls of a step before ending "
                     "the run with status 'timeout' (step 0: at least what is left of "
                     "start_timeout)"),
    ("start_when_matched", True, "wait until every topic of the graph is matched before "
                                 "step 0"),
    ("expected_readers", [""], "node names that must read every state topic and rho "
                               "besides the agents (e.g. recorder)"),
    ("start_timeout", 0.0, "seconds to wait for the network before ending with status "
                           "'timeout'; 0: no limit"),
    ("discovery_wait", DISCOVERY_WAIT, "seconds from the start in which step 0 waits for a "
                                       "recorder started before the plant to be seen (a "
                                       "node already up is seen at its next announcement); "
                                       "not with start_file; 0: no wait"),
    ("result_file", "", "JSON summary written at the end"),
    ("start_file", "", "step 0 waits until this file exists as well (lpv run writes it once "
                       "the other ends of the plant's topics have matched too); '': no file"),
    ("ready_file", "", "file written (atomically) when the network is ready, just before "
                       "step 0"),
    ("exit_on_done", False, "end the process after the run"),
    ("executor", spin.DEFAULT_EXECUTOR, "'waitset' (per-step inputs in a wait set) or "
                                        "'single' (rclpy's SingleThreadedExecutor)"),
)


def _names(ids) -> str:
    return ", ".join(f"agent_{i}" for i in ids)


class PlantSim(Node):
    """The coupled plant of eq. (all agents dymamic), the leader and N followers.

    Publishes ``rho`` (SchedulingParameter), ``agent_<i>/state`` for i = 0..N
    (AgentState) and ``clock`` (sim time t_k = k h); reads ``agent_<i>/control`` for
    i = 1..N.  Before step 0 it waits until every reader and writer the graph implies is
    matched, by node name (:class:`plant_sim.readiness.NetworkGate`), then writes
    ``ready_file`` if set.  One loop, two clocks (:mod:`plant_sim.clocks`):

    * **lockstep**: publish rho and all states of step k, wait for every follower's u of
      step k, integrate [t_k, t_k + h] with u held (:meth:`CoupledPlant.step`, the
      integrator of the sampled reference), publish step k+1.  A control missing after
      ``timeout`` seconds ends the run with status ``timeout``, naming the agents.
      Step 0 is the network's first round trip and may wait longer, for what is left of
      ``start_timeout`` (if set): a matched endpoint is matched on the plant's side only,
      and the other side's participant may still be working through the plant's
      thousands of endpoints (a control sent before its writer matched the plant's
      reader is lost to it).  Step 0 goes out again every second meanwhile, and each
      follower answers it again (:meth:`agent_node.agent_node.AgentNode.answer_again`).
    * **realtime**: the plant steps on absolute monotonic deadlines t_wall(0) + k h; a
      control of step k is *late* if it has not arrived by the deadline of step k+1; u
      acts from its arrival (:class:`plant_sim.clocks.Realtime`).

    ROS parameters (read-only): see :data:`PARAMETERS` (``--help`` on the command line
    lists them).

    Parameters
    ----------
    node_name : str
        Name of the node.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Notes
    -----
    The run ends with :attr:`status` one of 'done', 'degraded' (realtime: more late
    controls than the scenario's ``simulation.max_late_fraction``), 'diverged' (a
    non-finite state, control or cost, or a state or control beyond the scenario's
    ``max_tracking_error`` / ``max_control``: the plant stops stepping), 'timeout',
    'failed' (a foreign network's writer on the run's topics, :class:`ForeignWatch`:
    before step 0, at a look every :data:`GRAPH_CHECK_SECONDS` or at the end) or
    'interrupted' (:meth:`stop`); then :attr:`result` holds the summary written to
    ``result_file`` and :attr:`done` is True.  :attr:`loop` holds the state and the run
    record (:class:`plant_sim.run_record.RunRecord`).
    """

    def __init__(self, node_name: str = "plant_sim", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        values = {name: self.declare_parameter(
            name, default, ParameterDescriptor(description=text, read_only=True)).value
            for name, default, text in PARAMETERS}
        self.params = values
        self.timing = values["timing"]
        self.executor_kind = values["executor"]
        self.exit_on_done = values["exit_on_done"]
        #: One-line configuration error (the node then does nothing), or None.
        self.error: str | None = None
        #: None while running or waiting; then 'done', 'degraded', 'diverged', 'timeout',
        #: 'failed' (a foreign network) or 'interrupted'.
        self.status: str | None = None
        self.reason: str | None = None
        self.result: dict | None = None
        #: True (and :attr:`done_event` set) once the run has ended and the result is written.
        self.done = False
        self.done_event = threading.Event()
        self.running = False
        self.started = False
        self.events: list[dict] = []
        self._said: set = set()
        self._timer = self._wait_timer = None
        try:
            self._configure(values)
        except LPVError as exc:
            self.error = str(exc)
            self.get_logger().error(f"plant not started: {self.error}")
            return
        self._create_endpoints()
        # /diagnostics at 1 Hz, and once more at the end of the run (_finish)
        self.diagnostics = DiagnosticsPublisher(self, self.diagnostics_statuses)
        self._wait_timer = self.create_timer(WAIT_POLL_SECONDS, self._wait_callback)
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        self._last_wait_log = -math.inf
        self._wait_since = time.monotonic()

    # ------------------------------------------------------------------ set-up
    def _configure(self, v: dict) -> None:
        if self.timing not in TIMINGS:
            raise LPVError(f"parameter timing = {self.timing!r} is not one of "
                           f"{', '.join(TIMINGS)}")
        if self.executor_kind not in spin.EXECUTORS:
            raise LPVError(f"parameter executor = {self.executor_kind!r} is not one of "
                           f"{', '.join(spin.EXECUTORS)}")
        if v["uncertainty"] and v["uncertainty"] not in _UNCERTAINTY_MODELS:
            raise LPVError(f"parameter uncertainty = {v['uncertainty']!r} is not one of "
                           f"{', '.join(_UNCERTAINTY_MODELS)} or '' (the scenario's)")
        if not v["period"] >= 0 or not v["horizon"] >= 0:
            raise LPVError(f"parameters period = {v['period']} and horizon = "
                           f"{v['horizon']} must be >= 0 (0: the scenario's)")
        if not v["timeout"] > 0:
            raise LPVError(f"parameter timeout = {v['timeout']} must be > 0")
        if v["seed"] < 0:
            raise LPVError(f"parameter seed = {v['seed']} must be >= 0")
        if not v["start_timeout"] >= 0:
            raise LPVError(f"parameter start_timeout = {v['start_timeout']} must be >= 0")
        if not 0 <= v["discovery_wait"] <= 60:
            raise LPVError(f"parameter discovery_wait = {v['discovery_wait']} must be in "
                           "[0, 60] s")
        sc = load_scenario(v["scenario"])
        self.sc, self.N, self.n, self.p = sc, sc.N, sc.n, sc.p
        self.h = float(v["period"] or sc.simulation.period)
        self.horizon = float(v["horizon"] or sc.simulation.horizon)
        self.steps = int(round(self.horizon / self.h))
        if self.steps < 1:
            raise LPVError(f"horizon {self.horizon} s is shorter than one period {self.h} s")
        self.timeout, self.start_timeout = v["timeout"], v["start_timeout"]
        self.delta = DeltaSchedule.for_run(sc, v["uncertainty"], v["seed"])
        self.loop = PlantLoop(sc, self.delta, self.timing, self.h, self.steps)
        self.clock = self.loop.clock
        self.record = self.loop.record
        self.rejected = 0
        self.plain_batches = 0
        self.published_steps = 0
        self.republished = 0  # lockstep: steps sent again while waiting for controls
        self._republished_at = 0.0
        #: state j -> its copies sent again (a step is sent again to its missing followers)
        self.republished_states: dict[int, int] = {}
        # the states follower i reads: its own, x_j for j in S^c_i, x_0 if pinned
        reads = [set() for _ in range(sc.N + 1)]
        for i in range(1, sc.N + 1):
            reads[i].add(i)
        for j, i in sc.comm_edges:
            reads[i].add(j)
        for i in sc.pinned:
            reads[i].add(0)
        self._reads = [sorted(r) for r in reads]
        self._wall0 = self._wall_end = self._mono0 = math.nan
        self._next_progress = math.inf

    def _create_endpoints(self) -> None:
        N = self.N
        qos, wqos = profile(DATA_QOS), profile(DATA_WRITER_QOS)
        # The per-step topics go without rclpy's default QoS-event handlers (incompatible
        # QoS / type warnings): each is an extra waitable in every executor wait.
        self._rho_pub = self.create_publisher(SchedulingParameter, RHO, wqos,
                                              event_callbacks=_NO_PUB_EVENTS)
        self._clock_pub = self.create_publisher(Clock, CLOCK, profile(CLOCK_QOS))
        self._state_pubs = [self.create_publisher(AgentState, state_topic(i), wqos,
                                                  event_callbacks=_NO_PUB_EVENTS)
                            for i in range(N + 1)]
        self._inputs = None
        if self.timing == "realtime" or self.executor_kind == "waitset":
            # every control is taken when the plant decides (realtime: at the tick, with
            # its DDS receive time; lockstep: when they wake the plant's wait loop)
            self._inputs = DrainedInputs(self)
            self._control_subs = [None] + [
                self._inputs.subscribe(ControlInput, control_topic(i), qos, i)
                for i in range(1, N + 1)]
        else:
            self._control_subs = [None] + [
                self.create_subscription(
                    ControlInput, control_topic(i),
                    lambda data, i=i: self.control_callback(i, data), qos, raw=True,
                    event_callbacks=_NO_SUB_EVENTS)
                for i in range(1, N + 1)]
        # lockstep: the wait set holds one control subscription, the awaited follower's
        # (Lockstep.awaited); each list is kept, as WaitLoop caches wait sets by identity
        self._wake_one = [None] + [[sub] for sub in self._control_subs[1:]]
        self._last_in = N
        extra = {r for r in self.params["expected_readers"] if r}
        # lpv run (its start file) knows every process it started: no discovery window
        wait = 0.0 if self.params["start_file"] else self.params["discovery_wait"]
        self.gate = NetworkGate(self, self._state_pubs, self._rho_pub, self._control_subs,
                                self.sc, extra, discovery_wait=wait)
        self.foreign = ForeignWatch(self, [self._rho_pub, self._clock_pub, *self._state_pubs],
                                    self._control_subs, Clock)
        # Messages are built in place (lpv_ros.cdr) and sent as bytes straight to each
        # writer (the node outlives its writers, so rclpy's guarded wrapper is not needed).
        self._send_states = [raw_publisher(pub) for pub in self._state_pubs]
        self._send_rho = raw_publisher(self._rho_pub)
        self._send_clock = raw_publisher(self._clock_pub)
        self._states = StateBlockEncoder(range(N + 1), self.n)  # x_0..x_N of a step at once
        self._cdec = ControlDecoder(self.p)
        self._cblock = ControlBlockDecoder(self.p)  # a wake's controls at once
        self._rho_enc = RhoEncoder()
        self._clock_enc = ClockEncoder()
        self.get_logger().info(
            f"scenario {self.sc.name} (hash {self.sc.content_hash()[:12]}): N = {N}, "
            f"{self.timing}, h = {self.h * 1e3:g} ms, {self.steps} steps "
            f"({self.horizon:g} s), Delta model {self.delta.u['model']}, executor "
            f"{self.executor_kind}")

    # ------------------------------------------------------------------ waiting
    def network_gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready).

        Besides the gate's (the plant's side of every topic), the ``start_file`` if set
        and not there yet: the plant sees only its own ends of the topics matched.
        """
        gaps = self.gate.gaps()
        start = self.params["start_file"]
        if start and not os.path.exists(start):
            gaps.append(f"no start file {start} yet")
        return gaps

    def _wait_callback(self) -> None:
        if self.started or self.status is not None:
            return
        gaps = self.network_gaps() if self.params["start_when_matched"] else []
        if not gaps:
            self._start()
            return
        now = time.monotonic()
        shown = "; ".join(gaps[:6]) + (f"; ... ({len(gaps) - 6} more)" if len(gaps) > 6
                                        else "")
        if self.start_timeout and now - self._wait_since > self.start_timeout:
            self._finish("timeout", f"network not ready after {self.start_timeout:g} s: "
                                    f"{shown}")
        elif now - self._last_wait_log >= WAIT_LOG_SECONDS:
            self._last_wait_log = now
            self.get_logger().info(f"waiting for the network: {shown}")

    def _graph_callback(self) -> None:
        """End the run 'failed' on a foreign writer of the run's topics (ForeignWatch)."""
        if self.status is None and self._foreign_found():
            self._finish("failed", self._foreign_reason())

    def _foreign_found(self) -> bool:
        """Look at the graph for foreign writers; record each new one as an event."""
        domain = self.context.get_domain_id()
        for f in self.foreign.check():
            self._event("foreign_publisher", f.topic,
                        f"{f.words()}: another network on ROS_DOMAIN_ID={domain}")
        return bool(self.foreign.found)

    def _shared_words(self) -> str:
        """The control topics of more than one participant, in words (ForeignWatch.shared)."""
        shared, domain = self.foreign.shared(), self.context.get_domain_id()
        return (f"{len(shared)} control topics ({', '.join(shared[:3])}"
                f"{', ...' if len(shared) > 3 else ''}) were written by more than one "
                f"participant under the agents' names: perhaps a foreign network on "
                f"ROS_DOMAIN_ID={domain} (or a restarted agent's old writer)")

    def _foreign_reason(self) -> str:
        """The reason of a run that met a foreign network (docs/faults.md)."""
        found, domain = self.foreign.found, self.context.get_domain_id()
        more = f" and {len(found) - 1} more writers" if len(found) > 1 else ""
        return (f"a foreign network on ROS_DOMAIN_ID={domain}: {found[0].words()}{more}; "
                "its messages would mix with the run's: give each network its own domain "
                "(lpv run without --domain-id and ROS_DOMAIN_ID picks a free one)")

    def _event(self, kind: str, topic: str, detail: str) -> None:
        self.events.append({"kind": kind, "topic": topic, "detail": detail,
                            "wall_time": time.time()})
        self.get_logger().warning(f"{kind} on {topic}: {detail}")

    def _start(self) -> None:
        self.destroy_timer(self._wait_timer)
        self._wait_timer = None
        if self._foreign_found():  # not a step with another network's inputs
            self._finish("failed", self._foreign_reason())
            return
        self.started = self.running = True
        if self.params["ready_file"]:
            try:
                write_ready_file(self.params["ready_file"], self.timing, self.steps)
            except OSError as exc:
                self.get_logger().error(f"could not write ready_file: {exc}")
        self.get_logger().info(f"network ready: starting the {self.timing} run")
        self._wall0 = time.perf_counter()
        self._mono0 = time.monotonic()
        self.clock.start(self._mono0)
        self._next_progress = self._mono0 + PROGRESS_SECONDS
        #: lockstep: how long step 0 may wait for its controls (the start-up budget left)
        self._first_timeout = self.timeout if not self.start_timeout else max(
            self.timeout, self.start_timeout - (self._mono0 - self._wait_since))
        self._publish_step()
        self.loop.settle()
        if not self.clock.realtime:
            self._timer = self.create_timer(min(0.1, self.timeout / 4), self._watchdog_callback)

    # ------------------------------------------------------------------ write
    def _publish_step(self) -> None:
        """Publish the clock, rho and then every state by id of step k (t_k = k h).

        The order is :func:`lpv_ros.topics.publication_rank`'s: an agent is woken by the
        last of its inputs in it and takes the others, already queued, in the same wake
        (lpv_ros.drain); in a chain, follower i can answer while x_{i+1}.. still go out.
        Latencies are measured from the wall time (system clock, as DDS stamps arrivals)
        when the step's first message went out.
        """
        self.record.published(self.loop.k, time.time_ns() * 1e-9)
        self._republished_at = 0.0
        self._send_step()
        self.published_steps += 1

    def _states_read_by(self, followers: list[int]) -> list[int]:
        """The states the ``followers`` read (their own, S^c_i's, x_0 if pinned), sorted."""
        return sorted({j for i in followers for j in self._reads[i]})

    def _send_step(self, states: list[int] | None = None) -> None:
        """Publish clock, rho and the states of step k (identical messages when sent again).

        ``states``: only these (a step sent again to the followers that did not answer
        it: what they read, and their own state, by which each knows to answer again;
        at N = 1000 sending every state again, with every follower answering it again,
        was the traffic that held the late ones back).
        """
        k, rho, rho_dot, X = self.loop.step_message()
        t_ns = round(k * self.h * 1e9)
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

    # ------------------------------------------------------------------ read
    def control_callback(self, i: int, data: bytes, received_ns: int | None = None) -> None:
        """Offer u_i to the loop (lockstep: the open step's; realtime: the newest).

        ``received_ns`` is the DDS receive time (system clock) of a drained message; a
        callback's arrival is now.
        """
        if not self.running:
            return
        try:
            step, ident, u, _ssec, _snsec = self._cdec.decode(data)
        except CdrError as exc:
            self._reject(i, str(exc))
            return
        if ident != i:
            self._reject(i, f"id {ident}")
            return
        arrival = (time.time_ns() if received_ns is None else received_ns) * 1e-9
        try:
            verdict = self.loop.take(i, step, u, arrival)
        except Ended as end:
            self._finish(end.status, end.reason)
            return
        if verdict == COMPLETE:
            self._last_in = i
            self._update()
        elif verdict == CONFLICT and ("conflict", i) not in self._said:
            self._said.add(("conflict", i))
            self._event("conflicting_value", control_topic(i),
                        f"a second, different control for step {step} was refused")

    def _take_controls(self) -> None:
        """Take every queued control: a plain batch at once, else one by one.

        Plain: at least :data:`PLAIN_MIN` controls, all well formed with the ids of their
        topics, all of the open step, each new and within the limits
        (:meth:`PlantLoop.take_plain`); anything else goes through
        :meth:`control_callback` one by one, which judges and reports it.
        """
        batch = self._inputs.take(received=True)
        if len(batch) >= PLAIN_MIN and self.running:
            rec = self._cblock.decode([b[1] for b in batch])
            ids = [b[0] for b in batch]
            if rec is not None and rec["id"].tolist() == ids:
                verdict = self.loop.take_plain(ids, rec["step"], rec["u"],
                                               [b[2] * 1e-9 for b in batch])
                if verdict is not None:
                    self.plain_batches += 1
                    if verdict == COMPLETE:
                        self._last_in = ids[-1]
                        self._update()
                    return
        for i, data, received_ns in batch:
            self.control_callback(i, data, received_ns)

    def _reject(self, i: int, why: str) -> None:
        self.rejected += 1
        self.get_logger().warning(
            f"ignored a control on agent_{i}/control: {why} (expected id {i}, p = {self.p})",
            throttle_duration_sec=WAIT_LOG_SECONDS)

    # ------------------------------------------------------------------ update
    def _update(self) -> None:
        """Integrate the open step, then publish the next one (or finish)."""
        try:
            self.loop.advance()
        except Ended as end:
            self._finish(end.status, end.reason)
            return
        self._publish_step()  # the final state too, for observers
        self.loop.settle()
        end = self.loop.end_of_horizon()
        if end is not None:
            self._finish(end.status, end.reason)

    def deadline(self) -> float:
        """Monotonic time of the next realtime tick (inf when not stepping in realtime)."""
        return self.clock.deadline(self.loop.k) if self.running else math.inf

    def tick(self) -> None:
        """Realtime: close step k at its deadline with the controls that have arrived."""
        if not self.running:
            return
        self._take_controls()
        if not self.running:
            return  # a control beyond the limits ended the run
        for ev in self.loop.close_step():
            self._log_gap(ev)
        if time.monotonic() > self.deadline() + self.h:
            self.loop.overruns += 1
        self._update()
        if self.running and time.monotonic() >= self._next_progress:
            self._next_progress += PROGRESS_SECONDS
            self.get_logger().info(self._progress_line())

    def _log_gap(self, ev) -> None:
        if ev.opened:
            what = ("holding its last u" if self.loop.on_missing == "hold"
                    else "applying u = 0")
            self.get_logger().warning(f"agent_{ev.agent}: no fresh control for "
                                      f"{self.record.gap_steps} steps (since step "
                                      f"{ev.first}): {what}")
        else:
            self.get_logger().info(f"agent_{ev.agent} rejoined at step {ev.step} after "
                                   f"{ev.step - ev.first} steps")

    def _progress_line(self) -> str:
        """Return steps, late controls and latency p99 so far (the result's are exact)."""
        late, frac, p99 = self.record.progress(self.loop.k)
        p99 = f"{p99:.2f} ms" if math.isfinite(p99) else "n/a"
        return (f"progress: step {self.loop.k}/{self.steps}, late {late} "
                f"({100 * frac:.2f} %), latency p99 {p99}")

    def _watchdog_callback(self) -> None:
        """Lockstep: send a step again after REPUBLISH_SECONDS; end the run after timeout."""
        if not self.running:
            return
        if self._inputs is not None:  # controls queued behind the awaited one count
            self._take_controls()
            if not self.running:
                return
        k = self.loop.k
        waited = time.time_ns() * 1e-9 - self.record.pub_wall[k]
        missing = self.clock.missing()
        limit = self._first_timeout if k == 0 else self.timeout
        if waited > self._republished_at + REPUBLISH_SECONDS and waited < limit:
            # a reader that matched its writer late, or a lost sample: send step k again
            # (identical content: agents that have it ignore it, the others complete it)
            self._republished_at = waited
            self.republished += 1
            self.get_logger().warning(
                f"step {k}: no control from {_names(missing)} after {waited:.1f} s: "
                f"publishing step {k} again to them", throttle_duration_sec=2.0)
            self._send_step(self._states_read_by(missing))
        elif waited > limit:
            self.record.time_out(k, missing)
            # when the step it waited for first went out (the timeout counts from it)
            self._timeout_step_wall = float(self.record.pub_wall[k])
            self._finish("timeout", f"step {k}: no control from {_names(missing)} after "
                                    f"{limit:.1f} s")

    # ------------------------------------------------------------------ the end
    def stop(self, status: str = "interrupted") -> None:
        """End the run now (e.g. on Ctrl-C) and write the result; no-op once finished."""
        if self.error is None:
            self._finish(status, "stopped before the end of the horizon")

    def _finish(self, status: str, reason: str | None = None) -> None:
        if self.status is not None:
            return
        self._wall_end = time.perf_counter()
        self._rss_last_step = memory_mb()[0]  # before the summary's temporaries
        if status not in ("failed", "interrupted") and self._foreign_found():
            # a foreign network met since the last look: its inputs may have been stepped on
            reason = self._foreign_reason() + (f"; the plant's own end: {status}: {reason}"
                                               if reason else "")
            status = "failed"
        elif status in ("timeout", "diverged") and self.foreign.shared():
            reason = f"{reason}; {self._shared_words()}"
        self.status, self.reason, self.running = status, reason, False
        for timer in (self._timer, self._wait_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._wait_timer = None
        if reason is not None and status != "interrupted":
            self.get_logger().error(reason)
        self.result = self._summary()
        line = self._final_line(self.result)
        if self.params["result_file"]:
            try:
                path = Path(self.params["result_file"])
                write_text_atomic(path, json.dumps(self.result, indent=1) + "\n")
                line += f"; result in {path}"
            except OSError as exc:
                self.get_logger().error(f"could not write result_file: {exc}")
        self.get_logger().info(line)
        self.diagnostics.publish()  # the run's verdict, before an exit_on_done plant exits
        if self.exit_on_done and status in ("done", "degraded"):
            self._flush_last_step()
        self.done = True
        self.done_event.set()

    def _final_line(self, r: dict) -> str:
        line = (f"run {self.status}: {r['steps']}/{self.steps} steps, t = {r['t_final']:g} "
                f"s, J = {self.loop.J:.6g}, late {r['late_controls']}, "
                f"{r['steps_per_second'] or 0:.0f} steps/s")
        if r["latency_ms_p50"] is not None:
            line += (f", latency p50 {r['latency_ms_p50']:.3f} ms, "
                     f"p99 {r['latency_ms_p99']:.3f} ms")
        return line

    def _flush_last_step(self) -> None:
        """Wait (2 s at most) until every reader acknowledged the last step's messages."""
        until = time.monotonic() + 2.0
        diagnostics = [self.diagnostics.publisher] if self.diagnostics.publisher else []
        for pub in [*self._state_pubs, self._rho_pub, self._clock_pub, *diagnostics]:
            left = until - time.monotonic()
            if left <= 0:
                break
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - best effort at shutdown
                break

    def _summary(self) -> dict:
        loop, k = self.loop, self.loop.k
        wall = self._wall_end - self._wall0 if self.started else 0.0
        return {
            "status": self.status, "reason": self.reason,
            "scenario": self.sc.name, "scenario_hash": self.sc.content_hash(),
            "timing": self.timing, "period": self.h, "horizon": self.horizon,
            "steps": k, "steps_planned": self.steps,
            "uncertainty": self.delta.u["model"], "seed": int(self.delta.u["seed"]),
            "J": json_number(loop.J), "t_final": k * self.h,
            "rel_distance_min": json_number(loop.rd_min),
            "rel_distance_max": json_number(loop.rd_max),
            **self.record.summary(k, self.clock.realtime),
            "overruns": loop.overruns,
            "on_missing_control": loop.on_missing,
            "controls_rejected": self.rejected,
            # wakes whose controls were taken as one plain batch (PlantLoop.take_plain)
            "plain_batches": self.plain_batches,
            "conflicts": loop.conflicts,
            "events": self.events,
            "published_steps": self.published_steps,
            "republished_steps": self.republished,
            # the state topics in those steps sent again (only the missing followers' inputs)
            "republished_states": {str(j): c for j, c in sorted(self.republished_states.items())},
            "wall_seconds": wall,
            "steps_per_second": json_number(k / wall) if wall > 0 else None,
            # simulated seconds per wall second (1 when realtime keeps up)
            "realtime_factor": json_number(k * self.h / wall) if wall > 0 else None,
            "final_state": [[json_number(v) for v in row] for row in loop.X],
            "rss_mb_last_step": json_number(getattr(self, "_rss_last_step", math.nan)),
            # lockstep timeout: wall time (system clock) the step it waited for went out
            "timeout_step_published": json_number(getattr(self, "_timeout_step_wall",
                                                          math.nan)),
        }

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_stats(self) -> PlantStats:
        """The run's figures now, for the status ``plant_sim: loop`` (lpv_ros.diagnostics).

        Reads the loop and its record (late controls and latency by
        :meth:`~plant_sim.run_record.RunRecord.progress`, the steps since the last call
        for the achieved period, jitter and u age); the exact figures once the run ended.
        """
        loop, rec, k = self.loop, self.record, self.loop.k
        k0 = getattr(self, "_diag_k", 0)
        self._diag_k = k
        state = self.status or ("running" if self.running else "waiting")
        late, _frac, p99 = rec.progress(k) if k >= 1 else (0, 0.0, math.nan)
        if self.result is not None:
            late = self.result["late_controls"]
            p99 = self.result["latency_ms_p99"]
        if not hasattr(self, "_diag_fixed"):  # what does not change over the run
            self._diag_fixed = (hardware_id(), restarts_known(), self.sc.content_hash())
        hw, restarts, scenario_hash = self._diag_fixed
        walls = rec.pub_wall[k0:k + 1].tolist()  # the steps published since the last call
        age = int(rec.u_age[k0:k].max()) if self.clock.realtime and k > k0 else 0
        return PlantStats(
            node=self.get_name(), hardware_id=hw, timing=self.timing, state=state,
            step=k, steps=self.steps, period=self.h,
            step_walls=[w for w in walls if w == w], late_controls=late,
            controls=k * self.N, max_late_fraction=loop.max_late_fraction,
            latency_ms_p99=math.nan if p99 is None else p99, u_age_steps_max=age,
            gaps=sum(map(len, rec.gaps.values())) + rec.gaps_unlisted,
            gaps_open=len(rec.in_gap()), overruns=loop.overruns,
            republished=self.republished, J=loop.J, scenario_hash=scenario_hash,
            events=len(self.events), reason=self.reason, restarts=restarts)

    def diagnostics_statuses(self) -> list:
        """The plant's one status for its DiagnosticArray."""
        return [plant_status(self.diagnostics_stats())]

    def destroy_node(self) -> None:
        """Destroy the node and its inputs."""
        if getattr(self, "_inputs", None) is not None:
            self._inputs.destroy()
        super().destroy_node()

    # ------------------------------------------------------------------ WakeSource
    def wake_sources(self) -> list:
        """Return ``[self]``: the plant is the :class:`lpv_ros.spin.WakeSource` of its process."""
        return [self]

    def wake_subscriptions(self) -> list:
        """Return the awaited follower's control subscription (lockstep, waitset), once running."""
        if not self.running or self.clock.realtime or self._inputs is None:
            return _NO_SUBS
        return self._wake_one[self.clock.awaited(self._last_in)]

    def wake_timeout(self) -> float:
        """Return inf: the plant needs no call without data (its watchdog is a timer)."""
        return math.inf

    def on_wake(self, ready: set[int] | None) -> None:
        """Take every queued control (the awaited one woke the loop, or it polls)."""
        if self.running and not self.clock.realtime and self._inputs is not None:
            self._take_controls()  # all: the wait set holds one


def run(node: PlantSim, executor, stopper: spin.Stopper) -> None:
    """Drive the plant: realtime ticks on absolute deadlines, events in between.

    Under the ``waitset`` executor a :class:`lpv_ros.spin.WaitLoop` waits: in lockstep
    the controls wake it (the plant is its :class:`~lpv_ros.spin.WakeSource`), in
    realtime it sleeps to the next tick; timers and the rest run on its executor.
    """
    gc.collect()
    gc.freeze()  # as lpv_ros.spin.spin_until: set-up objects leave the collector's view
    ctx = executor.context
    loop = spin.WaitLoop(executor, node.wake_sources) if node.executor_kind == "waitset" \
        else None
    while ctx.ok() and not stopper.stopped and not (node.exit_on_done and node.done):
        now = time.monotonic()
        due = node.deadline()
        if now >= due:
            node.tick()
            continue
        if loop is not None:
            loop.turn(until=due)  # lockstep: the controls wake it; realtime: sleeps to due
        else:
            executor.spin_once(timeout_sec=min(spin.SPIN_TIMEOUT, due - now))
    if stopper.stopped:
        node.stop("interrupted")


def usage() -> str:
    """Return the node's parameters, one per line (``... plant_sim --help``)."""
    return parameters_help("ros2 run plant_sim plant_sim", PARAMETERS,
                           "The coupled plant of the network (eq. all agents dymamic).")


def main(args: list[str] | None = None) -> int:
    """Run the plant; with ``exit_on_done`` return 0 if the run is 'done', else 1.

    SIGINT and SIGTERM end the run with status 'interrupted' and still write the result;
    the context is shut down only afterwards, so the last log lines reach /rosout.
    """
    argv = sys.argv[1:] if args is None else args
    if help_requested(argv):
        print(usage())
        return 0
    stopper = spin.init(args)
    node = PlantSim()
    if node.error is not None:
        spin.shutdown(None, [node])
        return 1
    spin.run_node(stopper, node, lambda executor, st: run(node, executor, st))
    if node.exit_on_done or node.status in ("timeout", "diverged", "degraded", "failed"):
        return 0 if node.status == "done" else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant node: N+1 coupled LPV agents, stepped with the core's ZOH RK4 integrator."""

from __future__ import annotations

import gc
import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from lpv_core.errors import LPVError
from lpv_core.jsondata import json_number
from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import load_scenario
from lpv_core.stats import RunningQuantiles, memory_mb
from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
from lpv_ros import spin
from lpv_ros.cdr import CdrError, ClockEncoder, ControlDecoder, RhoEncoder, StateEncoder
from lpv_ros.drain import DrainedInputs
from lpv_ros.qos import profile
from lpv_ros.topics import (
    CLOCK,
    CLOCK_QOS,
    DATA_QOS,
    DATA_WRITER_QOS,
    RHO,
    agent_node_name,
    control_topic,
    readers_by_agent,
    state_topic,
)

__all__ = ["PlantSim", "TIMINGS", "main"]

#: The two ways the plant advances time.
TIMINGS = ("lockstep", "realtime")
_UNCERTAINTY_MODELS = ("nominal", "constant", "random")
#: Seconds between two progress lines while waiting for the network (and while running).
WAIT_LOG_SECONDS = 2.0
PROGRESS_SECONDS = 1.0
WAIT_POLL_SECONDS = 0.05
#: Lockstep: seconds without every control of a step before the step is sent again (an
#: agent that answered it already sends its control again: it may have been lost to a
#: reader that matched late).
REPUBLISH_SECONDS = 1.0
#: Steps with late controls listed one by one in the result (the first ones); the rest
#: are counted per agent and per minute only, so a long degraded run stays small.
MAX_STEP_RECORDS = 20000
#: Seconds between two looks at the ROS graph for extra publishers of a control topic.
GRAPH_CHECK_SECONDS = 1.0
_NO_SUBS: list = []  # wake_subscriptions before the run: one list object, never mutated
#: Gaps listed per follower in the result (the first ones; later ones are counted in
#: ``gaps_unlisted``), so a follower that flaps for hours cannot grow the plant's memory.
MAX_GAP_RECORDS = 1000

_NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
_NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)


def _names(ids) -> str:
    return ", ".join(f"agent_{i}" for i in ids)


class PlantSim(Node):
    """The coupled plant of eq. (all agents dymamic), the leader and N followers.

    Publishes ``rho`` (SchedulingParameter), ``agent_<i>/state`` for i = 0..N
    (AgentState) and ``clock`` (sim time t_k = k h); reads ``agent_<i>/control`` for
    i = 1..N.  Before step 0 it waits until every reader the graph implies is subscribed,
    *by node name*: agent_i on its own state, on x_j for j in S^c_i, on x_0 if pinned and
    on rho, and every node of ``expected_readers`` (e.g. the recorder) on every state
    topic and rho; and until each control topic has agent_i as a writer.  Another reader
    (a hand-started recorder) never stands in for a missing agent.

    * **lockstep**: publish rho and all states of step k, wait for every follower's u of
      step k, integrate [t_k, t_k + h] with u held (:meth:`CoupledPlant.step`, the
      integrator of the sampled reference), publish step k+1.  A control missing after
      ``timeout`` seconds ends the run with status ``timeout``, naming the agents.
    * **realtime**: the plant steps on absolute monotonic deadlines t_wall(0) + k h (no
      drift; a late tick is caught up at once and counted as an overrun).  A control of
      step k counts as *late* if it has not arrived by the deadline of step k+1.  The
      inputs act as a real actuator's would: u_i of step k takes effect when it arrives,
      modelled with one split of [t_k, t_k + h] at the step's median arrival delay (the
      previous u before it); a late u_i is held from the previous step and applied from
      the split of the step in which it arrives.

    ROS parameters (read-only after start): ``scenario`` (str, 'paper_example'),
    ``timing`` ('lockstep' | 'realtime'), ``period`` (float, 0: the scenario's),
    ``horizon`` (float, 0: the scenario's), ``uncertainty`` ('': the scenario's model, or
    'nominal' | 'constant' | 'random'), ``seed`` (int, the random model's seed; used
    when ``uncertainty`` is set), ``timeout`` (float, 5.0 s), ``start_when_matched``
    (bool, True), ``expected_readers`` (str[], ['']: node names that must read every
    state topic and rho besides the agents, e.g. 'recorder'), ``start_timeout`` (float,
    0: wait for the network without limit), ``result_file`` (str, '': none),
    ``exit_on_done`` (bool, False), ``executor`` ('events' | 'single').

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
    ``max_tracking_error`` / ``max_control``: the plant stops stepping), 'timeout' or
    'interrupted' (:meth:`stop`); then :attr:`result` holds the summary written to
    ``result_file`` and :attr:`done` is True.  Per step, :attr:`arrived` (steps x N,
    bool) says which controls arrived in time and :attr:`latency_ms` (steps x N) holds
    their sensing-to-actuation latency (wall time of arrival minus wall time the states
    of that step were published; NaN if none).
    """

    def __init__(self, node_name: str = "plant_sim", **kwargs) -> None:
        super().__init__(node_name, **kwargs)

        def declare(name, default, text):
            descriptor = ParameterDescriptor(description=text, read_only=True)
            return self.declare_parameter(name, default, descriptor).value

        self.scenario_name = declare("scenario", "paper_example", "scenario name or YAML path")
        self.timing = declare("timing", "lockstep", "'lockstep' or 'realtime'")
        period = declare("period", 0.0, "control period h [s]; 0: the scenario's")
        horizon = declare("horizon", 0.0, "simulated time [s]; 0: the scenario's")
        uncertainty = declare("uncertainty", "", "Delta(t) model; '': the scenario's, "
                              "else 'nominal', 'constant' or 'random'")
        seed = declare("seed", 0, "seed of the random Delta(t) (used with `uncertainty`)")
        self.timeout = declare("timeout", 5.0, "lockstep: seconds to wait for the controls "
                               "of a step before ending the run with status 'timeout'")
        self.start_when_matched = declare("start_when_matched", True, "wait until every "
                                          "topic of the graph is matched before step 0")
        self.expected_readers = [r for r in declare(
            "expected_readers", [""], "node names that must read every state topic and "
            "rho besides the agents (e.g. recorder)") if r]
        self.start_timeout = declare("start_timeout", 0.0, "seconds to wait for the network "
                                     "before ending with status 'timeout'; 0: no limit")
        self.result_file = declare("result_file", "", "JSON summary written at the end")
        self.exit_on_done = declare("exit_on_done", False, "end the process after the run")
        self.executor_kind = declare("executor", spin.DEFAULT_EXECUTOR,
                                     "'waitset' (per-step inputs in a wait set), "
                                     "'events' (C++ EventsExecutor) or 'single'")

        #: One-line configuration error (the node then does nothing), or None.
        self.error: str | None = None
        #: None while running or waiting; then 'done', 'degraded', 'diverged', 'timeout'
        #: or 'interrupted'.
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
        try:
            self._configure(period, horizon, uncertainty, seed)
        except LPVError as exc:
            self.error = str(exc)
            self.get_logger().error(f"plant not started: {self.error}")
            return
        self._create_endpoints()
        self._wait_timer = self.create_timer(WAIT_POLL_SECONDS, self._wait_callback)
        self._graph_timer = self.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback)
        self._timer = None
        self._last_wait_log = -math.inf
        self._wait_since = time.monotonic()

    # ------------------------------------------------------------------ set-up
    def _configure(self, period: float, horizon: float, uncertainty: str, seed: int) -> None:
        if self.timing not in TIMINGS:
            raise LPVError(f"parameter timing = {self.timing!r} is not one of "
                           f"{', '.join(TIMINGS)}")
        if self.executor_kind not in spin.EXECUTORS:
            raise LPVError(f"parameter executor = {self.executor_kind!r} is not one of "
                           f"{', '.join(spin.EXECUTORS)}")
        if uncertainty and uncertainty not in _UNCERTAINTY_MODELS:
            raise LPVError(f"parameter uncertainty = {uncertainty!r} is not one of "
                           f"{', '.join(_UNCERTAINTY_MODELS)} or '' (the scenario's)")
        if not period >= 0 or not horizon >= 0:
            raise LPVError(f"parameters period = {period} and horizon = {horizon} must be "
                           ">= 0 (0: the scenario's)")
        if not self.timeout > 0:
            raise LPVError(f"parameter timeout = {self.timeout} must be > 0")
        if seed < 0:
            raise LPVError(f"parameter seed = {seed} must be >= 0")
        if not self.start_timeout >= 0:
            raise LPVError(f"parameter start_timeout = {self.start_timeout} must be >= 0")
        sc = load_scenario(self.scenario_name)
        self.sc = sc
        self.N, self.n, self.p = sc.N, sc.n, sc.p
        self.h = float(period or sc.simulation.period)
        self.horizon = float(horizon or sc.simulation.horizon)
        self.steps = int(round(self.horizon / self.h))
        if self.steps < 1:
            raise LPVError(f"horizon {self.horizon} s is shorter than one period {self.h} s")
        sim = sc.simulation
        self.headway = float(sim.headway)
        self.max_error = float(sim.max_tracking_error)
        self.max_control = float(sim.max_control)
        self.max_late_fraction = float(sim.max_late_fraction)
        self.on_missing = sim.on_missing_control
        self.gap_steps = int(sim.gap_steps)
        self.delta = DeltaSchedule.for_run(sc, uncertainty, seed)
        self.plant = CoupledPlant(sc, self.delta)
        # Readers (node names) each state topic must have: agent i reads x_i, follower i
        # reads x_j for j in S^c_i, the pinned followers read x_0; everyone reads rho.
        readers: list[set[str]] = [{agent_node_name(i) for i in sc.pinned}]
        readers += [{agent_node_name(i)} for i in range(1, sc.N + 1)]
        for j, i in sc.comm_edges:
            readers[j].add(agent_node_name(i))
        extra = set(self.expected_readers)
        self.readers_needed = [r | extra for r in readers]
        self.rho_readers_needed = {agent_node_name(i) for i in range(1, sc.N + 1)} | extra
        # Run state.
        N, steps = sc.N, self.steps
        self.k = 0
        self.X = np.array(sc.x0, dtype=float)
        self.U = np.zeros((N + 1, sc.p))          # latest u of every agent
        self.U_applied = np.zeros((N + 1, sc.p))  # u in effect at the start of the step
        self.J = 0.0
        self._got = np.zeros(N + 1, dtype=bool)
        self._n_got = 0
        self._latest_step = np.full(N + 1, -1, dtype=np.int64)
        #: realtime: age (steps) of the u applied to each follower at each step
        # Per-step records for the whole horizon, written at once (np.full touches every
        # page): the plant's memory is set at start-up and does not grow while it runs.
        self.u_age = np.full((steps, N), 0, dtype=np.int32)
        self._in_gap = np.zeros(N + 1, dtype=bool)
        #: realtime: per follower, the gaps [first step, last step] without a fresh u
        self.gaps: dict[int, list[list[int]]] = {}
        self._gap_open: dict[int, list[int]] = {}  # the open gap of each follower in one
        self.gaps_unlisted = 0  # gaps beyond MAX_GAP_RECORDS of a follower (counted)
        self.arrived = np.full((steps, N), False)
        self.latency_ms = np.full((steps, N), np.nan)
        self.missed = np.full((steps, N), False)
        self._pub_wall = np.full(steps + 1, np.nan)
        self.rejected = 0
        self.conflicts = 0
        self.overruns = 0
        self.published_steps = 0
        self.republished = 0  # lockstep: steps sent again while waiting for controls
        self._republished_at = 0.0
        self._rd_min, self._rd_max = math.inf, -math.inf
        self._wall0 = math.nan
        self._wall_end = math.nan
        self._next_progress = math.inf
        self._progress_k = 0  # steps counted by the progress line so far
        self._progress_late = 0
        self._progress_latency = RunningQuantiles()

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
        if self.timing == "realtime" or self.executor_kind == "waitset":
            # realtime: no wake per control; every control is taken at the tick, with its
            # DDS receive time (lpv_ros.drain); lockstep with the wait set: the controls
            # wake the plant's wait loop (wake_subscriptions) and are taken then
            self._inputs = DrainedInputs(self, self.get_name() + "_in")
            self._control_subs = [None] + [
                self._inputs.subscribe(ControlInput, control_topic(i), qos, i)
                for i in range(1, N + 1)]
            self._wake_subs = self._control_subs[1:]
        else:
            self._inputs = None
            self._control_subs = [None] + [
                self.create_subscription(
                    ControlInput, control_topic(i),
                    lambda data, i=i: self.control_callback(i, data), qos, raw=True,
                    event_callbacks=_NO_SUB_EVENTS)
                for i in range(1, N + 1)]
        # Messages are built in place (lpv_ros.cdr) and sent as bytes.
        self._state_enc = [StateEncoder(i, self.n) for i in range(N + 1)]
        self._cdec = ControlDecoder(self.p)
        self._rho_enc = RhoEncoder()
        self._clock_enc = ClockEncoder()
        self.get_logger().info(
            f"scenario {self.sc.name} (hash {self.sc.content_hash()[:12]}): N = {N}, "
            f"{self.timing}, h = {self.h * 1e3:g} ms, {self.steps} steps "
            f"({self.horizon:g} s), Delta model {self.delta.u['model']}, executor "
            f"{self.executor_kind}")

    # ------------------------------------------------------------------ waiting
    def _readers(self, pub) -> set[str]:
        """Agent (and other) node names reading ``pub``'s topic, if all are matched.

        A reader counts by its node name (a hub node ``agents_<lo>_<hi>`` for its agents);
        and only once this writer has matched as many subscriptions as the ROS graph shows
        (discovered is not yet matched: a message published then would be lost to it).
        """
        ns = self.get_namespace()
        infos = [i for i in self.get_subscriptions_info_by_topic(pub.topic_name)
                 if i.node_namespace == ns]
        if pub.get_subscription_count() < len(infos):
            return set()
        return {name for i in infos for name in readers_by_agent(i.node_name)}

    def network_gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready)."""
        gaps = []
        for i, (pub, need) in enumerate(zip(self._state_pubs, self.readers_needed)):
            missing = need - self._readers(pub)
            if missing:
                gaps.append(f"agent_{i}/state lacks {', '.join(sorted(missing))}")
        missing = self.rho_readers_needed - self._readers(self._rho_pub)
        if missing:
            gaps.append(f"rho lacks {len(missing)} readers ({', '.join(sorted(missing)[:4])}"
                        f"{', ...' if len(missing) > 4 else ''})")
        ns = self.get_namespace()
        silent = [i for i in range(1, self.N + 1)
                  if self._control_subs[i].get_publisher_count() < 1
                  or agent_node_name(i) not in {
                      w.node_name for w in self.get_publishers_info_by_topic(
                          self._control_subs[i].topic_name) if w.node_namespace == ns}]
        if silent:
            gaps.append(f"no control writer from {_names(silent)}")
        return gaps

    def _wait_callback(self) -> None:
        if self.started or self.status is not None:
            return
        gaps = self.network_gaps() if self.start_when_matched else []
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
        """Report (once per topic) a control topic with more than one publisher."""
        for sub in self._control_subs[1:]:
            if sub.get_publisher_count() > 1 and sub.topic_name not in self._said:
                self._said.add(sub.topic_name)
                infos = self.get_publishers_info_by_topic(sub.topic_name)
                names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
                detail = (f"{len(infos)} publishers ({', '.join(names)}): a second value for "
                          "a step is refused")
                self.events.append({"kind": "multiple_publishers", "topic": sub.topic_name,
                                    "detail": detail, "wall_time": time.time()})
                self.get_logger().warning(f"multiple_publishers on {sub.topic_name}: {detail}")

    def _start(self) -> None:
        self.destroy_timer(self._wait_timer)
        self._wait_timer = None
        self.started = self.running = True
        self.get_logger().info(f"network ready: starting the {self.timing} run")
        self._wall0 = time.perf_counter()
        self._mono0 = time.monotonic()
        self._next_progress = self._mono0 + PROGRESS_SECONDS
        self._record_distances(self.X)
        self._publish_step(0)
        if self.timing == "lockstep":
            self._timer = self.create_timer(min(0.1, self.timeout / 4), self._watchdog_callback)

    # ------------------------------------------------------------------ per step
    def _publish_step(self, k: int) -> None:
        """Publish the clock, rho and then every state by id of step k (t_k = k h).

        The order is :func:`lpv_ros.topics.publication_rank`'s: an agent is woken by the
        last of its inputs in it and takes the others, already queued, in the same wake
        (lpv_ros.drain); in a chain, follower i can answer while x_{i+1}.. still go out.
        Latencies are measured from the wall time (system clock, as DDS stamps arrivals)
        when the step's first message went out.
        """
        if k < self._pub_wall.size:
            self._pub_wall[k] = time.time_ns() * 1e-9
        self._republished_at = 0.0
        self._send_step(k)
        self.published_steps += 1

    def _send_step(self, k: int) -> None:
        """Publish clock, states and rho of step k (identical messages when sent again)."""
        t = k * self.h
        t_ns = round(t * 1e9)
        sec, nsec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        self._clock_pub.publish(self._clock_enc.encode(sec, nsec))
        self._rho_pub.publish(self._rho_enc.encode(k, sec, nsec, float(self.sc.rho.value(t)),
                                                   float(self.sc.rho.derivative(t))))
        X = self.X  # the states by id: lpv_ros.topics.publication_rank
        for pub, enc, x in zip(self._state_pubs, self._state_enc, X):
            pub.publish(enc.encode(k, sec, nsec, x))

    def control_callback(self, i: int, data: bytes, received_ns: int | None = None) -> None:
        """Take u_i of a step (lockstep: the current one; realtime: the newest).

        ``received_ns`` is the DDS receive time (system clock) of a drained message;
        a callback's arrival is now.
        """
        if not self.running:
            return
        try:
            step, ident, u, _ssec, _snsec = self._cdec.decode(data)
        except CdrError as exc:
            ident, step, u = -1, -1, None
            why = str(exc)
        else:
            why = None if ident == i else f"id {ident}"
        if why is not None:
            self.rejected += 1
            self.get_logger().warning(
                f"ignored a control on agent_{i}/control: {why} (expected id {i}, "
                f"p = {self.p})", throttle_duration_sec=WAIT_LOG_SECONDS)
            return
        arrival = (time.time_ns() if received_ns is None else received_ns) * 1e-9
        k = self.k
        if self.timing == "lockstep":
            if step != k:
                return  # stale (or not yet published)
            if self._got[i]:
                if not np.array_equal(self.U[i], u):
                    self._conflict(i, step)
                return
        elif step > k or step < self._latest_step[i]:
            return  # not a step published yet, or older than what the agent sent before
        elif step == self._latest_step[i]:
            if not np.array_equal(self.U[i], u):
                self._conflict(i, step)
            return
        finite = all(map(math.isfinite, u))
        if not finite or max(map(abs, u)) > self.max_control:
            self._finish("diverged", f"step {step}: control of agent_{i} is "
                                     f"{'not finite' if not finite else 'beyond'}"
                                     f" max_control = {self.max_control:g} ({list(u)}): "
                                     "refusing to step")
            return
        self.U[i] = u
        self.latency_ms[step, i - 1] = (arrival - self._pub_wall[step]) * 1e3
        if self.timing == "realtime":
            self._latest_step[i] = step
            self.arrived[step, i - 1] = step == k
            return
        self.arrived[k, i - 1] = True
        self._got[i] = True
        self._n_got += 1
        if self._n_got == self.N:
            self._got[:] = False
            self._n_got = 0
            self._advance()

    def _conflict(self, i: int, step: int) -> None:
        self.conflicts += 1
        topic = control_topic(i)
        if ("conflict", topic) not in self._said:
            self._said.add(("conflict", topic))
            detail = f"a second, different control for step {step} was refused"
            self.events.append({"kind": "conflicting_value", "topic": topic,
                                "detail": detail, "wall_time": time.time()})
            self.get_logger().warning(f"conflicting_value on {topic}: {detail}")

    def _watchdog_callback(self) -> None:
        if not self.running:
            return
        k = self.k
        waited = time.time_ns() * 1e-9 - self._pub_wall[k]
        if waited > self._republished_at + REPUBLISH_SECONDS and waited < self.timeout:
            # a reader that matched its writer late, or a lost sample: send step k again
            # (identical content: agents that have it ignore it, the others complete it)
            self._republished_at = waited
            self.republished += 1
            self.get_logger().warning(
                f"step {k}: no control from "
                f"{_names([i for i in range(1, self.N + 1) if not self._got[i]])} after "
                f"{waited:.1f} s: publishing step {k} again", throttle_duration_sec=2.0)
            self._send_step(k)
            return
        if waited > self.timeout:
            missing = [i for i in range(1, self.N + 1) if not self._got[i]]
            self.missed[k, [i - 1 for i in missing]] = True
            # when the step it waited for first went out (the timeout counts from it)
            self._timeout_step_wall = float(self._pub_wall[k])
            self._finish("timeout", f"step {k}: no control from {_names(missing)} after "
                                    f"{self.timeout:.1f} s")

    def destroy_node(self) -> None:
        """Destroy the node and its inputs node."""
        if getattr(self, "_inputs", None) is not None:
            self._inputs.destroy()
        super().destroy_node()

    # lpv_ros.spin.WakeSource (lockstep under the waitset executor)
    def wake_sources(self) -> list:
        """Return ``[self]``: the plant is the :class:`lpv_ros.spin.WakeSource` of its process."""
        return [self]

    def wake_subscriptions(self) -> list:
        """Return the control subscriptions (lockstep, waitset), once the run has started."""
        if not self.running or self.timing != "lockstep" or self._inputs is None:
            return _NO_SUBS
        return self._wake_subs  # the same list every call (WaitLoop caches by it)

    def wake_timeout(self) -> float:
        """Return inf: the plant needs no call without data (its watchdog is a timer)."""
        return math.inf

    def on_wake(self, ready: set[int] | None) -> None:
        """Take the controls that woke the loop (all of them when polled)."""
        if self.running and self.timing == "lockstep" and self._inputs is not None:
            self._inputs.drain(self.control_callback, ready)

    def deadline(self) -> float:
        """Monotonic time of the next realtime tick (inf when not stepping in realtime)."""
        if not (self.running and self.timing == "realtime"):
            return math.inf
        return self._mono0 + (self.k + 1) * self.h

    def tick(self) -> None:
        """Realtime: close step k at its deadline with the controls that have arrived."""
        if not self.running:
            return
        k = self.k
        self._inputs.drain(self.control_callback)
        if not self.running:
            return  # a control beyond the limits ended the run
        self.missed[k] = ~self.arrived[k]
        if time.monotonic() > self.deadline() + self.h:
            self.overruns += 1
        self._account_ages(k)
        self._advance()
        if self.running and time.monotonic() >= self._next_progress:
            self._next_progress += PROGRESS_SECONDS
            self.get_logger().info(self._progress_line())

    def _account_ages(self, k: int) -> None:
        """Realtime: how old each follower's u is at step k; open and close its gaps.

        A follower without a fresh u for ``simulation.gap_steps`` steps (a dead process, a
        cut link) is logged once when the gap opens and once when it rejoins; meanwhile
        its last u is held (``simulation.on_missing_control: hold``, the default) or set to
        zero (``zero``).
        """
        latest = self._latest_step[1:]
        age = np.where(latest >= 0, k - latest, k + 1)
        self.u_age[k] = age
        stale = age >= self.gap_steps
        for i in np.nonzero(stale != self._in_gap[1:])[0] + 1:
            i = int(i)
            if stale[i - 1]:
                first = k - self.gap_steps + 1
                gap = self._gap_open[i] = [max(first, 0), k]
                listed = self.gaps.setdefault(i, [])
                if len(listed) < MAX_GAP_RECORDS:  # a flapping agent: count the rest
                    listed.append(gap)
                else:
                    self.gaps_unlisted += 1
                what = "holding its last u" if self.on_missing == "hold" else "applying u = 0"
                self.get_logger().warning(f"agent_{i}: no fresh control for "
                                          f"{self.gap_steps} steps (since step "
                                          f"{max(first, 0)}): {what}")
            else:
                gap = self._gap_open[i]
                self.get_logger().info(f"agent_{i} rejoined at step {k} after "
                                       f"{k - gap[0]} steps")
            self._in_gap[i] = stale[i - 1]
        for i in np.nonzero(self._in_gap)[0]:
            self._gap_open[int(i)][1] = k
            if self.on_missing == "zero":
                self.U[i] = 0.0

    def _progress_line(self) -> str:
        """Return the progress line: steps, late controls and latency p99 so far.

        It costs O(steps since the last line): those are added to running counts (late
        controls, a log-bin latency histogram, :class:`lpv_core.stats.RunningQuantiles`,
        p99 within 0.6 %), so a line costs the same at minute ten of a soak as at second
        one; the result's figures are exact (computed once from the full record).
        """
        k = max(self.k, 1)
        k0 = self._progress_k
        self._progress_late += int(self.missed[k0:k].sum())
        self._progress_latency.add(self.latency_ms[k0:k])
        self._progress_k = k
        late = self._progress_late
        p99 = self._progress_latency.quantile(0.99)
        p99 = f"{p99:.2f} ms" if math.isfinite(p99) else "n/a"
        return (f"progress: step {self.k}/{self.steps}, late {late} "
                f"({100 * late / (k * self.N):.2f} %), latency p99 {p99}")

    def _advance(self) -> None:
        """Integrate [t_k, t_k + h], then publish step k+1 (or finish)."""
        k = self.k
        t = k * self.h
        if self.timing == "realtime":
            # u of step k acts from its arrival: split at the step's median delay
            lat = self.latency_ms[k][self.arrived[k]]
            d = min(max(float(np.median(lat)) * 1e-3, 0.0), self.h) if lat.size else 0.0
            dJ = 0.0
            X = self.X
            if d > 0:
                X, dJ = self.plant.step(t, X, self.U_applied, d)
            if d < self.h:
                X, dJ2 = self.plant.step(t + d, X, self.U, self.h - d)
                dJ += dJ2
            self.U_applied[:] = self.U
        else:
            X, dJ = self.plant.step(t, self.X, self.U, self.h)
        if not (np.isfinite(X).all() and math.isfinite(dJ)):
            self._finish("diverged", f"step {k}: the state is not finite after integrating "
                                     "[t_k, t_k + h]: refusing to go on")
            return
        err = float(np.abs(X[1:] - X[0]).max()) if self.N else 0.0
        if err > self.max_error:
            self.X, self.J, self.k = X, self.J + dJ, k + 1
            self._finish("diverged", f"step {k + 1}: tracking error max_i |x_i - x_0| = "
                                     f"{err:.4g} beyond max_tracking_error = "
                                     f"{self.max_error:g}: the plant stops")
            return
        self.X, self.J, self.k = X, self.J + dJ, k + 1
        self._record_distances(X)
        self._publish_step(self.k)  # the final state too, for observers
        if self.k >= self.steps:
            late = int(self.missed.sum())
            frac = late / max(1, self.steps * self.N)
            if self.timing == "realtime" and frac > self.max_late_fraction:
                self._finish("degraded", f"{late} of {self.steps * self.N} controls late "
                                         f"({100 * frac:.3f} % > max_late_fraction "
                                         f"{100 * self.max_late_fraction:g} %)")
            else:
                self._finish("done")

    def _record_distances(self, X: np.ndarray) -> None:
        pos = X[:, 0]
        rd = pos[1:] - pos[:-1]
        lo, hi = rd.min() + self.headway, rd.max() + self.headway
        if lo < self._rd_min:
            self._rd_min = float(lo)
        if hi > self._rd_max:
            self._rd_max = float(hi)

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
        self.status, self.reason, self.running = status, reason, False
        for timer in (self._timer, self._wait_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._wait_timer = None
        if reason is not None and status != "interrupted":
            self.get_logger().error(reason)
        self.result = self._summary()
        r = self.result
        line = (f"run {status}: {r['steps']}/{self.steps} steps, t = {r['t_final']:g} s, "
                f"J = {self.J:.6g}, late {r['late_controls']}, "
                f"{r['steps_per_second'] or 0:.0f} steps/s")
        if r["latency_ms_p50"] is not None:
            line += (f", latency p50 {r['latency_ms_p50']:.3f} ms, "
                     f"p99 {r['latency_ms_p99']:.3f} ms")
        if self.result_file:
            try:
                path = Path(self.result_file)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(r, indent=1) + "\n")
                line += f"; result in {path}"
            except OSError as exc:
                self.get_logger().error(f"could not write result_file {self.result_file}: "
                                        f"{exc}")
        self.get_logger().info(line)
        if self.exit_on_done and status in ("done", "degraded"):
            # the last step's messages must reach every reader (agents, a recorder) before
            # the process goes: reliable writers report when all readers acknowledged
            until = time.monotonic() + 2.0
            for pub in [*self._state_pubs, self._rho_pub, self._clock_pub]:
                left = until - time.monotonic()
                if left <= 0:
                    break
                try:
                    pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
                except Exception:  # noqa: BLE001 - best effort at shutdown
                    break
        self.done = True
        self.done_event.set()

    def _windows(self, steps_done: int, seconds: float = 60.0) -> list[dict]:
        """Late controls and latency percentiles per window of ``seconds`` (a soak's minutes)."""
        w = max(1, int(round(seconds / self.h)))
        out = []
        for a in range(0, steps_done, w):
            b = min(steps_done, a + w)
            lat = self.latency_ms[a:b]
            lat = lat[np.isfinite(lat)]
            late = int(self.missed[a:b].sum())
            p50, p99 = np.percentile(lat, [50, 99]) if lat.size else (math.nan, math.nan)
            out.append({"t0": a * self.h, "t1": b * self.h, "late_controls": late,
                        "late_fraction": late / max(1, (b - a) * self.N),
                        "latency_ms_p50": json_number(p50),
                        "latency_ms_p99": json_number(p99)})
        return out

    def _summary(self) -> dict:
        steps_done = self.k
        wall = self._wall_end - self._wall0 if self.started else 0.0
        lat = self.latency_ms[np.isfinite(self.latency_ms)]
        p50, p99, pmax = (np.percentile(lat, [50, 99, 100]) if lat.size
                          else (math.nan, math.nan, math.nan))
        per_agent = self.missed.sum(axis=0)
        late = int(per_agent.sum())
        # the step being closed (or waited for, on a timeout) is step steps_done
        late_steps = np.nonzero(self.missed[:steps_done + 1].any(axis=1))[0]
        missed_by_step = {str(k): [int(i) + 1 for i in np.nonzero(self.missed[k])[0]]
                          for k in late_steps[:MAX_STEP_RECORDS]}
        return {
            "status": self.status,
            "reason": self.reason,
            "scenario": self.sc.name,
            "scenario_hash": self.sc.content_hash(),
            "timing": self.timing,
            "period": self.h,
            "horizon": self.horizon,
            "steps": steps_done,
            "steps_planned": self.steps,
            "uncertainty": self.delta.u["model"],
            "seed": int(self.delta.u["seed"]),
            "J": json_number(self.J),
            "t_final": steps_done * self.h,
            "rel_distance_min": json_number(self._rd_min),
            "rel_distance_max": json_number(self._rd_max),
            "late_controls": late,
            "late_fraction": late / max(1, steps_done * self.N),
            "missed_steps": late,
            "missed_per_agent": {str(i + 1): int(c) for i, c in enumerate(per_agent)},
            "missed_by_step": missed_by_step,
            # steps with a late control beyond the first MAX_STEP_RECORDS are counted in
            # missed_per_agent and windows, not listed
            "missed_by_step_truncated": bool(late_steps.size > MAX_STEP_RECORDS),
            "overruns": self.overruns,
            "gaps": {str(i): g for i, g in sorted(self.gaps.items())},
            "gaps_unlisted": self.gaps_unlisted,
            "u_age_steps_max": {str(i + 1): int(a) for i, a in
                                enumerate(self.u_age[:steps_done].max(axis=0))}
            if steps_done and self.timing == "realtime" else {},
            "on_missing_control": self.on_missing,
            "windows": self._windows(steps_done),
            "controls_received": int(lat.size),
            "controls_rejected": self.rejected,
            "conflicts": self.conflicts,
            "events": self.events,
            "published_steps": self.published_steps,
            "republished_steps": self.republished,
            "latency_ms_p50": json_number(p50),
            "latency_ms_p99": json_number(p99),
            "latency_ms_max": json_number(pmax),
            "wall_seconds": wall,
            "steps_per_second": json_number(steps_done / wall) if wall > 0 else None,
            # simulated seconds per wall second (1 when realtime keeps up)
            "realtime_factor": json_number(steps_done * self.h / wall) if wall > 0 else None,
            "final_state": [[json_number(v) for v in row] for row in self.X],
            "rss_mb_last_step": json_number(getattr(self, "_rss_last_step", math.nan)),
            # lockstep timeout: wall time (system clock) the step it waited for went out
            "timeout_step_published": json_number(getattr(self, "_timeout_step_wall",
                                                          math.nan)),
        }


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


def main(args: list[str] | None = None) -> int:
    """Run the plant; with ``exit_on_done`` return 0 if the run is 'done', else 1.

    SIGINT and SIGTERM end the run with status 'interrupted' and still write the result;
    the context is shut down only afterwards, so the last log lines reach /rosout.
    """
    stopper = spin.init(args)
    node = PlantSim()
    if node.error is not None:
        spin.shutdown(None, [node])
        return 1
    spin.run_node(stopper, node, lambda executor, st: run(node, executor, st))
    if node.exit_on_done or node.status in ("timeout", "diverged", "degraded"):
        return 0 if node.status == "done" else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant node: N+1 coupled LPV agents, stepped with the core's ZOH RK4 integrator."""

from __future__ import annotations

import array
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from lpv_core.errors import LPVError
from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import load_scenario
from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter

__all__ = ["PlantSim", "DATA_QOS", "TIMINGS", "main"]

#: QoS of the per-step topics (rho, states, controls).
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: The two ways the plant advances time.
TIMINGS = ("lockstep", "realtime")
_UNCERTAINTY_MODELS = ("nominal", "constant", "random")
#: Seconds between two progress lines while waiting for the network.
WAIT_LOG_SECONDS = 2.0
WAIT_POLL_SECONDS = 0.05


def _vector(values) -> np.ndarray:
    """View a message's float64[] (an array.array('d')) as a numpy vector."""
    if isinstance(values, array.array):
        return np.frombuffer(values, dtype=np.float64)
    return np.asarray(values, dtype=np.float64)


def _sim_time(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def _json_number(v: float) -> float | None:
    """Return a float for JSON: NaN and infinities become None (null)."""
    v = float(v)
    return v if math.isfinite(v) else None


def _names(ids) -> str:
    return ", ".join(f"agent_{i}" for i in ids)


class PlantSim(Node):
    """The coupled plant of eq. (all agents dymamic), the leader and N followers.

    Publishes ``rho`` (SchedulingParameter), ``agent_<i>/state`` for i = 0..N
    (AgentState) and ``clock`` (sim time t_k = k h); reads ``agent_<i>/control`` for
    i = 1..N.  Before step 0 it waits until every state topic has as many readers as the
    communication graph implies (agent i reads its own state, the followers with j in
    S^c_i read x_j, the pinned followers read x_0, all N read rho) and every control topic
    has a writer.

    * **lockstep**: publish rho and all states of step k, wait for every follower's u of
      step k, integrate [t_k, t_k + h] with u held (:meth:`CoupledPlant.step`, the
      integrator of the sampled reference), publish step k+1.  A control missing after
      ``timeout`` seconds ends the run with status ``timeout``, naming the agents.
    * **realtime**: a wall-clock timer at 1/h integrates with the latest u of every agent
      (held, zero before the first); a control of step k that has not arrived when step
      k+1 is published is a missed step of that agent.

    ROS parameters (read-only after start): ``scenario`` (str, 'paper_example'),
    ``timing`` ('lockstep' | 'realtime'), ``period`` (float, 0: the scenario's),
    ``horizon`` (float, 0: the scenario's), ``uncertainty`` ('': the scenario's model, or
    'nominal' | 'constant' | 'random'), ``seed`` (int, the random model's seed; used
    when ``uncertainty`` is set), ``timeout`` (float, 5.0 s), ``start_when_matched``
    (bool, True), ``extra_readers`` (int, 0: readers besides the agents, e.g. a recorder,
    expected on every state topic and rho), ``start_timeout`` (float, 0: wait for the
    network without limit), ``result_file`` (str, '': none), ``exit_on_done`` (bool,
    False).

    Parameters
    ----------
    node_name : str
        Name of the node.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Notes
    -----
    The run ends with :attr:`status` one of 'done', 'timeout', 'nan' (a non-finite state
    or control: the plant refuses to step) or 'interrupted' (:meth:`stop`); then
    :attr:`result` holds the summary written to ``result_file`` and :attr:`done_event` is
    set.  Per step, :attr:`arrived` (steps x N, bool) says which controls arrived in time
    and :attr:`latency_ms` (steps x N) holds their sensing-to-actuation latency (wall time
    of arrival minus wall time the states of that step were published; NaN if none).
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
        self.extra_readers = declare("extra_readers", 0, "readers besides the agents on "
                                     "every state topic and rho (e.g. a recorder)")
        self.start_timeout = declare("start_timeout", 0.0, "seconds to wait for the network "
                                     "before ending with status 'timeout'; 0: no limit")
        self.result_file = declare("result_file", "", "JSON summary written at the end")
        self.exit_on_done = declare("exit_on_done", False, "end the process after the run")

        #: One-line configuration error (the node then does nothing), or None.
        self.error: str | None = None
        #: None while running or waiting; then 'done', 'timeout', 'nan' or 'interrupted'.
        self.status: str | None = None
        self.reason: str | None = None
        self.result: dict | None = None
        self.done_event = threading.Event()
        #: Set at the end of the run when ``exit_on_done``: main() returns.
        self.exit_requested = False
        self.running = False
        self.started = False
        try:
            self._configure(period, horizon, uncertainty, seed)
        except LPVError as exc:
            self.error = str(exc)
            self.get_logger().error(f"plant not started: {self.error}")
            return
        self._create_endpoints()
        self._wait_timer = self.create_timer(WAIT_POLL_SECONDS, self._wait_callback)
        self._timer = None
        self._last_wait_log = -math.inf
        self._wait_since = time.monotonic()

    # ------------------------------------------------------------------ set-up
    def _configure(self, period: float, horizon: float, uncertainty: str, seed: int) -> None:
        if self.timing not in TIMINGS:
            raise LPVError(f"parameter timing = {self.timing!r} is not one of "
                           f"{', '.join(TIMINGS)}")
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
        if self.extra_readers < 0 or not self.start_timeout >= 0:
            raise LPVError(f"parameters extra_readers = {self.extra_readers} and "
                           f"start_timeout = {self.start_timeout} must be >= 0")
        sc = load_scenario(self.scenario_name)
        self.sc = sc
        self.N, self.n, self.p = sc.N, sc.n, sc.p
        self.h = float(period or sc.simulation["period"])
        self.horizon = float(horizon or sc.simulation["horizon"])
        self.steps = int(round(self.horizon / self.h))
        if self.steps < 1:
            raise LPVError(f"horizon {self.horizon} s is shorter than one period {self.h} s")
        self.headway = float(sc.simulation["headway"])
        self.delta = (DeltaSchedule(sc, model=uncertainty, seed=seed) if uncertainty
                      else DeltaSchedule(sc))
        self.plant = CoupledPlant(sc, self.delta)
        # Readers each state topic must have: agent i reads x_i, follower i reads x_j for
        # j in S^c_i, the pinned followers read x_0.
        readers = [len(sc.pinned)] + [1] * sc.N
        for j, _i in sc.comm_edges:
            readers[j] += 1
        self.readers_needed = [r + self.extra_readers for r in readers]
        self.rho_readers_needed = sc.N + self.extra_readers
        # Run state.
        N, steps = sc.N, self.steps
        self.k = 0
        self.X = np.array(sc.x0, dtype=float)
        self.U = np.zeros((N + 1, sc.p))
        self.J = 0.0
        self._got = np.zeros(N + 1, dtype=bool)
        self._n_got = 0
        self._latest_step = np.full(N + 1, -1, dtype=np.int64)
        self.arrived = np.zeros((steps, N), dtype=bool)
        self.latency_ms = np.full((steps, N), np.nan)
        self.missed = np.zeros((steps, N), dtype=bool)
        self._pub_wall = np.full(steps + 1, np.nan)
        self.rejected = 0
        self._rd_min, self._rd_max = math.inf, -math.inf
        self._wall0 = math.nan
        self._wall_end = math.nan

    def _create_endpoints(self) -> None:
        N = self.N

        # The per-step topics go without rclpy's default QoS-event handlers (incompatible
        # QoS / type warnings): each is an extra waitable in every executor wait, and in a
        # one-process network they cost ~40% of the step rate.  The QoS here is fixed.
        def pub(msg_type, topic):
            return self.create_publisher(
                msg_type, topic, DATA_QOS,
                event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

        self._rho_pub = pub(SchedulingParameter, "rho")
        self._clock_pub = self.create_publisher(Clock, "clock", 10)
        self._state_pubs = [pub(AgentState, f"agent_{i}/state") for i in range(N + 1)]
        self._control_subs = [None] + [
            self.create_subscription(
                ControlInput, f"agent_{i}/control",
                lambda msg, i=i: self.control_callback(i, msg), DATA_QOS,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            for i in range(1, N + 1)]
        # Messages are reused: publish() serializes them at once.
        self._state_msgs = [AgentState(id=i) for i in range(N + 1)]
        self._rho_msg = SchedulingParameter()
        self._clock_msg = Clock()
        self.get_logger().info(
            f"scenario {self.sc.name} (hash {self.sc.content_hash()[:12]}): N = {N}, "
            f"{self.timing}, h = {self.h * 1e3:g} ms, {self.steps} steps "
            f"({self.horizon:g} s), Delta model {self.delta.u['model']}")

    # ------------------------------------------------------------------ waiting
    def network_gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready)."""
        gaps = []
        for i, (pub, need) in enumerate(zip(self._state_pubs, self.readers_needed)):
            have = pub.get_subscription_count()
            if have < need:
                gaps.append(f"agent_{i}/state {have}/{need} readers")
        have = self._rho_pub.get_subscription_count()
        if have < self.rho_readers_needed:
            gaps.append(f"rho {have}/{self.rho_readers_needed} readers")
        silent = [i for i in range(1, self.N + 1)
                  if self._control_subs[i].get_publisher_count() < 1]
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

    def _start(self) -> None:
        self.destroy_timer(self._wait_timer)
        self._wait_timer = None
        self.started = self.running = True
        self.get_logger().info(f"network ready: starting the {self.timing} run")
        self._wall0 = time.perf_counter()
        self._record_distances(self.X)
        self._publish_step(0)
        if self.timing == "lockstep":
            self._timer = self.create_timer(min(0.1, self.timeout / 4), self._watchdog_callback)
        else:
            self._timer = self.create_timer(self.h, self._tick_callback)

    # ------------------------------------------------------------------ per step
    def _publish_step(self, k: int) -> None:
        """Publish the clock, rho and every state of step k (t_k = k h)."""
        t = k * self.h
        stamp = _sim_time(round(t * 1e9))
        if k < self._pub_wall.size:
            self._pub_wall[k] = time.perf_counter()
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        rho = self._rho_msg
        rho.stamp = stamp
        rho.rho = float(self.sc.rho.value(t))
        rho.rho_dot = float(self.sc.rho.derivative(t))
        rho.step = k
        self._rho_pub.publish(rho)
        X = self.X
        for i, (pub, msg) in enumerate(zip(self._state_pubs, self._state_msgs)):
            msg.stamp = stamp
            msg.x = array.array("d", X[i].tobytes())
            msg.step = k
            pub.publish(msg)

    def control_callback(self, i: int, msg: ControlInput) -> None:
        """Take u_i of a step (lockstep: the current one; realtime: the newest)."""
        if not self.running:
            return
        if msg.id != i or len(msg.u) != self.p:
            self.rejected += 1
            self.get_logger().warning(
                f"ignored a control on agent_{i}/control with id {msg.id} and "
                f"{len(msg.u)} values (expected id {i}, p = {self.p})",
                throttle_duration_sec=WAIT_LOG_SECONDS)
            return
        arrival = time.perf_counter()
        step, k = int(msg.step), self.k
        if self.timing == "lockstep":
            if step != k or self._got[i]:
                return  # stale or repeated
        elif step > k or step <= self._latest_step[i]:
            return  # not a step published yet, or older than what the agent sent before
        u = _vector(msg.u)
        if not np.isfinite(u).all():
            self._finish("nan", f"step {step}: control of agent_{i} is not finite "
                                f"({u.tolist()}): refusing to step")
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

    def _watchdog_callback(self) -> None:
        if not self.running:
            return
        k = self.k
        waited = time.perf_counter() - self._pub_wall[k]
        if waited > self.timeout:
            missing = [i for i in range(1, self.N + 1) if not self._got[i]]
            self.missed[k, [i - 1 for i in missing]] = True
            self._finish("timeout", f"step {k}: no control from {_names(missing)} after "
                                    f"{self.timeout:.1f} s")

    def _tick_callback(self) -> None:
        if not self.running:
            return
        k = self.k
        self.missed[k] = ~self.arrived[k]
        self._advance()

    def _advance(self) -> None:
        """Integrate [t_k, t_k + h] with U held, then publish step k+1 (or finish)."""
        k = self.k
        X, dJ = self.plant.step(k * self.h, self.X, self.U, self.h)
        if not (np.isfinite(X).all() and math.isfinite(dJ)):
            self._finish("nan", f"step {k}: the state is not finite after integrating "
                                f"[t_k, t_k + h]: refusing to go on")
            return
        self.X, self.J, self.k = X, self.J + dJ, k + 1
        self._record_distances(X)
        self._publish_step(self.k)  # the final state too, for observers
        if self.k >= self.steps:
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
                f"J = {self.J:.6g}, missed {r['missed_steps']}, "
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
        if self.exit_on_done:
            # the last step's messages must reach every reader (agents, a recorder) before
            # the process goes: reliable writers report when all readers acknowledged
            for p in [*self._state_pubs, self._rho_pub]:
                try:
                    p.wait_for_all_acked(Duration(seconds=2.0))
                except Exception:  # noqa: BLE001 - best effort at shutdown
                    break
        self.done_event.set()
        if self.exit_on_done:
            self.exit_requested = True

    def _summary(self) -> dict:
        steps_done = self.k
        wall = self._wall_end - self._wall0 if self.started else 0.0
        lat = self.latency_ms[np.isfinite(self.latency_ms)]
        p50, p99 = (np.percentile(lat, [50, 99]) if lat.size else (math.nan, math.nan))
        per_agent = self.missed.sum(axis=0)
        missed_by_step = {str(k): [int(i) + 1 for i in np.nonzero(row)[0]]
                          for k, row in enumerate(self.missed) if row.any()}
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
            "J": _json_number(self.J),
            "t_final": steps_done * self.h,
            "rel_distance_min": _json_number(self._rd_min),
            "rel_distance_max": _json_number(self._rd_max),
            "missed_steps": int(per_agent.sum()),
            "missed_per_agent": {str(i + 1): int(c) for i, c in enumerate(per_agent)},
            "missed_by_step": missed_by_step,
            "controls_received": int(lat.size),
            "controls_rejected": self.rejected,
            "latency_ms_p50": _json_number(p50),
            "latency_ms_p99": _json_number(p99),
            "wall_seconds": wall,
            "steps_per_second": _json_number(steps_done / wall) if wall > 0 else None,
            # simulated seconds per wall second (1 when realtime keeps up)
            "realtime_factor": _json_number(steps_done * self.h / wall) if wall > 0 else None,
            "final_state": self.X.tolist(),
        }


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> int:
    """Run the plant; with ``exit_on_done`` return 0 if the run is 'done', else 1.

    SIGINT and SIGTERM end the run with status 'interrupted' and still write the result;
    the context is shut down only afterwards (rclpy's own handlers would invalidate it
    first, so the last log lines could not reach /rosout).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    executor = None
    try:
        # The executor first: a Ctrl-C right after the node's first log line must not
        # land in the middle of constructing it.
        executor = SingleThreadedExecutor()
        node = PlantSim()
        if node.error is not None:
            return 1
        executor.add_node(node)
        while rclpy.ok() and not node.exit_requested:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None:
            node.stop("interrupted")
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if node is None:
        return 1
    if node.exit_on_done or node.status in ("timeout", "nan"):
        return 0 if node.status == "done" else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

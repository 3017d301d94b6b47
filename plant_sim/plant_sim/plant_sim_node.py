# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant node: a managed node that steps :class:`PlantLoop` and writes the next step.

The node holds the parameters and the lifecycle of a run; its parts hold the rest:
:mod:`~plant_sim.endpoints` (writers and readers), :mod:`~plant_sim.network_watch` (the
wait before step 0, foreign writers), :mod:`~plant_sim.stepping` (the step loop),
:mod:`~plant_sim.result` (the result file) and :mod:`~plant_sim.loop_status`
(``/diagnostics``).
"""

from __future__ import annotations

import gc
import sys
import threading
import time

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from lpv_core.errors import LPVError
from lpv_core.model import DeltaSchedule
from lpv_core.scenario import load_scenario
from lpv_ros import spin
from lpv_ros.node_base import AUTOSTART, ManagedNode, write_report
from lpv_ros.node_help import help_requested
from lpv_ros.params import Param, help_text
from lpv_ros.topics import control_topic

from .clocks import TIMINGS
from .endpoints import PlantEndpoints
from .loop_status import LoopDiagnostics
from .network_watch import NetworkWatch
from .plant_loop import PlantLoop
from .readiness import DISCOVERY_WAIT, write_ready_file
from .result import final_line, summary
from .stepping import IDLE, StepLoop

__all__ = ["PlantSim", "PARAMETERS", "CONFIG_EXAMPLE", "TIMINGS", "main", "run", "usage"]

#: The Delta(t) models a run may ask for ('': the scenario's).
UNCERTAINTY_MODELS = ("nominal", "constant", "random")

#: The node's parameters (read-only), declared, checked and printed from this table.
PARAMETERS = (
    Param("scenario", "paper_example", "scenario name or YAML path"),
    Param("timing", "lockstep", "how the plant keeps time: a step waits for every control "
          "(lockstep) or closes at its deadline (realtime)", choices=TIMINGS),
    Param("period", 0.0, "control period h [s]; 0: the scenario's", low=0.0),
    Param("horizon", 0.0, "simulated time [s]; 0: the scenario's", low=0.0),
    Param("uncertainty", "", "Delta(t) model; '': the scenario's",
          choices=UNCERTAINTY_MODELS, unset_ok=""),
    Param("seed", 0, "seed of the random Delta(t) (used with `uncertainty`)", low=0),
    Param("timeout", 5.0, "lockstep: seconds to wait for the controls of a step before "
          "ending the run with status 'timeout' (step 0: at least what is left of "
          "start_timeout)", low=0.0, low_open=True),
    Param("start_when_matched", True, "wait until every topic of the graph is matched "
          "before step 0"),
    Param("expected_readers", [""], "node names that must read every state topic and rho "
          "besides the agents (e.g. recorder)"),
    Param("start_timeout", 0.0, "seconds to wait for the network before ending with "
          "status 'timeout'; 0: no limit", low=0.0),
    Param("discovery_wait", DISCOVERY_WAIT, "seconds from the start in which step 0 waits "
          "for a recorder started before the plant to be seen (a node already up is seen "
          "at its next announcement); not with start_file; 0: no wait", low=0.0, high=60.0),
    Param("result_file", "", "JSON summary written at the end"),
    Param("start_file", "", "step 0 waits until this file exists as well (lpv run writes "
          "it once the other ends of the plant's topics have matched too); '': no file"),
    Param("ready_file", "", "file written (atomically) when the network is ready, just "
          "before step 0"),
    Param("exit_on_done", False, "end the process after the run"),
    Param("executor", spin.DEFAULT_EXECUTOR, "'waitset': per-step inputs in a wait set; "
          "'single': rclpy's SingleThreadedExecutor", choices=spin.EXECUTORS),
    AUTOSTART,
)
#: What a hand run adds after the installed parameter file (its comment names it).
CONFIG_EXAMPLE = "-p result_file:=out/plant.json -p exit_on_done:=true"


class PlantSim(ManagedNode):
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
      follower answers it again (the agent's ``answer_again``).
    * **realtime**: the plant steps on absolute monotonic deadlines t_wall(0) + k h; a
      control of step k is *late* if it has not arrived by the deadline of step k+1; u
      acts from its arrival (:class:`plant_sim.clocks.Realtime`).

    A managed node (``autostart`` true: configured and activated at once):
    *configure* checks the parameters (:data:`PARAMETERS`), loads the scenario, builds
    the plant and creates the endpoints; *activate* begins the run (the wait for the
    network, then stepping); *deactivate* pauses it (no step is integrated or published,
    simulated time stands still; realtime, the deadlines count again from the next
    *activate*, so the pause is not late); *activate* again goes on; *cleanup* and
    *shutdown* end a run not finished ('interrupted', its result written) and release
    every endpoint.

    Notes
    -----
    The run ends with :attr:`status` one of 'done', 'degraded' (realtime: more late
    controls than the scenario's ``simulation.max_late_fraction``), 'diverged' (a
    non-finite state, control or cost, or a state or control beyond the scenario's
    ``max_tracking_error`` / ``max_control``: the plant stops stepping), 'timeout',
    'failed' (a foreign network's writer on the run's topics, before step 0, at a look
    every second or at the end) or 'interrupted' (:meth:`stop`); then :attr:`result`
    holds the summary written to ``result_file`` and :attr:`done` is True.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, node_name: str = "plant_sim", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        v = self.params or {p.name: p.default for p in PARAMETERS}
        self.timing, self.executor_kind = v["timing"], v["executor"]
        self.exit_on_done = v["exit_on_done"]
        #: set once the run has ended and the result is written (:attr:`done`)
        self.done_event = threading.Event()
        self.loop = self.io = self.watch = self.diagnostics = None
        self._clear()
        # what the node holds before any run: a cleanup destroys everything else
        self._own = {id(e) for e in (*self.publishers, *self.subscriptions, *self.timers)}
        self.autostart()

    def _clear(self) -> None:
        #: None while running or waiting; then the run's status (see the notes)
        self.status: str | None = None
        self.reason: str | None = None
        self.result: dict | None = None
        self.done = self.started = False
        self.done_event.clear()
        self.events: list[dict] = []
        self.stepper = IDLE

    # ------------------------------------------------------------------ the parts
    @property
    def running(self) -> bool:
        """Whether the run is stepping (started, active, not ended)."""
        return self.stepper.running

    @property
    def steps(self) -> int:
        """Steps of the horizon."""
        return self.loop.steps

    @property
    def clock(self):
        """The run's clock (:mod:`plant_sim.clocks`)."""
        return self.loop.clock

    @property
    def record(self):
        """The run's record (:class:`plant_sim.run_record.RunRecord`)."""
        return self.loop.record

    @property
    def foreign(self):
        """The watch for foreign writers (:class:`plant_sim.foreign.ForeignWatch`)."""
        return self.watch.foreign

    def network_gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready)."""
        return self.watch.network_gaps()

    def wake_sources(self) -> list:
        """Return the step loop: the :class:`lpv_ros.spin.WakeSource` of the process."""
        return [self.stepper]

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Load the scenario, build the plant and its loop, create the endpoints."""
        v = self.params
        sc = load_scenario(v["scenario"])
        h = float(v["period"] or sc.simulation.period)
        horizon = float(v["horizon"] or sc.simulation.horizon)
        steps = int(round(horizon / h))
        if steps < 1:
            raise LPVError(f"horizon {horizon} s is shorter than one period {h} s")
        self.sc, self.N, self.horizon = sc, sc.N, horizon
        self.delta = DeltaSchedule.for_run(sc, v["uncertainty"], v["seed"])
        self._clear()
        self.loop = PlantLoop(sc, self.delta, self.timing, h, steps)
        try:
            drained = self.timing == "realtime" or self.executor_kind == "waitset"
            self.io = PlantEndpoints(self, self.loop, drained)
            self.stepper = StepLoop(self, self.loop, self.io, v["timeout"], self._finish,
                                    self._conflict)
            self.watch = NetworkWatch(self, self.io, sc, v, self._start, self._finish,
                                      self._event)
            self.diagnostics = LoopDiagnostics(self)  # 1 Hz, and once more at the end
        except Exception:
            self._release()
            raise
        gc.collect()
        gc.freeze()  # what configure built (the plant, the endpoints) leaves the collector's view
        self.get_logger().info(
            f"scenario {sc.name} (hash {sc.content_hash()[:12]}): N = {sc.N}, "
            f"{self.timing}, h = {h * 1e3:g} ms, {steps} steps ({horizon:g} s), Delta "
            f"model {self.delta.u['model']}, executor {self.executor_kind}")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Begin the run (wait for the network, then step 0), or go on after a pause."""
        if self.status is None:
            self.watch.activate()
            if self.started:
                self.stepper.resume()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Pause the run: no step is integrated or published until *activate*."""
        if self.status is None:
            self.watch.deactivate()
            if self.started:
                self.stepper.pause()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """End a run not finished ('interrupted'), then release every endpoint."""
        self.stop("interrupted", "cleaned up before the end of the horizon")
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """As *cleanup*, from any state."""
        self.stop("interrupted", "shut down before the end of the horizon")
        self._release()
        return super().on_shutdown(state)

    def _release(self) -> None:
        """Destroy what the run created (endpoints, timers); the node stays."""
        if self.io is not None:
            self.io.destroy()
        for timer in [t for t in self.timers if id(t) not in self._own]:
            self.destroy_timer(timer)
        for pub in [p for p in self.publishers if id(p) not in self._own]:
            self.destroy_publisher(pub)
        for sub in [s for s in self.subscriptions if id(s) not in self._own]:
            self.destroy_subscription(sub)
        self.io = self.watch = self.diagnostics = None
        self.stepper = IDLE

    def destroy_node(self) -> None:
        """Destroy the node and its drained readers."""
        if self.io is not None:
            self.io.destroy()
        super().destroy_node()

    # ------------------------------------------------------------------ the run
    def _start(self) -> None:
        """The network is ready: step 0 goes out (unless a foreign network is there)."""
        if self.watch.found():  # not a step with another network's inputs
            self._finish("failed", self.watch.foreign_reason())
            return
        self.started = True
        if self.params["ready_file"]:
            try:
                write_ready_file(self.params["ready_file"], self.timing, self.loop.steps)
            except OSError as exc:
                self.get_logger().error(f"could not write ready_file: {exc}")
        self.get_logger().info(f"network ready: starting the {self.timing} run")
        self.stepper.start(self.watch.budget_left())

    def _event(self, kind: str, topic: str, detail: str, key=None) -> None:
        """Record an integrity event of the run (in its result) and log it.

        ``key``: the event is recorded and logged the first time only (:attr:`once`).
        """
        line = f"{kind} on {topic}: {detail}"
        if key is None:
            self.get_logger().warning(line)
        elif not self.once(key, line):
            return
        self.events.append({"kind": kind, "topic": topic, "detail": detail,
                            "wall_time": time.time()})

    def _conflict(self, i: int, step: int) -> None:
        """A second, different control of agent i: an event, the first time only."""
        self._event("conflicting_value", control_topic(i),
                    f"a second, different control for step {step} was refused",
                    key=("conflict", i))

    def stop(self, status: str = "interrupted",
             reason: str = "stopped before the end of the horizon") -> None:
        """End the run now (e.g. on Ctrl-C) and write the result; no-op once finished."""
        if self.loop is not None and self.watch is not None:
            self._finish(status, reason)

    def _finish(self, status: str, reason: str | None = None) -> None:
        if self.status is not None:
            return
        self.stepper.end()
        status, reason = self.watch.verdict(status, reason)
        self.status, self.reason = status, reason
        if reason is not None and status != "interrupted":
            self.get_logger().error(reason)
        self.result = summary(self)
        line = final_line(self, self.result)
        if self.params["result_file"]:
            try:
                write_report(self.params["result_file"], self.result)
                line += f"; result in {self.params['result_file']}"
            except OSError as exc:
                self.get_logger().error(f"could not write result_file: {exc}")
        self.get_logger().info(line)
        self.diagnostics.publish()  # the run's verdict, before an exit_on_done plant exits
        if self.exit_on_done and status in ("done", "degraded"):
            # every reader acknowledged the last step's messages (2 s at most)
            diagnostics = self.diagnostics.publisher.publisher
            self.io.flush([diagnostics] if diagnostics is not None else [])
        self.done = True
        self.done_event.set()


def run(node: PlantSim, executor, stopper: spin.Stopper) -> None:
    """Drive the plant: realtime ticks on absolute deadlines, events in between.

    Under the ``waitset`` executor a :class:`lpv_ros.spin.WaitLoop` waits: in lockstep
    the controls wake it (the plant's step loop is its :class:`~lpv_ros.spin.WakeSource`),
    in realtime it sleeps to the next tick; timers, lifecycle services and the rest run
    on its executor.
    """
    gc.collect()
    gc.freeze()  # as lpv_ros.spin.spin_until: set-up objects leave the collector's view
    ctx = executor.context
    loop = spin.WaitLoop(executor, node.wake_sources) if node.executor_kind == "waitset" \
        else None
    while ctx.ok() and not stopper.stopped and not (node.exit_on_done and node.done):
        stepper = node.stepper  # another after a cleanup and configure
        now = time.monotonic()
        due = stepper.deadline()
        if now >= due:
            stepper.tick()
            continue
        if loop is not None:
            loop.turn(until=due)  # lockstep: the controls wake it; realtime: sleeps to due
        else:
            executor.spin_once(timeout_sec=min(spin.SPIN_TIMEOUT, due - now))
    if stopper.stopped:
        node.stop("interrupted")


def usage() -> str:
    """Return the node's parameters, one per line (``... plant_sim --help``)."""
    return help_text("ros2 run plant_sim plant_sim", PARAMETERS,
                     "The coupled plant of the network (eq. all agents dymamic).")


def main(args: list[str] | None = None) -> int:
    """Run the plant; with ``exit_on_done`` return 0 if the run is 'done', else 1.

    A parameter refused or a scenario that does not load: one error line, return 1.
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


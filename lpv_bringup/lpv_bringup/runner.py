# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""`lpv run`: a scenario (the paper's example by default) as a live ROS 2 node network.

Starts the recorder, the gain server, the followers and the plant with the commands
`ros2 run` would run, on a private ROS_DOMAIN_ID with localhost discovery; the plant
waits until every reader it needs is subscribed, by node name (no sleeps), says so in its
ready file, runs the horizon and exits; the runner then stops every process, computes the
sampled reference at the same period and writes ``run.json``.

The parts, one concern each:

- :mod:`~lpv_bringup.options`: :class:`RunOptions` and the command line;
- :mod:`~lpv_bringup.schedule`: the gain schedule (reused or synthesized);
- :mod:`~lpv_bringup.deployment`: followers per process (``--agents-per-process auto``);
- :mod:`~lpv_bringup.cpu_policy`: ``SCHED_RR`` / ``SCHED_BATCH``;
- :mod:`~lpv_bringup.processes`: start, restart, sample and stop the node processes;
- :mod:`~lpv_bringup.readiness`: the recorder's and the plant's ready files;
- :mod:`~lpv_bringup.supervisor`: the run until the plant exits (exits, restarts);
- :mod:`~lpv_bringup.run_report`: figures, bag check, status, run.json, the last line;
- :mod:`~lpv_bringup.run_files`: where a run writes.

No rclpy here: the runner only manages processes, so it works wherever the workspace is
built (PyPI wheels or a real ROS 2 install).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

from lpv_core import stop_request
from lpv_core.argtypes import check_steps
from lpv_core.cli import refuse_links
from lpv_core.progress import cli_output, logger
from lpv_ros.topics import (
    GAIN_SCHEDULE,
    PLANT_NODE,
    RECORDER_NODE,
    control_topic,
    use_fastdds_profile,
)

from . import live, netns
from .cpu_policy import (
    DEFAULT_RT_PRIORITY,
    CpuPolicy,
    batch_preexec,
    rt_priority_available,
    set_policy,
)
from .deployment import (
    followers_per_process,
    hub_ready_files,
    lifecycle_remap,
    managed_agent_nodes,
    start_agents,
    usable_cores,
)
from .domain import run_domain
from .errors import RunError
from .options import RunOptions, build_parser
from .processes import ProcessGroup, clean_leftovers, find_executable, stop_all
from .readiness import StartGate, read_json, wait_recorder
from .run_files import RunFiles
from .run_report import (
    EXIT_STATUS,
    agent_reports,
    analyze_bag,
    bag_check,
    failed_report,
    figures,
    final_line,
    integrity_keys,
    judge,
    plant_record_keys,
    process_keys,
)
from .schedule import ensure_schedule, load_key, prepare_schedule, write_scenario
from .supervisor import Supervisor, exit_words

#: The lifecycle manager's process (and log) name.
MANAGER_NODE = "lifecycle_manager"

__all__ = ["RunOptions", "RunError", "RunFailed", "run_network", "keyword_options",
           "run_from_args",
           "main", "build_parser", "final_line", "find_executable", "ensure_schedule",
           "EXIT_STATUS", "DEFAULT_RT_PRIORITY", "rt_priority_available", "set_policy"]

#: The child-side SCHED_BATCH switch under its earlier name (benchmarks import it).
_batch = batch_preexec
#: Grace of the recorder's SIGINT: it drains its queues and finalizes the bag [s].
RECORDER_GRACE = 15.0


class Terminated(KeyboardInterrupt):
    """The runner got SIGTERM: the run ends as after Ctrl-C (nodes stopped, run.json)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class RunFailed(RunError):
    """The run started and failed (run.json says ``failed``): exit 1, not bad input's 2."""


class _OnStop:
    """SIGINT and SIGTERM handler of `lpv run`: raise the stop, never lose it.

    SIGTERM raises :class:`Terminated`, SIGINT KeyboardInterrupt.  Inside an import the
    handler only records the signal, which comes again once the import is done
    (:func:`lpv_core.stop_request.deliver_after_import`): an exception thrown into an
    extension module's initialisation would be lost or become an ImportError.  Once the
    run is stopping (:meth:`holding`, the staged stop) a signal is recorded only, so that
    the stop and run.json are not cut short (the stop is bounded; the nodes also die with
    the runner: ``PR_SET_PDEATHSIG``).  A recorded request that no exception carried to
    the runner (one a library swallowed) is raised by :meth:`check`.
    """

    def __init__(self) -> None:
        self.received: int | None = None  # the first stop signal
        self.stopping = False  # the runner is stopping: record only

    def __call__(self, signum, frame) -> None:
        if self.received is None:
            self.received = signum
        if self.stopping:
            return
        if stop_request.in_import(frame):
            stop_request.deliver_after_import(signum)
            return
        self.raise_stop()

    def raise_stop(self) -> None:
        """Raise the recorded stop (SIGTERM: Terminated, SIGINT: KeyboardInterrupt)."""
        raise _stop_of(self.received)

    def check(self) -> None:
        """Raise a stop that was requested, unless the run is already stopping."""
        if self.received is not None and not self.stopping:
            self.raise_stop()

    @contextmanager
    def holding(self):
        """Record stop signals only inside; raise one that came meanwhile after it."""
        before, self.stopping = self.stopping, True
        try:
            yield
        finally:
            self.stopping = before
        self.check()


#: The handler of the `lpv run` in progress (run_from_args); an in-process run_network
#: gets one that is not installed (it never records anything).
_current: _OnStop | None = None


def _stop_of(signum: int) -> KeyboardInterrupt:
    """The exception a stop signal raises in the runner."""
    return Terminated(signum) if signum == signal.SIGTERM else KeyboardInterrupt()


def _keep_matplotlib(logs: Path) -> bool:
    """Point matplotlib's config and cache at ``logs/matplotlib`` unless the user chose.

    A run writes nothing outside its folder: the runner's own figures (the bag analysis)
    build matplotlib's font cache there, not in ``~/.cache/matplotlib``.  Returns whether
    MPLCONFIGDIR was set here (the runner removes it again at the end).
    """
    if "MPLCONFIGDIR" in os.environ:
        return False
    os.environ["MPLCONFIGDIR"] = str((logs / "matplotlib").resolve())
    return True


def _interrupt_reason(exc: KeyboardInterrupt) -> str:
    """run.json's reason of an interrupted run."""
    if isinstance(exc, Terminated):
        return f"interrupted ({signal.Signals(exc.signum).name})"
    if str(exc) == "SIGTERM":  # the namespaced hosts' own SIGTERM handler (netns)
        return "interrupted (SIGTERM)"
    return "interrupted (Ctrl-C)"


def run_network(scenario: str | RunOptions, out_dir: str | Path | None = None,
                **kwargs) -> dict:
    """Run the live network once and return (and write) the run.json mapping.

    Parameters
    ----------
    scenario : str or RunOptions
        The options, or the scenario with ``out_dir`` and the other options as keywords
        (:class:`RunOptions`' fields; ``mode`` is accepted for ``gains``).
    out_dir : str or Path, optional
        The output folder (with a scenario name).
    **kwargs
        :class:`RunOptions` fields.

    Returns
    -------
    dict
        The run.json mapping (docs/run-report.md).
    """
    if isinstance(scenario, RunOptions):
        if out_dir is not None or kwargs:
            raise TypeError("run_network(RunOptions) takes no other arguments")
        return _LiveRun(scenario).run()
    return _LiveRun(keyword_options(scenario, out_dir, **kwargs)).run()


def keyword_options(scenario: str, out_dir: str | Path | None = None,
                    **kwargs) -> RunOptions:
    """The options of ``run_network(scenario, out_dir, **kwargs)`` (``mode``: ``gains``)."""
    if "mode" in kwargs:  # the gain mode's earlier keyword
        kwargs.setdefault("gains", kwargs.pop("mode"))
    return RunOptions(scenario, **({"out": out_dir} if out_dir is not None else {}), **kwargs)


def _environment(opts: RunOptions, logs: Path, followers: int = 0) -> tuple[dict, str]:
    """The nodes' environment and where its ROS_DOMAIN_ID came from (:func:`run_domain`).

    Localhost discovery unless set, the Fast DDS profile of the run (for N =
    ``followers``: lpv_ros.topics.heartbeat_seconds), and the nodes' own
    files in ``logs`` unless the user chose elsewhere (ROS's logs in ``logs/ros``, not
    ``~/.ros/log``; matplotlib's cache in ``logs/matplotlib``, not ``~/.cache``).
    """
    env = dict(os.environ)
    domain, source = run_domain(opts.domain_id, env)
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_LOG_DIR", str((logs / "ros").resolve()))
    env.setdefault("MPLCONFIGDIR", str((logs / "matplotlib").resolve()))
    env["PYTHONUNBUFFERED"] = "1"
    use_fastdds_profile(env, logs / "fastdds.xml", followers)  # a user's own profile wins
    return env, source


def _executables(record: bool) -> dict:
    """The node executables of a run, by package."""
    exes = {pkg: find_executable(pkg, pkg) for pkg in ("gain_server", "agent_node", "plant_sim")}
    if record:
        exes["lpv_recorder"] = find_executable("lpv_recorder", "record")
    return exes


class _LiveRun:
    """One live run: prepare, start the nodes, supervise, stop, report."""

    def __init__(self, opts: RunOptions) -> None:
        cli_output(opts.quiet)
        self.opts, self.say = opts, logger("run").info
        self.guard = _current or _OnStop()
        self.files = RunFiles(Path(opts.out))
        refuse_links(self.files.out)  # before anything is written there
        self.files.logs.mkdir(parents=True, exist_ok=True)
        key = load_key(opts.key_file, self.say)
        chosen = prepare_schedule(opts.scenario, self.files.out, self.say, key=key,
                                  schedule_file=opts.schedule,
                                  allow_unproven=opts.allow_unproven_gains)
        self.sc, self.sched, self.sched_path = chosen.scenario, chosen.schedule, chosen.path
        self.proof_checked = chosen.proof_checked
        # what the nodes load: the scenario given, else the one the schedule carries
        self.scenario_spec = opts.scenario or str(
            write_scenario(self.sc, self.files.out / "scenario.yaml").resolve())
        self.h = opts.period or self.sc.simulation.period
        self.T = opts.horizon or self.sc.simulation.horizon
        check_steps(self.T, self.h)  # before any node starts
        self.cores = usable_cores()
        self.per_process = followers_per_process(self.sc.N, opts.agents_per_process,
                                                 opts.hosts, self.cores)
        exes = _executables(opts.record)
        left = clean_leftovers(self.files.logs, self.files.out)
        if left:
            self.say(f"[run] ended {len(left)} node processes a killed run left in "
                     f"{self.files.out} (pids {', '.join(map(str, left))})")
        self.files.fresh(opts.record)
        self.env, self.domain_from = _environment(opts, self.files.logs, self.sc.N)
        policy = CpuPolicy.resolve(opts.timing, opts.rt_priority, opts.scheduling, self.say)
        self.group = ProcessGroup(self.files.logs, self.env, exes, policy)
        self.integrity = {"expected_hash": self.sched.scenario_hash,
                          "expected_digest": self.sched.raw["digests"][opts.gains],
                          "key_file": str(Path(opts.key_file).resolve()) if opts.key_file
                          else "", "allow_unproven_gains": not self.proof_checked}
        self.topo = self.fault = self.rec = self.plant = self.supervisor = None
        self.manager = None  # the lifecycle manager's process while it runs
        # the run's own name for its nodes' change_state services (deployment.lifecycle_remap)
        self.suffix = f"_{uuid.uuid4().hex[:12]}"
        self.start_gate: StartGate | None = None
        self.live: live.LiveProcess | None = None

    def run(self) -> dict:
        """Start, supervise and stop the network; return the run.json mapping."""
        o = self.opts
        self.say(f"[run] {self.sc.name}: starting gain_server, plant_sim and {self.sc.N} "
                 f"agents (ROS_DOMAIN_ID={self.env['ROS_DOMAIN_ID']} from {self.domain_from}, "
                 f"{o.timing}, h = "
                 f"{1e3 * self.h:g} ms, {int(round(self.T / self.h))} steps, executor "
                 f"{o.executor}, {self._grouping()}, schedule digest "
                 f"{self.integrity['expected_digest'][:12]})")
        if self.sched.raw.get("performance_bound") is None:  # null: Schedule holds NaN
            self.say("[run] this design carries no Theorem 2 guarantee (no performance bound): "
                     "the run is compared with the sampled reference only (`lpv synth` says "
                     "what would give one)")
        if o.hosts:  # before the clock starts, as the namespaces are not the run
            self.topo = self.group.hosts = netns.Hosts(o.hosts, out=self.files.logs,
                                                       say=self.say,
                                                       followers=self.sc.N).create()
        self.t0, self.wall0 = time.perf_counter(), time.time()
        self.supervisor = Supervisor(self.group, self.files.plant_ready, o.on_agent_exit,
                                     self.say, self.say if o.timing == "realtime" else None,
                                     check=self._check)
        failure: tuple[str, str] | None = None
        stopped = False
        mpl_set = _keep_matplotlib(self.files.logs)
        try:
            self._start()
            self.supervisor.run(self.plant, self._limit())
            with self.guard.holding():  # a stop request meanwhile is raised after the stop
                self._stop()
                stopped = True
            return self._report(time.perf_counter() - self.t0)
        except KeyboardInterrupt as exc:
            self.guard.stopping = True
            failure = ("interrupted", _interrupt_reason(exc))
            raise
        except Exception as exc:
            self.guard.stopping = True
            if self.guard.received is not None:  # e.g. an import the signal broke: the stop
                failure = ("interrupted", _interrupt_reason(_stop_of(self.guard.received)))
                raise _stop_of(self.guard.received) from exc
            if isinstance(exc, RunError):  # the run started: a failed run (exit 1)
                failure = ("failed", str(exc))
                raise RunFailed(str(exc)) from exc
            failure = ("failed", f"unexpected {type(exc).__name__}: {exc}")  # a bug
            raise
        finally:
            self.guard.stopping = True  # run.json is written whatever comes now
            if not stopped:
                self._stop()
            if mpl_set:
                os.environ.pop("MPLCONFIGDIR", None)
            if failure is not None:  # run.json in every case, saying what happened
                self._write(failed_report(self.sc, self.sched, failure, self.group.procs,
                                          self.supervisor.events, self.files,
                                          time.perf_counter() - self.t0,
                                          known=self._known()))

    def _known(self) -> dict:
        """What a run that did not get to its end knows of itself beyond its processes."""
        o = self.opts
        out = {"timing": o.timing, "gains": o.gains, "period": self.h, "horizon": self.T,
               "lifecycle": read_json(self.files.lifecycle)}
        try:
            out.update(self._deployment())
        except (KeyError, TypeError, ValueError):
            pass  # run.json is written all the same
        return out

    def _grouping(self) -> str:
        """How the followers share processes, in words."""
        if not self.per_process:
            return "one agent process per follower host"
        return (f"{self.per_process} followers per process ({self.opts.agents_per_process}, "
                f"{self.cores} usable cores)")

    def _check(self) -> None:
        """Every poll of the supervisor: a due stop request, then the plant's start file."""
        self.guard.check()
        if self.manager is not None and not self.manager.alive:
            self._managed()
        if self.start_gate is not None:
            self.start_gate.poll()

    def _managed(self) -> None:
        """The lifecycle manager is done: every node active, or the run fails saying why."""
        p, self.manager = self.manager, None
        if p.popen.returncode == 0:
            return
        rec = read_json(self.files.lifecycle) or {}
        raise RunError(f"the managed nodes did not all come up: "
                       f"{rec.get('reason') or exit_words(p.popen.returncode)} (see {p.log})")

    def _limit(self) -> float:
        """Seconds the whole run may take."""
        o = self.opts
        per_step = self.T * 50 if o.timing == "lockstep" else 3 * self.T
        return o.run_timeout or (o.start_timeout + 60.0 + per_step)

    def _start(self) -> None:
        """Recorder, then gain server, followers and plant (inactive) and their manager."""
        o, f = self.opts, self.files
        if o.live is not None:  # its imports and server while the others start
            self.live = live.LiveProcess(self.group, f.logs, self.say)
            self.live.start(o, self.sc.N, self.h, self.T, self.scenario_spec)
        if o.record:  # first, so it is subscribed before anything is published
            self.rec = self.group.start(RECORDER_NODE, "recorder", "lpv_recorder", {
                "output": str(f.bag.resolve()), "num_followers": self.sc.N,
                "ready_file": str(f.recorder_ready.resolve()),
                "counts_file": str(f.recorder_counts.resolve()), "executor": o.executor})
        self.group.start("gain_server", "gain_server", "gain_server", {
            "schedule_file": str(self.sched_path.resolve()), "scenario": self.scenario_spec,
            "mode": o.gains, "expected_hash": self.sched.scenario_hash,
            "key_file": self.integrity["key_file"], "executor": o.executor,
            "allow_unproven_gains": not self.proof_checked, "autostart": False},
            remaps=lifecycle_remap("gain_server", self.suffix))
        start_agents(self.group, self.sc.N, o.hosts, self.per_process, o.gains, o.executor,
                     self.integrity, f.agent_reports, o.shared_inputs, autostart=False,
                     service_suffix=self.suffix)
        # started now, inactive (it publishes nothing before its activation): its
        # configure (scenario, plant, endpoints) overlaps the others' start-up
        self.plant = self.group.start(PLANT_NODE, "plant", "plant_sim", self._plant_params(),
                                      remaps=lifecycle_remap(PLANT_NODE, self.suffix))
        # every managed node configured at once, then activated stage by stage, the plant
        # last (lpv_bringup.lifecycle_manager); step 0 still waits for the start gate
        self.manager = self.group.start(MANAGER_NODE, "lifecycle", "lpv_bringup", {}, cmd=[
            str(find_executable("lpv_bringup", "lifecycle_manager")),
            "--stage", "gain_server",
            "--stage", ",".join(managed_agent_nodes(self.sc.N, o.hosts, self.per_process)),
            "--stage", PLANT_NODE, "--report", str(f.lifecycle.resolve()),
            "--timeout", f"{o.start_timeout:g}", "--service-suffix", self.suffix])
        if self.topo is not None and o.link:
            self.fault = netns.link_faults(self.topo, o.link, f.out, self.env)
        if self.rec is not None:
            wait_recorder(self.rec, f.recorder_ready, o.start_timeout, (
                GAIN_SCHEDULE, *(control_topic(i) for i in range(1, self.sc.N + 1))),
                check=self._check)
        if self.live is not None:
            self.live.wait(min(o.start_timeout, live.START_SECONDS))
        self.start_gate = StartGate(f.plant_start, self.sc.N,
                                    f.recorder_ready if self.rec is not None else None,
                                    hub_ready_files(self.sc.N, o.hosts, self.per_process,
                                                    o.shared_inputs, f.agent_reports),
                                    control_readers=len(live.expected(self.live, o.timing)))
        if self.fault is not None:
            self.fault.start()

    def _plant_params(self) -> dict:
        o, f = self.opts, self.files
        return {"scenario": self.scenario_spec, "timing": o.timing, "period": float(self.h),
                "horizon": float(self.T), "timeout": float(o.timeout),
                "result_file": str(f.plant_result.resolve()),
                "ready_file": str(f.plant_ready.resolve()),
                "start_file": str(f.plant_start.resolve()),
                "exit_on_done": True, "start_timeout": float(o.start_timeout),
                "autostart": False,
                "executor": o.executor,
                # the recorder must be subscribed (by name) before step 0: nothing is lost;
                # the live view too in lockstep (a whole run can take a second), never
                # in realtime (lpv_bringup.live)
                "expected_readers": ([RECORDER_NODE] if self.rec is not None else [])
                + (live.expected(self.live, o.timing))}

    def _stop(self) -> None:
        """Stop every node (the recorder last: it drains and finalizes the bag), the hosts."""
        self.group.sample()
        stop_all([p for p in self.group.procs if p is not self.rec])
        if self.rec is not None:
            stop_all([self.rec], grace=RECORDER_GRACE)
            if not (self.files.bag / "metadata.yaml").is_file():
                self.say(f"[run] the bag was not finalized: `lpv repair {self.files.bag}`")
        if self.fault is not None:
            self.fault.stop()
        if self.topo is not None:
            self.topo.destroy()

    def _deployment(self) -> dict:
        """How the run was deployed (run.json)."""
        o, ready = self.opts, self.supervisor.ready or {}
        started = ready.get("wall_time")
        return {"domain_id": int(self.env["ROS_DOMAIN_ID"]), "executor": o.executor,
                "startup_seconds": started - self.wall0 if started is not None else None,
                "rt_priority": self.group.policy.rt_priority,
                "scheduling": self.group.policy.name, "shared_inputs": o.shared_inputs,
                "agents_per_process": self.per_process,
                "agents_per_process_requested": o.agents_per_process,
                "usable_cores": self.cores}

    def _report(self, wall: float) -> dict:
        """Judge the run and write run.json."""
        f, o = self.files, self.opts
        if not f.plant_result.is_file():
            ev = self.supervisor.plant_exit(self.plant)  # process_events names it
            raise RunError(f"the plant ({PLANT_NODE}) {exit_words(ev['code'])} before it "
                           f"wrote its result; see {f.logs / (PLANT_NODE + '.log')}")
        res = json.loads(f.plant_result.read_text())
        reports = agent_reports(f.agent_reports)
        run = {**figures(self.sc, self.sched, res, timing=o.timing, gains=o.gains, h=self.h,
                         T=self.T, say=self.say),
               "wall_seconds": wall, **self._deployment(), **process_keys(self.group.procs, res),
               **integrity_keys(res, reports), "process_events": self.supervisor.events,
               **plant_record_keys(res), "logs": str(f.logs),
               "bag": str(f.bag) if self.rec is not None else None,
               # the runner's check, and every agent's own (lpv_core.proof)
               "proof_checked": self.proof_checked and all(
                   r.get("proof_checked", False) for r in reports.values())}
        run["lifecycle"] = read_json(f.lifecycle)
        if self.live is not None:
            run["live_view"] = self.live.report()
        if self.rec is not None:
            run.update(bag_check(f, res, reports, self.sc.N))
            if o.analyze_bag and (f.bag / "metadata.yaml").is_file():
                run.update(analyze_bag(f.bag, f.out, self.scenario_spec, self.say))
        if self.topo is not None:  # hosts, placement, link faults, the gap of every agent
            run.update(netns.run_keys(self.topo, self.fault, res, self.h,
                                      self.group.placement, self.say))
        run["status"], run["reason"] = judge(run, res, self.plant.popen.returncode)
        self.guard.check()  # a stop requested meanwhile (one a library swallowed)
        self._write(run)
        return run

    def _write(self, run: dict) -> None:
        from lpv_core.jsondata import write_text_atomic
        from lpv_core.report import write_json

        from .run_markdown import run_markdown

        write_json(self.files.run_json, run)
        if run.get("timing") == "realtime":  # latency, late controls, u age (run.json)
            from lpv_core.plots import timing_figure

            timing_figure(run, self.files.out / "timing.png")
        design = {k: getattr(self.sched, k) for k in ("design_points", "performance_bound",
                                                       "rho_dot_max")}
        write_text_atomic(self.files.out / "run.md",
                          run_markdown(run, self.files.out, design))


def run_from_args(args) -> int:
    """Run with parsed arguments; print the final line; exit 0 only for status done.

    SIGINT and SIGTERM end the run in stages (the nodes stopped, run.json with status
    ``interrupted``), at any moment: one that comes while a module is imported is honoured
    once the import is done (:class:`_OnStop`).  The exit code is then 130 (Ctrl-C,
    KeyboardInterrupt raised for the caller) or 143 (128 + SIGTERM).  A run that started
    and failed returns 1 (run.json ``failed``); bad input raises RunError (exit 2).
    """
    global _current
    handler, previous = _OnStop(), {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread: signals are not ours to handle
        handler = None
    _current = handler
    try:
        run = run_network(RunOptions.from_args(args))
    except Terminated as exc:
        print(f"lpv run: interrupted ({signal.Signals(exc.signum).name})", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt as exc:
        if str(exc) != "SIGTERM":
            raise  # Ctrl-C: 130 (main)
        # the namespaced hosts' own SIGTERM handler (netns) raised it: 143 as without them
        print("lpv run: interrupted (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except RunFailed as exc:
        print(f"lpv run: FAILED: {exc} -> {Path(args.out) / 'run.json'}", file=sys.stderr)
        return 1
    finally:
        _current = None
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
    print(final_line(run, args.out))
    return EXIT_STATUS.get(run["status"], 1)


def main(argv: list | None = None) -> int:
    """Entry point of the ``run`` executable (also reached as ``lpv run``)."""
    stop_request.hand_over()  # the `run` executable listened while it was starting
    args = build_parser().parse_args(argv)
    try:
        return run_from_args(args)
    except (RunError, ValueError) as exc:
        print(f"lpv run: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lpv run: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

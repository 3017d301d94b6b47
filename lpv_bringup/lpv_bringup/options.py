# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The options of one live run (:class:`RunOptions`) and the `lpv run` command line.

Every default is written once, in :class:`RunOptions`; :func:`build_parser` takes its
defaults from there and :meth:`RunOptions.from_args` builds the options from the parsed
command line.  A RunOptions is checked whole when it is made (:meth:`RunOptions.validate`):
the output folder, the key file, the scenario (read, not solved), the period and horizon
against each other and the limits, the followers per process against N, so a bad input is
one line before the schedule is synthesized and before any node starts.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import MISSING, dataclass, fields
from pathlib import Path

from lpv_core.argtypes import (
    MAX_HORIZON,
    ROS_DOMAIN_IDS,
    OneLineParser,
    check_key_file,
    check_out_dir,
    check_period,
    check_steps,
    integer,
    link_cut,
    number,
    period_seconds,
)
from lpv_core.errors import LPVError
from lpv_ros.topics import DEFAULT_EXECUTOR, EXECUTORS

from .cpu_policy import DEFAULT_RT_PRIORITY, SCHEDULING
from .deployment import AUTO, MAX_AGENT_PROCESSES
from .errors import RunError
from .supervisor import ON_EXIT

__all__ = ["RunOptions", "build_parser", "link_from_args", "TIMINGS", "GAIN_MODES",
           "LINK_EMULATORS"]

#: ``--timing``: the plant waits for every control (exact), or runs on the wall clock.
TIMINGS = ("lockstep", "realtime")
#: ``--gains``: the gain schedule's two modes.
GAIN_MODES = ("interpolated", "switching")
#: ``--live`` without a port: Foxglove's default WebSocket port.
LIVE_PORT = 8765
#: ``--link-emulator``.
LINK_EMULATORS = ("auto", "netem", "relay")


@dataclass
class RunOptions:
    """Everything one live run is told (keyword names of :func:`~lpv_bringup.runner.run_network`).

    Attributes
    ----------
    scenario : str or None
        Scenario YAML file or built-in name; None with ``schedule``: the scenario the
        schedule carries.
    out : str or Path
        Output folder.
    timing : str
        ``lockstep`` or ``realtime``.
    period, horizon : float or None
        Control period h and horizon [s] (None: the scenario's).
    gains : str
        Gain mode, ``interpolated`` or ``switching`` (every node's ``mode`` parameter).
    domain_id : int or None
        ROS_DOMAIN_ID (None: random).
    timeout : float
        Lockstep wait for a missing control before the plant gives up [s].
    start_timeout : float
        Wait for the recorder's and the network's readiness [s].
    run_timeout : float or None
        Bound of the whole run [s] (None: from the horizon and the timing).
    quiet : bool
        No progress output.
    analyze_bag : bool
        Analyse the recorded bag (J_bag, figures).
    record : bool
        Record every topic into ``<out>/bag``.
    agents_per_process : int or 'auto'
        Followers per agent process, 1..N (:mod:`lpv_bringup.deployment`; 0, accepted here
        but not on the command line, is auto).
    executor : str
        Every node's executor.
    schedule : str or None
        ``--schedule FILE``: run this schedule.json (checked: digests, scenario hash,
        proof) instead of reusing ``OUT/schedule.json`` or synthesizing; it carries its
        scenario, so ``scenario`` may be None (given, it must be the schedule's).
    allow_unproven_gains : bool
        Run a schedule whose proof cannot be checked; the run report says "proof not
        checked".
    key_file : str or None
        Shared key file: the schedule is signed and agents accept only signed schedules.
    on_agent_exit : str
        ``restart``, ``continue`` or ``abort`` (:mod:`lpv_bringup.supervisor`).
    hosts : int
        Namespaced hosts (0: none; :mod:`lpv_bringup.netns`).
    link : dict or None
        Faults on one follower host's link (:func:`lpv_bringup.netns.link_faults`).
    rt_priority : int or None
        ``SCHED_RR`` priority (None: auto, 0: off; :mod:`lpv_bringup.cpu_policy`).
    shared_inputs : bool
        Grouped followers share one hub subscription per topic.
    scheduling : str
        ``auto``, ``normal`` or ``batch``.
    live : int or None
        ``--live [PORT]``: the live view's WebSocket port (0: a free one; None: no live
        view; docs/live-view.md).
    live_host : str
        The address the live view binds (``0.0.0.0``: reachable from other machines).
    """

    scenario: str | None = None
    out: str | Path = "out"
    timing: str = "lockstep"
    period: float | None = None
    horizon: float | None = None
    gains: str = "interpolated"
    domain_id: int | None = None
    timeout: float = 5.0
    start_timeout: float = 120.0
    run_timeout: float | None = None
    quiet: bool = False
    analyze_bag: bool = True
    record: bool = True
    agents_per_process: int | str = AUTO
    executor: str = DEFAULT_EXECUTOR
    key_file: str | None = None
    schedule: str | None = None
    allow_unproven_gains: bool = False
    on_agent_exit: str = "restart"
    hosts: int = 0
    link: dict | None = None
    rt_priority: int | None = None
    shared_inputs: bool = True
    scheduling: str = "auto"
    live: int | None = None
    live_host: str = "127.0.0.1"

    def __post_init__(self) -> None:
        for name, value, allowed in (("--timing", self.timing, TIMINGS),
                                     ("--gains", self.gains, GAIN_MODES),
                                     ("--on-agent-exit", self.on_agent_exit, ON_EXIT),
                                     ("--scheduling", self.scheduling, SCHEDULING),
                                     ("--executor", self.executor, EXECUTORS)):
            if value not in allowed:
                raise RunError(f"{name} {value!r} is not one of {', '.join(allowed)}")
        if self.link and not self.hosts:
            raise RunError("--link-delay/--link-loss/--link-cut need --hosts K")
        self.validate()

    def validate(self) -> int:
        """Check every option against the others and the scenario; return the run's steps.

        Cheap and side-effect free: the scenario is read and checked, not solved, and
        nothing is created (the output folder and a missing key file are only checked to
        be makeable).  :meth:`__post_init__` calls it, so every way of starting a run
        (``lpv run``, the ``run`` executable, :func:`~lpv_bringup.runner.run_network`)
        refuses a bad input before the schedule is synthesized.

        Raises
        ------
        RunError, LPVError
            One line naming the option and why.
        """
        from lpv_core.scenario import load_scenario

        for name, value in (("--timeout", self.timeout), ("--start-timeout", self.start_timeout),
                            ("--run-timeout", self.run_timeout), ("--horizon", self.horizon)):
            if value is not None and not _positive(value, MAX_HORIZON):
                raise RunError(f"{name} {value!r}: expected a number in (0, "
                               f"{MAX_HORIZON:g}] s")
        if self.period is not None:
            check_period(self.period)
        _check_choice("--domain-id", self.domain_id, range(ROS_DOMAIN_IDS[0],
                                                           ROS_DOMAIN_IDS[1] + 1), none=True)
        _check_choice("--hosts", self.hosts, [0, *range(2, MAX_HOSTS + 1)])
        _check_choice("--rt-priority", self.rt_priority, range(100), none=True)
        _check_choice("--live", self.live, range(65536), none=True)
        if not isinstance(self.live_host, str) or not self.live_host.strip():
            raise RunError(f"--live-host {self.live_host!r}: expected an address to bind")
        host = (self.link or {}).get("host")
        if host is not None and not (isinstance(host, int) and 0 < host < self.hosts):
            raise RunError(f"--link-host {host!r}: choose a follower host 1..{self.hosts - 1}")
        check_out_dir(self.out)
        if self.key_file:
            check_key_file(self.key_file)
        if self.schedule is not None and not Path(self.schedule).is_file():
            raise RunError(f"--schedule {self.schedule}: no such file (a schedule.json of "
                           "`lpv synth`)")
        if self.schedule is not None:  # the schedule's own scenario, or the given one if
            from .schedule import schedule_scenario  # it is the schedule's (hash)

            sc, _ = schedule_scenario(self.schedule, self.scenario)
        elif self.scenario is None:
            raise RunError("give a scenario (a YAML file or a built-in name) or --schedule "
                           "FILE (a schedule.json carries its scenario)")
        else:
            sc = load_scenario(self.scenario)
        per = self.agents_per_process
        if per != AUTO and (isinstance(per, bool) or not isinstance(per, int)
                            or not 0 <= per <= sc.N):
            raise RunError(f"--agents-per-process {per!r}: expected auto or 1..{sc.N} (the "
                           f"scenario {sc.name} has N = {sc.N} followers)")
        h = self.period or sc.simulation.period
        T = self.horizon or sc.simulation.horizon
        try:
            return check_steps(T, h)
        except LPVError as exc:  # say where each came from: the scenario's or given
            raise RunError(f"{exc} (period from {'--period' if self.period else 'the scenario'}"
                           f", horizon from {'--horizon' if self.horizon else 'the scenario'})"
                           ) from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RunOptions:
        """The options of a parsed `lpv run` command line (:func:`build_parser`)."""
        given = vars(args)
        kw = {f.name: given[f.name] for f in fields(cls) if f.name in given}
        return cls(**kw, link=link_from_args(args))


def _positive(value, hi: float) -> bool:
    """``value`` is a real number in (0, hi]."""
    return (not isinstance(value, bool) and isinstance(value, (int, float))
            and math.isfinite(value) and 0 < value <= hi)


def _check_choice(name: str, value, allowed, none: bool = False) -> None:
    """Refuse ``value`` unless it is one of ``allowed`` integers (or None, with ``none``)."""
    if value is None and none:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value not in allowed:
        raise RunError(f"{name} {value!r} is out of range")


def _default(name: str):
    """The default of the RunOptions field ``name``."""
    f = next(f for f in fields(RunOptions) if f.name == name)
    return None if f.default is MISSING else f.default


def _rt_priority(text: str) -> int | None:
    """``--rt-priority``: 'auto' (None), 0 (off) or a SCHED_RR priority 1-99."""
    if text == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"expected auto, 0 (off) or a priority 1-99, got "
                                         f"{text!r}")
    return value


#: Namespaced hosts of ``--hosts`` (lpv_bringup.netns: 2 .. 64; 0 is off).
MAX_HOSTS = 64


def _hosts(text: str) -> int:
    """``--hosts``: 0 (off) or 2 .. MAX_HOSTS namespaced hosts."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value != 0 and not 2 <= value <= MAX_HOSTS:
        raise argparse.ArgumentTypeError(f"expected 0 (off) or 2-{MAX_HOSTS} hosts (host 0 "
                                         f"runs the plant, followers on 1..K-1), got {text!r}")
    return value


def _agents_per_process(text: str) -> int | str:
    """``--agents-per-process``: 'auto' or an integer >= 1 (at most N: RunOptions.validate)."""
    if text == AUTO:
        return AUTO
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected auto or a number of followers >= 1, got "
                                         f"{text!r}")
    return value


def link_from_args(args: argparse.Namespace) -> dict | None:
    """The ``link`` option from the ``--link-*`` arguments (None: no faults)."""
    cut = getattr(args, "link_cut", None)
    link = {"host": getattr(args, "link_host", None),
            "delay_ms": getattr(args, "link_delay", None),
            "loss_pct": getattr(args, "link_loss", None),
            "emulator": getattr(args, "link_emulator", "auto")}
    if cut:
        at, _, dur = str(cut).partition(":")
        link["cut_at"], link["cut_for"] = float(at), float(dur) if dur else None
    if not (link["delay_ms"] or link["loss_pct"] or cut or link["emulator"] == "relay"):
        return None
    return link


def _run_arguments(p: argparse.ArgumentParser) -> None:
    """What is run: scenario, output, timing, period, horizon, gains."""
    d = _default
    p.add_argument("scenario", nargs="?", default=d("scenario"),
                   help="scenario YAML file or built-in name (e.g. paper_example); with "
                        "--schedule FILE: default the schedule's own")
    p.add_argument("--out", default=d("out"), help="output folder (default %(default)s)")
    p.add_argument("--timing", choices=TIMINGS, default=d("timing"),
                   help="plant timing mode (default %(default)s)")
    p.add_argument("--period", type=period_seconds,
                   default=d("period"),
                   help="control period h [s], at least 1e-05 and at most the horizon "
                        "(default: scenario)")
    p.add_argument("--horizon", type=number(0.0, MAX_HORIZON, lo_open=True, unit="s"),
                   default=d("horizon"),
                   help="horizon [s] (default: scenario)")
    p.add_argument("--gains", choices=GAIN_MODES, default=d("gains"),
                   help="gain schedule mode (default %(default)s)")
    p.add_argument("--timeout", type=number(0.0, 3600.0, lo_open=True, unit="s"),
                   default=d("timeout"),
                   help="lockstep wait for a missing control before giving up [s] "
                        "(default %(default)s)")
    p.add_argument("--key", dest="key_file", default=d("key_file"),
                   help="shared key file: the schedule is signed with it and agents accept "
                        "only signed schedules (a new random key is written if FILE is "
                        "missing)")
    p.add_argument("--schedule", default=d("schedule"), metavar="FILE",
                   help="run this schedule.json (digests, scenario hash and proof checked) "
                        "instead of reusing OUT/schedule.json or synthesizing; it carries "
                        "its scenario (written to OUT/scenario.yaml for the nodes)")
    p.add_argument("--allow-unproven-gains", action="store_true",
                   default=d("allow_unproven_gains"),
                   help="run a schedule whose proof cannot be checked (an older file): gives "
                        "up the check that the gains are Theorem 1's; the report says so")
    p.add_argument("-q", "--quiet", action="store_true", default=d("quiet"),
                   help="no progress output")
    p.add_argument("--no-record", dest="record", action="store_false", default=d("record"),
                   help="do not record the run's topics into DIR/bag")
    p.add_argument("--live", nargs="?", const=LIVE_PORT, default=d("live"),
                   type=integer(0, 65535), metavar="PORT",
                   help=f"serve the run to Foxglove on ws://HOST:PORT (default port "
                        f"{LIVE_PORT}; 0: a free one; docs/live-view.md)")
    p.add_argument("--live-host", default=d("live_host"), dest="live_host", metavar="HOST",
                   help="address the live view binds (default %(default)s; 0.0.0.0: "
                        "reachable from other machines)")


def _deployment_arguments(p: argparse.ArgumentParser) -> None:
    """How it is deployed: domain, processes, executor, CPU policy, exits."""
    d = _default
    p.add_argument("--domain-id", type=integer(*ROS_DOMAIN_IDS), dest="domain_id",
                   default=d("domain_id"),
                   help="ROS_DOMAIN_ID (default: random)")
    p.add_argument("--agents-per-process", type=_agents_per_process, metavar="K|auto",
                   default=d("agents_per_process"), dest="agents_per_process",
                   help="followers per agent process (default auto: one process per "
                        "follower only if the usable cores are at least N + 2, else "
                        "ceil(N / (cores - 2)) per process, at most "
                        f"{MAX_AGENT_PROCESSES} processes; docs/deployment.md; with "
                        "--hosts, auto: one process per follower host); at most N")
    p.add_argument("--executor", choices=EXECUTORS, default=d("executor"),
                   help="executor of every node (default %(default)s; lpv_ros.spin)")
    p.add_argument("--own-inputs", dest="shared_inputs", action="store_false",
                   default=d("shared_inputs"),
                   help="grouped followers each subscribe to their inputs (default: one "
                        "hub subscription per topic and process, agent_group "
                        "--shared-inputs)")
    p.add_argument("--rt-priority", type=_rt_priority, default=d("rt_priority"),
                   metavar="PRIO",
                   help="run plant, agents and recorder SCHED_RR at this priority (1-99) "
                        "once the network is ready; 0: off; default auto: "
                        f"{DEFAULT_RT_PRIORITY} in realtime where permitted, off in lockstep")
    p.add_argument("--scheduling", choices=SCHEDULING, default=d("scheduling"),
                   help="CPU scheduling policy of plant and agents: batch (SCHED_BATCH: "
                        "no preemption on wakeup), normal, or auto (default: batch in "
                        "lockstep, normal in realtime)")
    p.add_argument("--on-agent-exit", choices=ON_EXIT, default=d("on_agent_exit"),
                   dest="on_agent_exit",
                   help="when a follower process or the gain server exits mid-run: restart "
                        "it (default; it rejoins from the latched schedule), continue "
                        "without it (realtime: the plant holds its last u), or abort")


def _host_arguments(p: argparse.ArgumentParser) -> None:
    """Namespaced hosts and the faults of one follower host's link."""
    p.add_argument("--hosts", type=_hosts, default=_default("hosts"),
                   help="run on K network namespaces of their own (root, iproute2): gain "
                        "server, plant, recorder on host 0, followers over hosts 1..K-1, "
                        "UDP only, discovery SUBNET (lpv_bringup.netns)")
    p.add_argument("--link-host", type=integer(1, MAX_HOSTS - 1), dest="link_host",
                   help="the follower host whose link gets the faults (default K-1)")
    p.add_argument("--link-delay", type=number(0.0, 10_000.0, unit="ms"), dest="link_delay",
                   metavar="MS",
                   help="added delay on that link, each way [ms] (tc netem, or a relay)")
    p.add_argument("--link-loss", type=number(0.0, 100.0, unit="%"), dest="link_loss",
                   metavar="PCT",
                   help="loss on that link, each way [%%]")
    p.add_argument("--link-emulator", choices=LINK_EMULATORS, default="auto",
                   dest="link_emulator",
                   help="auto: tc netem where the kernel has it, else the userspace relay")
    p.add_argument("--link-cut", type=link_cut, dest="link_cut", metavar="AT[:FOR]",
                   help="cut that link AT s after the plant starts stepping, restore it "
                        "FOR s later (never without FOR)")


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The `lpv run` arguments, added to ``parser`` (default: a new ``lpv run`` parser).

    Parameters
    ----------
    parser : argparse.ArgumentParser, optional
        The parser (or subparser) to add them to.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = parser or OneLineParser(
        prog="lpv run", description="Run a scenario as a live ROS 2 node network.")
    _run_arguments(p)
    _deployment_arguments(p)
    _host_arguments(p)
    return p

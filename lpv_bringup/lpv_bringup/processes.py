# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The node processes of a live run: their commands, start, restart, sampling and stop.

A node's command is what ``ros2 run PKG EXE --ros-args ...`` runs
(``<prefix>/lib/<pkg>/<exe>``, found through the ament index).  Every process gets a
session of its own (so a signal reaches its whole process group), its output in
``logs/<name>.log``, and is stopped in stages: SIGINT, then SIGTERM, then SIGKILL.
Every process also gets SIGTERM from the kernel when the runner dies (Linux
``PR_SET_PDEATHSIG``), so that no node outlives a runner killed with SIGKILL; the PIDs of
every incarnation, with their start times (``/proc/PID/stat`` field 22), are kept in
``logs/pids.json`` while the run lives, and the next run in the same folder ends whatever
a run killed before its stop left there (:func:`clean_leftovers`): exactly those processes,
a PID and its start time naming one process for the machine's uptime.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from lpv_core.jsondata import write_json_atomic
from lpv_core.stats import memory_mb
from lpv_ros.diagnostics import RESTARTS_ENV

from .cpu_policy import CpuPolicy
from .errors import RunError

__all__ = ["find_executable", "ros_args", "Proc", "ProcessGroup", "stop_all", "clean_leftovers",
           "child_preexec", "start_time", "RESCHEDULE_SECONDS", "autostarting",
           "remap_args"]

#: Seconds after a restart at which a restarted process gets the run's real-time policy
#: (its imports and discovery done; threads it starts later inherit the policy).
RESCHEDULE_SECONDS = 2.0
#: Grace of each stage of :func:`stop_all` after the first (SIGTERM, SIGKILL) [s].
STAGE_SECONDS = 2.0
#: prctl(2) option: the signal a process gets when its parent (the thread that forked it)
#: dies.
PR_SET_PDEATHSIG = 1


def _libc_prctl():
    """Return the C library's ``prctl`` (None where there is none: not Linux)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


#: Looked up once in the runner: the child, between fork and exec, only calls it.
_PRCTL = _libc_prctl()


def child_preexec(then: Callable[[], None] | None = None) -> Callable[[], None]:
    """What a node process runs between fork and exec: die with the runner, then ``then``.

    The child asks the kernel for SIGTERM when its parent dies (``PR_SET_PDEATHSIG``,
    kept across exec), then exits at once if the parent died before that request (its
    parent is no longer the runner), then runs ``then`` (the CPU policy's switch).

    Parameters
    ----------
    then : callable, optional
        A further pre-exec step.
    """
    parent = os.getpid()  # in the runner, before the fork

    def preexec() -> None:
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
            if os.getppid() != parent:  # the runner died before the request took hold
                os._exit(143)
        if then is not None:
            then()

    return preexec


def _stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command's name (field 3 on), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def start_time(pid: int) -> int | None:
    """When process ``pid`` started, in clock ticks since boot (None: no such process).

    With the PID it names one process: the kernel gives a PID again only to a process
    started later.  A zombie keeps its start time until it is reaped.

    Parameters
    ----------
    pid : int
        The process.

    Returns
    -------
    int or None
        ``/proc/PID/stat`` field 22 (``starttime``).
    """
    fields = _stat(pid)
    try:
        return int(fields[19]) if fields is not None else None
    except (IndexError, ValueError):
        return None


def _running(pid: int, started: int) -> bool:
    """Whether the process ``pid`` that started at ``started`` still runs (not a zombie)."""
    fields = _stat(pid)
    return (fields is not None and len(fields) > 19 and fields[0] not in ("Z", "X")
            and fields[19] == str(started))


def find_executable(pkg: str, exe: str) -> Path:
    """Resolve ``ros2 run PKG EXE`` as ros2run does: ``<prefix>/lib/<pkg>/<exe>``.

    Parameters
    ----------
    pkg, exe : str
        The package and its executable.

    Returns
    -------
    pathlib.Path
        The executable under the first entry of AMENT_PREFIX_PATH holding the package's
        marker ``share/ament_index/resource_index/packages/<pkg>``.
    """
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", pkg)
        if marker.is_file():
            path = Path(prefix, "lib", pkg, exe)
            if path.is_file() and os.access(path, os.X_OK):
                return path
            raise RunError(f"package {pkg} found in {prefix} but it has no executable {exe}")
    raise RunError(f"package {pkg} not found on AMENT_PREFIX_PATH: build the workspace "
                   "(bash tools/setup.sh) and `source tools/ros_env.sh`")


def remap_args(remaps: dict) -> list[str]:
    """``-r FROM:=TO`` for every rule of ``remaps`` (name -> new name)."""
    return [a for old, new in remaps.items() for a in ("-r", f"{old}:={new}")]


def ros_args(params: dict, node_name: str, remaps: dict | None = None) -> list[str]:
    """``--ros-args`` naming the node and setting ``params`` (a node's defaults left out).

    Parameters
    ----------
    params : dict
        Parameter name -> value (bool, number, string or list of strings).
    node_name : str
        The node's name (``-r __node:=``).
    remaps : dict, optional
        Further remapping rules, name -> new name (``-r FROM:=TO``).

    Returns
    -------
    list of str
    """
    out = ["--ros-args", "-r", f"__node:={node_name}", *remap_args(remaps or {})]
    for k, v in params.items():
        if v == "" or (isinstance(v, list) and not any(v)):
            continue  # the node's default ('' / []): rcl cannot parse an empty override
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, list):
            v = "[" + ",".join(f"'{x}'" for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return out


def autostarting(cmd: list) -> list:
    """``cmd`` with the node configuring and activating itself (a restart: no manager)."""
    return [c.replace("autostart:=false", "autostart:=true") for c in cmd]


@dataclass
class Proc:
    """One node process and what is measured of it."""

    name: str
    kind: str
    cmd: list
    popen: subprocess.Popen
    log: Path
    env: dict = field(default_factory=dict)
    peak_rss_mb: float = 0.0
    cpu_seconds: float = 0.0  # CPU of the current incarnation
    cpu_before: float = 0.0  # CPU of earlier incarnations (before restarts)
    cpu_at_start: float | None = None  # CPU when the network was ready (start-up done)
    rss_mb: float = 0.0  # resident set at the last sample
    rss_at_start: float | None = None  # ... when the network was ready
    restarts: int = 0
    handled: bool = False  # an exit already dealt with (left down)
    schedule_at: float | None = None  # monotonic time to apply the real-time policy
    pids: list = field(default_factory=list)  # the PID of every incarnation
    started: dict = field(default_factory=dict)  # PID -> its start time (start_time)

    def note_pid(self) -> None:
        """Record the current incarnation's PID and start time."""
        pid = self.popen.pid
        self.pids.append(pid)
        self.started[pid] = start_time(pid)

    @property
    def cpu_total(self) -> float:
        """CPU seconds of every incarnation of this process."""
        return self.cpu_before + self.cpu_seconds

    @property
    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.popen.poll() is None

    def sample(self) -> None:
        """Peak RSS (VmHWM), RSS and CPU time from /proc while the process lives."""
        pid = self.popen.pid
        rss, hwm = memory_mb(pid)
        if math.isfinite(hwm):
            self.peak_rss_mb = max(self.peak_rss_mb, hwm)
        if math.isfinite(rss):
            self.rss_mb = rss
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            tick = os.sysconf("SC_CLK_TCK")
            self.cpu_seconds = (int(stat[11]) + int(stat[12])) / tick
        except (OSError, ValueError, IndexError):
            pass

    def mark_start(self) -> None:
        """Note CPU and RSS now: the network is ready, start-up is over."""
        self.sample()
        self.cpu_at_start, self.rss_at_start = self.cpu_total, self.rss_mb


class ProcessGroup:
    """The processes of one run: start, restart, sample, apply the CPU policy, stop.

    Parameters
    ----------
    logs : pathlib.Path
        Folder of the processes' logs.
    env : dict
        Their environment.
    exes : dict
        Package -> its node executable (:func:`find_executable`).
    policy : CpuPolicy
        The run's CPU policy.
    hosts : lpv_bringup.netns.Hosts, optional
        The namespaced hosts of the run (None: everything on this host).
    """

    def __init__(self, logs: Path, env: dict, exes: dict, policy: CpuPolicy,
                 hosts=None) -> None:
        self.logs, self.env, self.exes = logs, env, exes
        self.policy, self.hosts = policy, hosts
        self.procs: list[Proc] = []
        self.placement: dict[str, int] = {}

    def start(self, name: str, kind: str, pkg: str, params: dict,
              cmd: list | None = None, host: int = 0, remaps: dict | None = None) -> Proc:
        """Start the node ``name`` (``pkg``'s executable with ``params``, or ``cmd``)."""
        cmd = cmd or [str(self.exes[pkg]), *ros_args(params, name, remaps)]
        env = self.env
        if self.hosts is not None:  # on namespaced host `host`: ip netns exec, UDP only
            cmd = [*self.hosts.exec_prefix(host), *cmd]
            env = {**env, **self.hosts.env(host)}
            self.placement[name] = host
        log = self.logs / f"{name}.log"
        p = Proc(name, kind, cmd, self._popen(cmd, env, log, "w", kind), log, env=env)
        p.note_pid()
        self.procs.append(p)
        self._write_pids()
        return p

    @property
    def pids_file(self) -> Path:
        """Where the PIDs of the run's processes are kept (name -> every incarnation's)."""
        return self.logs / "pids.json"

    def _write_pids(self) -> None:
        """Rewrite :attr:`pids_file` (atomically: a reader sees a whole file).

        ``runner`` and ``processes`` (name -> PIDs) name the processes, ``runner_start`` and
        ``start_times`` (PID -> start time) tell them from later ones with the same PID.
        """
        starts = {str(q): t for p in self.procs for q, t in p.started.items() if t is not None}
        try:
            write_json_atomic(self.pids_file, {
                "runner": os.getpid(), "runner_start": start_time(os.getpid()),
                "processes": {p.name: p.pids for p in self.procs}, "start_times": starts})
        except OSError:
            pass  # a record for whoever cleans up, not needed by the run itself

    def _popen(self, cmd: list, env: dict, log: Path, mode: str,
               kind: str) -> subprocess.Popen:
        flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | (os.O_APPEND if mode == "a"
                                                          else os.O_TRUNC)
        try:  # never through a link planted in the output folder
            fh = os.fdopen(os.open(log, flags, 0o644), mode)
        except OSError as exc:
            raise RunError(f"{log}: cannot write the node's log ({exc.strerror}; a "
                           "symbolic link there is not followed)") from None
        if mode == "a":
            fh.write(f"\n--- restarted by lpv run at {time.strftime('%H:%M:%S')} ---\n")
            fh.flush()
        try:
            return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=child_preexec(self.policy.preexec(kind)))
        finally:
            fh.close()

    def restart(self, p: Proc) -> None:
        """Start a process that exited again, with the same command (its log appended)."""
        p.sample()
        p.cpu_before += p.cpu_seconds
        p.cpu_seconds = 0.0
        # the node's /diagnostics say how often it was restarted (lpv_ros.diagnostics)
        env = {**(p.env or self.env), RESTARTS_ENV: str(p.restarts + 1)}
        p.popen = self._popen(autostarting(p.cmd), env, p.log, "a", p.kind)
        p.note_pid()
        p.restarts += 1
        self._write_pids()
        # the real-time policy once its start-up is done, as for the first start
        p.schedule_at = time.monotonic() + RESCHEDULE_SECONDS

    def network_ready(self) -> None:
        """The network is ready: real-time policy where due, CPU and RSS marks."""
        for p in self.procs:
            if p.alive:
                self.policy.make_realtime(p.popen.pid, p.kind)
        for p in self.procs:
            p.mark_start()

    def sample(self) -> None:
        """Sample every process; apply the policy to restarted ones once due."""
        now = time.monotonic()
        for p in self.procs:
            p.sample()
            if p.schedule_at is not None and now >= p.schedule_at:
                p.schedule_at = None
                if p.alive:
                    self.policy.make_realtime(p.popen.pid, p.kind)


def stop_all(procs: list[Proc], grace: float = 5.0) -> None:
    """SIGINT every live process, then SIGTERM and SIGKILL stragglers.

    Parameters
    ----------
    procs : list of Proc
        The processes (each is its own process group).
    grace : float, optional
        Seconds they get to end after SIGINT; SIGTERM and SIGKILL get
        :data:`STAGE_SECONDS` each.
    """
    stages = ((signal.SIGINT, grace), (signal.SIGTERM, STAGE_SECONDS),
              (signal.SIGKILL, STAGE_SECONDS))
    for sig, wait in stages:
        alive = [p for p in procs if p.alive]
        if not alive:
            return
        for p in alive:
            try:
                os.killpg(p.popen.pid, sig)
            except ProcessLookupError:
                pass
        end = time.perf_counter() + wait
        for p in alive:
            try:
                p.popen.wait(timeout=max(0.0, end - time.perf_counter()))
            except subprocess.TimeoutExpired:
                pass


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(
            errors="replace")
    except OSError:
        return ""


def _another_runner(record: dict) -> int | None:
    """The PID of the live ``lpv run`` a pids.json names (None: it is gone, or it is us)."""
    runner = int(record.get("runner") or 0)
    if not runner or runner == os.getpid():
        return None
    started = record.get("runner_start")
    if started is not None:
        return runner if _running(runner, int(started)) else None
    cmd = _cmdline(runner)  # a record without start times: the runner's command line
    return runner if "lpv" in cmd and "run" in cmd else None


def _signal(pid: int, sig: int) -> None:
    """Signal ``pid``'s process group if it leads one (every node does), else ``pid``."""
    try:
        if os.getpgid(pid) == pid:
            os.killpg(pid, sig)
        else:
            os.kill(pid, sig)
    except OSError:
        pass


def clean_leftovers(logs: Path, out: Path, wait: float = 5.0) -> list[int]:
    """End the node processes a killed run left in ``out``; return their PIDs.

    ``logs/pids.json`` names every process a run started, each PID with its start time.
    Its nodes die with their runner (``PR_SET_PDEATHSIG``), but one that ignores or
    outlives that SIGTERM (stuck in a DDS call) would disturb the next run on its domain.
    A PID counts as the old run's only if the process of that PID started at the recorded
    time, so a PID the kernel gave to another process since is left alone (whatever its
    command line says), and so is a PID recorded without a start time.  Its process group
    gets SIGTERM, then SIGKILL after ``wait`` seconds.

    Parameters
    ----------
    logs : pathlib.Path
        The run's logs folder (``pids.json``).
    out : pathlib.Path
        The run's folder (named in the error).
    wait : float, optional
        Seconds each signal gets.

    Returns
    -------
    list of int
        The PIDs that were the old run's and still ran.

    Raises
    ------
    RunError
        If the runner named in the file is alive: another ``lpv run`` uses this folder.
    """
    import json

    try:
        record = json.loads((logs / "pids.json").read_text())
        pids = sorted({int(q) for v in record.get("processes", {}).values() for q in v})
        starts = {int(q): int(t) for q, t in (record.get("start_times") or {}).items()}
        runner = _another_runner(record)
    except (OSError, ValueError, TypeError, AttributeError):
        return []
    if runner is not None:
        raise RunError(f"another lpv run (pid {runner}) is using {out}: stop it or choose "
                       "another --out")
    left = [q for q in pids if q != os.getpid() and q in starts and _running(q, starts[q])]
    for sig, grace in ((signal.SIGTERM, wait), (signal.SIGKILL, wait)):
        alive = [q for q in left if _running(q, starts[q])]
        if not alive:
            break
        for q in alive:
            _signal(q, sig)
        until = time.monotonic() + grace
        while time.monotonic() < until and any(_running(q, starts[q]) for q in alive):
            time.sleep(0.05)  # polling the processes' state, not a synchronisation sleep
    return left

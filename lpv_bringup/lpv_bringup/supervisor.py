# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Supervising a live run until the plant exits: exits of other nodes, readiness, progress.

An agent (or agent group) or the gain server that exits mid-run is restarted
(``restart``, the default: it rejoins from the latched schedule), left down
(``continue``: the realtime plant holds its last u and records the gap), or ends the run
(``abort``).  Any other process exiting (the recorder: the bag would be incomplete) ends
the run.  When the plant's ready file appears the run's real-time policy is applied and
every process's CPU and RSS are marked, so that the per-step figures exclude start-up.
Every process's memory (``/proc/PID/status``: VmRSS, and VmHWM, its peak) is read every
:data:`SAMPLE_SECONDS`, the plant's at every poll (it exits by itself; the others are
read once more by the runner just before it stops them).
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

from .errors import RunError
from .processes import Proc, ProcessGroup
from .readiness import plant_ready

__all__ = ["ON_EXIT", "MAX_RESTARTS", "PROGRESS_SECONDS", "Supervisor", "ProgressEcho",
           "exit_words", "signal_name"]

#: What `lpv run` does when a follower process (or the gain server) exits mid-run.
ON_EXIT = ("restart", "continue", "abort")
#: Restarts of one process at most; after that it is left down.
MAX_RESTARTS = 5
#: Process kinds whose exit the run survives (the others end it).
SURVIVABLE_KINDS = ("agent", "gain_server")
#: Process kinds the run does not depend on: an exit is recorded and left down, whatever
#: ``--on-agent-exit`` says (the live view, lpv_bringup.live).
OPTIONAL_KINDS = ("live_view",)
#: Process kinds that exit once their work is done (the lifecycle manager, once every node
#: is active): the runner judges their exit code itself.
FINITE_KINDS = ("lifecycle",)
#: Seconds between two progress lines of a realtime run.
PROGRESS_SECONDS = 2.0
#: Poll interval of the supervision loop, and of CPU sampling [s].
POLL_SECONDS = 0.05
SAMPLE_SECONDS = 0.5


def signal_name(code: int | None) -> str | None:
    """The signal that ended a process of return code ``code`` (None: it exited)."""
    if code is None or code >= 0:
        return None
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def exit_words(code: int | None) -> str:
    """How a process ended: ``exited with code -9 (killed by SIGKILL)``, ``... code 1``."""
    sig = signal_name(code)
    return f"exited with code {code}" + (f" (killed by {sig})" if sig else "")


class ProgressEcho:
    """Echo the newest progress line of the plant's log, every :data:`PROGRESS_SECONDS`."""

    def __init__(self, log: Path, say: Callable[[str], None]) -> None:
        self.log, self.say, self.pos, self.last = log, say, 0, 0.0

    def poll(self) -> None:
        """Read what the log gained and echo its last progress line, if due."""
        now = time.perf_counter()
        if now - self.last < PROGRESS_SECONDS:
            return
        self.last = now
        try:
            with open(self.log) as fh:
                fh.seek(self.pos)
                text = fh.read()
                self.pos = fh.tell()
        except OSError:
            return
        lines = [ln for ln in text.splitlines() if "progress:" in ln]
        if lines:
            self.say("[run] " + lines[-1].split("progress:", 1)[1].strip())


class Supervisor:
    """Wait for the plant to exit and deal with what happens meanwhile.

    Parameters
    ----------
    group : ProcessGroup
        The run's processes.
    ready_file : pathlib.Path
        The plant's ready file.
    on_exit : str
        One of :data:`ON_EXIT`.
    say : callable
        Progress output.
    progress : callable, optional
        Where the plant's progress lines go (None: not echoed).
    check : callable, optional
        Called every poll: raises a stop request that is due (the runner's).
    """

    def __init__(self, group: ProcessGroup, ready_file: Path, on_exit: str,
                 say: Callable[[str], None],
                 progress: Callable[[str], None] | None = None,
                 check: Callable[[], None] | None = None) -> None:
        if on_exit not in ON_EXIT:
            raise RunError(f"--on-agent-exit {on_exit!r} is not one of {', '.join(ON_EXIT)}")
        self.group, self.ready_file, self.on_exit = group, ready_file, on_exit
        self.say, self.progress, self.check = say, progress, check
        self.events: list[dict] = []  # process exits and what was done (run.json)
        self.ready: dict | None = None  # the plant's ready mapping once it appeared
        self.t0 = time.perf_counter()

    def run(self, plant: Proc, limit: float) -> None:
        """Supervise until ``plant`` exits (RunError after ``limit`` s from the start)."""
        echo = ProgressEcho(plant.log, self.progress) if self.progress else None
        last_sample = 0.0
        while plant.alive:
            if self.check is not None:
                self.check()
            now = time.perf_counter()
            if now - self.t0 > limit:
                raise RunError(f"the run did not finish within {limit:.0f} s "
                               f"(see {plant.log.parent})")
            for p in self.group.procs:
                if p is not plant and not p.handled and not p.alive:
                    self._exited(p, now)
            self._watch_ready()
            if now - last_sample > SAMPLE_SECONDS:
                self.group.sample()
                last_sample = now
            else:  # the plant ends on its own: its peak (VmHWM) read within a poll of it
                plant.sample()
            if echo is not None and self.ready is not None:
                echo.poll()
            time.sleep(POLL_SECONDS)  # process supervision poll, not a synchronisation sleep
        if self.ready is None:  # a run shorter than one poll: its start time, no marks
            self.ready = plant_ready(self.ready_file)
        if plant.popen.returncode is not None and plant.popen.returncode < 0:
            self.plant_exit(plant)  # killed: no verdict of its own, the event says so

    def _event(self, p: Proc, now: float, action: str) -> dict:
        """run.json's record of ``p``'s exit (``signal`` too when a signal killed it)."""
        code = p.popen.returncode
        ev = {"name": p.name, "kind": p.kind, "code": code,
              "wall_seconds": round(now - self.t0, 3), "action": action}
        if code is not None and code < 0:
            ev["signal"] = signal_name(code)
        return ev

    def plant_exit(self, plant: Proc) -> dict:
        """Record that the plant ended the run (once); return the event."""
        for ev in self.events:
            if ev["name"] == plant.name and ev["action"] == "ended the run":
                return ev
        ev = self._event(plant, time.perf_counter(), "ended the run")
        self.events.append(ev)
        return ev

    def _watch_ready(self) -> None:
        """Once the plant's ready file appears: real-time policy, CPU and RSS marks."""
        if self.ready is not None:
            return
        self.ready = plant_ready(self.ready_file)
        if self.ready is not None:
            self.group.network_ready()

    def _exited(self, p: Proc, now: float) -> None:
        """Restart ``p``, leave it down or end the run, as the policy says."""
        how = exit_words(p.popen.returncode)
        if p.kind in FINITE_KINDS:
            p.handled = True
            return
        if p.kind in OPTIONAL_KINDS:  # the control loop never depended on it
            self.say(f"[run] {p.name} {how}: the run goes on without it")
            p.handled = True
            self.events.append(self._event(p, now, "left down"))
            return
        if self.on_exit == "abort" or p.kind not in SURVIVABLE_KINDS:
            # run.json's process_events names it (failed_report)
            self.events.append(self._event(p, now, "ended the run"))
            how = how.replace("exited", "exited early", 1)
            raise RunError(f"{p.name} {how} (see {p.log})")
        if self.on_exit == "restart" and p.restarts < MAX_RESTARTS:
            self.say(f"[run] {p.name} {how}: restarting it "
                     f"({p.restarts + 1}/{MAX_RESTARTS})")
            ev = self._event(p, now, "restarted")
            self.group.restart(p)
        else:
            self.say(f"[run] {p.name} {how}: the run goes on without it")
            p.handled = True
            ev = self._event(p, now, "left down")
        self.events.append(ev)

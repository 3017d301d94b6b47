# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``lpv run --live [PORT]``: the live view (``lpv_live``'s ``live_view``) as one more process.

The live view is started first (its imports and its WebSocket server take a second or two,
while the recorder, the gain server and the followers start), as kind ``live_view``: normal
scheduling, never in the run's real-time policy (:mod:`lpv_bringup.cpu_policy` lists only
plant, agents and recorder), and a run does not depend on it: its exit is recorded in
``process_events`` (``left down``) and neither restarts it nor ends or degrades the run.
It only subscribes, so the plant's foreign-writer watch has nothing to see.

Before the plant starts, the runner waits (at most :data:`START_SECONDS`) for the view's
ready file (``logs/live_view.ready``: its URL, once it has subscribed to every topic of
the network) and prints ``[run] live view: ws://HOST:PORT``.  In lockstep the plant then
also waits for the view's readers by name before step 0 (a lockstep run can be over in a
second: a view that joined late would miss it, and J(t) would not start at step 0); in
realtime it never waits for it.  A view that is not ready in time is left to join late.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from .processes import Proc, ProcessGroup, find_executable, ros_args
from .readiness import POLL_SECONDS, read_json

__all__ = ["LIVE_NODE", "LIVE_KIND", "START_SECONDS", "LiveProcess", "expected"]

#: The live view's node (and process) name.
LIVE_NODE = "live_view"
#: Its process kind (run.json ``cpu_seconds_per_step``, ``process_events``).
LIVE_KIND = "live_view"
#: Longest wait for the view's ready file before the plant starts anyway [s].
START_SECONDS = 30.0


class LiveProcess:
    """The live view of one run: start it, wait for its URL, report it.

    Parameters
    ----------
    group : ProcessGroup
        The run's processes.
    logs : pathlib.Path
        The run's logs folder (the view's ready and summary files).
    say : callable
        Progress output.
    """

    def __init__(self, group: ProcessGroup, logs: Path, say: Callable[[str], None]) -> None:
        self.group, self.say = group, say
        self.ready_file = logs / "live_view.ready"
        self.summary_file = logs / "live_view.json"
        self.proc: Proc | None = None
        self.ready: dict | None = None

    def start(self, opts, N: int, h: float, T: float, scenario: str | None = None) -> Proc:
        """Start the view with the run's scenario, timing, period and horizon.

        ``scenario``: what the nodes load (default ``opts.scenario``; the runner passes the
        file of a schedule's own scenario when none was given).
        """
        for f in (self.ready_file, self.summary_file):
            f.unlink(missing_ok=True)  # a previous run's
        params = {"port": int(opts.live), "host": opts.live_host, "num_followers": int(N),
                  "scenario": str(scenario or opts.scenario or ""), "timing": opts.timing,
                  "period": float(h),
                  "horizon": float(T), "ready_file": str(self.ready_file.resolve()),
                  "summary_file": str(self.summary_file.resolve())}
        cmd = [str(find_executable("lpv_live", "live_view")), *ros_args(params, LIVE_NODE)]
        self.proc = self.group.start(LIVE_NODE, LIVE_KIND, "lpv_live", params, cmd=cmd)
        return self.proc

    def wait(self, timeout: float) -> dict | None:
        """Wait for the view's ready file (or its exit, or ``timeout``); print its URL."""
        until = time.perf_counter() + timeout
        while self.ready is None:
            self.ready = read_json(self.ready_file)
            if self.ready is not None:
                self.say(f"[run] live view: {self.ready['url']} (Foxglove: Open connection, "
                         "Foxglove WebSocket; docs/live-view.md)")
                break
            if not self.proc.alive:
                self.say(f"[run] the live view exited with code {self.proc.popen.returncode} "
                         f"(see {self.proc.log}): the run goes on without it")
                break
            if time.perf_counter() > until:
                self.say(f"[run] the live view is not ready after {timeout:.0f} s: the run "
                         "starts without waiting for it")
                break
            time.sleep(POLL_SECONDS)  # polling a file the view writes, as for the recorder
        return self.ready

    def report(self) -> dict:
        """run.json's ``live_view``: its URL and its summary (clients, drops, losses)."""
        return {"url": (self.ready or {}).get("url"), "ready": self.ready is not None,
                "summary": read_json(self.summary_file)}


def expected(view: LiveProcess | None, timing: str) -> list[str]:
    """The plant's ``expected_readers`` for the view: itself in lockstep once ready."""
    if view is None or timing != "lockstep" or view.ready is None or not view.proc.alive:
        return []
    return [LIVE_NODE]

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The CPU scheduling policy of a live run's processes (``--rt-priority``, ``--scheduling``).

Two policies, chosen once per run by :meth:`CpuPolicy.resolve`:

- real time (``--rt-priority``): plant, agents and recorder run ``SCHED_RR`` at one
  priority, set on every thread once the network is ready (a start-up at real-time
  priority, imports and the discovery of every participant, starves the recorder and the
  gain server); the default ``auto`` uses :data:`DEFAULT_RT_PRIORITY` in realtime runs
  where the user may, and nothing in lockstep;
- batch (``--scheduling``): plant and agents run ``SCHED_BATCH`` from exec (lockstep's
  default).  A lockstep step is a batch computation; under ``SCHED_OTHER`` every
  publication wakes a reader that preempts the writer at once, cutting a step into many
  context switches, while a ``SCHED_BATCH`` thread does not preempt on wakeup.  Measured in
  bench/RESULTS.md: +40 % lockstep steps/s one process per follower, +45 % grouped.  Not
  for realtime, where a woken agent that waits for a time slice is late.

Why round robin, and the recorder at the same priority: a reliable writer whose reader's
shared-memory queue is full waits by yielding, and a yield only lets threads of the same
priority run.  With the recorder below the control loop it would never drain that queue;
at one priority in round robin a yield reaches it and no thread holds a core for longer
than a quantum.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass

from .errors import RunError

__all__ = ["DEFAULT_RT_PRIORITY", "RT_POLICY", "RT_KINDS", "BATCH_KINDS", "SCHEDULING",
           "CpuPolicy", "rt_priority_available", "set_policy", "batch_preexec"]

#: ``SCHED_RR`` priority of ``--rt-priority auto`` in realtime: low enough to leave the
#: kernel's own real-time threads above it.
DEFAULT_RT_PRIORITY = 10
#: The real-time policy (None where the platform has none).
RT_POLICY = getattr(os, "SCHED_RR", None)
#: Process kinds that run at the real-time priority (the gain server, idle once its
#: schedule is latched, stays normal).
RT_KINDS = ("plant", "agent", "recorder")
#: Process kinds that run ``SCHED_BATCH`` with ``--scheduling batch``.
BATCH_KINDS = ("plant", "agent")
#: ``--scheduling``: auto (batch in lockstep, normal in realtime), normal, batch.
SCHEDULING = ("auto", "normal", "batch")


def rt_priority_available(priority: int) -> bool:
    """Whether this user may make a process ``SCHED_RR`` at ``priority`` (tried on a child).

    Parameters
    ----------
    priority : int
        The real-time priority, 1..99.

    Returns
    -------
    bool
        True if a child process could switch itself to that policy and priority.
    """
    if priority <= 0 or RT_POLICY is None:
        return False
    code = ("import os; os.sched_setscheduler(0, os.SCHED_RR, "
            f"os.sched_param({int(priority)}))")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True,
                              timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def set_policy(pid: int, policy: int, priority: int = 0) -> int:
    """Give every thread of ``pid`` the scheduling ``policy``; return how many it did.

    Parameters
    ----------
    pid : int
        The process.
    policy : int
        ``os.SCHED_RR`` or ``os.SCHED_FIFO`` (with ``priority`` 1..99),
        ``os.SCHED_BATCH`` or ``os.SCHED_OTHER`` (``priority`` 0).
    priority : int, optional
        The static priority.

    Returns
    -------
    int
        The number of threads whose policy was set.
    """
    done = 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for tid in tids:
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
            done += 1
        except (OSError, ValueError):  # a thread that ended, or not permitted
            pass
    return done


def batch_preexec() -> None:
    """In the child before exec: ``SCHED_BATCH``, inherited by every thread it starts."""
    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


@dataclass(frozen=True)
class CpuPolicy:
    """The policy of one run: a real-time priority (0: none) and whether batch is on."""

    rt_priority: int = 0
    batch: bool = False

    @classmethod
    def resolve(cls, timing: str, rt_priority: int | None, scheduling: str,
                say: Callable[[str], None]) -> CpuPolicy:
        """The policy of a run from its options (``None`` priority: auto).

        Parameters
        ----------
        timing : str
            ``lockstep`` or ``realtime``.
        rt_priority : int or None
            ``--rt-priority``: None (auto), 0 (off) or 1..99.
        scheduling : str
            One of :data:`SCHEDULING`.
        say : callable
            Progress output (says when an explicit priority is not permitted).

        Returns
        -------
        CpuPolicy
        """
        if scheduling not in SCHEDULING:
            raise RunError(f"--scheduling {scheduling!r} is not one of "
                           f"{', '.join(SCHEDULING)}")
        if scheduling == "auto":
            scheduling = "batch" if timing == "lockstep" else "normal"
        batch = scheduling == "batch" and hasattr(os, "SCHED_BATCH")
        return cls(_priority(timing, rt_priority, say), batch)

    @property
    def name(self) -> str:
        """The policy of plant and agents as run.json says it: rr, batch or normal."""
        return "rr" if self.rt_priority else "batch" if self.batch else "normal"

    def preexec(self, kind: str) -> Callable[[], None] | None:
        """What a process of ``kind`` runs before exec (``SCHED_BATCH``), or None."""
        return batch_preexec if self.batch and kind in BATCH_KINDS else None

    def make_realtime(self, pid: int, kind: str) -> None:
        """``SCHED_RR`` for every thread of ``pid`` if its kind runs real time here."""
        if self.rt_priority and kind in RT_KINDS:  # real time wins over batch
            set_policy(pid, RT_POLICY, self.rt_priority)


def _priority(timing: str, rt_priority: int | None, say: Callable[[str], None]) -> int:
    """The real-time priority in effect (0: none) for ``--rt-priority``."""
    if rt_priority is None:  # auto: realtime runs only, silently off where not permitted
        want = DEFAULT_RT_PRIORITY if timing == "realtime" else 0
        return want if want and rt_priority_available(want) else 0
    if not 0 <= rt_priority <= 99:
        raise RunError(f"--rt-priority {rt_priority}: expected auto, 0 (off) or 1..99")
    if rt_priority and not rt_priority_available(rt_priority):
        say(f"[run] --rt-priority {rt_priority}: SCHED_RR is not permitted here: "
            "plant, agents and recorder run at normal priority")
        return 0
    return rt_priority

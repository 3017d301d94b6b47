# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""One way to run nodes: the executor, the spin loop and a clean shutdown on signals.

Every node drives its executor with a loop of ``spin_once(timeout_sec=...)`` (or a
:class:`WaitLoop`), and SIGINT/SIGTERM only set a flag that ends the loop: no exception
is raised inside a callback, a publisher waiting for acknowledgements or a context being
shut down, so no log ends in a traceback.

Two executors (:data:`EXECUTORS`).  ``waitset`` (the default) blocks in one rcl wait set
over just the subscriptions that wake a node each step (an agent's last input, the
lockstep plant's controls; :class:`WakeSource`), subscriptions of the node itself in a
callback group no executor runs (:mod:`lpv_ros.drain`), and hands everything else
(schedules, timers, parameter services, graph checks) to a SingleThreadedExecutor that
it services without blocking every :data:`COLD_SECONDS`, or blocks in while there is
nothing to wake for (an agent before its schedule).  ``single`` runs everything,
every per-step message a callback, on the SingleThreadedExecutor: the plain rclpy
baseline (``bench/bench_floor.py`` measures the least a wait set process can cost).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import rclpy
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.signals import SignalHandlerOptions

from lpv_core import stop_request
from lpv_ros import rclpy_private, topics
from lpv_ros.topics import DEFAULT_EXECUTOR, EXECUTORS

__all__ = ["EXECUTORS", "DEFAULT_EXECUTOR", "make_executor", "Stopper", "spin_until",
           "init", "shutdown", "run_node", "WakeSource", "spin_waitset", "spin_loop", "WaitLoop",
           "scheduling_policy"]

#: Longest a spin_once blocks, so a stop request is seen within this time [s].
SPIN_TIMEOUT = 0.1
#: ``waitset``: period at which the executor of the slow entities is serviced [s].  One
#: wait of the SingleThreadedExecutor costs ~120 us (measured, rclpy 7.1.6): at 5 Hz that
#: is 0.06 % of a core per process; what it serves (schedule updates, 1 s graph checks,
#: the lockstep plant's watchdog, parameter services) waits <= 0.2 s.  Each service runs
#: every callback ready then (one wait), at most :data:`COLD_MAX`.
COLD_SECONDS = 0.2
COLD_MAX = 256
#: :class:`WaitLoop`: a turn runs ready callbacks of the executor until this long [s]
#: has passed (one at least), the rest at the next turn's start.
SLICE_SECONDS = 0.0005
#: :func:`spin_loop` looks at the context every this many turns (a wait loop turns once
#: a step; a shutdown context is seen within a fraction of a second at 200 Hz).
CONTEXT_TURNS = 32


def scheduling_policy() -> str:
    """Return the calling thread's CPU scheduling policy: normal, batch, fifo, rr or idle.

    ``lpv run`` sets it per process kind (``--scheduling``, ``--rt-priority``); nodes
    report it so a run shows what it ran with.
    """
    try:
        policy = os.sched_getscheduler(0)
    except (AttributeError, OSError):
        return "unknown"
    names = {getattr(os, f"SCHED_{k.upper()}", None): k
             for k in ("other", "batch", "fifo", "rr", "idle")}
    name = names.get(policy, str(policy))
    return "normal" if name == "other" else name


def make_executor(kind: str = DEFAULT_EXECUTOR, context=None) -> Executor:
    """Return the SingleThreadedExecutor of ``kind`` (``waitset``: the slow side of a WaitLoop).

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`EXECUTORS`.
    """
    if kind in EXECUTORS:
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor {kind!r} is not one of {', '.join(EXECUTORS)}")


class Stopper:
    """SIGINT/SIGTERM handlers that only record the request (see the module notes)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        #: signals received so far (the recorder: the first drains, the second stops at once)
        self.count = 0
        self._previous: dict = {}

    def install(self) -> Stopper:
        """Install the handlers for SIGINT and SIGTERM (main thread only).

        A signal the executable recorded while it was starting
        (:mod:`lpv_core.stop_request`) is taken over: the node stops at its first look.
        """
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        early = stop_request.requested()
        if early is not None:
            self._handler(early, None)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def _handler(self, signum, _frame) -> None:
        self.signal = signum
        self.count += 1
        self.event.set()

    @property
    def stopped(self) -> bool:
        """True once a stop was requested."""
        return self.event.is_set()


def init(args: list[str] | None = None) -> Stopper:
    """rclpy.init without rclpy's signal handlers, and our flag-setting ones installed.

    A node's process: the run's Fast DDS profile first, if none is named
    (:func:`lpv_ros.topics.hand_run_profile`: a node started by hand gets it too).
    """
    topics.hand_run_profile()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return Stopper().install()


def spin_until(executor: Executor, stopper: Stopper,
               done: Callable[[], bool] = lambda: False,
               timeout: float = SPIN_TIMEOUT) -> None:
    """Spin until a signal, ``done()``, or the context is shut down.

    Everything allocated while setting up (modules, nodes, tables) is moved out of the
    garbage collector's generations first (``gc.freeze``), so a collection in the hot path
    only scans what the loop itself allocates.
    """
    gc.collect()
    gc.freeze()
    context = executor.context
    while not stopper.stopped and not done() and context.ok():
        executor.spin_once(timeout_sec=timeout)


def shutdown(executor: Executor | None, nodes: Iterable) -> None:
    """Shut the executor down, destroy the nodes, shut the context down; never raises."""
    for step in ([lambda: executor.shutdown()] if executor is not None else []) + \
            [lambda n=n: n.destroy_node() for n in nodes] + [rclpy.try_shutdown]:
        try:
            step()
        except Exception:  # noqa: BLE001 - teardown must finish; nothing left to report to
            pass


def run_node(stopper: Stopper, node, loop: Callable | None = None,
             kind: str | None = None) -> None:
    """Spin one node until a signal (or ``loop(executor, stopper)`` returns), then shut down.

    The executor is ``kind``, else the node's ``executor_kind`` parameter, else the default.
    """
    executor = make_executor(kind or getattr(node, "executor_kind", DEFAULT_EXECUTOR))
    try:
        executor.add_node(node)
        (loop or spin_until)(executor, stopper)
    finally:
        shutdown(executor, [node])


class WakeSource(Protocol):
    """Per-step inputs read from a wait set (``waitset`` executor), not by an executor."""

    def wake_subscriptions(self) -> Sequence:
        """Return the subscriptions whose data should wake the loop now (may change).

        Return the same list object for as long as the set is unchanged, and a new one
        when it changes (never mutate it in place): the loop caches the handles it adds
        to its wait set by the identity of these lists.
        """

    def wake_timeout(self) -> float:
        """Return the seconds until :meth:`on_wake` is due without data (inf: never)."""

    def on_wake(self, ready: set[int] | None) -> None:
        """Take and handle what is queued.

        ``ready`` holds the ready subscriptions' handle pointers, or is None when the
        loop polls every source.
        """


class WaitLoop:
    """One rcl wait set over the sources' wake subscriptions, the executor on the side.

    Each turn waits for data on any wake subscription (or a source's timeout, the
    caller's deadline, or an overdue service of the executor) and calls every source's
    ``on_wake``.  Every ``cold_seconds`` the executor is serviced at the start of a
    turn, so right after the work of the one before (a hub's answer, the realtime
    plant's tick: the slack of the step), for :data:`SLICE_SECONDS` a turn (one callback
    at least): the node's periodic work (graph checks, /diagnostics, match reports:
    0.5-2.5 ms each at N = 50, measured) is spread over steps instead of one block of
    up to 6 ms that made a step late once a second.  Once none is ready, every source
    is polled (what a wake missed is taken then).  A loop that no wake turns wakes for
    the service once it is ``cold_seconds`` overdue.  Without any wake subscription it
    blocks in the executor (an agent before its schedule) or, given a deadline, sleeps
    to it (the realtime plant between ticks).
    """

    def __init__(self, executor: Executor, sources: Callable[[], Sequence[WakeSource]],
                 cold_seconds: float = COLD_SECONDS):
        self.executor = executor
        self.sources = sources
        self.cold_seconds = cold_seconds
        self._ws = None
        self._size = -1
        self._next_cold = 0.0
        self._wake_lists: list = []  # the sources' wake lists last seen, and ...
        self._handles: list = []  # ... the subscription handles they gave

    def defer_service(self, seconds: float) -> None:
        """Service the executor (and poll the sources) in ``seconds``, then every ``seconds``."""
        self.cold_seconds = seconds
        self._next_cold = time.monotonic() + seconds

    def service(self) -> int:
        """Run every callback of the executor that is ready now (no blocking); count them."""
        return self._run_ready(math.inf)[0]

    def _run_ready(self, end: float) -> tuple[int, bool]:
        """Run ready callbacks (one at least) until none is left or monotonic time ``end``.

        Return how many ran and whether ``end`` stopped them (some may be left).
        """
        n = 0
        while n < COLD_MAX:
            try:
                handler, _entity, _node = self.executor.wait_for_ready_callbacks(
                    timeout_sec=0.0)
            except (TimeoutException, ShutdownException, ExternalShutdownException,
                    ConditionReachedException):
                break
            handler()
            if handler.exception() is not None:  # as Executor.spin_once does
                raise handler.exception()
            n += 1
            if time.monotonic() >= end:
                return n, True
        return n, False

    def _serve_slice(self) -> None:
        """Run ready callbacks of the executor for at most :data:`SLICE_SECONDS`.

        One at least; none left: poll the sources, and the next service is due later.
        """
        if self._run_ready(time.monotonic() + SLICE_SECONDS)[1]:
            return  # the rest at the next turn's start
        self._next_cold = time.monotonic() + self.cold_seconds
        for src in self.sources():
            src.on_wake(None)

    def turn(self, until: float = math.inf) -> None:
        """Wait once (at most to monotonic time ``until``) and handle what woke the loop."""
        if time.monotonic() >= self._next_cold:
            self._serve_slice()
        sources = self.sources()
        lists = [src.wake_subscriptions() for src in sources]
        cached = self._wake_lists  # held, so no new list can reuse a cached one's id
        if len(lists) != len(cached) or any(a is not b for a, b in zip(lists, cached)):
            self._wake_lists = lists  # a wake set changed: collect the handles again
            self._handles = [rclpy_private.subscription_handle(sub) for x in lists for sub in x]
        subs = self._handles
        now = time.monotonic()
        timeout = min(self._next_cold + self.cold_seconds - now, SPIN_TIMEOUT, until - now,
                      *(src.wake_timeout() for src in sources))
        timeout = max(0.0, timeout)
        if not subs:
            if math.isfinite(until):
                time.sleep(timeout)
            else:
                self.executor.spin_once(timeout_sec=timeout)
        else:
            if len(subs) != self._size:
                self._ws = rclpy_private.wait_set(len(subs), self.executor.context)
                self._size = len(subs)
            ready = rclpy_private.wait_ready(self._ws, subs, int(timeout * 1e9))
            for src in sources:
                if ready:
                    src.on_wake(ready)
                elif src.wake_timeout() <= 0.0:
                    src.on_wake(None)


def spin_waitset(executor: Executor, stopper: Stopper,
                 sources: Callable[[], Sequence[WakeSource]],
                 done: Callable[[], bool] = lambda: False) -> None:
    """:func:`spin_until` for the ``waitset`` executor: a :class:`WaitLoop` until stopped."""
    spin_loop(WaitLoop(executor, sources), stopper, done)


def spin_loop(loop: WaitLoop, stopper: Stopper,
              done: Callable[[], bool] = lambda: False) -> None:
    """Turn ``loop`` until a signal, ``done()``, or the context is shut down.

    As :func:`spin_until`, everything allocated while setting up leaves the garbage
    collector's generations first (``gc.freeze``).  The context (a lock) is looked at
    every :data:`CONTEXT_TURNS` turns; a signal and ``done`` at every turn.
    """
    gc.collect()
    gc.freeze()
    context = loop.executor.context
    turns = 0
    while not stopper.stopped and not done():
        if not turns % CONTEXT_TURNS and not context.ok():
            break
        turns += 1
        loop.turn()

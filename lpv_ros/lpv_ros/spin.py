# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""One way to run nodes: the executor, the spin loop and a clean shutdown on signals.

rclpy 7.1.6 (Jazzy) ships ``rclpy.experimental.EventsExecutor``, a C++ executor that
costs about a third of the CPU per delivery of the Python SingleThreadedExecutor.  Its
``spin()`` busy-loops in this version (a core at 100 %, latched messages never taken,
SIGTERM ignored), so every node here drives an executor with a loop of
``spin_once(timeout_sec=...)`` instead, and SIGINT/SIGTERM only set a flag that ends the
loop: no exception is raised inside a callback, a publisher waiting for
acknowledgements or a context being shut down, so no log ends in a traceback.
"""

from __future__ import annotations

import gc
import signal
import threading
from collections.abc import Callable, Iterable

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

__all__ = ["EXECUTORS", "DEFAULT_EXECUTOR", "make_executor", "Stopper", "spin_until",
           "init", "shutdown", "run_node"]

#: Executor names accepted by every node's ``executor`` parameter and ``--executor``.
EXECUTORS = ("events", "single")
#: The default: rclpy's C++ EventsExecutor, driven by spin_once.
DEFAULT_EXECUTOR = "events"
#: Longest a spin_once blocks, so a stop request is seen within this time [s].
SPIN_TIMEOUT = 0.1


def make_executor(kind: str = DEFAULT_EXECUTOR, context=None) -> Executor:
    """Return an ``events`` (C++ EventsExecutor) or ``single`` (SingleThreadedExecutor).

    Raises
    ------
    ValueError
        If ``kind`` is not one of :data:`EXECUTORS`.
    """
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor {kind!r} is not one of {', '.join(EXECUTORS)}")


class Stopper:
    """SIGINT/SIGTERM handlers that only record the request (see the module notes)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def install(self) -> Stopper:
        """Install the handlers for SIGINT and SIGTERM (main thread only)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, _frame) -> None:
        self.signal = signum
        self.event.set()

    @property
    def stopped(self) -> bool:
        """True once a stop was requested."""
        return self.event.is_set()


def init(args: list[str] | None = None) -> Stopper:
    """rclpy.init without rclpy's signal handlers, and our flag-setting ones installed."""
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

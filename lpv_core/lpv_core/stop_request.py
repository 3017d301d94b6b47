# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A SIGINT or SIGTERM that comes while a process is still starting is kept, not lost.

A node's imports (rclpy, numpy) and set-up take about a second.  A process started in
the background by a non-interactive shell inherits SIGINT *ignored* (POSIX), and Python
installs no handler of its own then, so until the node's own handler is in place every
Ctrl-C-like SIGINT is dropped; a SIGTERM kills it before it can write its report.  Every
executable of the project (``lib/<pkg>/<exe>``, what ``ros2 run`` and ``lpv run`` start)
calls :func:`listen` on its first line, before those imports: the request is recorded,
and the node's own handler (:class:`lpv_ros.spin.Stopper`, the recorder's, the runner's)
takes it over with :func:`requested` when it is installed, so the node stops as soon as
it can.  What comes before the interpreter runs that first line (some tens of ms) meets
the disposition the process inherited.

A handler that *raises* (KeyboardInterrupt, the runner's Terminated) must not do so
inside an import: an exception thrown into an extension module's initialisation (numpy,
scipy) is lost or becomes ``ImportError: initialization failed``.  Such a handler asks
:func:`in_import` first and, inside one, returns after :func:`deliver_after_import`, which
sends the signal to the main thread again as soon as every import on its stack is done.

Only the standard library, so the first line costs nothing.
"""

from __future__ import annotations

import _thread
import signal
import sys
import time

__all__ = ["listen", "requested", "hand_over", "in_import", "deliver_after_import",
           "interrupt"]

#: Poll interval of the thread waiting for the main thread to leave its imports [s].
_IMPORT_POLL = 0.005
#: The frames of the import system (CPython runs it frozen).
_IMPORT_MODULES = ("_frozen_importlib", "_frozen_importlib_external", "importlib._bootstrap",
                   "importlib._bootstrap_external")
_pending: set[int] = set()  # signals a thread waits to deliver again
_pending_lock = _thread.allocate_lock()

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_got: list[int] = []
_previous: dict[int, object] = {}


def _record(signum: int, _frame) -> None:
    _got.append(signum)


def listen() -> None:
    """Record SIGINT and SIGTERM from now on (main thread; the previous handlers kept)."""
    for sig in _SIGNALS:
        _previous[sig] = signal.signal(sig, _record)


def requested() -> int | None:
    """Return the first signal recorded since :func:`listen`, or None."""
    return _got[0] if _got else None


def hand_over() -> int | None:
    """Give the signals back to ordinary handling; deliver one recorded meanwhile.

    For a command that handles signals the ordinary way (``lpv synth``: Ctrl-C raises
    KeyboardInterrupt).  SIGTERM gets its previous handler again; SIGINT too, unless it
    was inherited *ignored*: then Python's KeyboardInterrupt (decision: an explicit
    SIGINT to an ``lpv`` command stops it, as rclpy's handler does for a node, whatever
    the shell that started it in the background chose).  Does nothing if
    :func:`listen` was not called (an in-process caller keeps its own handlers).
    """
    if not _previous:
        return None
    for sig, old in _previous.items():
        if sig == signal.SIGINT and old in (signal.SIG_IGN, None, signal.default_int_handler):
            old = interrupt  # Python's KeyboardInterrupt, never inside an import
        signal.signal(sig, old if old is not None else signal.SIG_DFL)
    _previous.clear()
    got = requested()
    if got is not None:
        signal.raise_signal(got)
    return got


def in_import(frame) -> bool:
    """Whether ``frame`` (a signal handler's second argument) runs inside an import.

    Parameters
    ----------
    frame : frame or None
        The frame the signal interrupted; its callers are searched for the import system.

    Returns
    -------
    bool
    """
    while frame is not None:
        if frame.f_globals.get("__name__") in _IMPORT_MODULES or \
                frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _main_in_import(main: int) -> bool | None:
    """Whether thread ``main`` is inside an import (None: it is gone)."""
    frame = sys._current_frames().get(main)
    return None if frame is None else in_import(frame)


def _deliver(main: int, signum: int) -> None:
    """Thread: wait until ``main`` left its imports, then signal it again."""
    while _main_in_import(main):
        time.sleep(_IMPORT_POLL)  # polling another thread's stack, not a synchronisation
    with _pending_lock:  # a handler that runs from now on may defer once more
        _pending.discard(signum)
        if _main_in_import(main) is not None:
            signal.pthread_kill(main, signum)


def deliver_after_import(signum: int) -> None:
    """Send ``signum`` to this (the main) thread again once it is out of every import.

    For a signal handler that found itself :func:`in_import`: it returns at once, and its
    signal comes again when the import is done (a handler that runs then asks again).
    At most one such delivery per signal is pending.

    Parameters
    ----------
    signum : int
        The signal.
    """
    with _pending_lock:
        if signum in _pending:
            return
        _pending.add(signum)
        _thread.start_new_thread(_deliver, (_thread.get_ident(), signum))


def interrupt(signum: int, frame) -> None:
    """SIGINT handler: KeyboardInterrupt, as Python's own, but never inside an import.

    Raises
    ------
    KeyboardInterrupt
        Unless ``frame`` is inside an import: then the signal comes again after it.
    """
    if in_import(frame):
        deliver_after_import(signum)
        return
    raise KeyboardInterrupt

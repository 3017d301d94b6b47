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

Only the standard library, so the first line costs nothing.
"""

from __future__ import annotations

import signal

__all__ = ["listen", "requested", "hand_over"]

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
        if sig == signal.SIGINT and old in (signal.SIG_IGN, None):
            old = signal.default_int_handler
        signal.signal(sig, old if old is not None else signal.SIG_DFL)
    _previous.clear()
    got = requested()
    if got is not None:
        signal.raise_signal(got)
    return got

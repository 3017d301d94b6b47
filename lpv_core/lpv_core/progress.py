# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Progress lines of long operations: one ``logging`` tree (``lpv.*``), one CLI handler.

Library code logs its progress at INFO on :func:`logger` (``lpv.design``, ``lpv.run``,
...) and never prints; the ``lpv`` command installs :func:`cli_output` (stderr, or nothing
but warnings with ``--quiet``), and a node forwards the lines to its own logger for the
duration of a call with :func:`forwarded`.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Iterator

__all__ = ["ROOT", "logger", "cli_output", "forwarded"]

#: Name of the logger every progress logger descends from.
ROOT = "lpv"


def logger(name: str) -> logging.Logger:
    """The progress logger ``lpv.<name>``."""
    return logging.getLogger(f"{ROOT}.{name}")


class _StderrHandler(logging.Handler):
    """Writes each message on its own line to the current ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(self.format(record), file=sys.stderr, flush=True)
        except Exception:  # noqa: BLE001 - logging's contract: report, never raise
            self.handleError(record)


def cli_output(quiet: bool = False) -> None:
    """Print progress lines to stderr (``quiet``: warnings only); replaces an earlier call."""
    root = logging.getLogger(ROOT)
    for h in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(logging.WARNING if quiet else logging.INFO)
    root.propagate = False


class _CallbackHandler(logging.Handler):
    def __init__(self, sink: Callable[[str], None]) -> None:
        super().__init__()
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.sink(self.format(record))
        except Exception:  # noqa: BLE001 - logging's contract: report, never raise
            self.handleError(record)


@contextlib.contextmanager
def forwarded(sink: Callable[[str], None]) -> Iterator[None]:
    """Pass every progress line to ``sink`` while the block runs."""
    root = logging.getLogger(ROOT)
    handler = _CallbackHandler(sink)
    level = root.level
    root.addHandler(handler)
    if root.getEffectiveLevel() > logging.INFO:
        root.setLevel(logging.INFO)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)

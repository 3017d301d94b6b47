# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The types of the ``lpv`` options: every value is checked while the line is parsed.

A bad value (``--period 0``, ``--horizon nan``, ``--domain-id 500``, ``--link-cut abc``)
is refused before anything starts, as one line naming the option, the range and the
value, with exit code 2 (:class:`OneLineParser`), like a bad scenario file.  Bounds
that depend on the scenario (``horizon / period`` steps against ``Limits.max_steps``)
are checked once the scenario is read, before any node starts
(:func:`check_steps`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from .errors import LPVError
from .limits import Limits

__all__ = ["OneLineParser", "number", "integer", "link_cut", "check_steps",
           "ROS_DOMAIN_IDS"]

#: ROS_DOMAIN_ID values a ROS 2 participant can use on Linux (Fast DDS: ports derived
#: from the id must stay below 65536; the ROS 2 docs recommend 0-101 and 215-232).
ROS_DOMAIN_IDS = (0, 232)


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line: ``prog: error: ...`` and exit 2."""

    def error(self, message: str):  # noqa: D102 - argparse's
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fmt(v: float) -> str:
    return f"{v:g}"


def _ranged(name: str, convert: Callable[[str], float], rng: str,
            inside: Callable[[float], bool]) -> Callable[[str], float]:
    """An argparse ``type``: ``convert(text)`` if ``inside`` it, else one line naming ``rng``."""
    what = "an integer" if name == "integer" else "a number"

    def parse(text: str):
        try:
            v = convert(text)
        except ValueError:
            v = None
        if v is None or not inside(v):
            raise argparse.ArgumentTypeError(f"expected {what} in {rng}, got {text!r}")
        return v

    parse.__name__ = name  # argparse names the type in its messages
    return parse


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           unit: str = "") -> Callable[[str], float]:
    """A finite float in [lo, hi] (``lo_open``: (lo, hi]) as an argparse ``type``."""
    rng = (f"{'(' if lo_open else '['}{'-inf' if lo is None else _fmt(lo)}, "
           f"{'inf' if hi is None else _fmt(hi)}]{' ' + unit if unit else ''}")
    return _ranged("number", float, rng, lambda v: math.isfinite(v) and (
        lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or v <= hi))


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An integer in [lo, hi] as an argparse ``type``."""
    rng = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
    return _ranged("integer", int, rng,
                   lambda v: (lo is None or v >= lo) and (hi is None or v <= hi))


def link_cut(text: str) -> str:
    """``--link-cut AT[:FOR]``: AT >= 0 and FOR > 0 seconds, both finite; kept as text."""
    at, sep, dur = text.partition(":")
    try:
        a = float(at)
        d = float(dur) if sep else 1.0
    except ValueError:
        a = d = math.nan
    if not (math.isfinite(a) and a >= 0 and math.isfinite(d) and d > 0):
        raise argparse.ArgumentTypeError(f"expected AT[:FOR] with AT >= 0 and FOR > 0 "
                                         f"seconds, got {text!r}")
    return text


def check_steps(horizon: float, period: float, limits: Limits | None = None) -> int:
    """The steps of a run, horizon / period, once both are known (the scenario's or set).

    Raises
    ------
    LPVError
        If the period is not below the horizon or the steps exceed ``max_steps``.
    """
    limits = limits or Limits()
    if not (period > 0 and horizon > 0 and math.isfinite(horizon / period)):
        raise LPVError(f"period {period!r} s and horizon {horizon!r} s must be "
                       "positive")
    steps = int(round(horizon / period))
    if steps < 1:
        raise LPVError(f"horizon {horizon:g} s is shorter than one period "
                       f"({period:g} s)")
    if steps > limits.max_steps:
        raise LPVError(f"horizon {horizon:g} s / period {period:g} s = {steps} steps, "
                       f"more than max_steps = {limits.max_steps} (docs/scenario.md, Limits)")
    return steps

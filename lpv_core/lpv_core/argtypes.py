# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The types of the ``lpv`` options: every value is checked while the line is parsed.

A bad value (``--period 0``, ``--horizon nan``, ``--domain-id 500``, ``--link-cut abc``)
is refused before anything starts, as one line naming the option, the range and the
value, with exit code 2 (:class:`OneLineParser`), like a bad scenario file.  Bounds
that depend on the scenario (``horizon / period`` steps against ``Limits.max_steps``)
are checked once the scenario is read, before any node starts
(:func:`check_steps`).  Paths are checked before the first solve without creating
anything: an output folder (:func:`check_out_dir`) and a key file (:func:`check_key_file`).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from .errors import LPVError
from .limits import Limits

__all__ = ["OneLineParser", "number", "integer", "link_cut", "period_seconds", "check_period",
           "check_steps", "check_out_dir", "check_key_file", "ROS_DOMAIN_IDS", "MIN_PERIOD",
           "MAX_PERIOD", "MAX_HORIZON"]

#: ROS_DOMAIN_ID values a ROS 2 participant can use on Linux (Fast DDS: ports derived
#: from the id must stay below 65536; the ROS 2 docs recommend 0-101 and 215-232).
ROS_DOMAIN_IDS = (0, 232)
#: Shortest control period [s]: 10 us (100 kHz).  The live network cannot hold 1 kHz on
#: 2 cores (docs/realtime.md), so a shorter period is a unit slip (ms for s), not a run.
MIN_PERIOD = 1e-5
#: Longest control period [s].
MAX_PERIOD = 60.0
#: Longest horizon [s].
MAX_HORIZON = 1e7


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


def _period_problem(period, shown: str) -> str | None:
    """Why ``period`` [s] (``shown`` as given) is not a control period (None: it is one)."""
    if isinstance(period, bool) or not isinstance(period, (int, float)) \
            or not math.isfinite(period) or not 0 < period <= MAX_PERIOD:
        return f"expected a number in (0, {_fmt(MAX_PERIOD)}] s, got {shown}"
    if period < MIN_PERIOD:
        return (f"{shown} s is below the shortest period {MIN_PERIOD:g} s (100 kHz; the "
                "network cannot hold even 1 kHz, docs/realtime.md; milliseconds given as "
                "seconds?)")
    return None


def check_period(period: float, option: str = "--period") -> float:
    """A control period within [:data:`MIN_PERIOD`, :data:`MAX_PERIOD`] s.

    Raises
    ------
    LPVError
        One line naming ``option``, the value and why it is refused.
    """
    problem = _period_problem(period, repr(period))
    if problem:
        raise LPVError(f"{option}: {problem}")
    return float(period)


def period_seconds(text: str) -> float:
    """``--period`` as an argparse ``type``: [:data:`MIN_PERIOD`, :data:`MAX_PERIOD`] s."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    problem = _period_problem(value, repr(text))
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return value


period_seconds.__name__ = "period"  # argparse names the type in its messages


def check_out_dir(path: str | Path, option: str = "--out") -> Path:
    """An output folder that exists or can be made, checked without creating anything.

    Parameters
    ----------
    path : str or Path
        The folder.
    option : str, optional
        The option named in the error.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    LPVError
        If ``path`` exists and is not a folder (a file, a broken link), lies under a file,
        or its nearest existing folder is not writable.
    """
    out = Path(path)
    try:
        if out.exists() or out.is_symlink():
            if not out.is_dir():
                raise LPVError(f"{option} {path}: exists and is not a folder (lpv writes "
                               "its files into a folder): give another path or move it away")
            if not os.access(out, os.W_OK | os.X_OK):
                raise LPVError(f"{option} {path}: the folder is not writable")
            return out
        for parent in out.absolute().parents:  # the nearest one that exists is made into
            if parent.exists():
                if not parent.is_dir():
                    raise LPVError(f"{option} {path}: {parent} is not a folder, so nothing "
                                   "can be made under it")
                if not os.access(parent, os.W_OK | os.X_OK):
                    raise LPVError(f"{option} {path}: cannot create it, {parent} is not "
                                   "writable")
                break
    except OSError as exc:  # a name too long, a loop of links
        raise LPVError(f"{option} {path}: {exc.strerror}") from None
    return out


def check_key_file(path: str | Path, option: str = "--key") -> bytes | None:
    """The key of a key file that exists, or None where a new one can be written later.

    Called before the first solve: a key that would be refused only after the design
    (``/dev/zero``, a folder, a short key, a folder that does not exist) is refused now,
    and nothing is written (the new key is made when the schedule is).

    Raises
    ------
    LPVError
        One line naming the file (:func:`lpv_core.integrity.load_key`'s, or why a new
        key could not be written there).
    """
    from .integrity import load_key

    key = Path(path)
    try:
        if key.exists() or key.is_symlink():
            return load_key(key)  # a regular file of 16 to 4096 bytes, or one line
        if str(path).endswith(os.sep):
            raise LPVError(f"{option} {path}: names a folder, not a key file")
        folder = key.absolute().parent
        if not folder.is_dir():
            raise LPVError(f"{option} {path}: the key file is missing and its folder "
                           f"{folder} does not exist, so no new key can be written there")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise LPVError(f"{option} {path}: the key file is missing and its folder "
                           f"{folder} is not writable, so no new key can be written there")
    except OSError as exc:
        raise LPVError(f"{option} {path}: {exc.strerror}") from None
    return None


def check_steps(horizon: float, period: float, limits: Limits | None = None) -> int:
    """The steps of a run, horizon / period, once both are known (the scenario's or set).

    Raises
    ------
    LPVError
        If the period is longer than the horizon or outside :func:`check_period`'s range,
        or the steps exceed ``max_steps``.
    """
    limits = limits or Limits()
    if not (period > 0 and horizon > 0 and math.isfinite(horizon / period)):
        raise LPVError(f"period {period!r} s and horizon {horizon!r} s must be "
                       "positive")
    check_period(period, "period")
    steps = int(round(horizon / period))
    if steps < 1 or period > horizon:
        raise LPVError(f"horizon {horizon:g} s is shorter than one period "
                       f"({period:g} s)")
    if steps > limits.max_steps:
        raise LPVError(f"horizon {horizon:g} s / period {period:g} s = {steps} steps, "
                       f"more than max_steps = {limits.max_steps} (docs/scenario.md, Limits)")
    return steps

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Input limits: how large a scenario or schedule file may be before any work is done.

Every limit is checked before the work that grows with it: the file size before the file
is read, the follower count before anything of size N is built, the length of an edge list
before it is walked, a matrix's rows and columns before it is converted.  Defaults cover
the benchmarked range (``bench/RESULTS.md``) with room to spare; a larger problem is
allowed explicitly, never by the environment:

- ``lpv synth SCENARIO --limit max_followers=5000`` (any verb that takes a scenario;
  the option repeats),
- the gain server's ROS parameter ``limits`` (``"max_schedule_bytes=600000000,..."``),
- ``load_scenario(spec, limits=Limits(max_followers=5000))`` and
  ``load_schedule(path, limits=...)`` in Python.

YAML aliases (``*name``) are refused outright (:mod:`lpv_core.scenario`): they are the
only way a small file expands into a large document.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from .errors import LPVError

__all__ = ["Limits", "DEFAULT_LIMITS", "parse_limits"]


@dataclass(frozen=True)
class Limits:
    """Upper bounds on the size of the input (all positive integers).

    Attributes
    ----------
    max_file_bytes : int
        Size of a scenario YAML file (1 MiB; the paper example is 2 KB, N = 2000 with
        explicit initial states about 100 KB).
    max_schedule_bytes : int
        Size of a ``schedule.json`` (256 MiB; the paper example's is about 1 MB).
    max_followers : int
        N, the number of followers (2000).
    max_edges : int
        Entries of each edge list: ``coupling.edges``, ``msd.springs`` (two directed edges
        each), ``communication.edges`` and ``communication.pinned`` (100000).
    max_dim : int
        Every matrix dimension: n, p, m and the rows q of each C_ij (64).
    max_terms : int
        Coefficients of A(rho) and of kbar(rho) (16).
    max_table : int
        Entries of a ``rho`` table (100000).
    max_steps : int
        horizon / period, the steps of a sampled or live run (10000000; the paper's is 2400).
    """

    max_file_bytes: int = 1 << 20
    max_schedule_bytes: int = 256 << 20
    max_followers: int = 2000
    max_edges: int = 100_000
    max_dim: int = 64
    max_terms: int = 16
    max_table: int = 100_000
    max_steps: int = 10_000_000

    def __post_init__(self) -> None:
        """Refuse a limit that is not a positive integer."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise LPVError(f"limit {f.name} must be a positive integer, got {value!r}")

    def with_overrides(self, items: list[str] | str | None) -> Limits:
        """Return a copy with ``NAME=VALUE`` overrides applied (see :func:`parse_limits`)."""
        return replace(self, **parse_limits(items))


#: The documented defaults.
DEFAULT_LIMITS = Limits()


def parse_limits(items: list[str] | str | None) -> dict[str, int]:
    """Parse ``NAME=VALUE`` overrides (a list, or one comma-separated string).

    Parameters
    ----------
    items : list of str, str or None
        E.g. ``["max_followers=5000"]`` or ``"max_followers=5000,max_dim=128"``; values
        are integers (``1_000_000`` and ``1e6`` style are accepted when integral).

    Returns
    -------
    dict
        Limit name -> value.

    Raises
    ------
    LPVError
        One line naming an unknown limit (and the known ones) or a bad value.
    """
    if items is None:
        return {}
    if isinstance(items, str):
        items = [items]
    names = [f.name for f in fields(Limits)]
    out: dict[str, int] = {}
    for item in items:
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            name, sep, text = part.partition("=")
            name = name.strip()
            if not sep:
                raise LPVError(f"limit {part!r}: expected NAME=VALUE (limits: {', '.join(names)})")
            if name not in names:
                raise LPVError(f"unknown limit {name!r} (limits: {', '.join(names)})")
            out[name] = _positive_int(name, text.strip())
    return out


def _positive_int(name: str, text: str) -> int:
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        try:
            f = float(text)
        except ValueError:
            f = float("nan")
        if not (f == f and f not in (float("inf"), float("-inf")) and f == int(f)):
            raise LPVError(f"limit {name}: expected a positive integer, got {text!r}") from None
        value = int(f)
    if value < 1:
        raise LPVError(f"limit {name}: expected a positive integer, got {text!r}")
    return value

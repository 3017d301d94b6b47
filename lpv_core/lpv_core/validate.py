# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Validation of parsed scenario data: the checks every section uses, with one-line errors."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ScenarioError
from .limits import DEFAULT_LIMITS, Limits

#: Most design points (``design.count``, ``design.points``, ``design.max_points``, beta).
MAX_DESIGN_POINTS = 64


class _V:
    """Validation context: knows the source name and the limits, builds one-line errors."""

    def __init__(self, source: str, limits: Limits | None = None) -> None:
        self.source = source
        self.limits = limits or DEFAULT_LIMITS

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, key, message)

    def over(self, key: str, what: str, got: int, limit: str) -> ScenarioError:
        """The error for an input beyond a limit, saying how to allow it."""
        value = getattr(self.limits, limit)
        return self.fail(key, f"{what} {got} exceeds the limit {limit} = {value} "
                              f"(allow more with --limit {limit}=N)")

    def mapping(self, obj: Any, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(obj, dict):
            raise self.fail(key, f"expected a mapping, got {_kind(obj)}")
        extra = sorted((k for k in obj if k not in allowed), key=str)
        if extra:
            raise self.fail(f"{key}.{extra[0]}" if key else str(extra[0]),
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(obj))
        if missing:
            raise self.fail(f"{key}.{missing[0]}" if key else missing[0], "missing required key")
        return obj

    def choice(self, obj: Any, key: str, options, message: str) -> str:
        """A string among ``options`` (unhashable or non-string values are refused too)."""
        if not isinstance(obj, str) or obj not in options:
            raise self.fail(key, message)
        return obj

    def number(self, obj: Any, key: str, positive: bool = False, nonneg: bool = False) -> float:
        if not _is_number(obj):
            raise self.fail(key, f"expected a number, got {_short(obj)}")
        try:
            val = float(obj)
        except OverflowError:
            val = math.inf
        if not math.isfinite(val):
            raise self.fail(key, f"must be finite, got {_short(obj)}")
        if positive and val <= 0:
            raise self.fail(key, f"must be positive, got {_short(obj)}")
        if nonneg and val < 0:
            raise self.fail(key, f"must be non-negative, got {_short(obj)}")
        return val

    def integer(self, obj: Any, key: str, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(obj, (bool, np.bool_)) or not isinstance(obj, (int, np.integer)):
            raise self.fail(key, f"expected an integer, got {_short(obj)}")
        obj = int(obj)
        if lo is not None and obj < lo:
            raise self.fail(key, f"must be >= {lo}, got {_short(obj)}")
        if hi is not None and obj > hi:
            raise self.fail(key, f"must be <= {hi}, got {_short(obj)}")
        return obj

    def _floats(self, obj: Any, key: str, message: str) -> np.ndarray:
        """Nested lists of numbers (sizes already checked) as a float64 array."""
        try:
            return np.array(obj, dtype=float)
        except OverflowError:
            raise self.fail(key, "contains NaN or infinity (a number too large for float64)") \
                from None
        except (TypeError, ValueError):
            raise self.fail(key, message) from None

    def matrix(self, obj: Any, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
        message = "expected a matrix (equal-length rows of numbers)"
        obj = _plain(obj)
        limit = self.limits.max_dim
        if not _is_number(obj):
            if not isinstance(obj, list):
                raise self.fail(key, f"{message}, got {_kind(obj)}")
            if len(obj) > limit:
                raise self.over(key, "a matrix of", len(obj), "max_dim")
            for row in obj:
                if _is_number(row):
                    continue
                if not isinstance(row, list):
                    raise self.fail(key, f"{message}, got a row that is {_kind(row)}")
                if len(row) > limit:
                    raise self.over(key, "a matrix row of", len(row), "max_dim")
                bad = next((x for x in row if not _is_number(x)), None)
                if bad is not None or any(not _is_number(x) for x in row):
                    raise self.fail(key, f"{message}, got an entry that is {_kind(bad)}")
        arr = self._floats(obj, key, message)
        if arr.ndim == 1 and shape[0] is not None and shape[1] == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim == 0 and shape == (1, 1):
            arr = arr.reshape(1, 1)
        if arr.ndim != 2:
            raise self.fail(key, f"expected a 2-D matrix, got {arr.ndim}-D")
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise self.fail(key, f"expected shape {_fmt_shape(shape)}, got "
                                     f"{arr.shape[0]}x{arr.shape[1]}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "contains NaN or infinity")
        return arr

    def vector(self, obj: Any, key: str, length: int | None = None,
               limit: str = "max_dim") -> np.ndarray:
        """A flat list of finite numbers, at most the limit ``limit`` long.

        ``limit`` names a :class:`~lpv_core.limits.Limits` field, or is ``"design"``
        (at most :data:`MAX_DESIGN_POINTS`).
        """
        obj = _plain(obj)
        if not isinstance(obj, list):
            raise self.fail(key, f"expected a list of numbers, got {_kind(obj)}")
        cap = MAX_DESIGN_POINTS if limit == "design" else getattr(self.limits, limit)
        if len(obj) > cap:
            if limit == "design":
                raise self.fail(key, f"{len(obj)} entries, more than {MAX_DESIGN_POINTS}")
            raise self.over(key, "a list of", len(obj), limit)
        bad = next((x for x in obj if not _is_number(x)), None)
        if bad is not None or any(not _is_number(x) for x in obj):
            if isinstance(bad, list):
                raise self.fail(key, "expected a flat list of numbers")
            raise self.fail(key, f"expected a list of numbers, got an entry that is {_kind(bad)}")
        arr = self._floats(obj, key, "expected a list of numbers")
        if length is not None and arr.size != length:
            raise self.fail(key, f"expected {length} entries, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "contains NaN or infinity")
        return arr


def _is_number(x: Any) -> bool:
    """A real number (int or float, numpy scalars too), not a bool."""
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)))


def _plain(obj: Any) -> Any:
    """A numpy array as nested lists (a small one: callers check sizes after this)."""
    if isinstance(obj, np.ndarray) and obj.size <= (1 << 20):
        return obj.tolist()
    return obj


def _kind(obj: Any) -> str:
    """Name what a value is, briefly (for messages)."""
    if obj is None:
        return "null"
    if isinstance(obj, str):
        return f"the string {_short(obj)}"
    return {"dict": "a mapping", "list": "a list", "bool": f"the boolean {obj}"}.get(
        type(obj).__name__, f"a {type(obj).__name__}")


def _short(obj: Any, width: int = 60) -> str:
    """Show a value on one line (its repr), cut to ``width`` characters (inputs can be huge)."""
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    if isinstance(obj, int) and not isinstance(obj, bool) and abs(obj) > 10 ** 30:
        return f"an integer of about {int(obj.bit_length() * 0.30103) + 1} digits"
    text = " ".join(repr(obj).split()) if not isinstance(obj, (list, dict)) else \
        f"{_kind(obj)} of {len(obj)} entries"
    return text if len(text) <= width else text[:width - 3] + "..."


def _fmt_list(values) -> str:
    """[a, b] with plain numbers (no numpy reprs such as np.float64(1.0))."""
    return "[" + ", ".join(f"{float(x):g}" for x in values) + "]"


def _fmt_shape(shape: tuple[int | None, int | None]) -> str:
    return "x".join("?" if s is None else str(s) for s in shape)

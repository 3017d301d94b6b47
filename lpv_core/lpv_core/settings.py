# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The scenario's ``design`` and ``simulation`` sections as frozen, validated settings.

Both are built only through ``from_mapping`` (the validation of the YAML section, defaults
filled in) and changed only through ``replace``, which validates again: a value that is
not a valid setting never reaches the design or the plant.  ``to_dict`` gives the plain
data the scenario hash covers (:meth:`lpv_core.scenario.Scenario.effective_config`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .validate import _V, MAX_DESIGN_POINTS

__all__ = ["DesignSettings", "SimulationSettings", "OBJECTIVES", "late_over_limit"]

#: ``design.objective``: per point (errata 4), jointly for Theorem 2 (:mod:`lpv_core.joint`),
#: or plain feasibility.
OBJECTIVES = ("bound", "theorem2", "feasibility")

_DESIGN_KEYS = {"points", "count", "beta", "corner_fraction", "corners", "rate_condition",
                "max_points", "objective", "margin", "q", "switching", "table_tol", "backend"}
_SIMULATION_KEYS = {"horizon", "period", "headway", "max_tracking_error", "max_control",
                    "max_late_fraction", "on_missing_control", "gap_steps"}


@dataclass(frozen=True)
class DesignSettings:
    """The ``design`` section (docs/scenario.md): design points, corners, objective, solver.

    ``points`` is None (``count`` equally spaced points), ``"auto"`` (searched by
    :mod:`lpv_core.pointsearch`) or the points; ``beta`` is ``"auto"`` or the values;
    ``corners`` is ``"auto"`` or the fixed centred fraction (then equal to
    ``corner_fraction``).
    """

    points: str | tuple[float, ...] | None = None
    count: int = 4
    beta: str | tuple[float, ...] = "auto"
    corner_fraction: float = 0.9
    corners: str | float = "auto"
    rate_condition: str = "pointwise"
    max_points: int = 8
    objective: str = "bound"
    switching: str = "nearest"
    q: float | None = None
    backend: str = "clarabel"
    margin: float = 1e-6
    table_tol: float = 1e-5

    @classmethod
    def from_mapping(cls, obj: Any, gamma: tuple[float, float],
                     v: _V | None = None) -> DesignSettings:
        """Validate a ``design`` mapping; design points must lie in ``gamma``.

        A :class:`~lpv_core.errors.ScenarioError` names the key (``design.<key>``).
        """
        v = v or _V("<design>")
        v.mapping(obj, "design", _DESIGN_KEYS, set())
        cf, corners = _corners(obj, v)
        return cls(
            points=_points(obj.get("points"), gamma, v),
            count=v.integer(obj.get("count", 4), "design.count", lo=1, hi=MAX_DESIGN_POINTS),
            beta=_beta(obj.get("beta", "auto"), v),
            corner_fraction=cf, corners=corners,
            rate_condition=_one_of(obj.get("rate_condition", "pointwise"),
                                   "design.rate_condition", ("pointwise", "uniform"), v,
                                   "expected 'pointwise' (the proof's rate condition along "
                                   "rho(t)) or 'uniform' (eq. condition TH3 as printed)"),
            max_points=v.integer(obj.get("max_points", 8), "design.max_points", lo=1,
                                 hi=MAX_DESIGN_POINTS),
            objective=_one_of(obj.get("objective", "bound"), "design.objective",
                              OBJECTIVES, v, "expected 'bound' (each design point's Theorem 1 "
                              "bound), 'theorem2' (the design points solved together for "
                              "Theorem 2's bound) or 'feasibility'"),
            switching=_one_of(obj.get("switching", "nearest"), "design.switching",
                              ("nearest",), v, "expected 'nearest'"),
            q=_q(obj.get("q"), v),
            backend=_one_of(obj.get("backend", "clarabel"), "design.backend",
                            ("clarabel", "cvxpy"), v, "expected 'clarabel' (conic data built "
                            "directly) or 'cvxpy' (the reference path)"),
            margin=v.number(obj.get("margin", 1e-6), "design.margin", positive=True),
            table_tol=v.number(obj.get("table_tol", 1e-5), "design.table_tol", positive=True),
        )

    def replace(self, gamma: tuple[float, float], v: _V | None = None,
                **changes: Any) -> DesignSettings:
        """These settings with ``changes`` applied, validated again as a ``design`` mapping.

        Changing ``corners`` to a fraction without ``corner_fraction`` moves both (they
        name one fixed fraction); changing ``corner_fraction`` alone keeps ``corners``
        ``"auto"`` if it was.
        """
        unknown = sorted(set(changes) - _DESIGN_KEYS)
        if unknown:
            raise TypeError(f"DesignSettings has no setting {unknown[0]!r}")
        data = {k: val for k, val in self.to_dict().items() if val is not None}
        if "corners" in changes and changes["corners"] != "auto" \
                and "corner_fraction" not in changes:
            changes["corner_fraction"] = changes["corners"]
        if "corner_fraction" in changes and "corners" not in changes \
                and data["corners"] != "auto":
            changes["corners"] = changes["corner_fraction"]
        data.update(changes)
        return DesignSettings.from_mapping({k: val for k, val in data.items()
                                            if val is not None}, gamma, v)

    def to_dict(self) -> dict:
        """Plain JSON data (lists for tuples), as the scenario hash covers it."""
        return _plain(dataclasses.asdict(self))


def late_over_limit(late: int, controls: int, max_late_fraction: float) -> bool:
    """Whether ``late`` of ``controls`` controls exceed ``simulation.max_late_fraction``.

    The one test of too many late controls: the plant ends a realtime run ``degraded`` by
    it, and the nodes' ``/diagnostics`` say WARN by it (:mod:`lpv_ros.diagnostics`).

    Parameters
    ----------
    late : int
        Controls late so far.
    controls : int
        Controls due so far (steps x followers); 0 counts as 1.
    max_late_fraction : float
        The scenario's ``simulation.max_late_fraction``.

    Returns
    -------
    bool
        True if the fraction late is above the limit.
    """
    return late / max(1, controls) > max_late_fraction


@dataclass(frozen=True)
class SimulationSettings:
    """The ``simulation`` section: horizon, control period and the live run's limits.

    ``max_tracking_error`` and ``max_control`` are a live run's safety limits (beyond them
    the plant stops with status ``diverged``); ``max_late_fraction``, ``on_missing_control``
    and ``gap_steps`` apply to realtime runs (late controls beyond the fraction make the
    run ``degraded``; what the plant applies for a follower with no fresh u; steps without
    a fresh u after which a follower is in a gap).
    """

    horizon: float = 12.0
    period: float = 0.005
    headway: float = 1.0
    max_tracking_error: float = 100.0
    max_control: float = 1.0e4
    max_late_fraction: float = 0.001
    on_missing_control: str = "hold"
    gap_steps: int = 10

    @classmethod
    def from_mapping(cls, obj: Any, v: _V | None = None) -> SimulationSettings:
        """Validate a ``simulation`` mapping (raises ScenarioError naming the key)."""
        v = v or _V("<simulation>")
        v.mapping(obj, "simulation", _SIMULATION_KEYS, set())
        late = v.number(obj.get("max_late_fraction", 0.001), "simulation.max_late_fraction",
                        nonneg=True)
        if late > 1:
            raise v.fail("simulation.max_late_fraction", "must lie in [0, 1]")
        horizon = v.number(obj.get("horizon", 12.0), "simulation.horizon", positive=True)
        period = v.number(obj.get("period", 0.005), "simulation.period", positive=True)
        if horizon / period > v.limits.max_steps:
            raise v.over("simulation", "horizon / period =", math.ceil(horizon / period),
                         "max_steps")
        return cls(
            horizon=horizon, period=period,
            headway=v.number(obj.get("headway", 1.0), "simulation.headway"),
            max_tracking_error=v.number(obj.get("max_tracking_error", 100.0),
                                        "simulation.max_tracking_error", positive=True),
            max_control=v.number(obj.get("max_control", 1.0e4), "simulation.max_control",
                                 positive=True),
            max_late_fraction=late,
            on_missing_control=_one_of(obj.get("on_missing_control", "hold"),
                                       "simulation.on_missing_control", ("hold", "zero"), v),
            gap_steps=v.integer(obj.get("gap_steps", 10), "simulation.gap_steps", lo=1),
        )

    def replace(self, v: _V | None = None, **changes: Any) -> SimulationSettings:
        """These settings with ``changes`` applied, validated again."""
        unknown = sorted(set(changes) - _SIMULATION_KEYS)
        if unknown:
            raise TypeError(f"SimulationSettings has no setting {unknown[0]!r}")
        return SimulationSettings.from_mapping({**self.to_dict(), **changes}, v)

    def to_dict(self) -> dict:
        """Plain JSON data, as the scenario hash covers it."""
        return dataclasses.asdict(self)


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _plain(val) for k, val in obj.items()}
    if isinstance(obj, tuple):
        return [_plain(val) for val in obj]
    return obj


def _one_of(value: Any, key: str, options: tuple[str, ...], v: _V,
            message: str | None = None) -> str:
    if not isinstance(value, str) or value not in options:
        raise v.fail(key, message or f"expected one of {', '.join(repr(o) for o in options)}")
    return value


def _points(points: Any, gamma: tuple[float, float], v: _V) -> str | tuple[float, ...] | None:
    if points is None or points == "auto":
        return points  # "auto": searched by the design (lpv_core.pointsearch)
    pts = v.vector(points, "design.points", limit="design")
    if pts.size < 1 or np.any(np.diff(pts) <= 0):
        raise v.fail("design.points", "expected strictly increasing design points")
    for r in pts:
        if not gamma[0] <= r <= gamma[1]:
            raise v.fail("design.points", f"design point {r:g} outside Gamma "
                                          f"[{gamma[0]:g}, {gamma[1]:g}]")
    return tuple(pts.tolist())


def _beta(beta: Any, v: _V) -> str | tuple[float, ...]:
    if beta == "auto":
        return beta
    b = v.vector(beta if isinstance(beta, (list, tuple)) else [beta], "design.beta",
                 limit="design")
    if np.any(b <= 0):
        raise v.fail("design.beta", "must be positive")
    return tuple(b.tolist())


def _corners(obj: dict, v: _V) -> tuple[float, str | float]:
    """(corner_fraction, corners): 'auto' (chosen by the design) or a fixed fraction.

    A lone ``corner_fraction`` means a fixed fraction (scenario files that predate ``corners``).
    """
    cf = v.number(obj.get("corner_fraction", 0.9), "design.corner_fraction")
    if not 0 < cf < 1:
        raise v.fail("design.corner_fraction",
                     "must lie in (0, 1) (strict ordering rho_s < underline rho_{s+1} < "
                     "bar rho_s < rho_{s+1})")
    corners = obj.get("corners", cf if "corner_fraction" in obj else "auto")
    if corners != "auto":
        corners = v.number(corners, "design.corners")
        if not 0 < corners < 1:
            raise v.fail("design.corners", "expected 'auto' or a fraction in (0, 1)")
        if "corner_fraction" in obj and corners != cf:
            raise v.fail("design.corners", f"conflicts with design.corner_fraction = {cf:g}")
        cf = corners
    return cf, corners


def _q(q: Any, v: _V) -> float | None:
    if q is None:
        return None
    q = v.number(q, "design.q")
    if not 0 <= q < 1:
        raise v.fail("design.q", "must lie in [0, 1)")
    return q

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Gain tables and the parsed gain schedule: the data the wire, the file and the agents share.

A :class:`GainTable` samples K_i(rho) of eq. (final gain) on a rho grid and interpolates
it linearly; a switching table repeats each switching point, the later entry applying for
rho >= the point (jumps encoded exactly).  :func:`schedule_from_dict` checks a schedule
mapping field by field and builds the :class:`Schedule`; :mod:`lpv_core.gains` reads and
writes the file (``schedule.json``) and :mod:`lpv_core.wire` puts it on the wire, both on
top of this module, which imports neither.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, fields

import numpy as np

from .errors import LPVError
from .limits import DEFAULT_LIMITS, Limits
from .schedule import table_eval

__all__ = ["GainTable", "AgentSchedule", "Schedule", "schedule_from_dict"]

_UNBOUNDED = Limits(**{f.name: 1 << 62 for f in fields(Limits)})


@dataclass
class GainTable:
    """K(rho) sampled on ``grid``; ``values`` has one row-major p*n row per grid point."""

    grid: np.ndarray
    values: np.ndarray
    p: int
    n: int

    def __post_init__(self) -> None:
        # the lookup of table_eval on plain floats and pre-shaped rows (an agent calls K
        # once a step): bisect on a list instead of np.searchsorted, the same arithmetic
        # (one numpy call per table, not per grid point: a schedule of N followers builds
        # 2 N tables each time it is parsed)
        vals = np.asarray(self.values, dtype=float)
        rows = vals.reshape(len(vals), self.p * self.n)
        self._g = np.asarray(self.grid, dtype=float).ravel().tolist()
        self._rows = list(rows.reshape(len(rows), self.p, self.n))
        self._flat = [tuple(r) for r in rows.tolist()]

    def K(self, rho: float) -> np.ndarray:
        """Linear interpolation of the table at rho (clipped to the grid), shape (p, n).

        The same value as :func:`lpv_core.schedule.table_eval` (a repeated grid point
        takes the later entry for rho >= it), bit for bit.
        """
        g, rows = self._g, self._rows
        if len(g) < 2:
            return table_eval(self.grid, self.values, rho).reshape(self.p, self.n)
        r = min(max(rho, g[0]), g[-1])
        k = min(max(bisect_right(g, r) - 1, 0), len(g) - 2)
        g0, g1 = g[k], g[k + 1]
        if g1 == g0:
            return rows[k + 1]
        w = (r - g0) / (g1 - g0)
        return (1 - w) * rows[k] + w * rows[k + 1]

    def K_rows(self, rho: float) -> tuple[tuple[float, ...], ...]:
        """:meth:`K` as p rows of n Python floats, bit for bit the same values.

        The agent's per-step lookup: the same bisection and the same IEEE operations per
        entry ((1 - w) a + w b), no numpy array per call.
        """
        g, flat, n = self._g, self._flat, self.n
        if len(g) < 2:
            v = tuple(float(x) for x in self.K(rho).ravel())
        else:
            r = min(max(rho, g[0]), g[-1])
            k = min(max(bisect_right(g, r) - 1, 0), len(g) - 2)
            g0, g1 = g[k], g[k + 1]
            if g1 == g0:
                v = flat[k + 1]
            else:
                w = (r - g0) / (g1 - g0)
                c = 1 - w
                v = [c * a + w * b for a, b in zip(flat[k], flat[k + 1])]
        return tuple(tuple(v[r0:r0 + n]) for r0 in range(0, len(v), n))


@dataclass
class AgentSchedule:
    """Everything follower i needs: its neighbours S^c_i, g_i, vartheta_i and its tables."""

    id: int
    neighbors: list[int]
    pinned: bool
    vartheta: float
    tables: dict  # mode -> GainTable


@dataclass
class Schedule:
    """Parsed ``schedule.json``."""

    scenario: str
    scenario_hash: str
    n: int
    p: int
    N: int
    gamma: tuple[float, float]
    design_points: list[float]
    corner_points: list[float]
    rho_dot_max: float
    performance_bound: float
    table_rel_error: float
    agents: dict  # id -> AgentSchedule
    raw: dict

    def agent(self, i: int) -> AgentSchedule:
        """The schedule of follower i; a one-line error if i is not a follower."""
        if i not in self.agents:
            raise LPVError(f"agent_id {i} is not a follower of scenario {self.scenario!r} "
                           f"(followers are 1..{self.N})")
        return self.agents[i]

    def tables_of(self, mode: str = "interpolated") -> tuple[dict, dict, dict]:
        """Per-follower gain tables, neighbours S^c_i and pinning g_i of one mode.

        The three mappings (follower id -> value) that
        :func:`lpv_core.simulate.simulate_sampled` takes, as
        :func:`lpv_core.simulate.tables_of` gives them for a design: a loaded schedule
        is simulated as ``simulate_sampled(sc, *schedule.tables_of())``.

        Parameters
        ----------
        mode : {'interpolated', 'switching'}
            Which table of every follower.

        Raises
        ------
        LPVError
            If ``mode`` is not one of the two.
        """
        if mode not in ("interpolated", "switching"):
            raise LPVError(f"mode {mode!r} is not one of interpolated, switching")
        ids = sorted(self.agents)
        return ({i: self.agents[i].tables[mode] for i in ids},
                {i: list(self.agents[i].neighbors) for i in ids},
                {i: bool(self.agents[i].pinned) for i in ids})


class _Check:
    """Type and size checks of a parsed schedule mapping, each failure one LPVError line."""

    def __init__(self, source: str, limits: Limits) -> None:
        self.source = source
        self.limits = limits

    def fail(self, where: str, what: str) -> LPVError:
        return LPVError(f"{self.source}: not a valid schedule file ({where}: {what})")

    def get(self, obj: dict, key: str, where: str):
        if not isinstance(obj, dict):
            raise self.fail(where, f"expected an object, got {_kind(obj)}")
        if key not in obj:
            raise self.fail(f"{where}.{key}" if where else key, "missing")
        return obj[key]

    def integer(self, v, where: str, lo: int, hi: int, limit: str = "") -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(where, f"expected an integer, got {_kind(v)}")
        if v < lo:
            raise self.fail(where, f"must be >= {lo}, got {v}")
        if v > hi:
            hint = (f" exceeds the limit {limit} = {hi} (allow more with the limit "
                    f"{limit}=N)") if limit else f" must be <= {hi}"
            raise self.fail(where, f"{v if v < 10 ** 30 else 'a huge integer'}{hint}")
        return v

    def number(self, v, where: str, optional: bool = False) -> float:
        if v is None and optional:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"expected a number, got {_kind(v)}")
        try:
            return float(v)
        except OverflowError:
            raise self.fail(where, "a number too large for float64") from None

    def text(self, v, where: str) -> str:
        if not isinstance(v, str):
            raise self.fail(where, f"expected a string, got {_kind(v)}")
        return v

    def floats(self, v, where: str) -> np.ndarray:
        if not isinstance(v, list):
            raise self.fail(where, f"expected a list of numbers, got {_kind(v)}")
        if not set(map(type, v)) <= {float, int}:  # else: each entry, named if wrong
            self._each_number(v, where)
        try:
            return np.array(v, dtype=float)
        except OverflowError:
            raise self.fail(where, "a number too large for float64") from None

    def _each_number(self, v: list, where: str) -> None:
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.fail(where, f"expected a list of numbers, got an entry that is "
                                       f"{_kind(x)}")

    def ints(self, v, where: str, lo: int, hi: int) -> list[int]:
        if not isinstance(v, list):
            raise self.fail(where, f"expected a list of integers, got {_kind(v)}")
        return [self.integer(x, where, lo, hi) for x in v]


def _kind(v) -> str:
    if v is None:
        return "null"
    return {"dict": "an object", "list": "a list", "str": "a string", "bool": "a boolean",
            "int": "an integer", "float": "a number"}.get(type(v).__name__,
                                                          type(v).__name__)


def _parse(raw: dict, source: str, limits: Limits | None = None) -> Schedule:
    """Check every field's type and size, then build the :class:`Schedule`."""
    lim = limits or DEFAULT_LIMITS
    c = _Check(source, lim)
    if not isinstance(raw, dict):
        raise c.fail("schedule", f"expected an object, got {_kind(raw)}")
    n = c.integer(c.get(raw, "n", ""), "n", 1, lim.max_dim, "max_dim")
    p = c.integer(c.get(raw, "p", ""), "p", 1, lim.max_dim, "max_dim")
    N = c.integer(c.get(raw, "N", ""), "N", 1, lim.max_followers, "max_followers")
    gamma = c.floats(c.get(raw, "gamma", ""), "gamma")
    if gamma.size != 2:
        raise c.fail("gamma", f"expected [rho_min, rho_max], got {gamma.size} numbers")
    agents_raw = c.get(raw, "agents", "")
    if not isinstance(agents_raw, list):
        raise c.fail("agents", f"expected a list, got {_kind(agents_raw)}")
    if len(agents_raw) > N:
        raise c.fail("agents", f"{len(agents_raw)} agents for N = {N} followers")
    agents = {}
    for k, a in enumerate(agents_raw):
        where = f"agents[{k}]"
        ident = c.integer(c.get(a, "id", where), f"{where}.id", 1, N)
        if ident in agents:
            raise c.fail(f"{where}.id", f"agent {ident} appears twice")
        neighbors = c.ints(c.get(a, "neighbors", where), f"{where}.neighbors", 1, N)
        pinned = c.get(a, "pinned", where)
        if not isinstance(pinned, bool):
            raise c.fail(f"{where}.pinned", f"expected true or false, got {_kind(pinned)}")
        vartheta = c.number(c.get(a, "vartheta", where), f"{where}.vartheta")
        tables = {}
        for mode in ("interpolated", "switching"):
            t = c.get(a, mode, where)
            grid = c.floats(c.get(t, "rho_grid", f"{where}.{mode}"), f"{where}.{mode}.rho_grid")
            vals = c.floats(c.get(t, "gains", f"{where}.{mode}"), f"{where}.{mode}.gains")
            if vals.size != grid.size * p * n or grid.size < 2 or np.any(np.diff(grid) < 0):
                raise LPVError(f"{source}: agent {ident}: {mode} table has "
                               f"{vals.size} gains for {grid.size} grid points "
                               f"(p*n = {p * n})")
            tables[mode] = GainTable(grid, vals.reshape(grid.size, p * n), p, n)
        agents[ident] = AgentSchedule(ident, neighbors, pinned, vartheta, tables)
    return Schedule(
        scenario=c.text(c.get(raw, "scenario", ""), "scenario"),
        scenario_hash=c.text(c.get(raw, "scenario_hash", ""), "scenario_hash"), n=n, p=p,
        N=N, gamma=(float(gamma[0]), float(gamma[1])),
        design_points=c.floats(c.get(raw, "design_points", ""), "design_points").tolist(),
        corner_points=c.floats(c.get(raw, "corner_points", ""), "corner_points").tolist(),
        rho_dot_max=c.number(raw.get("rho_dot_max"), "rho_dot_max", optional=True),
        performance_bound=c.number(raw.get("performance_bound"), "performance_bound",
                                   optional=True),
        table_rel_error=c.number(raw.get("table_rel_error"), "table_rel_error", optional=True),
        agents=agents, raw=raw)


def schedule_from_dict(raw: dict, source: str = "<schedule>",
                       limits: Limits | None = None) -> Schedule:
    """Parse an in-memory schedule mapping (as written by :func:`lpv_core.gains.schedule_dict`).

    Types are checked as for a file; sizes only against ``limits`` if given (the data is
    in memory already: :func:`lpv_core.gains.load_schedule` passes the limits of files).

    Raises
    ------
    LPVError
        One line naming ``source`` and the field that is missing, of the wrong type or
        too large.
    """
    return _parse(raw, source, limits or _UNBOUNDED)

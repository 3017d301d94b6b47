# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Gain tables and the schedule file (``schedule.json``) shared by the gain server and agents.

A table samples K_i(rho) (eq. final gain) on a rho grid that contains every design and
corner point and is refined inside the interpolation windows until linear interpolation
is within ``table_tol`` (relative) of the exact K_i(rho); a switching table repeats each
switching point, the later entry applying for rho >= the point (jumps encoded exactly).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import LPVError
from .integrity import seal_schedule, verify_schedule_file
from .report import clean
from .schedule import table_eval

__all__ = ["GainTable", "AgentSchedule", "Schedule", "schedule_dict", "load_schedule"]

SCHEMA_VERSION = 1


@dataclass
class GainTable:
    """K(rho) sampled on ``grid``; ``values`` has one row-major p*n row per grid point."""

    grid: np.ndarray
    values: np.ndarray
    p: int
    n: int

    def K(self, rho: float) -> np.ndarray:
        """Linear interpolation of the table at rho (clipped to the grid), shape (p, n)."""
        return table_eval(self.grid, self.values, rho).reshape(self.p, self.n)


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


def schedule_dict(design, key: bytes | None = None) -> dict:
    """Everything the gain server needs, as a JSON-ready mapping, sealed.

    The mapping carries the scenario hash of the effective configuration, the digests of
    its content and, with ``key``, their signatures (:func:`lpv_core.integrity.seal_schedule`).
    """
    sc, gd, cert = design.scenario, design.graphs, design.certificate
    tables = {mode: design.tables(mode) for mode in ("interpolated", "switching")}
    agents = []
    for i in range(1, sc.N + 1):
        ent = {"id": i, "neighbors": list(gd.S_c[i]), "pinned": bool(gd.g[i]),
               "vartheta": float(gd.vartheta[i])}
        for mode, (grid, values, _err) in tables.items():
            ent[mode] = {"rho_grid": grid.tolist(),
                         "gains": (values / gd.vartheta[i]).ravel().tolist()}
        agents.append(ent)

    def num(v):
        return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

    return seal_schedule(clean({
        "schema": SCHEMA_VERSION,
        "scenario": sc.name, "scenario_hash": sc.content_hash(),
        "n": sc.n, "p": sc.p, "N": sc.N, "gamma": list(sc.gamma),
        "design_points": design.points,
        "corner_points": [c for pair in design.corners for c in pair],
        "switch_points": [float(r) for r in np.unique(tables["switching"][0][1:-1])],
        "rho_dot_max": num(cert.get("rho_dot_max")) if cert.get("guaranteed") else None,
        "performance_bound": num(cert.get("bound")),
        "table_rel_error": tables["interpolated"][2],
        "sigma": gd.sigma, "lambda_hat": gd.lambda_hat,
        "agents": agents,
    }), key)


def _parse(raw: dict, source: str) -> Schedule:
    try:
        n, p = int(raw["n"]), int(raw["p"])
        agents = {}
        for a in raw["agents"]:
            tables = {}
            for mode in ("interpolated", "switching"):
                grid = np.asarray(a[mode]["rho_grid"], dtype=float)
                vals = np.asarray(a[mode]["gains"], dtype=float)
                if vals.size != grid.size * p * n or grid.size < 2 or np.any(np.diff(grid) < 0):
                    raise LPVError(f"{source}: agent {a['id']}: {mode} table has "
                                   f"{vals.size} gains for {grid.size} grid points "
                                   f"(p*n = {p * n})")
                tables[mode] = GainTable(grid, vals.reshape(grid.size, p * n), p, n)
            agents[int(a["id"])] = AgentSchedule(int(a["id"]), [int(j) for j in a["neighbors"]],
                                                 bool(a["pinned"]), float(a["vartheta"]), tables)

        def f(v):
            return float("nan") if v is None else float(v)

        return Schedule(
            scenario=str(raw["scenario"]), scenario_hash=str(raw["scenario_hash"]), n=n, p=p,
            N=int(raw["N"]), gamma=(float(raw["gamma"][0]), float(raw["gamma"][1])),
            design_points=[float(r) for r in raw["design_points"]],
            corner_points=[float(r) for r in raw["corner_points"]],
            rho_dot_max=f(raw.get("rho_dot_max")),
            performance_bound=f(raw.get("performance_bound")),
            table_rel_error=f(raw.get("table_rel_error")), agents=agents, raw=raw)
    except (KeyError, TypeError, ValueError) as exc:
        raise LPVError(f"{source}: not a valid schedule file "
                       f"({type(exc).__name__}: {exc})") from None


def load_schedule(path: str | Path, key: bytes | None = None, verify: bool = True) -> Schedule:
    """Read and validate ``schedule.json`` written by ``lpv synth``.

    With ``verify`` (the default) the file must match its own digests and, with ``key``,
    carry valid signatures (:func:`lpv_core.integrity.verify_schedule_file`).
    """
    path = Path(path)
    if not path.is_file():
        raise LPVError(f"{path}: schedule file not found (run `lpv synth SCENARIO --out DIR`)")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise LPVError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    except UnicodeDecodeError:
        raise LPVError(f"{path}: not a schedule file (not UTF-8 text)") from None
    if not isinstance(raw, dict):
        raise LPVError(f"{path}: not a schedule file (JSON {type(raw).__name__}, "
                       "expected an object)")
    sched = _parse(raw, str(path))
    if verify:
        verify_schedule_file(raw, str(path), key)
    return sched


def schedule_from_dict(raw: dict, source: str = "<schedule>") -> Schedule:
    """Parse an in-memory schedule mapping (as written by :func:`schedule_dict`)."""
    return _parse(raw, source)

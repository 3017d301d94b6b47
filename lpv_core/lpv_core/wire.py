# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The gain schedule on the wire: plain-Python fields of lpv_msgs/GainSchedule and back.

The gain server turns a ``schedule.json`` mapping into the fields of one GainSchedule
message with :func:`schedule_to_wire`; every agent turns its own AgentGains entry back
into its neighbours, pinning and :class:`~lpv_core.gaintable.GainTable` with
:func:`agent_from_wire`.  Nothing here imports rclpy or the message package, so the
conversion is tested without ROS and both ends share one validation.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from .errors import LPVError
from .gaintable import GainTable, schedule_from_dict
from .jsondata import nan_if_none

__all__ = ["MODES", "WIRE_FORMAT", "schedule_to_wire", "schedule_to_wires", "agent_from_wire",
           "fields_from_message", "wire_proof"]

#: Format tag of the proof a GainSchedule carries (:func:`wire_proof`).
WIRE_FORMAT = "lpv-proof/1"

#: The two gain-scheduling modes a schedule carries tables for.
MODES = ("interpolated", "switching")


def schedule_to_wire(schedule_raw: dict, mode: str) -> dict:
    """Fields of a GainSchedule message for one mode of a schedule mapping.

    Parameters
    ----------
    schedule_raw : dict
        A schedule mapping as written by :func:`lpv_core.gains.schedule_dict` (the content
        of ``schedule.json``); it is validated with
        :func:`lpv_core.gaintable.schedule_from_dict` first.
    mode : {'interpolated', 'switching'}
        Which of the two tables of every follower goes on the wire.

    Returns
    -------
    dict
        The GainSchedule fields except ``stamp``: ``scenario``, ``scenario_hash``, ``n``,
        ``p``, ``num_followers``, ``rho_min``, ``rho_max``, ``design_points``,
        ``corner_points``, ``mode``, ``rho_dot_max`` and ``performance_bound`` (NaN when
        the schedule has none), ``table_rel_error``, ``agents`` (one dict per follower
        in ascending id order with ``id``, ``neighbors``, ``pinned``, ``vartheta``,
        ``rho_grid`` and ``gains``, row-major p*n per grid point, flat), ``digest`` and
        ``signature`` (the stored digest and signature of this mode, '' if none: see
        :mod:`lpv_core.integrity`), ``proof`` (the carried scenario and proof as JSON
        text, '' if none: :func:`wire_proof`), all plain Python numbers,
        strings and lists.

    Raises
    ------
    LPVError
        If ``mode`` is unknown or the mapping is not a valid schedule.

    Notes
    -----
    A switching table is piecewise constant with its jumps encoded by repeated grid
    points, so linear interpolation reproduces it exactly: its ``table_rel_error`` is 0.
    The interpolated table carries the error the synthesis measured.  The certified rate
    and performance bound of Theorem 2 hold for the interpolated schedule (Lemma 1); the
    switching schedule's gains jump, which the theorem does not cover, so in that mode
    both are NaN ("no guarantee").
    """
    return schedule_to_wires(schedule_raw, (mode,))[mode]


def schedule_to_wires(schedule_raw: dict, modes: Sequence[str] = MODES) -> dict[str, dict]:
    """:func:`schedule_to_wire` of several modes, the mapping parsed and validated once.

    Parameters
    ----------
    schedule_raw : dict
        A schedule mapping (the content of ``schedule.json``).
    modes : sequence of str
        The modes wanted (default both).

    Returns
    -------
    dict
        Mode -> the fields of :func:`schedule_to_wire` for that mode.

    Raises
    ------
    LPVError
        As :func:`schedule_to_wire`.
    """
    for mode in modes:
        if mode not in MODES:
            raise LPVError(f"mode {mode!r} is not one of {', '.join(MODES)}")
    sched = schedule_from_dict(schedule_raw)  # validates every table
    proof = wire_proof(sched.raw)
    return {mode: _wire_fields(sched, mode, proof) for mode in modes}


def _wire_fields(sched, mode: str, proof: str) -> dict:
    """The GainSchedule fields of one mode of a parsed schedule (``proof``: its text)."""
    raw = sched.raw
    agents = []
    for i in sorted(sched.agents):
        a = sched.agents[i]
        table = a.tables[mode]
        agents.append({
            "id": int(a.id),
            "neighbors": [int(j) for j in a.neighbors],
            "pinned": bool(a.pinned),
            "vartheta": float(a.vartheta),
            "rho_grid": np.asarray(table.grid, dtype=float).ravel().tolist(),
            "gains": np.asarray(table.values, dtype=float).ravel().tolist(),
        })
    interpolated = mode == "interpolated"
    table_error = nan_if_none(raw.get("table_rel_error")) if interpolated else 0.0
    return {
        "scenario": sched.scenario,
        "scenario_hash": sched.scenario_hash,
        "n": sched.n,
        "p": sched.p,
        "num_followers": sched.N,
        "rho_min": float(sched.gamma[0]),
        "rho_max": float(sched.gamma[1]),
        "design_points": [float(r) for r in sched.design_points],
        "corner_points": [float(r) for r in sched.corner_points],
        "mode": mode,
        "rho_dot_max": nan_if_none(raw.get("rho_dot_max") if interpolated else None),
        "performance_bound": nan_if_none(raw.get("performance_bound") if interpolated
                                          else None),
        "table_rel_error": table_error,
        "agents": agents,
        "digest": str((raw.get("digests") or {}).get(mode, "")),
        "signature": str((raw.get("signatures") or {}).get(mode, "")),
        "proof": proof,
    }


def agent_from_wire(agent_id: int, neighbors: Sequence[int], pinned: bool,
                    rho_grid: Sequence[float], gains: Sequence[float], n: int, p: int,
                    num_followers: int | None = None) -> tuple[list[int], bool, GainTable]:
    """Validate one AgentGains entry and build the follower's gain table.

    Parameters
    ----------
    agent_id : int
        The follower's id i (1..N), used in the messages and to reject a self-loop.
    neighbors : sequence of int
        Communication in-neighbours S^c_i, in the order the controller sums them.
    pinned : bool
        g_i: whether agent i reads the leader's state.
    rho_grid : sequence of float
        Non-decreasing grid of rho values (a repeated value encodes a jump).
    gains : sequence of float
        K_i on the grid, row-major p*n per grid point, ``len(rho_grid) * p * n`` values.
    n, p : int
        State and input dimensions.
    num_followers : int, optional
        N; when given, every neighbour id must lie in 1..N.

    Returns
    -------
    neighbors : list of int
        S^c_i as plain ints, order kept.
    pinned : bool
    table : GainTable
        K_i(rho) by linear interpolation on the grid (a single grid point gives a
        constant gain).

    Raises
    ------
    LPVError
        With a one-line message naming the agent and what is wrong: bad dimensions, an
        empty, non-finite or decreasing grid, the wrong number of gains, non-finite gains,
        or a neighbour that is the agent itself, repeated or out of range.
    """
    who = f"agent {agent_id}"
    n, p = int(n), int(p)
    if n < 1 or p < 1:
        raise LPVError(f"{who}: dimensions n = {n}, p = {p} must be at least 1")
    nbrs = [int(j) for j in neighbors]
    if len(set(nbrs)) != len(nbrs):
        raise LPVError(f"{who}: repeated neighbour in {nbrs}")
    for j in nbrs:
        if j == agent_id:
            raise LPVError(f"{who}: lists itself as a neighbour")
        if j < 1 or (num_followers is not None and j > num_followers):
            top = "N" if num_followers is None else str(num_followers)
            raise LPVError(f"{who}: neighbour {j} is not a follower id in 1..{top}")
    grid = np.asarray(rho_grid, dtype=float).ravel()
    vals = np.asarray(gains, dtype=float).ravel()
    if grid.size == 0:
        raise LPVError(f"{who}: empty rho grid")
    if not np.all(np.isfinite(grid)):
        raise LPVError(f"{who}: rho grid has non-finite values")
    if grid.size > 1:
        drops = np.nonzero(np.diff(grid) < 0)[0]
        if drops.size:
            k = int(drops[0])
            raise LPVError(f"{who}: rho grid is not non-decreasing "
                           f"(rho_grid[{k + 1}] = {grid[k + 1]:.6g} < "
                           f"rho_grid[{k}] = {grid[k]:.6g})")
    if vals.size != grid.size * p * n:
        raise LPVError(f"{who}: {vals.size} gains for {grid.size} grid points "
                       f"(expected {grid.size} * p*n = {grid.size * p * n})")
    if not np.all(np.isfinite(vals)):
        raise LPVError(f"{who}: gains have non-finite values")
    values = vals.reshape(grid.size, p * n)
    if grid.size == 1:  # a constant gain: the table needs two points to interpolate
        grid = np.repeat(grid, 2)
        values = np.repeat(values, 2, axis=0)
    return nbrs, bool(pinned), GainTable(grid, values, p, n)


def fields_from_message(msg) -> dict:
    """The :func:`schedule_to_wire` fields of a received GainSchedule (duck-typed).

    The inverse of building the message from the fields: attribute access only, so the
    same function serves rclpy messages and test doubles; arrays become lists.
    """
    fields = {k: getattr(msg, k) for k in (
        "scenario", "scenario_hash", "n", "p", "num_followers", "rho_min", "rho_max",
        "mode", "rho_dot_max", "performance_bound", "table_rel_error", "digest",
        "signature")}
    fields["proof"] = str(getattr(msg, "proof", ""))
    fields["design_points"] = list(msg.design_points)
    fields["corner_points"] = list(msg.corner_points)
    fields["agents"] = [{"id": a.id, "neighbors": list(a.neighbors), "pinned": a.pinned,
                         "vartheta": a.vartheta, "rho_grid": a.rho_grid, "gains": a.gains}
                        for a in msg.agents]
    return fields


def wire_proof(raw: dict) -> str:
    """The ``GainSchedule.proof`` text of a schedule mapping ('' if it carries none).

    Canonical JSON of the carried scenario and the proof: what an agent needs to check
    the gains it receives with no file (:func:`verify_wire_proof`).  The digest does not
    cover it: it is checked against the fields the digest covers.
    """
    proof, scenario = raw.get("proof"), raw.get("effective_scenario")
    if not isinstance(proof, dict) or not isinstance(scenario, dict):
        return ""
    return json.dumps({"format": WIRE_FORMAT, "scenario": scenario, "proof": proof},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)

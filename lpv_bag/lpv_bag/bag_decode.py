# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Decoding a run bag's messages: the typestore of its connections, states and inputs by step.

:func:`bag_typestore` decodes with the definitions stored in the bag first (a bag of
``ros2 bag record`` and one of the recorder read the same way), then the installed ones;
:func:`decode_messages` groups every state, control and rho of the chosen connections by
step and keeps the last gain schedule; :func:`state_arrays` and :func:`control_arrays`
turn the complete steps into arrays, checked.  :mod:`lpv_bag.bag_reader` is the reader
built on them.  Nothing here imports rclpy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags import typesys

from lpv_core.errors import LPVError

from .bag_types import make_typestore, oneline, types_from_definition

__all__ = ["bag_typestore", "decode_messages", "state_arrays", "control_arrays"]


def bag_typestore(connections, path: Path, warnings: list) -> tuple:
    """A typestore for the connections, and the types it cannot decode.

    The bag's own definitions come first, then the Jazzy store and the installed lpv_msgs.
    """
    stored: dict = {}
    undefined = set()
    for c in connections:
        fmt = c.msgdef.format.name.lower()
        if fmt in ("msg", "idl") and c.msgdef.data.strip():
            try:
                stored.update(types_from_definition(c.msgtype, fmt, c.msgdef.data))
            except (typesys.TypesysError, IndexError, ValueError) as exc:
                warnings.append(f"{c.topic}: stored definition of {c.msgtype} does not "
                                f"parse ({oneline(exc)}); using the installed one")
                undefined.add(c.msgtype)
        else:
            undefined.add(c.msgtype)
    if undefined - set(stored):
        store = make_typestore()
        try:
            store.register(dict(stored))
        except typesys.TypesysError as exc:
            raise LPVError(f"{path}: {oneline(exc)}") from None
    else:
        store = typesys.get_typestore(typesys.Stores.EMPTY)
        store.register(stored)
    missing = {c.msgtype for c in connections if c.msgtype not in store.fielddefs}
    for c in connections:
        if c.msgtype in missing or not c.digest:
            continue
        have = store.hash_rihs01(c.msgtype)
        if have != c.digest:
            msg = (f"{path}: topic {c.topic}: type {c.msgtype} hash {c.digest} differs from "
                   f"the definition used ({have})")
            if c.msgtype in stored:
                warnings.append(msg)
            else:
                raise LPVError(msg + ": the installed package does not match the bag")
    return store, missing


def _warn_once(warnings: list, text: str) -> None:
    if text not in warnings:
        warnings.append(text)


def _time_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _schedule_fields(msg) -> dict:
    """The GainSchedule header and every follower's neighbours and pinning, as plain data."""
    schedule = {k: getattr(msg, k) for k in (
        "scenario", "scenario_hash", "n", "p", "num_followers", "rho_min", "rho_max",
        "mode", "rho_dot_max", "performance_bound", "table_rel_error")}
    schedule["design_points"] = [float(v) for v in msg.design_points]
    schedule["corner_points"] = [float(v) for v in msg.corner_points]
    schedule["agents"] = [{"id": int(a.id), "neighbors": [int(j) for j in a.neighbors],
                           "pinned": bool(a.pinned)} for a in msg.agents]
    for k in ("n", "p", "num_followers"):
        schedule[k] = int(schedule[k])
    for k in ("rho_min", "rho_max", "rho_dot_max", "performance_bound", "table_rel_error"):
        schedule[k] = float(schedule[k])
    return schedule


def _wire_fields(msg) -> dict:
    """Every field of a GainSchedule as plain Python data (what the proof check reads)."""
    from lpv_core.wire import fields_from_message

    fields = fields_from_message(msg)
    for k in ("n", "p", "num_followers"):
        fields[k] = int(fields[k])
    fields["design_points"] = [float(v) for v in fields["design_points"]]
    fields["corner_points"] = [float(v) for v in fields["corner_points"]]
    fields["agents"] = [{"id": int(a["id"]), "neighbors": [int(j) for j in a["neighbors"]],
                         "pinned": bool(a["pinned"]), "vartheta": float(a["vartheta"]),
                         "rho_grid": np.asarray(a["rho_grid"], dtype=float).tolist(),
                         "gains": np.asarray(a["gains"], dtype=float).tolist()}
                        for a in fields["agents"]]
    return fields


def decode_messages(reader, use: list, chosen: dict, store, path: Path,
                     warnings: list[str]) -> tuple:
    """Every state, control, rho and the schedule of the chosen connections, by step."""
    states: dict[int, dict[int, np.ndarray]] = {}
    stamps: dict[int, int] = {}
    controls: dict[int, dict[int, np.ndarray]] = {}
    rho: dict[int, tuple[float, float]] = {}
    schedule = wire = None
    t_first = t_last = None
    for c, t, raw in reader.messages(connections=use):
        t_first = t if t_first is None else min(t_first, t)
        t_last = t if t_last is None else max(t_last, t)
        role, i = chosen[c.id]
        if role == "clock":
            continue
        try:
            msg = store.deserialize_cdr(raw, c.msgtype)
        except Exception as exc:  # rosbags raises several types on a bad payload
            raise LPVError(f"{path}: topic {c.topic}: message does not decode as "
                           f"{c.msgtype} ({type(exc).__name__}: {oneline(exc)})") from None
        if role in ("state", "control") and int(msg.id) != i:
            _warn_once(warnings, f"{c.topic}: messages with another agent's id "
                                 f"({msg.id}) ignored")
            continue
        if role == "state":
            k = int(msg.step)
            row = states.setdefault(k, {})
            if i not in row:
                row[i] = np.asarray(msg.x, dtype=float).copy()
                stamps.setdefault(k, _time_ns(msg.stamp))
        elif role == "control":
            controls.setdefault(int(msg.step), {}).setdefault(
                i, np.asarray(msg.u, dtype=float).copy())
        elif role == "rho":
            rho.setdefault(int(msg.step), (float(msg.rho), float(msg.rho_dot)))
        elif role == "gain_schedule":
            schedule, wire = _schedule_fields(msg), _wire_fields(msg)
    return states, stamps, controls, rho, (schedule, wire), t_first, t_last


def control_arrays(controls: dict, N: int, p: int | None, path: Path,
                    warnings: list[str]) -> tuple[int, dict[int, np.ndarray]]:
    """U of every step that has the controls of all followers (and p if not known)."""
    U: dict[int, np.ndarray] = {}
    follower_ids = set(range(1, N + 1))
    for k, row in controls.items():
        if not follower_ids <= set(row):
            continue
        sizes = {row[i].size for i in follower_ids}
        if p is None:
            p = sizes.pop() if len(sizes) == 1 else None
        if p is None or sizes != {p}:
            raise LPVError(f"{path}: step {k}: controls of lengths {sorted(sizes)}")
        Uk = np.zeros((N + 1, p))
        for i in follower_ids:
            Uk[i] = row[i]
        U[k] = Uk
    if p is None:
        p = 1
        warnings.append("no step has the controls of every follower")
    return p, U


def state_arrays(states: dict, schedule: dict | None, path: Path) -> tuple:
    """N, n, the complete and the partial steps, and X of the complete ones, checked."""
    ids_seen = {i for row in states.values() for i in row}
    if not ids_seen:
        raise LPVError(f"{path}: the agent_<i>/state topics hold no messages")
    if schedule is not None:
        N = schedule["num_followers"]
    else:
        N = max(ids_seen)
    want_ids = set(range(N + 1))
    full = sorted(k for k, row in states.items() if want_ids <= set(row))
    partial = sorted(k for k, row in states.items() if not want_ids <= set(row))
    if not full:
        raise LPVError(f"{path}: no step has the states of all {N + 1} agents (0..{N})")
    dims = {v.size for k in full for v in states[k].values()}
    if len(dims) != 1:
        raise LPVError(f"{path}: states of different lengths {sorted(dims)}")
    n = dims.pop()
    if schedule is not None and schedule["n"] != n:
        raise LPVError(f"{path}: states have {n} components but the schedule says n = "
                       f"{schedule['n']}")
    X = np.array([[states[k][i] for i in range(N + 1)] for k in full])
    return N, n, full, partial, X

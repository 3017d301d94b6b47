# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The schedule file (``schedule.json``) shared by the gain server and agents: written, read.

:func:`schedule_dict` turns a design into the sealed mapping: per follower, tables of
K_i(rho) (eq. final gain) on a rho grid that contains every design and corner point and
is refined inside the interpolation windows until linear interpolation is within
``table_tol`` (relative) of the exact K_i(rho).  :func:`load_schedule` reads the file
back, checked and verified.  The tables and the parsed schedule are
:mod:`lpv_core.gaintable`'s (re-exported here).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import LPVError
from .gaintable import AgentSchedule, GainTable, Schedule, schedule_from_dict
from .integrity import seal_schedule, verify_schedule_file
from .jsondata import clean, json_number
from .limits import DEFAULT_LIMITS, Limits
from .proof import schedule_proof

__all__ = ["GainTable", "AgentSchedule", "Schedule", "schedule_dict", "load_schedule",
           "schedule_from_dict"]

SCHEMA_VERSION = 1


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

    return seal_schedule(clean({
        "schema": SCHEMA_VERSION,
        "scenario": sc.name, "scenario_hash": sc.content_hash(),
        "n": sc.n, "p": sc.p, "N": sc.N, "gamma": list(sc.gamma),
        "design_points": design.points,
        "corner_points": [c for pair in design.corners for c in pair],
        "switch_points": [float(r) for r in np.unique(tables["switching"][0][1:-1])],
        "rho_dot_max": json_number(cert.get("rho_dot_max")) if cert.get("guaranteed") else None,
        "performance_bound": json_number(cert.get("bound")),
        "table_rel_error": tables["interpolated"][2],
        "sigma": gd.sigma, "lambda_hat": gd.lambda_hat,
        "agents": agents,
        "proof": schedule_proof(design),  # what the gains rest on (lpv_core.proof)
        # the effective scenario, so the proof is checked with no other file (every path:
        # gain server, lpv run, the agents through the message's proof field)
        "effective_scenario": sc.to_mapping(),
    }), key)


def load_schedule(path: str | Path, key: bytes | None = None, verify: bool = True,
                  limits: Limits | None = None) -> Schedule:
    """Read and validate ``schedule.json`` written by ``lpv synth``.

    With ``verify`` (the default) the file must match its own digests and, with ``key``,
    carry valid signatures (:func:`lpv_core.integrity.verify_schedule_file`).  The file's
    size is checked against ``limits.max_schedule_bytes`` before it is read, N, n and p
    against their limits before any table is built.

    Raises
    ------
    LPVError
        One line naming the file, for every malformed file: missing, unreadable, too
        large, not UTF-8, not JSON, any field of the wrong type or size, tampered.
    """
    lim = limits or DEFAULT_LIMITS
    path = Path(path)
    if not path.is_file():
        raise LPVError(f"{path}: schedule file not found (run `lpv synth SCENARIO --out DIR`)")
    cap = lim.max_schedule_bytes
    try:
        size = path.stat().st_size
        if size <= cap:
            with path.open("rb") as fh:
                data = fh.read(cap + 1)
            size = len(data) if len(data) > cap else size
    except OSError as exc:
        raise LPVError(f"{path}: cannot read the schedule file "
                       f"({exc.strerror or type(exc).__name__})") from None
    if size > cap:
        raise LPVError(f"{path}: schedule file of {size} bytes exceeds the limit "
                       f"max_schedule_bytes = {cap} (allow more with the limit "
                       "max_schedule_bytes=N)")
    try:
        raw = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise LPVError(f"{path}: not a schedule file (not UTF-8 text: byte "
                       f"0x{data[exc.start]:02x} at offset {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise LPVError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    except RecursionError:
        raise LPVError(f"{path}: malformed JSON: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise LPVError(f"{path}: malformed JSON: {' '.join(str(exc).split())[:200]}") from None
    if not isinstance(raw, dict):
        raise LPVError(f"{path}: not a schedule file (JSON {type(raw).__name__}, "
                       "expected an object)")
    try:
        sched = schedule_from_dict(raw, str(path), lim)
        if verify:
            verify_schedule_file(raw, str(path), key)
    except LPVError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError,
            RecursionError) as exc:
        # a structure the checks above did not foresee: still one line naming the file
        raise LPVError(f"{path}: not a valid schedule file ({type(exc).__name__}: "
                       f"{' '.join(str(exc).split())[:200]})") from None
    return sched

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The proof a gain schedule carries, and its check against the scenario: no solve.

Digests catch accidents, not edits: whoever edits ``schedule.json`` can seal it again
(:func:`lpv_core.integrity.seal_schedule`).  A schedule is a claim about its scenario
that can be checked, so ``lpv synth`` writes, beside the tables, what the claim rests on
(``proof``): the design points rho_s, beta_s, the corners of Lemma 1's windows and every
LMI decision vector x_s of Theorem 1 (Y_s and the multipliers).  :func:`verify_proof`
re-checks it with the scenario's own matrices and graphs, in float64, eigenvalues only:

1. every Pi_i(x_s; A(rho_s), beta_s) of eq. (LMI Dircted) and every Riccati form is
   negative definite, Pi_i <= -margin/2 (decision: the design's margin, less half for
   the solver's tolerance; the design itself accepts a point at max eig < 0) and
   Y_s > 0;
2. the communication graph the schedule carries (S^c_i, g_i, vartheta_i) is the
   scenario's;
3. every follower's table, both modes, equals the table the proof gives
   (K_i(rho) = -(vartheta_i sigma)^-1 R^-1 B1' Y_rho^-1, eq. final gain, sampled on the
   same grid, and the switching protocol's), finite, to rounding;
4. Theorem 2 recomputed from the proof gives the schedule's performance bound and
   admissible rate.

Halved gains, an extra neighbour or a NaN, re-sealed, fail 3 or 2 in one line naming
what failed.  With a key the signature still decides who made a schedule; without one
the proof decides whether it is right.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .errors import LPVError

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing's machinery
if TYPE_CHECKING:  # a node imports gains, which imports this: no yaml or scipy there
    from .scenario import Scenario

__all__ = ["schedule_proof", "verify_proof", "PI_FRACTION"]

#: Pi_i must be <= -PI_FRACTION * margin at every design point (see the module).
PI_FRACTION = 0.5
#: Relative agreement of a table entry with the proof's (float64 rounding of the same
#: formula evaluated twice).
TABLE_RTOL = 1e-9
#: Relative agreement of the recomputed Theorem 2 figures with the schedule's.
CERT_RTOL = 1e-6


def schedule_proof(design) -> dict:
    """The ``proof`` entry of a schedule: what :func:`verify_proof` needs besides the scenario."""
    return {"points": [float(r) for r in design.points],
            "beta": [float(b) for b in design.beta],
            "corners": [[float(a), float(b)] for a, b in design.corners],
            "x": [np.asarray(s.x, dtype=float).tolist() for s in design.solutions],
            "margin": float(design.scenario.design.margin)}


def _vector(v: Any, size: int, what: str, source: str) -> np.ndarray:
    try:
        x = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise LPVError(f"{source}: proof: {what} is not a list of numbers") from None
    if x.shape != (size,) or not np.all(np.isfinite(x)):
        raise LPVError(f"{source}: proof: {what} must be {size} finite numbers")
    return x


def _rebuild(sc: Scenario, proof: Any, source: str):
    """The Design the proof describes (solutions verified in float64), or a one-line error."""
    from .design import Design
    from .graphs import analyse_graphs
    from .lmi import LMIData
    from .schedule import Interpolation, neighbourhood
    from .solver import PointSolution, verify_point

    if not isinstance(proof, dict) or not {"points", "beta", "corners", "x"} <= set(proof):
        raise LPVError(f"{source}: the schedule carries no proof of its gains (written by an "
                       "older lpv, or stripped): synthesize it again with `lpv synth`")
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    points = list(proof["points"]) if isinstance(proof["points"], list) else []
    M = len(points)
    if not 1 <= M <= 64:
        raise LPVError(f"{source}: proof: expected 1 to 64 design points, got {M}")
    pts = _vector(points, M, "points", source)
    beta = _vector(proof["beta"], M, "beta", source)
    corners = _vector(np.ravel(np.asarray(proof["corners"], dtype=object)).tolist()
                      if M > 1 else [], 2 * (M - 1), "corners", source).reshape(-1, 2)
    xs = proof["x"] if isinstance(proof["x"], list) else []
    if len(xs) != M:
        raise LPVError(f"{source}: proof: expected {M} decision vectors, got {len(xs)}")
    margin = float(proof.get("margin", sc.design.margin))
    sols = []
    for s, (r, b) in enumerate(zip(pts.tolist(), beta.tolist())):
        x = _vector(xs[s], data.layout.size, f"x at design point {s + 1}", source)
        worst, node, ari, gap = verify_point(data, x, sc.A(r), b)
        Y = data.layout.Y(x)
        if not (worst <= -PI_FRACTION * margin and ari < 0 and np.linalg.eigvalsh(Y).min() > 0):
            raise LPVError(f"{source}: proof: at design point rho = {r:.6g} the LMI of node "
                           f"{node} does not hold (max eig Pi_{node} = {worst:.3e}, Riccati "
                           f"{ari:.3e}; Theorem 1 needs Pi_i <= -{PI_FRACTION * margin:g})")
        sols.append(PointSolution(rho=r, beta=b, status="verified", x=x, Y=Y,
                                  max_eig_pi=worst, max_eig_ari=ari, schur_mismatch=gap,
                                  bound_thm1=math.nan, max_eig_node=node))
    U = [neighbourhood(sc.A, r, b, sc.gamma) for r, b in zip(pts.tolist(), beta.tolist())]
    corner_list = [tuple(c) for c in corners.tolist()]
    return Design(scenario=sc, graphs=gd, lmi=data, points=pts.tolist(), beta=beta.tolist(),
                  U=U, corners=corner_list, solutions=sols,
                  interp=Interpolation(pts.tolist(), corner_list, [s.x for s in sols]))


def _same(a: Any, b: np.ndarray, rtol: float) -> bool:
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        return False
    scale = max(float(np.abs(b).max(initial=0.0)), 1e-300)
    return a.shape == b.shape and bool(np.all(np.isfinite(a))) and \
        float(np.abs(a - b).max(initial=0.0)) <= rtol * scale


def _check_agents(d, raw: dict, source: str) -> None:
    gd = d.graphs
    tables = {mode: d.tables(mode) for mode in ("interpolated", "switching")}
    agents = raw.get("agents")
    if not isinstance(agents, list) or len(agents) != d.scenario.N:
        raise LPVError(f"{source}: proof: the schedule must carry all {d.scenario.N} followers")
    for ent in agents:
        i = ent.get("id") if isinstance(ent, dict) else None
        if not isinstance(i, int) or not 1 <= i <= d.scenario.N:
            raise LPVError(f"{source}: proof: a follower entry without a valid id")
        if list(ent.get("neighbors", [])) != list(gd.S_c[i]) or \
                bool(ent.get("pinned")) != bool(gd.g[i]):
            raise LPVError(f"{source}: follower {i}: neighbours {ent.get('neighbors')} / pinned "
                           f"{ent.get('pinned')} are not the scenario's communication graph "
                           f"({list(gd.S_c[i])} / {bool(gd.g[i])})")
        if not _same(ent.get("vartheta"), np.asarray(float(gd.vartheta[i])), TABLE_RTOL):
            raise LPVError(f"{source}: follower {i}: vartheta is not the scenario's")
        for mode, (grid, values, _err) in tables.items():
            tab = ent.get(mode) if isinstance(ent.get(mode), dict) else {}
            if not _same(tab.get("rho_grid"), grid, 0.0):
                raise LPVError(f"{source}: follower {i}: the {mode} table's rho grid is not the "
                               "one the proof gives")
            if not _same(tab.get("gains"), (values / gd.vartheta[i]).ravel(), TABLE_RTOL):
                raise LPVError(f"{source}: follower {i}: the {mode} gains are not what the "
                               "proof gives (K_i = -(vartheta_i sigma)^-1 R^-1 B1' Y^-1, eq. "
                               "final gain)")


def _check_certificate(d, raw: dict, source: str) -> dict:
    from .design import theorem2_certificate

    cert = theorem2_certificate(d, check=False)
    for key, got in (("performance_bound", cert.get("bound")),
                     ("rho_dot_max", cert.get("rho_dot_max") if cert.get("guaranteed")
                      else None)):
        claimed = raw.get(key)
        if got is None or claimed is None or not math.isfinite(float(got)):
            ok = claimed is None or got is None or not math.isfinite(float(got))
        else:
            ok = isinstance(claimed, (int, float)) and \
                abs(float(claimed) - float(got)) <= CERT_RTOL * max(abs(float(got)), 1e-300)
        if not ok:
            raise LPVError(f"{source}: the schedule's {key} {claimed!r} is not what Theorem 2 "
                           f"gives for its proof ({got!r})")
    return cert


def verify_proof(sc: Scenario, raw: dict, source: str) -> dict:
    """Check a schedule mapping against its proof and the scenario (see the module).

    Parameters
    ----------
    sc : Scenario
        The scenario the schedule claims (its hash is checked by the caller).
    raw : dict
        The schedule file's mapping.
    source : str
        Named in the error.

    Returns
    -------
    dict
        ``seconds``, ``max_eig_pi`` (the worst over the design points), ``bound``,
        ``rho_dot_max`` and ``q`` (Theorem 2) as recomputed.

    Raises
    ------
    LPVError
        One line naming what failed.
    """
    t0 = time.perf_counter()
    d = _rebuild(sc, raw.get("proof"), source)
    if not _same(raw.get("design_points"), np.asarray(d.points), 0.0):
        raise LPVError(f"{source}: design_points are not the proof's")
    _check_agents(d, raw, source)
    cert = _check_certificate(d, raw, source)
    return {"seconds": time.perf_counter() - t0,
            "max_eig_pi": max(s.max_eig_pi for s in d.solutions),
            "bound": cert.get("bound"), "rho_dot_max": cert.get("rho_dot_max"),
            "q": cert.get("q")}

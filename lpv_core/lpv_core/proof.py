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
   negative definite, Pi_i <= -margin/2 and Y_s > 0 (:func:`lmi_certified`; decision:
   the design's margin, less half for the solver's residual.  The synthesis accepts a
   point by this same test, so ``lpv synth`` never writes a schedule this check
   refuses: a solver point short of it is solved again with twice the margin, and a
   design point still short of it is infeasible, see :func:`lpv_core.solver.solve_point`);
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

import json
import math
import time
from typing import Any

import numpy as np

from .acceptance import PI_FRACTION, lmi_certified  # re-exported: the one test
from .errors import LPVError
from .wire import WIRE_FORMAT, wire_proof  # the GainSchedule.proof text (re-exported)

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing's machinery
if TYPE_CHECKING:  # a node imports gains, which imports this: no yaml or scipy there
    from .limits import Limits
    from .scenario import Scenario

__all__ = ["schedule_proof", "verify_proof", "verify_schedule", "verify_wire_proof",
           "wire_proof", "carried_scenario", "proved_design", "ProofUnavailable",
           "PI_FRACTION", "lmi_certified"]

#: Relative agreement of a table entry with the proof's (float64 rounding of the same
#: formula evaluated twice).
TABLE_RTOL = 1e-9
#: Relative agreement of the recomputed Theorem 2 figures with the schedule's.
CERT_RTOL = 1e-6


class ProofUnavailable(LPVError):
    """A schedule that carries nothing its proof can be checked against (or no proof)."""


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
    margin = float(sc.design.margin)  # the scenario's (hash-checked), never the proof's own
    if not _close(proof.get("margin", margin), margin, 0.0):
        raise LPVError(f"{source}: proof: margin {proof.get('margin')!r} is not the scenario's "
                       f"design.margin {margin:g}")
    sols = []
    for s, (r, b) in enumerate(zip(pts.tolist(), beta.tolist())):
        x = _vector(xs[s], data.layout.size, f"x at design point {s + 1}", source)
        worst, node, ari, gap = verify_point(data, x, sc.A(r), b)
        Y = data.layout.Y(x)
        if not lmi_certified(worst, ari, float(np.linalg.eigvalsh(Y).min()), margin):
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


def _check_entries(d, mode: str, agents: Any, source: str) -> None:
    """Every follower entry of one mode (wire form) is what the proof gives."""
    gd = d.graphs
    grid, values, _err = d.tables(mode)
    if not isinstance(agents, list) or len(agents) != d.scenario.N:
        raise LPVError(f"{source}: proof: the schedule must carry all {d.scenario.N} followers")
    seen = set()
    for ent in agents:
        i = ent.get("id") if isinstance(ent, dict) else None
        if not isinstance(i, int) or isinstance(i, bool) or not 1 <= i <= d.scenario.N \
                or i in seen:
            raise LPVError(f"{source}: proof: a follower entry without a valid id")
        seen.add(i)
        if [int(j) for j in ent.get("neighbors", [])] != list(gd.S_c[i]) or \
                bool(ent.get("pinned")) != bool(gd.g[i]):
            raise LPVError(f"{source}: follower {i}: neighbours {list(ent.get('neighbors'))} / "
                           f"pinned {ent.get('pinned')} are not the scenario's communication "
                           f"graph ({list(gd.S_c[i])} / {bool(gd.g[i])})")
        if not _same(ent.get("vartheta"), np.asarray(float(gd.vartheta[i])), TABLE_RTOL):
            raise LPVError(f"{source}: follower {i}: vartheta is not the scenario's")
        if not _same(ent.get("rho_grid"), grid, 0.0):
            raise LPVError(f"{source}: follower {i}: the {mode} table's rho grid is not the "
                           "one the proof gives")
        if not _same(ent.get("gains"), (values / gd.vartheta[i]).ravel(), TABLE_RTOL):
            raise LPVError(f"{source}: follower {i}: the {mode} gains are not what the "
                           "proof gives (K_i = -(vartheta_i sigma)^-1 R^-1 B1' Y^-1, eq. "
                           "final gain)")


def _close(a: Any, b: Any, rtol: float) -> bool:
    """Equal to ``rtol`` (relative), or both NaN/None: a figure recomputed from the proof."""
    def num(x):
        try:
            return math.nan if x is None else float(x)
        except (TypeError, ValueError):
            return None
    a, b = num(a), num(b)
    if a is None or b is None:
        return False
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= rtol * max(abs(a), abs(b), 1e-300)


def _check_wire(d, cert: dict, fields: dict, source: str) -> None:
    """One mode of a schedule as it goes on the wire against the proof (every field acted on).

    The header (scenario, dimensions, Gamma, design and corner points, the certified rate
    and bound of the interpolated mode, NaN for switching, the table error) and every
    follower entry: an edited gamma, corner, bound or gain, re-sealed, fails here.
    """
    sc = d.scenario
    mode = fields.get("mode")
    if mode not in ("interpolated", "switching"):
        raise LPVError(f"{source}: proof: unknown mode {mode!r}")
    expect = {"scenario": sc.name, "scenario_hash": sc.content_hash(), "n": sc.n, "p": sc.p,
              "num_followers": sc.N}
    for key, want in expect.items():
        if fields.get(key) != want:
            raise LPVError(f"{source}: {key} {fields.get(key)!r} is not the proved "
                           f"scenario's ({want!r})")
    for key, want in (("rho_min", sc.gamma[0]), ("rho_max", sc.gamma[1])):
        if not _close(fields.get(key), want, 0.0):
            raise LPVError(f"{source}: {key} {fields.get(key)!r} is not the scenario's Gamma "
                           f"[{sc.gamma[0]:g}, {sc.gamma[1]:g}] that the gains were proved on")
    if not _same(fields.get("design_points"), np.asarray(d.points), 0.0):
        raise LPVError(f"{source}: design_points are not the proof's")
    corners = np.asarray([c for pair in d.corners for c in pair], dtype=float)
    if not _same(fields.get("corner_points"), corners, 0.0):
        raise LPVError(f"{source}: corner_points are not the proof's")
    interpolated = mode == "interpolated"
    rate = cert.get("rho_dot_max") if cert.get("guaranteed") and interpolated else None
    bound = cert.get("bound") if interpolated else None
    for key, got in (("performance_bound", bound), ("rho_dot_max", rate)):
        if got is not None and not math.isfinite(got):
            got = None  # no rate limit (one design point, Corollary 1): null in the file
        if not _close(fields.get(key), got, CERT_RTOL):
            raise LPVError(f"{source}: the schedule's {key} {fields.get(key)!r} is not what "
                           f"Theorem 2 gives for its proof ({got!r}, {mode} mode)")
    err = d.tables("interpolated")[2] if interpolated else 0.0
    if not _close(fields.get("table_rel_error"), err, CERT_RTOL) and \
            not (abs(float(fields.get("table_rel_error") or 0.0) - err) <= 1e-15):
        raise LPVError(f"{source}: table_rel_error {fields.get('table_rel_error')!r} is not "
                       f"the proof's ({err!r})")
    _check_entries(d, mode, fields.get("agents"), source)


def _result(d, cert: dict, t0: float) -> dict:
    return {"seconds": time.perf_counter() - t0,
            "max_eig_pi": max(s.max_eig_pi for s in d.solutions),
            "bound": cert.get("bound"), "rho_dot_max": cert.get("rho_dot_max"),
            "q": cert.get("q"), "scenario": d.scenario.name,
            "scenario_hash": d.scenario.content_hash()}


def verify_proof(sc: Scenario, raw: dict, source: str) -> dict:
    """Check a schedule mapping against its proof and the scenario (see the module).

    Both modes are checked as they would go on the wire (:func:`lpv_core.wire.schedule_to_wire`):
    every field an agent or the plant acts on.

    Parameters
    ----------
    sc : Scenario
        The scenario the schedule claims (its hash is checked here too).
    raw : dict
        The schedule file's mapping.
    source : str
        Named in the error.

    Returns
    -------
    dict
        ``seconds``, ``max_eig_pi`` (the worst over the design points), ``bound``,
        ``rho_dot_max`` and ``q`` (Theorem 2) as recomputed, ``scenario`` and
        ``scenario_hash``.

    Raises
    ------
    LPVError
        One line naming what failed.
    """
    t0 = time.perf_counter()
    d, cert = _verified_design(sc, raw, source)
    return _result(d, cert, t0)


def _verified_design(sc: Scenario, raw: dict, source: str) -> tuple:
    """The Design the proof describes and its Theorem 2 certificate, both modes checked."""
    from .design import theorem2_certificate
    from .wire import schedule_to_wires

    d = _rebuild(sc, raw.get("proof"), source)
    cert = theorem2_certificate(d, check=False)
    for fields in schedule_to_wires(raw).values():  # both modes
        _check_wire(d, cert, fields, source)
    return d, cert


def carried_scenario(mapping: Any, scenario_hash: str, source: str,
                     limits: Limits | None = None) -> Scenario:
    """The effective scenario a schedule carries, loaded and checked against its hash.

    Raises
    ------
    ProofUnavailable
        If the schedule carries no scenario (an older lpv wrote it, or it was stripped).
    LPVError
        If the carried scenario is not valid, or its hash is not ``scenario_hash``.
    """
    from .scenario import scenario_from_dict

    if not isinstance(mapping, dict):
        raise ProofUnavailable(f"{source}: the schedule carries no scenario to check its proof "
                               "against (written by an older lpv, or stripped)")
    sc = scenario_from_dict(mapping, f"{source}: its scenario", limits)
    got = sc.content_hash()
    if got != scenario_hash:
        raise LPVError(f"{source}: the scenario it carries has hash {got[:12]}..., not the "
                       f"schedule's scenario_hash {str(scenario_hash)[:12]}...")
    return sc


def verify_schedule(raw: dict, source: str, scenario: Scenario | None = None,
                    limits: Limits | None = None) -> dict:
    """The proof check of a schedule file on every path (gain server, ``lpv run``).

    Parameters
    ----------
    raw : dict
        The schedule mapping (digests already checked by the caller).
    source : str
        Named in the error.
    scenario : Scenario, optional
        The scenario to check against; by default the one the schedule carries
        (``effective_scenario``, :meth:`lpv_core.scenario.Scenario.to_mapping`).
    limits : Limits, optional
        Input limits for loading the carried scenario.

    Returns
    -------
    dict
        As :func:`verify_proof`.

    Raises
    ------
    ProofUnavailable
        If there is nothing to check the proof against, or no proof.
    LPVError
        If the proof does not hold, or a field is not what it gives.
    """
    return verify_proof(_claimed_scenario(raw, source, scenario, limits), raw, source)


def _claimed_scenario(raw: dict, source: str, scenario: Scenario | None,
                      limits: Limits | None) -> Scenario:
    """The scenario a schedule is checked against: given (hash-checked) or carried."""
    want = raw.get("scenario_hash")
    if scenario is None:
        scenario = carried_scenario(raw.get("effective_scenario"), want, source, limits)
    elif scenario.content_hash() != want:
        raise LPVError(f"{source}: computed for scenario hash {str(want)[:12]}..., but "
                       f"scenario '{scenario.name}' has hash {scenario.content_hash()[:12]}...")
    if not isinstance(raw.get("proof"), dict):
        raise ProofUnavailable(f"{source}: the schedule carries no proof of its gains (written "
                               "by an older lpv, or stripped)")
    return scenario


def proved_design(raw: dict, source: str, scenario: Scenario | None = None,
                  limits: Limits | None = None) -> tuple:
    """The design a schedule's proof describes, checked as :func:`verify_schedule`: no solve.

    What ``lpv simulate --schedule FILE`` simulates: the LMI solutions, corners and
    interpolation of the proof (the gains the schedule's tables sample), with the Theorem 2
    certificate recomputed from them.

    Parameters
    ----------
    raw : dict
        The schedule mapping (digests already checked by the caller).
    source : str
        Named in the error.
    scenario : Scenario, optional
        The scenario to check against; by default the one the schedule carries.
    limits : Limits, optional
        Input limits for loading the carried scenario.

    Returns
    -------
    design : lpv_core.design.Design
        With ``certificate`` set (Theorem 2, ``check=False``: no Upsilon grid).
    result : dict
        As :func:`verify_proof`.

    Raises
    ------
    ProofUnavailable, LPVError
        As :func:`verify_schedule`.
    """
    t0 = time.perf_counter()
    sc = _claimed_scenario(raw, source, scenario, limits)
    d, cert = _verified_design(sc, raw, source)
    d.certificate = cert
    return d, _result(d, cert, t0)


def verify_wire_proof(fields: dict, text: str, source: str = "schedule",
                      limits: Limits | None = None) -> dict:
    """Check one received mode of a schedule (its fields) against the proof it carries.

    Parameters
    ----------
    fields : dict
        The message's fields (:func:`lpv_core.wire.fields_from_message`).
    text : str
        The message's ``proof`` (:func:`wire_proof`).
    source : str
        Named in the error.
    limits : Limits, optional
        Input limits (the text's size against ``max_schedule_bytes``, the scenario's).

    Returns
    -------
    dict
        As :func:`verify_proof`.

    Raises
    ------
    ProofUnavailable
        If the message carries no proof.
    LPVError
        If the proof does not hold for the carried scenario, or a field is not what it gives.
    """
    from .design import theorem2_certificate
    from .limits import DEFAULT_LIMITS

    t0 = time.perf_counter()
    if not text:
        raise ProofUnavailable(f"{source} carries no proof of its gains")
    cap = (limits or DEFAULT_LIMITS).max_schedule_bytes
    if len(text) > cap:
        raise LPVError(f"{source}: a proof of {len(text)} bytes exceeds max_schedule_bytes = "
                       f"{cap}")
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError):
        raise LPVError(f"{source}: its proof is not valid JSON") from None
    if not isinstance(obj, dict) or obj.get("format") != WIRE_FORMAT:
        raise LPVError(f"{source}: its proof is not of format {WIRE_FORMAT}")
    sc = carried_scenario(obj.get("scenario"), fields.get("scenario_hash"), source, limits)
    d = _rebuild(sc, obj.get("proof"), source)
    cert = theorem2_certificate(d, check=False)
    _check_wire(d, cert, fields, source)
    return _result(d, cert, t0)

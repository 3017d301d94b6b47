# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Replaying a recorded run: J and the trajectory from a bag, by lpv_core's plant model.

:func:`reconstruct` recomputes the run step by step with the plant's own integrator
(:meth:`lpv_core.model.CoupledPlant.step`) from the recorded x_k and u_k, which gives the
live J of a lockstep run to rounding; :func:`run_summary` condenses one run into the
figures of ``analysis.json``.  The numbers come from lpv_core; this module only maps the
bag's content (:class:`~lpv_bag.bag_reader.BagRun`) onto it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lpv_bag.bag_reader import BagRun
from lpv_core.errors import LPVError
from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import Scenario, load_scenario
from lpv_core.simulate import SimResult

__all__ = ["reconstruct", "run_summary", "carried_scenario", "check_proof",
           "scenario_of", "incomplete_reason"]


def _period(run: BagRun, period: float | None, nominal: float) -> float:
    """The period from the state stamps (whole ns); the scenario's h when they agree."""
    if period:
        return float(period)
    k, s = run.state_steps, run.stamps
    if k.size >= 2:
        dk = np.diff(k)
        ds = np.diff(s)
        per = ds[dk > 0] / dk[dk > 0]
        if per.size and np.median(per) > 0:
            h = round(float(np.median(per))) / 1e9
            return float(nominal) if abs(h - nominal) < 1e-9 else h
    raise LPVError(f"{run.path}: cannot tell the control period from fewer than two steps: "
                   "pass --period")


def reconstruct(run: BagRun, scenario: Scenario | str | Path | None = None,
                uncertainty: str | None = None, seed: int | None = None,
                period: float | None = None) -> tuple[SimResult, dict]:
    """The recorded run as a SimResult, with J recomputed by the plant's integrator.

    For every step k with the states x_k and every follower's u_k recorded, the step cost
    is ``CoupledPlant(sc).step(t_k, X_k, U_k, h)[1]`` (e'Qe integrated with the state by
    RK4, plus u'Ru h), summed in step order as the plant node does: in lockstep this is
    the live J to rounding.  The same step also predicts x_{k+1}, compared with the
    recorded one (``state_residual_max``).

    Parameters
    ----------
    run : BagRun
        From :func:`read_bag`.
    scenario : Scenario or str or Path, optional
        The scenario (object, built-in name or YAML path); default: the one the bag
        carries (:func:`scenario_of`).  Its content hash must match the schedule's.
    uncertainty : str, optional
        Delta(t) model the plant was run with when it overrode the scenario's
        ('nominal', 'constant' or 'random'), as the plant's ``uncertainty`` parameter.
    seed : int, optional
        Seed of the random model (with ``uncertainty``).
    period : float, optional
        Control period h [s]; default: from consecutive state stamps.

    Returns
    -------
    result : SimResult
        ``kind`` 'bag'; t = k h on the recorded steps, X, U (held over steps without
        controls; the last row repeats the previous one), dX from the plant model, J.
    info : dict
        ``J``, ``J_steps`` (steps summed), ``complete`` (every step 0..K-1 has all states
        and every follower's input of that step), ``missing_steps`` (without all states),
        ``held_steps`` (some input held from an earlier step, as a realtime plant does:
        J is then approximate), ``first_step``, ``last_step``, ``period``,
        ``state_residual_max``, ``rho_residual_max``, ``stamp_residual_ns``, ``scenario``,
        ``scenario_hash`` and ``proof_checked`` (the recorded schedule held against the
        proof it carries, :func:`check_proof`).

    Raises
    ------
    LPVError
        If no scenario is known, the scenario does not load, its hash differs from the
        schedule's, the dimensions differ from the bag's, or the schedule's proof fails.
    """
    sc = scenario_of(run, scenario)
    proof = check_proof(run)
    h = _period(run, period, sc.simulation.period)
    delta = DeltaSchedule.for_run(sc, uncertainty, seed)
    plant = CoupledPlant(sc, delta)
    steps = [int(k) for k in run.state_steps]
    # the last step the plant published (a state of it may have been lost: partial step)
    last = max([steps[-1], *run.partial_steps])
    U_of = _held_inputs(run, sc.p, steps[0], last)
    J, summed, resid, held_steps = _step_costs(run, plant, U_of, steps, last, h)
    missing = sorted(set(range(0, last)) - set(summed))
    t = np.array(steps, dtype=float) * h
    U = np.array([U_of[k][0] for k in steps])
    dX = np.array([plant.rhs(tk, Xk, Uk) for tk, Xk, Uk in zip(t, run.X, U)])
    rho_res, stamp_res = _recorded_residuals(run, sc, h)
    sched = run.schedule
    mode = sched["mode"] if sched is not None else "unknown"
    res = SimResult("bag", mode, t, run.X, U, dX, float(J), h, sc.simulation.headway)
    info = {
        "J": float(J), "J_steps": len(summed),
        "complete": not missing and steps[0] == 0 and not held_steps,
        "held_steps": held_steps,
        "missing_steps": _ranges(missing), "first_step": steps[0], "last_step": last,
        "period": h, "sim_duration": (last - steps[0]) * h,
        "state_residual_max": resid, "rho_residual_max": rho_res,
        "stamp_residual_ns": stamp_res, "scenario": sc.name,
        "scenario_hash": sc.content_hash(), "uncertainty": delta.u["model"],
        "proof_checked": proof is not None,
    }
    return res, info


def check_proof(run: BagRun) -> dict | None:
    """Check the recorded gain schedule against the proof it carries (no solve).

    Returns
    -------
    dict or None
        :func:`lpv_core.proof.verify_wire_proof`'s result; None if the bag has no schedule
        or its schedule carries no proof (``proof_checked`` false in the analysis).

    Raises
    ------
    LPVError
        A proof that does not hold, or a field that is not what it gives (one line).
    """
    from lpv_core.proof import verify_wire_proof

    wire = run.schedule_wire
    if not wire or not wire.get("proof"):
        return None
    return verify_wire_proof(wire, wire["proof"], f"{run.path}: its gain_schedule")


def carried_scenario(run: BagRun) -> tuple[Scenario | None, str]:
    """The scenario the bag carries, hash-checked, and where it came from.

    First the one the gain schedule's proof carries (``GainSchedule.proof``), then the one
    the recorder stored in the bag's metadata (:data:`~lpv_bag.bag_types.SCENARIO_KEYS`).

    Returns
    -------
    scenario : Scenario or None
        None if the bag carries none (an older recorder or schedule).
    source : str
        ``'gain_schedule'``, ``'metadata'`` or ``''``.

    Raises
    ------
    LPVError
        A carried scenario that is not valid, or whose hash is not the schedule's (one line).
    """
    from lpv_bag.bag_types import SCENARIO_KEYS
    from lpv_core.proof import carried_scenario as load_carried

    wire = run.schedule_wire or {}
    want = wire.get("scenario_hash") or run.custom_data.get(SCENARIO_KEYS["hash"], "")
    found = []
    if wire.get("proof"):
        try:
            found.append((json.loads(wire["proof"]).get("scenario"), "gain_schedule"))
        except (ValueError, AttributeError, RecursionError):
            raise LPVError(f"{run.path}: the gain schedule's proof is not valid JSON") from None
    text = run.custom_data.get(SCENARIO_KEYS["scenario"])
    if text:
        try:
            found.append((json.loads(text), "metadata"))
        except (ValueError, RecursionError):
            raise LPVError(f"{run.path}: metadata.yaml: {SCENARIO_KEYS['scenario']} is not "
                           "valid JSON") from None
    names = {"gain_schedule": "its gain_schedule", "metadata": "metadata.yaml"}
    for mapping, source in found:
        if isinstance(mapping, dict):
            return load_carried(mapping, want, f"{run.path} ({names[source]})"), source
    return None, ""


def scenario_of(run: BagRun, scenario: Scenario | str | Path | None = None) -> Scenario:
    """The run's scenario, checked against the schedule's hash and the bag's dimensions.

    ``scenario`` if given; else the one the bag carries (:func:`carried_scenario`); else,
    for a bag of an older recorder, the built-in scenario of the schedule's name.

    Raises
    ------
    LPVError
        One line: no scenario known, a hash or dimension that does not match.
    """
    sched = run.schedule
    if scenario is None:
        sc, _source = carried_scenario(run)
        if sc is None and sched is None:
            raise LPVError(f"{run.path}: the bag has no gain_schedule message: name the "
                           "scenario with --scenario")
        if sc is None:  # a bag of an older recorder: the built-in scenario of that name
            try:
                sc = load_scenario(sched["scenario"])
            except LPVError as exc:
                raise LPVError(f"{run.path}: the schedule's scenario {sched['scenario']!r} "
                               f"does not load ({exc}) and the bag carries none: pass its "
                               "YAML file with --scenario") from None
    else:
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if sched is not None and sc.content_hash() != sched["scenario_hash"]:
        raise LPVError(f"{run.path}: scenario {sc.name} (hash {sc.content_hash()[:12]}) is not "
                       f"the one the run's schedule was made for (hash "
                       f"{sched['scenario_hash'][:12]}, scenario {sched['scenario']!r})")
    if (sc.N, sc.n) != (run.N, run.n) or (run.controls and sc.p != run.p):
        raise LPVError(f"{run.path}: bag has N = {run.N}, n = {run.n}, p = {run.p}; scenario "
                       f"{sc.name} has N = {sc.N}, n = {sc.n}, p = {sc.p}")
    return sc


def _step_costs(run: BagRun, plant: CoupledPlant, U_of: dict, steps: list[int], last: int,
                h: float) -> tuple[float, list[int], float, int]:
    """J summed in step order, the steps summed, the state residual and the held steps."""
    index = {k: j for j, k in enumerate(steps)}
    J = 0.0
    summed = []
    resid = 0.0
    held_steps = 0
    for k in range(steps[0], last):
        if k not in index:
            continue
        Uk, exact = U_of[k]
        held_steps += not exact
        X1, dJ = plant.step(k * h, run.X[index[k]], Uk, h)
        J += dJ
        summed.append(k)
        if k + 1 in index:
            scale = max(1.0, float(np.abs(run.X[index[k + 1]]).max()))
            resid = max(resid, float(np.abs(X1 - run.X[index[k + 1]]).max()) / scale)
    return J, summed, resid, held_steps


def _recorded_residuals(run: BagRun, sc: Scenario, h: float) -> tuple[float | None, int]:
    """Largest deviation of the recorded rho from the scenario's, and of the stamps from k h."""
    rho_res = max((abs(r - float(sc.rho.value(k * h))) for k, (r, _rd) in run.rho.items()),
                  default=None)
    stamp_res = int(np.abs(run.stamps - np.round(run.state_steps * h * 1e9)).max())
    return rho_res, stamp_res


def _held_inputs(run: BagRun, p: int, first: int, last: int) -> dict:
    """Step k -> (U_k, exact) for k in [first, last], as the plant holds them.

    A step with every follower's u of that step is exact (lockstep); otherwise each u_i is
    the newest one recorded for a step <= k (zero before the first), as the realtime
    plant applies its latest input, which is then an approximation of what it used.
    """
    N = run.N
    cur = np.zeros((N + 1, p))
    for i, byk in run.agent_controls.items():
        before = [k for k in byk if k < first]
        if before:
            cur[i] = byk[max(before)]
    out = {}
    for k in range(first, last + 1):
        if k in run.controls:
            cur = run.controls[k].copy()
            out[k] = (run.controls[k], True)
            continue
        for i, byk in run.agent_controls.items():
            if k in byk:
                cur[i] = byk[k]
        out[k] = (cur.copy(), False)
    return out


def _ranges(ks: list[int]) -> list:
    """Compress sorted ints into [a, b] ranges (single values stay ints)."""
    out: list = []
    for k in ks:
        if out and isinstance(out[-1], list) and out[-1][1] == k - 1:
            out[-1][1] = k
        elif out and isinstance(out[-1], int) and out[-1] == k - 1:
            out[-1] = [out[-1], k]
        else:
            out.append(k)
    return out


def run_summary(run: BagRun, res: SimResult, info: dict) -> dict:
    """The scalar figures of one recorded run (the per-run part of ``analysis.json``).

    Parameters
    ----------
    run : BagRun
        The bag's content.
    res : SimResult
        From :func:`reconstruct`.
    info : dict
        From :func:`reconstruct`.

    Returns
    -------
    dict
        ``bag``, ``mode``, ``J``, ``rel_distance_min``/``max``, ``max_abs_u``,
        ``control_jumps`` (follower id -> largest |u_i(t_{k+1}) - u_i(t_k)| over recorded
        consecutive steps), ``messages``, ``duration``, ``qos``, the reconstruction
        ``info`` and, when a ``run.json`` of ``lpv run`` sits beside the bag, ``J_live``
        and ``J_live_rel_diff``.
    """
    rd = res.rel_distance
    max_u = max((float(np.abs(u[1:]).max()) for u in run.controls.values()), default=0.0)
    out = {
        "bag": str(run.path), "storage": run.storage, "namespace": run.namespace or "/",
        "mode": res.mode, "J": res.J,
        "rel_distance_min": float(rd.min()), "rel_distance_max": float(rd.max()),
        "max_abs_u": max_u, "control_jumps": _control_jumps(run),
        "messages": dict(sorted(run.messages.items())), "duration": run.duration,
        "qos": run.qos, "steps": info["last_step"] - info["first_step"],
        "final_error_norm": float(np.linalg.norm(res.errors[-1])),
        "schedule": None if run.schedule is None else {
            k: v for k, v in run.schedule.items() if k != "agents"},
        **{k: v for k, v in info.items() if k != "J"},
        "incomplete_reason": incomplete_reason(info),
        "partial_steps": _ranges(run.partial_steps), "warnings": list(run.warnings),
    }
    out.update(_live_j(run, res.J))
    out["warnings"].extend(_replay_warnings(info))
    return out


def _control_jumps(run: BagRun) -> dict:
    """Follower id -> largest input change between recorded consecutive steps."""
    ks = sorted(run.controls)
    jumps = {}
    for i in range(1, run.N + 1):
        best = 0.0
        for a, b in zip(ks[:-1], ks[1:]):
            if b == a + 1:
                best = max(best, float(np.abs(run.controls[b][i] - run.controls[a][i]).max()))
        jumps[str(i)] = best
    return jumps


def _live_j(run: BagRun, J: float) -> dict:
    """``J_live`` and ``J_live_rel_diff`` from the ``run.json`` beside the bag, if any."""
    out: dict = {}
    live = run.path.parent / "run.json"
    if live.is_file():
        try:
            rj = json.loads(live.read_text())
            if str(rj.get("bag", "")) and Path(rj["bag"]).name == run.path.name and \
                    rj.get("J_live") is not None:
                out["J_live"] = float(rj["J_live"])
                out["J_live_rel_diff"] = abs(J - out["J_live"]) / max(abs(out["J_live"]),
                                                                     1e-300)
        except (ValueError, OSError, TypeError):
            pass
    return out


def _span(r) -> str:
    return f"{r[0]}-{r[1]}" if isinstance(r, list) else str(r)


def incomplete_reason(info: dict) -> str | None:
    """Which steps a replay lacks and why, in words (None for a complete run).

    Parameters
    ----------
    info : dict
        From :func:`reconstruct`.

    Returns
    -------
    str or None
        E.g. ``steps 0-41 of 0-2399 missing: the recording began after the run's first
        steps (...)``; every cause found, joined by ``; ``.
    """
    if info["complete"]:
        return None
    why = []
    ranges = list(info["missing_steps"])
    last = info["last_step"]
    head = ranges and (ranges[0] == 0 or (isinstance(ranges[0], list) and ranges[0][0] == 0))
    if head:
        first = ranges.pop(0)
        why.append(f"steps {_span(first)} of 0-{last} missing: the recording began after "
                   "the run's first steps (start the recorder before the network: a plant "
                   "waits for a recorder it sees in the graph, or pass the plant "
                   "expected_readers:=\"[recorder]\")")
    if ranges:
        shown = ", ".join(_span(r) for r in ranges[:6]) + (", ..." if len(ranges) > 6 else "")
        why.append(f"steps {shown} of 0-{last} missing: some agent's state of those steps "
                   "is not in the bag (messages lost: see the bag's counts)")
    if info["held_steps"]:
        why.append(f"{info['held_steps']} steps lack some follower's input of that step "
                   "(realtime timing or lost controls): the newest earlier input was held, "
                   "so J approximates the live J")
    return "; ".join(why) or "the bag misses steps (see missing_steps)"


def _replay_warnings(info: dict) -> list[str]:
    """What makes the recomputed J differ from the live one, from the reconstruction info."""
    warnings = []
    if info["state_residual_max"] > 1e-9:
        warnings.append(
            f"recorded states differ from the plant model by up to "
            f"{info['state_residual_max']:.3g} (relative): another Delta(t) model "
            "(--uncertainty/--seed) or realtime timing? J is then not the live J")
    if info["missing_steps"] or info["first_step"]:
        warnings.append("the bag misses steps (see missing_steps): J covers only the "
                        "recorded ones")
    if info["held_steps"]:
        warnings.append(f"{info['held_steps']} steps lack some follower's input of that "
                        "step (realtime timing or lost messages): the newest earlier "
                        "input was held, so J approximates the live J")
    return warnings

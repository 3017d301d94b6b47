# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The gain schedule of a live run: reused when it is this design's, synthesized otherwise.

Either way the gains are checked against the proof the schedule carries
(:mod:`lpv_core.proof`) before any node starts: a schedule whose digests match but whose
gains are not what its proof gives (an edit, re-sealed) refuses the run in one line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lpv_core.errors import LPVError

from .errors import RunError

__all__ = ["load_key", "ensure_schedule", "prepare_schedule", "schedule_scenario",
           "write_scenario", "RunSchedule"]


def load_key(key_file: str | None, say: Callable[[str], None]) -> bytes | None:
    """The shared key of ``--key FILE`` (a new random one if FILE does not exist).

    Parameters
    ----------
    key_file : str or None
        The key file (None: the run is not signed).
    say : callable
        Progress output (says when a new key was written).

    Returns
    -------
    bytes or None
    """
    if not key_file:
        return None
    from lpv_core.integrity import load_or_make_key

    key, created = load_or_make_key(key_file)
    if created:
        say(f"[run] {key_file} did not exist: wrote a new random key (mode 0600)")
    return key


@dataclass(frozen=True)
class RunSchedule:
    """The schedule a run publishes.

    Its scenario, the loaded file, where it is, whether its gains were checked against
    their proof (False only with ``allow_unproven``).
    """

    scenario: Any
    schedule: Any
    path: Path
    proof_checked: bool


def schedule_scenario(schedule_file: str | Path, scenario: str | None = None,
                      key: bytes | None = None) -> tuple:
    """The scenario a ``--schedule FILE`` run runs, and the loaded schedule; nothing solved.

    The given ``scenario`` must be the one the schedule was designed for (its hash, so
    also its design options); without one it is the effective scenario the schedule
    carries (:func:`lpv_core.proof.carried_scenario`, hash-checked), so ``lpv run
    --schedule FILE`` needs no scenario file.  Cheap (the file's digests, one scenario
    load): :meth:`~lpv_bringup.options.RunOptions.validate` calls it before anything is
    written.

    Parameters
    ----------
    schedule_file : str or Path
        A schedule.json of ``lpv synth``.
    scenario : str, optional
        Scenario YAML file or built-in name (None: the schedule's own).
    key : bytes, optional
        The shared key its signatures are checked against.

    Returns
    -------
    (Scenario, Schedule)

    Raises
    ------
    RunError
        One line: a damaged file, a scenario of another hash, or no scenario to run (an
        older schedule carries none and none was given).
    """
    from lpv_core.gains import load_schedule
    from lpv_core.proof import ProofUnavailable, carried_scenario
    from lpv_core.scenario import load_scenario

    try:
        sched = load_schedule(schedule_file, key=key)
    except LPVError as exc:
        raise RunError(f"--schedule: {exc}") from None
    if scenario is not None:
        sc = load_scenario(scenario)
        if sched.scenario_hash != sc.content_hash():
            raise RunError(f"--schedule {schedule_file}: made for scenario "
                           f"'{sched.scenario}' (hash {sched.scenario_hash[:12]}), not this "
                           f"run's {sc.name} (hash {sc.content_hash()[:12]}: another scenario "
                           "or other design options; drop the scenario argument to run the "
                           "schedule's own)")
        return sc, sched
    try:
        sc = carried_scenario(sched.raw.get("effective_scenario"), sched.scenario_hash,
                              str(schedule_file))
    except ProofUnavailable:
        raise RunError(f"--schedule {schedule_file}: the schedule carries no scenario (an "
                       f"older lpv wrote it): name it, `lpv run SCENARIO --schedule "
                       f"{schedule_file}`") from None
    except LPVError as exc:
        raise RunError(str(exc)) from None
    return sc, sched


def write_scenario(sc, path: Path) -> Path:
    """Write ``sc``'s effective configuration as a scenario YAML that loads to its hash.

    What the nodes of a ``--schedule FILE`` run load (their ``scenario`` parameter) when
    no scenario was given: the one the schedule carries, written into the run folder.
    """
    import yaml

    from lpv_core.jsondata import write_text_atomic
    from lpv_core.scenario import load_scenario

    head = (f"# The effective scenario of {sc.name} (hash {sc.content_hash()[:12]}), as the "
            "run's schedule.json carries it:\n# written by `lpv run --schedule FILE` for "
            "its nodes; `lpv synth` of this file designs the same schedule.\n")
    write_text_atomic(path, head + yaml.safe_dump(sc.to_mapping(), sort_keys=False))
    if load_scenario(path).content_hash() != sc.content_hash():  # never a file of another
        raise RunError(f"{path}: the written scenario does not load to hash "
                       f"{sc.content_hash()[:12]}")
    return path


def ensure_schedule(scenario: str, out: Path, say: Callable[[str], None],
                    key: bytes | None = None) -> tuple:
    """``(scenario, schedule, path)`` of :func:`prepare_schedule` (reuse or synthesize)."""
    got = prepare_schedule(scenario, out, say, key=key)
    return got.scenario, got.schedule, got.path


def prepare_schedule(scenario: str | None, out: Path, say: Callable[[str], None],
                     key: bytes | None = None, schedule_file: str | None = None,
                     allow_unproven: bool = False) -> RunSchedule:
    """The scenario and a schedule of exactly the design this run would make, proved.

    With ``schedule_file`` (``lpv run --schedule FILE``) that file is used: it must pass
    its digests (and, with a key, its signatures), be of this scenario's effective
    configuration (hash) and prove its gains; it is copied to ``OUT/schedule.json`` so the
    run folder holds what ran.  Without it, ``OUT/schedule.json`` is reused only if it
    passes the same checks, else the runner says which check failed and synthesizes again.

    Parameters
    ----------
    scenario : str or None
        Scenario YAML file or built-in name; None only with ``schedule_file``: the
        scenario the schedule carries (:func:`schedule_scenario`).
    out : pathlib.Path
        The run's output folder.
    say : callable
        Progress output.
    key : bytes, optional
        The shared key: the schedule is signed with it and checked against it.
    schedule_file : str, optional
        A schedule to run instead of reusing or synthesizing one.
    allow_unproven : bool
        Run a ``schedule_file`` whose proof cannot be checked (no proof or no scenario in
        it): ``proof_checked`` is then False and the run report says so.

    Raises
    ------
    RunError
        A schedule file that fails a check, or whose proof cannot be checked without
        ``allow_unproven``; a reused file whose proof fails.
    """
    from lpv_core.gains import load_schedule, schedule_dict
    from lpv_core.report import write_json
    from lpv_core.scenario import load_scenario

    path = Path(out) / "schedule.json"
    if schedule_file:
        sc, sched = schedule_scenario(schedule_file, scenario, key=key)
        want = sc.content_hash()
        checked = _proved(sc, sched, schedule_file, allow_unproven)
        if Path(schedule_file).resolve() != path.resolve():
            write_json(path, sched.raw)
            sched = load_schedule(path, key=key)
        whose = "" if scenario is not None else f"the schedule's own scenario {sc.name}, "
        say(f"[run] using --schedule {schedule_file} ({whose}scenario hash {want[:12]}, "
            "digests match, " + (f"gains proved in {checked['seconds']:.2f} s)" if checked
                                 else "proof NOT checked: --allow-unproven-gains)"))
        return RunSchedule(sc, sched, path, checked is not None)
    if scenario is None:
        raise RunError("give a scenario (a YAML file or a built-in name) or --schedule FILE")
    sc = load_scenario(scenario)
    want = sc.content_hash()
    if path.is_file():
        try:
            sched = load_schedule(path, key=key)
        except LPVError as exc:
            say(f"[run] not reusing {path}: {exc}: re-synthesizing")
        else:
            if sched.scenario_hash != want:
                say(f"[run] not reusing {path}: its scenario hash {sched.scenario_hash[:12]} "
                    f"is not this design's {want[:12]} (another scenario or other design "
                    "options): re-synthesizing")
            elif "proof" not in sched.raw:
                say(f"[run] not reusing {path}: it carries no proof of its gains (an older "
                    "lpv wrote it): re-synthesizing")
            else:  # digests match: the proof decides whether the gains are right
                checked = _proved(sc, sched, path)
                say(f"[run] reusing {path} (hash {want[:12]}, proof checked): its scenario "
                    f"hash is this design's, digests match, gains proved in "
                    f"{checked['seconds']:.2f} s, no synthesis")
                return RunSchedule(sc, sched, path, True)
    from lpv_core.design import synthesize

    say(f"[run] synthesizing the gain schedule of {sc.name}")
    write_json(path, schedule_dict(synthesize(sc), key=key))
    sched = load_schedule(path, key=key)
    _proved(sc, sched, path)
    return RunSchedule(sc, sched, path, True)


def _proved(sc, sched, path, allow_unproven: bool = False) -> dict | None:
    """Check ``sched`` against its proof (lpv_core.proof); a failure refuses the run.

    Returns None for a schedule whose proof cannot be checked, if ``allow_unproven``.
    """
    from lpv_core.proof import ProofUnavailable, verify_schedule

    try:
        return verify_schedule(sched.raw, str(path), scenario=sc)
    except ProofUnavailable as exc:
        if allow_unproven:
            return None
        raise RunError(f"{exc}: not running gains whose proof cannot be checked (synthesize "
                       "again, or pass --allow-unproven-gains to run them unchecked)") from None
    except LPVError as exc:
        raise RunError(f"{exc}: not running these gains (remove the file to synthesize "
                       "again)") from None

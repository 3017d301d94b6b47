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

__all__ = ["load_key", "ensure_schedule", "prepare_schedule", "RunSchedule"]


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


def ensure_schedule(scenario: str, out: Path, say: Callable[[str], None],
                    key: bytes | None = None) -> tuple:
    """``(scenario, schedule, path)`` of :func:`prepare_schedule` (reuse or synthesize)."""
    got = prepare_schedule(scenario, out, say, key=key)
    return got.scenario, got.schedule, got.path


def prepare_schedule(scenario: str, out: Path, say: Callable[[str], None],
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
    scenario : str
        Scenario YAML file or built-in name.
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

    sc = load_scenario(scenario)
    want = sc.content_hash()
    path = Path(out) / "schedule.json"
    if schedule_file:
        try:
            sched = load_schedule(schedule_file, key=key)
        except LPVError as exc:
            raise RunError(f"--schedule: {exc}") from None
        if sched.scenario_hash != want:
            raise RunError(f"--schedule {schedule_file}: made for scenario "
                           f"'{sched.scenario}' (hash {sched.scenario_hash[:12]}), not this "
                           f"run's {sc.name} (hash {want[:12]}: another scenario or other "
                           "design options)")
        checked = _proved(sc, sched, schedule_file, allow_unproven)
        if Path(schedule_file).resolve() != path.resolve():
            write_json(path, sched.raw)
            sched = load_schedule(path, key=key)
        say(f"[run] using --schedule {schedule_file} (scenario hash {want[:12]}, digests "
            "match, " + (f"gains proved in {checked['seconds']:.2f} s)" if checked else
                         "proof NOT checked: --allow-unproven-gains)"))
        return RunSchedule(sc, sched, path, checked is not None)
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

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The gain schedule of a live run: reused when it is this design's, synthesized otherwise.

Either way the gains are checked against the proof the schedule carries
(:mod:`lpv_core.proof`) before any node starts: a schedule whose digests match but whose
gains are not what its proof gives (an edit, re-sealed) refuses the run in one line.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from lpv_core.errors import LPVError

from .errors import RunError

__all__ = ["load_key", "ensure_schedule"]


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


def ensure_schedule(scenario: str, out: Path, say: Callable[[str], None],
                    key: bytes | None = None) -> tuple:
    """The scenario and a schedule of exactly the design this run would make.

    ``OUT/schedule.json`` is reused only if it passes its own digests (and, with a key,
    its signatures) and its scenario hash equals the effective configuration's; otherwise
    the runner says which check failed and synthesizes again.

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

    Returns
    -------
    tuple
        (scenario, loaded schedule, path of schedule.json).
    """
    from lpv_core.gains import load_schedule, schedule_dict
    from lpv_core.report import write_json
    from lpv_core.scenario import load_scenario

    sc = load_scenario(scenario)
    want = sc.content_hash()
    path = Path(out) / "schedule.json"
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
                say(f"[run] using {path} (scenario hash {want[:12]}, digests match, gains "
                    f"proved in {checked['seconds']:.2f} s)")
                return sc, sched, path
    from lpv_core.design import synthesize

    say(f"[run] synthesizing the gain schedule of {sc.name}")
    write_json(path, schedule_dict(synthesize(sc), key=key))
    sched = load_schedule(path, key=key)
    _proved(sc, sched, path)
    return sc, sched, path


def _proved(sc, sched, path: Path) -> dict:
    """Check ``sched`` against its proof (lpv_core.proof); a failure refuses the run."""
    from lpv_core.proof import verify_proof

    try:
        return verify_proof(sc, sched.raw, str(path))
    except LPVError as exc:
        raise RunError(f"{exc}: not running these gains (remove the file to synthesize "
                       "again)") from None

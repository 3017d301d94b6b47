# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A schedule carries its proof; an edited one, re-sealed, is refused in one line.

Issue: without ``--key``, ``lpv run`` reused an edited ``OUT/schedule.json`` whose digests
were recomputed (``seal_schedule``): gains halved ran to DONE.  The proof (design points,
beta_s, corners, every x_s of Theorem 1) is re-checked against the scenario with
eigenvalues only (lpv_core.proof): these tests edit the file as an attacker would, seal it
again, and expect the check to name what failed.
"""

from __future__ import annotations

import copy
import json
import math

import pytest

from lpv_core.cli import main as lpv_main
from lpv_core.errors import LPVError
from lpv_core.integrity import seal_schedule
from lpv_core.proof import PI_FRACTION, verify_proof
from lpv_core.scenario import load_scenario


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    out = tmp_path_factory.mktemp("proof")
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out, json.loads((out / "schedule.json").read_text())


def _check(raw) -> dict:
    return verify_proof(load_scenario("paper_example"), raw, "schedule.json")


def test_a_fresh_schedule_proves_its_gains_and_its_certificate(synth):
    _out, raw = synth
    got = _check(raw)
    margin = raw["proof"]["margin"]
    assert got["max_eig_pi"] <= -PI_FRACTION * margin < 0  # Theorem 1 at every point
    assert got["bound"] == pytest.approx(raw["performance_bound"], rel=1e-9)
    assert len(raw["proof"]["x"]) == len(raw["design_points"])


def _edited(raw, edit) -> dict:
    bad = copy.deepcopy(raw)
    edit(bad)
    return json.loads(json.dumps(seal_schedule(bad)))  # digests recomputed: they match


def _halve(bad):
    for a in bad["agents"]:
        a["interpolated"]["gains"] = [g / 2 for g in a["interpolated"]["gains"]]


def _neighbour(bad):
    bad["agents"][4]["neighbors"] = [*bad["agents"][4]["neighbors"], 9]


def _nan(bad):
    bad["agents"][2]["switching"]["gains"][0] = float("nan")  # json writes NaN


def _bound(bad):
    bad["performance_bound"] = 0.5 * bad["performance_bound"]


def _lmi(bad):
    bad["proof"]["x"][1] = [-v for v in bad["proof"]["x"][1]]


def _strip(bad):
    del bad["proof"]


@pytest.mark.parametrize("edit, words", [
    (_halve, "interpolated gains are not what the proof gives"),
    (_neighbour, "not the scenario's communication graph"),
    (_nan, "switching gains are not what the proof gives"),
    (_bound, "performance_bound"),
    (_lmi, "does not hold"),
    (_strip, "carries no proof")])
def test_an_edited_schedule_resealed_is_refused_naming_what_failed(synth, edit, words):
    _out, raw = synth
    with pytest.raises(LPVError, match=words) as exc:
        _check(_edited(raw, edit))
    assert "\n" not in str(exc.value)


def test_lpv_run_refuses_edited_gains_before_anything_starts(synth, tmp_path, capsys):
    pytest.importorskip("lpv_bringup.runner", reason="lpv_bringup is not built")
    out, raw = synth
    (tmp_path / "schedule.json").write_text(json.dumps(_edited(raw, _halve)))
    code = lpv_main(["run", "paper_example", "--out", str(tmp_path), "--horizon", "0.1",
                     "--no-record", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "not running these gains" in err[-1], err
    assert not (tmp_path / "logs" / "plant_sim.log").exists()  # no node was started
    assert math.isfinite(raw["performance_bound"])

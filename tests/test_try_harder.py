"""`lpv synth` hints and `--try-harder` (issue 33).

``tests/data/ring6_random.yaml`` solves Theorem 1 at every default design point but gives
no Theorem 2 guarantee; the hint names only options not in effect, and ``--try-harder``
keeps the first guaranteed design, recorded in report.json and schedule.json, whose
certificate is recomputed from the schedule alone (lpv_core.proof).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest

from lpv_core.cli import TRY_HARDER, guarantee_hints, main, no_guarantee_hint
from lpv_core.gains import load_schedule
from lpv_core.proof import PI_FRACTION, verify_proof
from lpv_core.scenario import load_scenario, scenario_from_dict

RING6 = Path(__file__).parent / "data" / "ring6_random.yaml"
#: each option the hints may name, and the settings under which it is in effect
OPTIONS = {"--points auto": {"points": "auto"}, "--objective theorem2": {"objective": "theorem2"},
           "--corners auto": {"corners": "auto"},
           "--rate-condition pointwise": {"rate_condition": "pointwise"}}
VARIANTS = {"points": [None, "auto"], "objective": ["bound", "theorem2"],
            "corners": ["auto", 0.9], "rate_condition": ["pointwise", "uniform"]}


@pytest.mark.parametrize("combo", list(itertools.product(*VARIANTS.values())))
def test_a_hint_never_names_an_option_in_effect(combo):
    sc = load_scenario(RING6)
    changes = {k: v for k, v in zip(VARIANTS, combo) if v is not None}
    if changes.get("corners") == 0.9:
        changes["corner_fraction"] = 0.9
    sc.override_design(**changes)
    s = sc.design
    hint = no_guarantee_hint({"rho_dot_limit": 0.01}, s)
    for option, setting in OPTIONS.items():
        in_effect = all(getattr(s, k) == v for k, v in setting.items())
        assert (option in hint) != in_effect, (option, changes, hint)
    assert "rho(t) slower than sup|rho_dot| = 0.01" in hint  # the problem, always last
    assert guarantee_hints({"rho_dot_limit": 0.01}, s)[-1].startswith("rho(t) slower")
    left = [t for t, ch in TRY_HARDER if not all(getattr(s, k) == v for k, v in ch.items())]
    assert ("--try-harder" in hint) == bool(left)


def test_hints_are_ranked_points_objective_rate():
    hints = guarantee_hints({"rho_dot_limit": 0.5}, load_scenario(RING6).design)
    assert hints[0] == "--points auto" and hints[1] == "--objective theorem2"
    assert hints[-1].startswith("rho(t) slower than sup|rho_dot| = 0.5")
    assert "--corners auto" not in " ".join(hints)  # the default is auto already


def test_default_design_says_no_guarantee_without_naming_what_is_in_effect(tmp_path, capsys):
    assert main(["synth", str(RING6), "--out", str(tmp_path), "-q"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert "no Theorem 2 guarantee" in line and "--corners auto" not in line
    assert "--points auto" in line and "--try-harder" in line
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["guaranteed"] is False and rep["q"] >= 1 and "try_harder" not in rep
    # Theorem 1 holds at every point: the missing guarantee is Theorem 2's alone
    margin = rep["margin"]
    assert all(p["max_eig_pi"] <= -PI_FRACTION * margin for p in rep["lmi"])


def test_try_harder_ends_guaranteed_and_records_how(tmp_path, capsys):
    assert main(["synth", str(RING6), "--out", str(tmp_path), "-q", "--try-harder"]) == 0
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "report.json").read_text())
    made = rep["try_harder"]
    assert made["default"]["guaranteed"] is False and made["took"] in dict(TRY_HARDER)
    assert made["attempts"][-1]["options"] == made["took"]
    assert all(not a["guaranteed"] for a in made["attempts"][:-1])
    assert f"took {made['took']}" in out and "[guaranteed]" in out
    assert "How this design was made" in (tmp_path / "report.md").read_text()
    # the schedule records it under its digest, and its certificate is recomputed from it
    sched = load_schedule(tmp_path / "schedule.json")
    assert sched.raw["try_harder"] == made
    sc = scenario_from_dict(sched.raw["effective_scenario"])
    for k, v in dict(TRY_HARDER)[made["took"]].items():
        assert getattr(sc.design, k) == v
    proof = verify_proof(sc, sched.raw, "schedule.json")
    assert proof["max_eig_pi"] <= -PI_FRACTION * sc.design.margin  # Theorem 1, every point
    assert proof["q"] < 1 and math.isfinite(proof["bound"])  # Theorem 2
    assert rep["guaranteed"] is True and rep["bound"] == pytest.approx(proof["bound"])


def test_try_harder_leaves_a_guaranteed_design_alone(tmp_path, capsys):
    assert main(["synth", "paper_example", "--out", str(tmp_path), "-q", "--try-harder"]) == 0
    assert "try-harder" not in capsys.readouterr().out
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["guaranteed"] is True and "try_harder" not in rep

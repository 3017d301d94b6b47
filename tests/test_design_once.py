# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Design once (issue 33): the LMIs are solved by `lpv synth` only, later steps take its file.

``lpv simulate --schedule FILE`` simulates the gains of a schedule.json, its proof checked
and nothing solved, with the scenario the file carries (the scenario's own YAML may be
gone); ``lpv run`` reuses ``OUT/schedule.json`` of the same design and says so; the
demo script synthesizes once and passes the schedule on.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
import yaml

from lpv_core.cli import main as lpv_main
from lpv_core.errors import LPVError

ROOT = Path(__file__).resolve().parents[1]
#: A scenario of our own (not a built-in): six masses on a ring, three design points.
RING6 = {
    "name": "ring6", "followers": 6,
    "msd": {"mass": 3.0, "kbar": [2.4, -1.4], "spring": 0.1, "damper": 0.1,
            "springs": "ring"},
    "communication": {"edges": [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]], "pinned": [1, 4]},
    "gamma": [-1.0, 1.0], "rho": {"type": "cos", "amplitude": 1.0, "omega": 1.0},
    "cost": {"Q": [[10.0, 0.0], [0.0, 100.0]], "R": [[0.001]]},
    "initial_states": [[0.5, 0], [0.45, 0], [0.4, 0], [0.3, 0], [0.2, 0], [0.15, 0],
                       [0.25, 0]],
    "design": {"points": [-1.0, 0.0, 1.0]},
    "simulation": {"horizon": 0.5, "period": 0.01, "headway": 1.0},
}
#: The figures of simulation.json that depend on the design (not on the wall clock).
FIGURES = ("scenario", "scenario_hash", "J_interpolated", "J_switching", "J_sampled", "bound",
           "bound_paper_formula", "rel_distance_min", "rel_distance_max",
           "max_abs_u_interpolated", "max_abs_u_switching", "final_error_norm")


@pytest.fixture(scope="module")
def synthesized(tmp_path_factory) -> tuple[Path, dict]:
    """ring6.yaml synthesized and simulated the usual way; then the YAML is deleted."""
    d = tmp_path_factory.mktemp("design")
    (d / "ring6.yaml").write_text(yaml.safe_dump(RING6))
    assert lpv_main(["synth", str(d / "ring6.yaml"), "--out", str(d / "s"), "-q"]) == 0
    assert lpv_main(["simulate", str(d / "ring6.yaml"), "--out", str(d / "ref"), "-q",
                     ]) == 0
    (d / "ring6.yaml").unlink()
    return d, json.loads((d / "ref" / "simulation.json").read_text())


@pytest.fixture
def no_solve(monkeypatch):
    """Any LMI solve fails the test."""
    import lpv_core.design

    def refuse(*_a, **_k):
        raise AssertionError("synthesize() was called: the schedule's design was solved again")

    monkeypatch.setattr(lpv_core.design, "synthesize", refuse)


def test_simulate_a_schedule_without_its_scenario_file(synthesized, tmp_path, no_solve):
    """The same simulation.json figures as from the scenario, with no solve and no YAML."""
    d, ref = synthesized
    moved = tmp_path / "schedule.json"  # another folder, the YAML gone
    moved.write_text((d / "s" / "schedule.json").read_text())
    assert lpv_main(["simulate", "--schedule", str(moved), "--out", str(tmp_path / "o"),
                     "-q"]) == 0
    got = json.loads((tmp_path / "o" / "simulation.json").read_text())
    assert {k: got[k] for k in FIGURES} == {k: ref[k] for k in FIGURES}
    assert got["schedule"] == str(moved)
    assert (tmp_path / "o" / "control_signals.png").is_file()


def test_simulate_schedule_says_its_proof_was_checked(synthesized, tmp_path, no_solve,
                                                     capsys):
    d, _ref = synthesized
    sched = d / "s" / "schedule.json"
    assert lpv_main(["simulate", "--schedule", str(sched), "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert f"using --schedule {sched}" in err and "proof checked" in err, err
    assert "no synthesis" in err, err


def _resealed(raw: dict, path: Path) -> Path:
    from lpv_core.integrity import seal_schedule

    path.write_text(json.dumps(seal_schedule(raw)))
    return path


def _one_line(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lpv: error:"), err
    for w in words:
        assert w in err[0], (w, err[0])
    return err[0]


def test_simulate_schedule_refuses_halved_resealed_gains(synthesized, tmp_path, capsys):
    d, _ref = synthesized
    raw = json.loads((d / "s" / "schedule.json").read_text())
    for a in raw["agents"]:
        a["interpolated"]["gains"] = [0.5 * g for g in a["interpolated"]["gains"]]
    bad = _resealed(raw, tmp_path / "halved.json")
    assert lpv_main(["simulate", "--schedule", str(bad), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "gains are not what the proof gives")
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_simulate_schedule_refuses_a_carried_scenario_of_another_hash(synthesized, tmp_path,
                                                                      capsys):
    d, _ref = synthesized
    raw = json.loads((d / "s" / "schedule.json").read_text())
    raw["effective_scenario"]["simulation"]["horizon"] = 0.6
    bad = _resealed(raw, tmp_path / "edited.json")
    assert lpv_main(["simulate", "--schedule", str(bad), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "the scenario it carries has hash", "not the schedule's scenario_hash")


def test_simulate_schedule_of_another_scenario_is_refused(synthesized, tmp_path, capsys):
    d, _ref = synthesized
    assert lpv_main(["simulate", "paper_example", "--schedule",
                     str(d / "s" / "schedule.json"), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "paper_example", "hash")


def test_simulate_schedule_refuses_design_overrides(synthesized, tmp_path, capsys):
    d, _ref = synthesized
    assert lpv_main(["simulate", "--schedule", str(d / "s" / "schedule.json"),
                     "--corners", "0.5", "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "--schedule FILE fixes the design")


def test_simulate_needs_a_scenario_or_a_schedule(tmp_path, capsys):
    assert lpv_main(["simulate", "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "--schedule FILE")


def test_run_reuses_the_schedule_of_its_design_and_says_so(tmp_path):
    """`lpv run`'s schedule step (no nodes): synthesized once, then reused, proof checked."""
    pytest.importorskip("lpv_bringup.schedule", reason="lpv_bringup is not installed")
    from lpv_bringup.schedule import prepare_schedule

    (tmp_path / "ring6.yaml").write_text(yaml.safe_dump(RING6))
    said: list[str] = []
    first = prepare_schedule(str(tmp_path / "ring6.yaml"), tmp_path, said.append)
    assert any("synthesizing" in s for s in said), said
    said.clear()
    again = prepare_schedule(str(tmp_path / "ring6.yaml"), tmp_path, said.append)
    path = tmp_path / "schedule.json"
    want = f"[run] reusing {path} (hash {first.schedule.scenario_hash[:12]}, proof checked)"
    assert any(s.startswith(want) for s in said), said
    assert not any("synthesizing" in s for s in said), said
    assert again.proof_checked and again.schedule.raw == first.schedule.raw


def _demo_commands() -> list[list[str]]:
    """The `lpv` commands of tools/demo.sh, continuation lines joined."""
    text = (ROOT / "tools" / "demo.sh").read_text().replace("\\\n", " ")
    return [shlex.split(ln.split("||")[0]) for ln in text.splitlines()
            if ln.strip().startswith("lpv ")]


def test_the_demo_designs_once_and_passes_the_schedule_on():
    """One `lpv synth`; every later verb takes its schedule.json and solves nothing."""
    cmds = _demo_commands()
    verbs = [c[1] for c in cmds]
    assert verbs.count("synth") == 1 and verbs[0] == "synth", verbs
    assert {"simulate", "run"} <= set(verbs), verbs
    for c in cmds[1:]:
        assert "--schedule" in c, c  # no verb after synth designs again
        assert c[c.index("--schedule") + 1] == '$schedule' or \
            c[c.index("--schedule") + 1].endswith("schedule.json"), c


def test_a_schedule_without_proof_cannot_be_simulated(synthesized, tmp_path):
    from lpv_core.proof import ProofUnavailable, proved_design

    raw = json.loads((synthesized[0] / "s" / "schedule.json").read_text())
    raw.pop("proof")
    with pytest.raises(ProofUnavailable):
        proved_design(raw, "stripped.json")
    assert issubclass(ProofUnavailable, LPVError)


# ----------------------------------------------------------- lpv run --schedule FILE
def _run_options(**kw):
    options = pytest.importorskip("lpv_bringup.options",
                                  reason="lpv_bringup is not installed")
    return options.RunOptions(**kw)


def test_run_options_take_the_scenario_a_schedule_carries(synthesized, tmp_path):
    """No scenario argument: the schedule's own (its YAML gone) decides N and the steps."""
    d, _ref = synthesized
    opts = _run_options(schedule=str(d / "s" / "schedule.json"), out=tmp_path / "o")
    assert opts.scenario is None and opts.validate() == 50  # ring6: 0.5 s at h = 10 ms
    from lpv_bringup.schedule import schedule_scenario

    sc, sched = schedule_scenario(d / "s" / "schedule.json")
    assert sc.name == "ring6" and sc.content_hash() == sched.scenario_hash


def test_lpv_run_refuses_a_scenario_that_is_not_the_schedules(synthesized, tmp_path,
                                                             capsys):
    """An explicit scenario of another hash: one line, exit 2, nothing written."""
    pytest.importorskip("lpv_bringup.options", reason="lpv_bringup is not installed")
    d, _ref = synthesized
    out = tmp_path / "o"
    assert lpv_main(["run", "paper_example", "--schedule", str(d / "s" / "schedule.json"),
                     "--out", str(out)]) == 2
    line = _one_line(capsys, "made for scenario 'ring6'", "not this run's paper_example",
                     "drop the scenario argument")
    assert "Traceback" not in line and not out.exists()


def test_lpv_run_needs_a_scenario_or_a_schedule(tmp_path, capsys):
    pytest.importorskip("lpv_bringup.options", reason="lpv_bringup is not installed")
    assert lpv_main(["run", "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "give a scenario", "--schedule FILE")


def test_run_of_an_older_schedule_without_its_scenario_asks_for_one(synthesized, tmp_path,
                                                                   capsys):
    """A schedule that carries no scenario cannot be run without naming it."""
    pytest.importorskip("lpv_bringup.options", reason="lpv_bringup is not installed")
    d, _ref = synthesized
    raw = json.loads((d / "s" / "schedule.json").read_text())
    raw.pop("effective_scenario")
    old = _resealed(raw, tmp_path / "old.json")
    assert lpv_main(["run", "--schedule", str(old), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "carries no scenario", "lpv run SCENARIO --schedule")


def test_the_scenario_file_a_run_writes_loads_to_the_schedules_hash(synthesized, tmp_path):
    """OUT/scenario.yaml, what the nodes of such a run load, is the carried scenario."""
    pytest.importorskip("lpv_bringup.schedule", reason="lpv_bringup is not installed")
    from lpv_bringup.schedule import schedule_scenario, write_scenario
    from lpv_core.scenario import load_scenario

    sc, sched = schedule_scenario(synthesized[0] / "s" / "schedule.json")
    path = write_scenario(sc, tmp_path / "scenario.yaml")
    assert load_scenario(path).content_hash() == sched.scenario_hash
    assert (tmp_path / "scenario.yaml").read_text().startswith("# The effective scenario")


@pytest.mark.nodes
def test_lpv_run_of_a_moved_schedule_runs_its_own_scenario(synthesized, tmp_path):
    """`lpv run --schedule FILE --out DIR`, no scenario argument, no scenario file: done."""
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    import subprocess
    import sys

    d, _ref = synthesized
    moved = tmp_path / "elsewhere" / "schedule.json"
    moved.parent.mkdir()
    moved.write_text((d / "s" / "schedule.json").read_text())
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "lpv_core.cli", "run", "--schedule", str(moved),
                        "--out", str(out)], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path)
    said = r.stdout + r.stderr
    assert r.returncode == 0, said[-3000:]
    assert "the schedule's own scenario ring6" in said and "synthesizing" not in said, said
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["scenario"] == "ring6" and run["proof_checked"]
    assert run["J_live"] == run["J_reference"] and run["J_bag"] is not None
    assert (out / "scenario.yaml").is_file()

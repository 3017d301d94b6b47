# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A bag and a schedule carry their scenario (issue 33): no scenario file needed after a run.

An own scenario file (not a built-in) is run live with ``lpv run``, then deleted; the bag
and the schedule are moved to another folder.  ``lpv analyze`` reads the scenario the bag
carries (the gain schedule's proof, else the bag's ``metadata.yaml``), checks the proof
and replays J; a carried scenario whose hash is not the schedule's is refused in one line.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
pytest.importorskip("rosbags", reason="rosbags is not installed (requirements/ros-jazzy.txt)")

from lpv_core.errors import LPVError  # noqa: E402

#: A scenario of our own: six masses on a ring, three design points, a short horizon.
RING6 = {
    "name": "ring6", "description": "six masses on a ring (issue 33's own scenario)",
    "followers": 6,
    "msd": {"mass": 3.0, "kbar": [2.4, -1.4], "spring": 0.1, "damper": 0.1,
            "springs": "ring"},
    "communication": {"edges": [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]], "pinned": [1, 4]},
    "gamma": [-1.0, 1.0], "rho": {"type": "cos", "amplitude": 1.0, "omega": 1.0},
    "uncertainty": {"class": "unit_interval", "model": "nominal", "per": "spring"},
    "cost": {"Q": [[10.0, 0.0], [0.0, 100.0]], "R": [[0.001]]},
    "initial_states": [[0.5, 0], [0.45, 0], [0.4, 0], [0.3, 0], [0.2, 0], [0.15, 0],
                       [0.25, 0]],
    "design": {"points": [-1.0, 0.0, 1.0]},
    "simulation": {"horizon": 0.3, "period": 0.01, "headway": 1.0},
}
#: Hang guard of a subprocess (never reached on a working host, whatever its load).
HANG_GUARD = 600


def lpv(*args, cwd: Path) -> subprocess.CompletedProcess:
    """The `lpv` CLI in a fresh interpreter, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "lpv_core.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=HANG_GUARD,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))


def one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    """Exit 2 and a single ``lpv: error:`` line naming every word."""
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lpv: error:"), r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def moved(tmp_path_factory) -> Path:
    """A lockstep run of ring6.yaml whose YAML is gone; its bag and schedule.json moved."""
    work = tmp_path_factory.mktemp("machine_a")
    (work / "ring6.yaml").write_text(yaml.safe_dump(RING6))
    r = lpv("run", "ring6.yaml", "--out", "run", "--timeout", "120", cwd=work)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (work / "ring6.yaml").unlink()  # the scenario file is gone
    other = tmp_path_factory.mktemp("machine_b")
    shutil.copytree(work / "run" / "bag", other / "bag")
    shutil.copy(work / "run" / "schedule.json", other / "schedule.json")
    shutil.copy(work / "run" / "run.json", other / "live_run.json")  # J_live to compare
    shutil.rmtree(work)
    return other


def test_the_bag_metadata_carries_the_scenario(moved):
    """The recorder writes the schedule's scenario (name, hash, mapping) into metadata.yaml."""
    from lpv_core.scenario import scenario_from_dict

    info = yaml.safe_load((moved / "bag" / "metadata.yaml").read_text())
    custom = info["rosbag2_bagfile_information"]["custom_data"]
    sc = scenario_from_dict(json.loads(custom["lpv.effective_scenario"]))
    assert custom["lpv.scenario"] == "ring6"
    assert sc.content_hash() == custom["lpv.scenario_hash"]
    assert custom["lpv.scenario_hash"] == json.loads(
        (moved / "schedule.json").read_text())["scenario_hash"]


def test_a_moved_bag_is_analysed_verified_and_replayed(moved):
    """`lpv analyze BAG` with no scenario file anywhere: complete, proof checked, J_live."""
    r = lpv("analyze", "bag", "--out", "analysis", "-q", cwd=moved)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "INCOMPLETE" not in r.stdout, r.stdout
    res = json.loads((moved / "analysis" / "analysis.json").read_text())
    live = json.loads((moved / "live_run.json").read_text())
    assert res["scenario"] == "ring6" and res["complete"] and res["proof_checked"], res
    assert res["runs"]["interpolated"]["proof_checked"]
    assert res["J"] == pytest.approx(live["J_live"], rel=1e-12)
    assert (moved / "analysis" / "control_signals.png").is_file()  # figures need it too


def test_the_bag_metadata_alone_gives_the_scenario(moved):
    """A schedule without a proof (an older gain server): the metadata's scenario replays,
    and the analysis says the proof was not checked."""
    from lpv_analysis.replay import carried_scenario, reconstruct
    from lpv_bag.bag_reader import read_bag

    run = read_bag(moved / "bag")
    bare = dataclasses.replace(run, schedule_wire={**run.schedule_wire, "proof": ""})
    sc, source = carried_scenario(bare)
    assert source == "metadata" and sc.name == "ring6"
    _res, info = reconstruct(bare)
    assert info["complete"] and not info["proof_checked"]


@pytest.mark.parametrize("where", ["gain_schedule", "metadata"])
def test_a_carried_scenario_of_another_hash_is_refused(moved, where):
    """An edited carried scenario (horizon 0.3 -> 0.4) no longer has the schedule's hash."""
    from lpv_analysis.replay import reconstruct
    from lpv_bag.bag_reader import read_bag

    run = read_bag(moved / "bag")
    proof = json.loads(run.schedule_wire["proof"])
    edited = json.loads(json.dumps(proof["scenario"]))
    edited["simulation"]["horizon"] = 0.4
    if where == "gain_schedule":
        proof["scenario"] = edited
        bad = dataclasses.replace(run, schedule_wire={**run.schedule_wire,
                                                      "proof": json.dumps(proof)})
    else:
        bad = dataclasses.replace(run, schedule_wire={**run.schedule_wire, "proof": ""},
                                  custom_data={**run.custom_data,
                                               "lpv.effective_scenario": json.dumps(edited)})
    with pytest.raises(LPVError) as err:
        reconstruct(bad)
    text = str(err.value)
    assert "\n" not in text and "hash" in text and "not the schedule's" in text, text


def test_the_gain_schedules_scenario_comes_first(moved, tmp_path):
    """Through the CLI: with metadata.yaml's copy edited, the scenario the proof carries
    (checked with it) is the one used, so the bag still analyses."""
    bag = tmp_path / "bag"
    shutil.copytree(moved / "bag", bag)
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    custom = info["rosbag2_bagfile_information"]["custom_data"]
    sc = json.loads(custom["lpv.effective_scenario"])
    sc["simulation"]["horizon"] = 0.4
    custom["lpv.effective_scenario"] = json.dumps(sc)
    meta.write_text(yaml.safe_dump(info))
    r = lpv("analyze", bag, "--out", tmp_path / "a", "--no-figures", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr  # the gain schedule's own (right) scenario is used

"""The `lpv` CLI: contract keys of report.json / schedule.json / simulation.json, bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lpv_core.cli import main
from lpv_core.gains import load_schedule
from lpv_core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
REPORT_KEYS = {"N", "sigma", "lambda_hat", "theta", "design_points", "beta", "corners", "lmi",
               "eta", "varrho", "varrho_paper_formula", "q", "q_paper_formula", "rho_dot_max",
               "bound", "bound_paper_formula", "solve_seconds"}
LMI_KEYS = {"rho", "status", "max_eig_pi", "bound_thm1"}


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    assert main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out


def test_report_contract(synth_dir):
    rep = json.loads((synth_dir / "report.json").read_text())
    assert REPORT_KEYS <= set(rep)
    assert rep["N"] == 20 and len(rep["theta"]) == 20
    assert len(rep["beta"]) == len(rep["design_points"]) == len(rep["lmi"])
    assert all(len(c) == 2 and c[0] < c[1] for c in rep["corners"])
    for p in rep["lmi"]:
        assert LMI_KEYS <= set(p)
        assert p["status"] == "optimal" and p["max_eig_pi"] < 0
    # the corrected varrho includes |d gamma / d rho| > 1 (errata 5)
    assert rep["varrho"] > rep["varrho_paper_formula"]
    assert rep["q"] < 1 and rep["bound"] > 0 and rep["solve_seconds"] > 0
    assert (synth_dir / "report.md").read_text().startswith("# Synthesis report")


def test_schedule_file_round_trip(synth_dir):
    sched = load_schedule(synth_dir / "schedule.json")
    sc = load_scenario("paper_example")
    assert sched.scenario_hash == sc.content_hash()
    assert sorted(sched.agents) == list(range(1, 21))
    a8 = sched.agent(8)
    assert a8.pinned and a8.neighbors == [7]
    assert sched.agent(1).neighbors == [] and sched.agent(1).pinned
    assert sched.table_rel_error <= 1e-4
    with pytest.raises(ValueError, match="agent_id 25"):
        sched.agent(25)


def _run(*args):
    return subprocess.run([sys.executable, "-m", "lpv_core.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize("text, where", [
    ("name: [unclosed", "malformed YAML"),
    ("name: x\nfollowers: 2\n", "missing required key"),
])
def test_bad_scenario_is_one_line_error(tmp_path, text, where):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = _run("synth", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert str(f) in lines[0] and where in lines[0]


def test_infeasible_names_point_and_node(tmp_path):
    text = (ROOT / "lpv_core/lpv_core/scenarios/paper_example.yaml").read_text()
    text = text.replace("beta: auto ", "beta: 5.0 ")
    f = tmp_path / "big_beta.yaml"
    f.write_text(text)
    r = _run("synth", str(f), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    msg = r.stderr.strip()
    assert "design point rho" in msg and "node" in msg and "largest feasible beta" in msg


def test_unknown_scenario_name():
    r = _run("synth", "no_such_scenario")
    assert r.returncode == 2 and "built-in: paper_example" in r.stderr


def test_help_on_every_verb():
    for verb in ("synth", "simulate", "montecarlo", "sampling", "scenarios"):
        r = _run(verb, "--help")
        assert r.returncode == 0 and "usage: lpv" in r.stdout

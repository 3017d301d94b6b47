"""design.objective: theorem2 -- the design points solved together for Theorem 2's bound.

Certificates and behaviour only (docs/theorem2-design.md): the joint design passes the
same checks as any design (every Pi_i <= -margin at every design point, the Upsilon grid
check of Lemma 1), its q and bound are what the schedule's proof gives, it is never worse
than the per-point design it starts from, the a priori handle bound holds, and J stays
below the bound.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from lpv_core.analysis import monte_carlo
from lpv_core.design import (
    certify_design,
    interpolation_check,
    place_corners,
    synthesize,
    theorem2_certificate,
)
from lpv_core.errors import InfeasibleError, LPVError, ScenarioError
from lpv_core.gains import schedule_dict
from lpv_core.joint import TAU_PROBE, JointSteps, joint_search
from lpv_core.proof import PI_FRACTION, verify_proof
from lpv_core.report import report_markdown, synthesis_report
from lpv_core.scenario import load_scenario, scenario_from_dict
from lpv_core.solver import verify_point


def _theorem2(sc, **changes):
    sc = copy.copy(sc)
    sc.design = dataclasses.replace(sc.design, objective="theorem2", **changes)
    return sc


@pytest.fixture(scope="module")
def joint():
    """The paper example designed with objective theorem2 (pointwise rate condition)."""
    return synthesize(_theorem2(load_scenario("paper_example")))


# ------------------------------------------------------------------ scenario validation


def test_theorem2_is_a_valid_objective(paper_yaml):
    import yaml

    d = yaml.safe_load(paper_yaml.read_text())
    d["design"]["objective"] = "theorem2"
    assert scenario_from_dict(d, "mine.yaml").design.objective == "theorem2"


@pytest.mark.parametrize("bad", ["theorem3", "Theorem2", 2, None])
def test_a_bad_objective_is_refused_in_one_line_naming_the_key(paper_yaml, bad):
    import yaml

    d = yaml.safe_load(paper_yaml.read_text())
    d["design"]["objective"] = bad
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    msg = str(ei.value)
    assert "\n" not in msg and isinstance(ei.value, LPVError)
    assert ei.value.key == "design.objective"
    assert msg.startswith("mine.yaml: design.objective: "), msg
    assert "theorem2" in msg and "bound" in msg


# ------------------------------------------------------------ the joint design, verified


def test_every_design_point_verified_with_the_margin(joint):
    sc = joint.scenario
    margin = sc.design.margin
    for sol in joint.solutions:
        worst, node, ari, gap = verify_point(joint.lmi, sol.x, sc.A(sol.rho), sol.beta)
        assert worst <= -margin, (sol.rho, node, worst)
        assert ari < 0 and gap < 1e-8
        assert np.linalg.eigvalsh(sol.Y).min() > 0


def test_upsilon_grid_check_passes(joint):
    cert = joint.certificate
    assert cert["verified"] and cert["upsilon_max_eig"] < 0
    assert interpolation_check(joint)["max_eig"] < 0  # Lemma 1, recomputed


def test_q_and_bound_recomputed_from_the_schedule_equal_the_report(joint):
    rep = synthesis_report(joint, "clarabel", joint.timings["design_seconds"])
    proof = verify_proof(joint.scenario, schedule_dict(joint), "schedule.json")
    assert proof["q"] == pytest.approx(rep["q"], rel=1e-9, abs=1e-12)
    assert proof["bound"] == pytest.approx(rep["bound"], rel=1e-9)
    assert proof["max_eig_pi"] <= -joint.scenario.design.margin
    carried = rep["objective_comparison"]["carried"]
    assert rep["objective_comparison"][carried]["bound"] == pytest.approx(rep["bound"])


def test_report_lists_the_three_certificates_and_the_carried_one(joint):
    rep = synthesis_report(joint, "clarabel", joint.timings["design_seconds"])
    cmp_ = rep["objective_comparison"]
    assert cmp_["carried"] in ("joint", "per_point")
    for key in ("per_point", "joint", "single_point"):
        assert {"bound_pointwise", "bound_uniform"} <= set(cmp_[key])
    md = report_markdown(rep)
    for label in ("per point", "joint", "single design point", "carried"):
        assert label in md
    assert md.count("**yes**") == 1


def test_never_worse_than_per_point_and_beats_the_single_point_here(joint):
    cmp_ = joint.certificate["objectives"]
    per_point = synthesize(load_scenario("paper_example")).certificate
    assert cmp_["per_point"]["bound"] == pytest.approx(per_point["bound"], rel=1e-9)
    assert joint.certificate["bound"] <= per_point["bound"]
    # the point: the scheduled design (M = 4) certifies less than one design point
    assert len(joint.points) >= 2
    assert joint.certificate["bound"] < cmp_["single_point"]["bound"]


def test_handle_bound_and_first_order_test(joint):
    """A probe tau > 0: the handle holds, the a priori varrho bound holds, slopes agree."""
    d_pp = joint.alternative or joint
    _, info = joint_search(d_pp, JointSteps(theorem2_certificate, place_corners), probe=True)
    cands = {c["tau"]: c for c in info["candidates"]}
    probe, common = cands[TAU_PROBE], cands[0.0]
    assert probe["feasible"] and common["feasible"]
    assert common["max_dY"] == 0.0 and common["q"] == 0.0  # one Y: Corollary 1's case
    # ||d Y^-1/d rho|| <= delta_s / (y^2 w_s): the exact varrho never exceeds it
    assert 0 < probe["varrho"] <= probe["varrho_handle_bound"]
    assert probe["max_dY"] <= max(probe["delta"]) * (1 + 1e-6)
    fo = info["first_order"]
    fd = (math.log(probe["bound"]) - math.log(common["bound"])) / TAU_PROBE
    assert fo["dlnbound_dtau"] == pytest.approx(fd, rel=0.25)


def test_monte_carlo_J_below_the_bound(joint):
    mc = monte_carlo(joint, draws=2, seed=7)
    assert mc["bound"] == joint.certificate["bound"]
    assert mc["all_below_bound"] and 0 < mc["J_max"] <= mc["bound"]


def test_uniform_rate_condition_beats_the_per_point_uniform_bound():
    sc = _theorem2(load_scenario("paper_example"), rate_condition="uniform")
    d = synthesize(sc, certify=False)
    cert = certify_design(d)
    assert cert["rate_condition"] == "uniform" and cert["verified"]
    assert cert["bound_uniform"] <= cert["objectives"]["per_point"]["bound_uniform"]


# -------------------------------------------------------- property: random small scenarios


def _random_scenario(seed: int) -> object:
    rng = np.random.default_rng(seed)
    n, N = 2, int(rng.integers(2, 4))
    A0 = np.array([[0.0, 1.0], [-rng.uniform(0.5, 2.0), -rng.uniform(0.1, 0.6)]])
    A1 = np.array([[0.0, 0.0], [rng.uniform(-0.8, 0.8), 0.0]])
    d = {
        "name": f"random_{seed}", "followers": N,
        "model": {"A": [A0.tolist(), A1.tolist()], "B1": [[0.0], [1.0]], "B2": [[0.0], [1.0]]},
        "coupling": {"edges": [{"from": 1, "to": 2, "C": [[0.1, 0.05]]}]},
        "communication": {"edges": [[k, k + 1] for k in range(1, N)], "pinned": [1]},
        "gamma": [-1.0, 1.0],
        "rho": {"type": "cos", "amplitude": 1.0, "omega": float(rng.uniform(0.3, 1.5))},
        "cost": {"Q": np.diag(rng.uniform(0.5, 5.0, n)).tolist(), "R": [[0.1]]},
        "initial_states": rng.uniform(-1.0, 1.0, (N + 1, n)).tolist(),
        "design": {"count": int(rng.integers(2, 5)),
                   "rate_condition": str(rng.choice(["pointwise", "uniform"]))},
    }
    return scenario_from_dict(d, f"random_{seed}.yaml")


@pytest.mark.parametrize("seed", [1, 4, 5, 9])  # 5: the handle search finds tau > 0
def test_joint_never_worse_than_the_per_point_design_it_starts_from(seed):
    sc = _random_scenario(seed)
    try:
        per_point = synthesize(sc)
    except (InfeasibleError, LPVError) as exc:
        pytest.skip(f"per-point design infeasible for this draw: {exc}")
    d = synthesize(_theorem2(sc))
    cert, base = d.certificate, per_point.certificate
    assert cert["verified"]
    assert cert["objectives"]["per_point"]["bound"] == base["bound"]
    if base["bound"] is not None:
        assert cert["bound"] is not None and cert["bound"] <= base["bound"] * (1 + 1e-9)
    # the joint SDP asks twice the margin, so its points keep -margin after the solver's
    # residual; the per-point design is accepted at max eig < 0 (and the proof at -margin/2)
    need = sc.design.margin if cert["objectives"]["carried"] == "joint" else \
        PI_FRACTION * sc.design.margin
    for sol in d.solutions:
        worst, *_ = verify_point(d.lmi, sol.x, sc.A(sol.rho), sol.beta)
        assert worst <= -need

"""Corners and design points chosen by the design (issue 12): certificates and behaviour."""

import numpy as np
import pytest

from lpv_core.corners import CORNER_MARGIN, rate_envelope
from lpv_core.design import synthesize, theorem2_certificate
from lpv_core.errors import LPVError
from lpv_core.lmi import pi_matrix
from lpv_core.scenario import RhoSignal, load_scenario, scenario_from_dict
from lpv_core.schedule import corner_points

FRACTIONS = [0.5, 0.55, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 0.97, 0.99]


def random_scenario(seed: int = 7) -> dict:
    """A random mass-spring-damper scenario with rho(0) inside an interpolation window."""
    rng = np.random.default_rng(seed)
    N = 6
    edges = [[k, k + 1] for k in range(1, N)] + [[N, 1]]
    return {
        "name": f"random_{seed}", "followers": N,
        "msd": {"mass": float(rng.uniform(2.0, 4.0)),
                "kbar": [float(rng.uniform(2.0, 3.0)), float(rng.uniform(-1.5, -0.8))],
                "spring": float(rng.uniform(0.05, 0.15)), "damper": 0.1, "springs": "ring"},
        "communication": {"edges": edges, "pinned": [1, 4]},
        "gamma": [-1.0, 1.0],
        # offset/amplitude/phase: rho(t) is slow near -0.9 and 0.7, rho(0) = 0.61...
        "rho": {"type": "cos", "amplitude": 0.8, "omega": float(rng.uniform(0.3, 0.6)),
                "offset": -0.1, "phase": 0.5},
        "cost": {"Q": [[10.0, 0.0], [0.0, 100.0]], "R": [[0.001]]},
        "initial_states": [[0.5, 0.0]] + [[float(rng.uniform(0, 1)), float(rng.uniform(0, 0.3))]
                                          for _ in range(N)],
        "design": {"count": 4},
    }


@pytest.fixture(scope="module")
def paper():
    return synthesize(load_scenario("paper_example"))


@pytest.fixture(scope="module")
def rand():
    return synthesize(scenario_from_dict(random_scenario(), "random"))


def _fixed(d, f):
    dd = d.with_corners(corner_points(d.points, d.U, f))
    return theorem2_certificate(dd, check=False)


@pytest.mark.parametrize("which", ["paper", "rand"])
def test_auto_corners_no_worse_than_every_fixed_fraction(which, request):
    d = request.getfixturevalue(which)
    cert = d.certificate
    assert d.corner_choice["mode"] == "auto"
    for f in FRACTIONS:
        ref = _fixed(d, f)
        assert cert["q"] <= ref["q"] * (1 + 1e-9) + 1e-12, f
        if ref["bound"] is not None:
            assert cert["bound"] is not None and cert["bound"] <= ref["bound"] * (1 + 1e-9), f


def test_auto_corners_uniform_condition_no_worse():
    sc = load_scenario("paper_example")
    sc.override_design(rate_condition="uniform")
    d = synthesize(sc)
    for f in FRACTIONS:
        ref = _fixed(d, f)
        assert d.certificate["q"] <= ref["q"] * (1 + 1e-9)
        if ref["bound"] is not None:
            assert d.certificate["bound"] <= ref["bound"] * (1 + 1e-9)
    # the report's comparison is the fixed default, and it is looser
    ff = d.certificate["fixed_fraction"]
    assert ff["fraction"] == 0.9 and ff["bound_uniform"] > d.certificate["bound_uniform"]


@pytest.mark.parametrize("which", ["paper", "rand"])
def test_corners_strictly_inside_overlaps(which, request):
    d = request.getfixturevalue(which)
    for s, ((under, bar), (lo, hi)) in enumerate(zip(d.corners,
                                                     corner_points(d.points, d.U, 1.0))):
        assert d.points[s] < under < bar < d.points[s + 1]
        margin = CORNER_MARGIN * (hi - lo) * (1 - 1e-9)
        assert under >= lo + margin and bar <= hi - margin


@pytest.mark.parametrize("which", ["paper", "rand"])
def test_K_continuous_across_chosen_corners(which, request):
    d = request.getfixturevalue(which)
    eps = 1e-8
    for under, bar in d.corners:
        for c in (under, bar):
            for i in (1, d.scenario.N):
                jump = np.abs(d.K(i, c + eps) - d.K(i, c - eps)).max()
                assert jump < 1e-5 * np.abs(d.K(i, c)).max()


@pytest.mark.parametrize("which", ["paper", "rand"])
def test_upsilon_negative_on_chosen_windows(which, request):
    # Lemma 1 re-verified for the chosen corners, independently of interpolation_check
    d = request.getfixturevalue(which)
    sc, margin = d.scenario, d.scenario.design.margin
    assert d.certificate["upsilon_max_eig"] < -margin and d.certificate["verified"]
    for under, bar in d.corners:
        for r in np.concatenate([[under, bar], np.linspace(under, bar, 23)]):
            x, A = d.interp.x(r), sc.A(r)
            for i in range(1, sc.N + 1):
                e = np.linalg.eigvalsh(pi_matrix(d.lmi, i, x, A, 0.0, reduced=True)).max()
                assert e < -margin


@pytest.mark.parametrize("which", ["paper", "rand"])
def test_pointwise_q_holds_along_the_trajectory(which, request):
    # the proof's inequality ||d/dt Y^-1|| <= q lambda_min(Y^-1 B R^-1 B' Y^-1 + Qbar) along
    # rho(t), with d/dt Y^-1 by finite differences in t
    d = request.getfixturevalue(which)
    sc, data, cert = d.scenario, d.lmi, d.certificate
    BRB = sc.B1 @ data.Rinv @ sc.B1.T
    w = abs(sc.rho.params["omega"])
    worst = 0.0
    for t in np.linspace(0.0, 2 * np.pi / w, 6001):
        r = float(sc.rho.value(t))
        if not any(lo + 1e-6 < r < hi - 1e-6 for lo, hi in d.corners):
            continue
        h = 1e-6
        Yi = np.linalg.inv(d.Y(r))
        D = (np.linalg.inv(d.Y(float(sc.rho.value(t + h))))
             - np.linalg.inv(d.Y(float(sc.rho.value(t - h))))) / (2 * h)
        lam = np.linalg.eigvalsh(Yi @ BRB @ Yi + data.Qbar).min()
        worst = max(worst, np.linalg.norm(D, 2) / lam)
    assert cert["rate_condition"] == "pointwise"
    assert worst <= cert["q"] * (1 + 1e-3)
    assert worst >= cert["q"] * (1 - 1e-2)  # and q is not loose
    assert cert["q_pointwise"] <= cert["q_uniform"] * (1 + 1e-12)


def test_rate_envelope_bounds_rho_dot():
    sigs = [RhoSignal("cos", {"amplitude": 0.8, "omega": 1.7, "phase": 0.3, "offset": -0.1}),
            RhoSignal("table", {"t": [0.0, 1.0, 3.0, 3.5], "rho": [0.0, 0.9, -0.5, 0.2]}),
            RhoSignal("ramp", {"start": -1.0, "rate": 0.25}),
            RhoSignal("constant", {"value": 0.3})]
    for sig in sigs:
        ts = np.linspace(0.0, 8.0, 20001)
        r, v = np.asarray(sig.value(ts)), np.abs(sig.derivative(ts))
        env = rate_envelope(sig, r)
        assert np.all(v <= env * (1 + 1e-9) + 1e-12)
        # attained: the envelope is no larger than the speeds seen at nearby rho
        for rho in np.linspace(r.min(), r.max(), 25):
            near = np.abs(r - rho) < 2e-3
            if near.any():
                assert rate_envelope(sig, rho) <= v[near].max() + 0.02 * sig.sup_rate() + 1e-12


def test_points_auto_returns_the_best_verified_design(paper):
    sc = load_scenario("paper_example")
    sc.override_design(points="auto")
    d = synthesize(sc)
    ps = d.point_search
    assert d.certificate["verified"] and d.certificate["upsilon_max_eig"] < 0
    assert len(d.points) <= sc.design.max_points and ps["chosen"] == d.points
    for c in ps["candidates"]:
        assert {"points", "q", "bound", "feasible"} <= set(c)
        if c["bound"] is not None:
            assert d.certificate["bound"] <= c["bound"] * (1 + 1e-9)
    # the paper's four points are among the candidates, with the same bound as synth
    four = [c for c in ps["candidates"]
            if len(c["points"]) == 4 and np.allclose(c["points"], paper.points)]
    assert four and four[0]["bound"] == pytest.approx(paper.certificate["bound"], rel=1e-6)


def test_points_auto_never_returns_an_unverified_design(monkeypatch):
    import lpv_core.design as design_mod

    real = design_mod.interpolation_check

    def failing_for_few_points(d, *a, **k):
        out = real(d, *a, **k)
        if len(d.points) <= 3:
            out = dict(out, max_eig=1.0)
        return out

    monkeypatch.setattr(design_mod, "interpolation_check", failing_for_few_points)
    sc = load_scenario("paper_example")
    sc.override_design(points="auto", max_points=4)
    d = synthesize(sc)
    assert len(d.points) == 4 and d.certificate["verified"]
    rejected = [c for c in d.point_search["candidates"] if c.get("verified") is False]
    assert rejected and all(len(c["points"]) <= 3 for c in rejected)
    sc = load_scenario("paper_example")
    sc.override_design(points="auto", max_points=3)
    with pytest.raises(LPVError, match="no verified design"):
        synthesize(sc)


@pytest.mark.parametrize("design,key", [
    ({"corners": 1.5}, "design.corners"),
    ({"corners": "best"}, "design.corners"),
    ({"corners": 0.8, "corner_fraction": 0.9}, "design.corners"),
    ({"rate_condition": "sometimes"}, "design.rate_condition"),
    ({"max_points": 0}, "design.max_points"),
    ({"points": "many"}, "design.points"),
])
def test_design_keys_validated(design, key, make_dict):
    from lpv_core.errors import ScenarioError

    d = make_dict()
    d["design"] = design
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        scenario_from_dict(d, "t.yaml")


def test_design_keys_defaults_and_legacy_fraction(make_dict):
    d = make_dict()
    des = scenario_from_dict(d).design
    assert des.corners == "auto" and des.rate_condition == "pointwise"
    assert des.corner_fraction == 0.9 and des.max_points == 8
    d["design"] = {"corner_fraction": 0.8}  # the key of earlier versions: a fixed fraction
    assert scenario_from_dict(d).design.corners == 0.8
    d["design"] = {"corners": 0.7, "points": "auto"}
    des = scenario_from_dict(d).design
    assert des.corners == des.corner_fraction == 0.7 and des.points == "auto"
    # the new keys live in the design mapping, so they change the content hash
    base = scenario_from_dict(make_dict()).content_hash()
    assert scenario_from_dict(d).content_hash() != base


def test_cli_reports_choice_beside_fixed_default(tmp_path):
    import json

    from lpv_core.cli import main

    assert main(["synth", "paper_example", "--out", str(tmp_path / "a"), "-q"]) == 0
    rep = json.loads((tmp_path / "a" / "report.json").read_text())
    ff = rep["fixed_fraction"]
    assert rep["corners_mode"] == "auto" and ff["fraction"] == 0.9
    assert rep["bound"] <= ff["bound"] and rep["bound_uniform"] <= ff["bound_uniform"]
    assert rep["bound_paper_formula"] is not None  # the paper-formula figures stay
    md = (tmp_path / "a" / "report.md").read_text()
    assert "fixed fraction 0.9" in md and "what the design chose" in md
    # a number keeps the fixed fraction, and certifies what the comparison said
    assert main(["synth", "paper_example", "--out", str(tmp_path / "b"), "-q",
                 "--corner-fraction", "0.9"]) == 0
    fixed = json.loads((tmp_path / "b" / "report.json").read_text())
    assert fixed["corners_mode"] == "fixed" and fixed["fixed_fraction"] is None
    assert fixed["bound"] == pytest.approx(ff["bound"], rel=1e-9)
    assert np.allclose(fixed["corners"], ff["corners"], rtol=0, atol=1e-15)

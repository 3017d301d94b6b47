"""`lpv synth` never writes a schedule its own proof check refuses.

The synthesis keeps a design point by the proof's test (:func:`lpv_core.proof.
lmi_certified`, Pi_i <= -PI_FRACTION margin), a point the solver leaves short of it is
solved again asking twice the margin, and ``lpv synth`` holds the schedule against its
proof before writing it.  Found on small rings: the solver, asked Pi_i <= -1e-6, stopped
at max eig -2.7e-8 (ring_chain(2), four points) or -4.5e-7, and the schedule written was
refused by ``verify_proof``.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
import yaml

import lpv_core.acceptance as acceptance
import lpv_core.proof as proof
from lpv_core.cli import main
from lpv_core.errors import InfeasibleError, LPVError
from lpv_core.families import ring_chain
from lpv_core.graphs import analyse_graphs
from lpv_core.integrity import seal_schedule
from lpv_core.lmi import LMIData
from lpv_core.proof import PI_FRACTION, lmi_certified, verify_proof, verify_schedule
from lpv_core.scenario import load_scenario, scenario_from_dict
from lpv_core.schedule import auto_beta
from lpv_core.solver import MARGIN_EXTRA, initial_error_gram, solve_point, verify_point


def _small_ring() -> dict:
    text = (resources.files("lpv_core") / "scenarios" / "small_ring.yaml").read_text()
    return yaml.safe_load(text)


def _mapping(family: str, points: list[float], objective: str = "bound") -> dict:
    m = _small_ring() if family == "small_ring" else ring_chain(int(family.split(":")[1]))
    m["design"] = {"points": list(points), "objective": objective}
    return m


#: Small rings and point counts, cheap to solve (seconds each); the first is the case the
#: solver left at -2.7e-8 when asked -1e-6, the second a 4-follower ring with 2 points.
CASES = [
    ("ring_chain:2", [-1.0, -1 / 3, 1 / 3, 1.0], "bound"),
    ("small_ring", [-0.8, 0.8], "bound"),
    ("ring_chain:3", [-1.0, 1.0], "bound"),
    ("ring_chain:4", [-1.0, 0.0, 1.0], "bound"),
    ("ring_chain:5", [0.0], "bound"),
    ("ring_chain:3", [-1.0, 0.0, 1.0], "theorem2"),
]


@pytest.mark.parametrize(("family", "points", "objective"), CASES,
                         ids=[f"{f}-{len(p)}pts-{o}" for f, p, o in CASES])
def test_what_synth_writes_passes_its_proof_check(tmp_path, family, points, objective):
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(_mapping(family, points, objective)))
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out), "-q"]) == 0
    raw = json.loads((out / "schedule.json").read_text())
    sc = load_scenario(str(path))
    margin = sc.design.margin
    got = verify_proof(sc, raw, "schedule.json")  # against the scenario file
    assert got["max_eig_pi"] <= -PI_FRACTION * margin
    assert verify_schedule(raw, "schedule.json")["max_eig_pi"] == got["max_eig_pi"]  # carried
    rep = json.loads((out / "report.json").read_text())
    for p in rep["lmi"]:  # every point was kept by the proof's own test
        assert p["max_eig_pi"] <= -PI_FRACTION * margin, p["rho"]
        assert p["solve_margin"] in (margin, (1.0 + MARGIN_EXTRA) * margin)


def _point(N: int = 2, s: int = 1, points=(-1.0, -1 / 3, 1 / 3, 1.0)):
    sc = scenario_from_dict(_mapping(f"ring_chain:{N}", list(points)), "ring")
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    r = list(points)[s]
    b = auto_beta(sc.A, list(points), sc.gamma)[s]
    W = initial_error_gram(sc.initial_errors())
    return sc, gd, data, r, b, W


def test_a_point_short_of_the_proofs_margin_is_solved_again(monkeypatch):
    """With the proof asking the whole margin, the solver's first point (about -margin,
    its residual on either side) is short of it: the retry asks twice the margin."""
    sc, gd, data, r, b, W = _point()
    margin = sc.design.margin
    monkeypatch.setattr(acceptance, "PI_FRACTION", 1.0 + 1e-3)
    sol = solve_point(data, sc.A(r), b, r, W, gd.lambda_hat, gd.sigma, margin=margin,
                      diagnose=False)
    assert sol.solve_margin == (1.0 + MARGIN_EXTRA) * margin
    worst, *_ = verify_point(data, sol.x, sc.A(r), b)
    assert worst == sol.max_eig_pi <= -(1.0 + 1e-3) * margin
    monkeypatch.setattr(acceptance, "PI_FRACTION", 10.0)  # beyond what twice the margin gives
    with pytest.raises(InfeasibleError, match="misses the proof's margin"):
        solve_point(data, sc.A(r), b, r, W, gd.lambda_hat, gd.sigma, margin=margin,
                    diagnose=False)


def _short_of_margin(data, x_good: np.ndarray, A, b, margin: float) -> np.ndarray:
    """A decision vector short of the proof's margin: Pi_i < 0, max eig about -margin/4.

    The largest eigenvalue of the affine Pi_i(lam x) of eq. (LMI Dircted) is convex in
    lam, 0 at lam = 0 (x = 0 gives a zero max eigenvalue) and below -margin at lam = 1:
    bisect lam for -margin/4 (Y = lam Y_s stays positive definite).
    """
    assert verify_point(data, np.zeros_like(x_good), A, b)[0] == 0.0
    lo, hi = 0.0, 1.0  # max eig above -margin/4 at lo, below at hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if verify_point(data, mid * x_good, A, b)[0] < -0.25 * margin:
            hi = mid
        else:
            lo = mid
    return hi * x_good


def test_a_schedule_whose_certificate_misses_the_margin_is_refused(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(_mapping("ring_chain:3", [-1.0, 1.0])))
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out), "-q"]) == 0
    raw = json.loads((out / "schedule.json").read_text())
    sc = load_scenario(str(path))
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    margin = sc.design.margin
    r, b = raw["proof"]["points"][0], raw["proof"]["beta"][0]
    x = _short_of_margin(data, np.asarray(raw["proof"]["x"][0]), sc.A(r), b, margin)
    worst, _, ari, _ = verify_point(data, x, sc.A(r), b)
    assert -PI_FRACTION * margin < worst < 0 and ari < 0  # Theorem 1 holds, the margin not
    assert not lmi_certified(worst, ari, float(np.linalg.eigvalsh(data.layout.Y(x)).min()),
                             margin)
    raw["proof"]["x"][0] = x.tolist()
    forged = seal_schedule(raw, None)
    with pytest.raises(LPVError, match=r"does not hold .*Theorem 1 needs Pi_i <= -5e-07"):
        verify_proof(sc, forged, "forged")


def test_synth_writes_nothing_when_its_proof_check_fails(tmp_path, monkeypatch, capsys):
    """The last check before writing is the readers' own: were it to refuse, one line and
    no schedule.json (the synthesis keeps its own reference to the test)."""
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(_mapping("ring_chain:3", [-1.0, 1.0])))
    monkeypatch.setattr(proof, "lmi_certified", lambda *a: False)
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not pass its own proof check: nothing written" in err[0]
    assert not (out / "schedule.json").exists() and not (out / "report.json").exists()


def test_proof_check_and_synthesis_share_one_test():
    import lpv_core.joint as joint
    import lpv_core.solver as solver

    assert solver.lmi_certified is proof.lmi_certified is joint.lmi_certified
    margin = 1e-6
    assert lmi_certified(-PI_FRACTION * margin, -1.0, 1.0, margin)
    assert not lmi_certified(-0.99 * PI_FRACTION * margin, -1.0, 1.0, margin)
    assert not lmi_certified(-1.0, 0.0, 1.0, margin)
    assert not lmi_certified(-1.0, -1.0, 0.0, margin)


def test_the_joint_sdp_asks_the_retry_margin(tmp_path):
    """Both paths ask (1 + MARGIN_EXTRA) margin where they need slack: the joint SDP's
    node cones are the per-point template's shifted by MARGIN_EXTRA margin."""
    from lpv_core.solver import template_cache

    sc, gd, data, r, b, W = _point(N=3, s=0, points=(-1.0, 1.0))
    tpl, _ = template_cache(data).get(data, W, sc.design.margin, [sc.A(r)])
    shifted = tpl.rhs(MARGIN_EXTRA * sc.design.margin)
    assert np.array_equal(tpl.rhs(0.0), tpl.b) and not np.array_equal(shifted, tpl.b)
    diff = tpl.b - shifted
    assert np.allclose(diff[diff != 0], MARGIN_EXTRA * sc.design.margin)
    assert int(np.count_nonzero(diff)) == sum(s for s in tpl.sizes[:gd.N])  # diagonals only



def _stalling(monkeypatch, stall_when):
    """ConicTemplate.solve answering InsufficientProgress (a useless iterate) when asked.

    The min-slack template (``t_index`` set) always solves."""
    import lpv_core.solver as solver

    real = solver.ConicTemplate.solve
    calls = []

    def solve(self, A_rho, beta, verbose=False, extra_margin=0.0, overrides=None):
        calls.append(overrides)
        status, x, timings, iters = real(self, A_rho, beta, verbose, extra_margin, overrides)
        if stall_when(overrides) and getattr(self, "t_index", None) is None:
            return "InsufficientProgress", np.zeros_like(x), timings, iters
        return status, x, timings, iters

    monkeypatch.setattr(solver.ConicTemplate, "solve", solve)
    return calls


def test_a_stalled_solve_is_retried_and_kept_only_if_it_certifies(monkeypatch):
    """A stall (some hosts, near the edge) is not the solver's last word: the same SDP with
    the settings of STALL_RETRIES, and the point kept passes the proof's own test."""
    from lpv_core.solver import STALL_RETRIES

    sc, gd, data, r, b, W = _point()
    calls = _stalling(monkeypatch, lambda overrides: overrides is None)
    sol = solve_point(data, sc.A(r), b, r, W, gd.lambda_hat, gd.sigma,
                      margin=sc.design.margin, diagnose=False)
    assert calls[:2] == [None, STALL_RETRIES[0]]  # the zero iterate did not certify
    worst, _, ari, _ = verify_point(data, sol.x, sc.A(r), b)
    assert lmi_certified(worst, ari, float(np.linalg.eigvalsh(sol.Y).min()),
                         sc.design.margin)
    assert np.isfinite(sol.bound_thm1)  # the objective's point, not a bare feasible one


def test_a_solve_that_stalls_every_way_but_is_feasible_keeps_the_min_slack_point(
        monkeypatch):
    sc, gd, data, r, b, W = _point()
    _stalling(monkeypatch, lambda overrides: True)
    sol = solve_point(data, sc.A(r), b, r, W, gd.lambda_hat, gd.sigma,
                      margin=sc.design.margin, diagnose=False)
    assert sol.status == "min_slack_verified"
    worst, _, ari, _ = verify_point(data, sol.x, sc.A(r), b)
    assert lmi_certified(worst, ari, float(np.linalg.eigvalsh(sol.Y).min()),
                         sc.design.margin)


def test_an_infeasible_point_stays_infeasible_after_the_retries():
    """beta far beyond what the LMIs allow: no retry invents a certificate."""
    sc, gd, data, r, b, W = _point()
    with pytest.raises(InfeasibleError, match="infeasible"):
        solve_point(data, sc.A(r), 50.0 * b + 50.0, r, W, gd.lambda_hat, gd.sigma,
                    margin=sc.design.margin, diagnose=False)

"""Design grid, Lemma 1 interpolation, Theorem 2 certificate and gain tables (paper example)."""

import numpy as np
import pytest

from lpv_core.design import synthesize
from lpv_core.gains import GainTable
from lpv_core.model import DeltaSchedule, consensus_control, consensus_error
from lpv_core.scenario import load_scenario
from lpv_core.schedule import table_eval
from lpv_core.simulate import simulate_continuous, simulate_sampled, summary, tables_of


@pytest.fixture(scope="module")
def design():
    return synthesize(load_scenario("paper_example"))


def test_beta_covers_full_spacing(design):
    # eq. (designpoints) with beta_s over [rho_{s-1}, rho_{s+1}] (errata 8)
    sc = design.scenario
    for s, (r, b) in enumerate(zip(design.points, design.beta)):
        nb = [design.points[k] for k in (s - 1, s + 1) if 0 <= k < len(design.points)]
        for r2 in nb:
            dA = sc.A(r2) - sc.A(r)
            assert np.linalg.eigvalsh(dA.T @ dA).max() <= b ** 2 * (1 + 1e-9)
        lo, hi = design.U[s]
        assert lo <= min(nb + [r]) + 1e-9 and hi >= max(nb + [r]) - 1e-9


def test_corner_ordering(design):
    # rho_s < underline rho_{s+1} < bar rho_s < rho_{s+1}
    for s, (under, bar) in enumerate(design.corners):
        assert design.points[s] < under < bar < design.points[s + 1]


def test_every_point_verified(design):
    for sol in design.solutions:
        assert sol.status == "optimal"
        assert sol.max_eig_pi < 0 and sol.max_eig_ari < 0
        assert sol.schur_mismatch < 1e-8


def test_interpolated_schedule_satisfies_reduced_lmis(design):
    # Lemma 1: Upsilon_i(rho, x_rho) < 0 at A(rho) for all rho in Gamma
    assert design.certificate["upsilon_max_eig"] < 0


def test_K_continuous_across_corners_switching_not(design):
    eps = 1e-7
    for under, bar in design.corners:
        for c in (under, bar):
            for i in (1, 20):
                jump = np.abs(design.K(i, c + eps) - design.K(i, c - eps)).max()
                assert jump < 1e-4 * np.abs(design.K(i, c)).max()
    sw = sorted(set(design.tables("switching")[0][1:-1]))
    for r in sw:
        jump = np.abs(design.K(1, r + eps, "switching") - design.K(1, r - eps, "switching")).max()
        assert jump > 1e-3 * np.abs(design.K(1, r, "switching")).max()


def test_gain_formula(design):
    # eq. (final gain): K_i = -(vartheta_i sigma)^-1 R^-1 B1' Y_rho^-1
    sc, gd = design.scenario, design.graphs
    for rho in (-1.0, -0.5, 0.0, 0.61, 1.0):
        Y = design.Y(rho)
        for i in (1, 7, 20):
            K = -np.linalg.inv(sc.R) @ sc.B1.T @ np.linalg.inv(Y) / (gd.vartheta[i] * gd.sigma)
            assert np.allclose(design.K(i, rho), K, rtol=1e-12)


def test_varrho_matches_finite_differences(design):
    # corrected varrho includes d gamma / d rho (errata 5): compare with numerical d Y^-1/d rho
    cert = design.certificate
    best = 0.0
    for under, bar in design.corners:
        for r in np.linspace(under + 1e-4, bar - 1e-4, 301):
            h = 1e-6
            D = (np.linalg.inv(design.Y(r + h)) - np.linalg.inv(design.Y(r - h))) / (2 * h)
            best = max(best, np.linalg.norm(D, 2))
    assert best == pytest.approx(cert["varrho"], rel=1e-3)
    assert cert["varrho"] > cert["varrho_paper_formula"]


def test_eta_is_a_minimum(design):
    sc, data = design.scenario, design.lmi
    BRB = sc.B1 @ data.Rinv @ sc.B1.T
    vals = []
    for r in np.linspace(*sc.gamma, 801):
        Yi = np.linalg.inv(design.Y(r))
        vals.append(np.linalg.eigvalsh(Yi @ BRB @ Yi + data.Qbar).min())
    assert design.certificate["eta"] <= min(vals) + 1e-12
    assert design.certificate["eta"] >= min(vals) * (1 - 1e-3)


def test_guarantee_refused_when_q_not_below_one(design):
    from lpv_core.design import theorem2_certificate

    sc = design.scenario
    saved = sc.rho
    try:
        from lpv_core.scenario import RhoSignal
        fast = design.certificate["rho_dot_limit"] * 1.5
        sc.rho = RhoSignal("cos", {"amplitude": 1.0, "omega": fast, "phase": 0.0, "offset": 0.0})
        cert = theorem2_certificate(design)
        assert not cert["guaranteed"] and cert["bound"] is None
        assert cert["q"] >= 1 and "q" in cert["reason"]
        # what would give one: the hint names the rate that does (rho_dot_limit), and
        # the report does not call the scenario's own rate admissible
        from lpv_core.cli import no_guarantee_hint
        from lpv_core.report import report_markdown, synthesis_report

        hint = no_guarantee_hint(cert)
        assert f"{cert['rho_dot_limit']:.4g}" in hint and "--points auto" in hint
        rep = synthesis_report(design, "clarabel", 0.0)
        rep.update({k: cert[k] for k in ("guaranteed", "rho_dot_max", "rho_dot_limit", "q",
                                         "bound", "guarantee_refused_because")
                    if k in cert})
        rep["guaranteed"] = False
        md = report_markdown(rep)
        assert f"none (q = {cert['q']:.4g} >= 1: no guarantee)" in md and "rho_dot_limit" in md
    finally:
        sc.rho = saved


def test_gain_table_error_and_breakpoints(design):
    grid, values, err = design.tables("interpolated")
    assert err <= 1e-4
    for r in design.points + [c for pair in design.corners for c in pair]:
        assert np.min(np.abs(grid - r)) < 1e-14
    # independent check at random points
    rng = np.random.default_rng(0)
    for r in rng.uniform(-1, 1, 200):
        exact = design.K_base(r).ravel()
        assert np.abs(table_eval(grid, values, r) - exact).max() <= 1e-4 * np.abs(exact).max()


def test_switching_table_encodes_jumps_exactly(design):
    grid, values, _ = design.tables("switching")
    tab = GainTable(grid, values, 1, 2)
    for r in np.linspace(-1, 1, 101):
        assert np.allclose(tab.K(r), design.K_base(r, "switching"), rtol=1e-13)


@pytest.mark.parametrize("mode", ["interpolated", "switching"])
def test_gain_rows_are_the_table_bit_for_bit(design, mode):
    """K_rows (the agents' per-step lookup, Python floats) equals K and table_eval exactly,
    at and between grid points, at repeated (switching) points and clipped outside Gamma."""
    grid, values, _ = design.tables(mode)
    tab = GainTable(grid, values, 2, 1)  # p x n = 2 x 1: the rows are split, not just copied
    rng = np.random.default_rng(1)
    rhos = [*rng.uniform(-1.2, 1.2, 300), *grid[::7], -5.0, 5.0]
    for r in rhos:
        rows = tab.K_rows(float(r))
        assert np.array_equal(np.array(rows), tab.K(float(r)))
        assert np.array_equal(np.array(rows).ravel(), table_eval(grid, values, float(r)))
        assert all(type(v) is float for row in rows for v in row)
    one = GainTable(grid[:1], values[:1], 1, 2)  # a one-point table: constant
    assert one.K_rows(0.3) == tuple(map(tuple, values[:1].reshape(1, 2).tolist()))


def test_consensus_control_is_eq_controller():
    """u_i = -K_i {sum_j (x_j - x_i) + g_i (x_0 - x_i)} in Python floats: the numpy formula
    to rounding, the same value for arrays and tuples, and the terms summed in order."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        p, n, m = rng.integers(1, 4), rng.integers(1, 5), rng.integers(0, 4)
        K = rng.normal(size=(p, n))
        xi, x0 = rng.normal(size=n), rng.normal(size=n)
        nbs = [rng.normal(size=n) for _ in range(m)]
        pinned = bool(rng.integers(0, 2))
        z = sum((xj - xi for xj in nbs), np.zeros(n)) + (x0 - xi if pinned else 0.0)
        u = consensus_control(K, xi.tolist(), [x.tolist() for x in nbs], pinned, x0.tolist())
        assert isinstance(u, tuple) and len(u) == p
        np.testing.assert_allclose(u, -K @ z, rtol=1e-12, atol=1e-14)
        assert u == consensus_control(K.tolist(), xi, nbs, pinned, x0)
        e = consensus_error(xi.tolist(), [x.tolist() for x in nbs], pinned, x0.tolist())
        assert e == list(z)  # elementwise, as numpy adds the terms: bit for bit
    assert consensus_control([[1.0, 2.0]], (1.0, 1.0), [], False, None) == (-0.0,)


def test_sampled_reference_converges_to_continuous(design):
    tabs, nb, pn = tables_of(design)
    cont = simulate_continuous(design, horizon=3.0)
    samp = simulate_sampled(design.scenario, tabs, nb, pn, period=0.002, horizon=3.0)
    assert abs(samp.J - cont.J) / cont.J < 5e-3


def test_random_draw_below_bound(design):
    bound = design.certificate["bound"]
    assert design.certificate["guaranteed"] and bound is not None
    for seed in (3, 11):
        res = simulate_continuous(design, delta=DeltaSchedule(design.scenario, "random", seed))
        s = summary(res)
        assert 0 < s["J"] <= bound
        assert s["final_error_norm"] < 0.05 * np.linalg.norm(design.scenario.initial_errors())


def test_delta_draws_respect_norm_bound(design):
    for uclass in ("unit_interval", "unit_ball"):
        sc = design.scenario
        saved = sc.uncertainty["class"]
        sc.uncertainty["class"] = uclass
        try:
            d = DeltaSchedule(sc, "random", 5)
            for t in np.linspace(0, 12, 40):
                D = d.at(t)
                assert np.all(np.linalg.norm(D, 2, axis=(1, 2)) <= 1 + 1e-12)
                if uclass == "unit_interval":
                    assert D.min() >= 0
            # symmetric per spring: both directions share one Delta
            groups = {}
            for e, edge in enumerate(sc.coupling):
                groups.setdefault(edge.group, []).append(d.at(1.0)[e])
            assert all(np.allclose(v[0], v[-1]) for v in groups.values())
        finally:
            sc.uncertainty["class"] = saved


def test_corollary1_single_design_point():
    # Corollary 1: one design point covering Gamma, no interpolation, no rate condition
    from pathlib import Path

    import yaml

    from lpv_core.scenario import scenario_from_dict

    d = yaml.safe_load((Path(__file__).resolve().parents[1]
                        / "lpv_core/lpv_core/scenarios/paper_example.yaml").read_text())
    d["gamma"] = [0.8, 1.0]
    d["rho"] = {"type": "cos", "amplitude": 0.1, "offset": 0.9}
    d["design"] = {"points": [0.9]}
    des = synthesize(scenario_from_dict(d, "corollary1"))
    cert = des.certificate
    assert des.corners == [] and cert["varrho"] == 0.0 and cert["guaranteed"]
    assert cert["bound"] == pytest.approx(cert["bound_thm1_at_rho0"], rel=1e-12)
    assert cert["upsilon_max_eig"] < 0
    assert np.allclose(des.K(1, 0.8), des.K(1, 1.0))

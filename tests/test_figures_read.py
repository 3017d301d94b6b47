"""Figures a control engineer reads at a glance (issue 33), checked as matplotlib objects.

Each figure function is run on the Agg canvas with ``_save`` wrapped, so the Figure it
drew is inspected (axes labels, titles, line counts, limits) and the file is still
written.
"""

from __future__ import annotations

import numpy as np
import pytest

from lpv_core import plots
from lpv_core.design import synthesize
from lpv_core.model import DeltaSchedule
from lpv_core.scenario import load_scenario


@pytest.fixture
def drawn(monkeypatch):
    """The figures drawn (and saved) while the test runs."""
    figs = []
    save = plots._save

    def keep(fig, path):
        figs.append(fig)
        fig.clear = lambda *a, **k: None  # kept for the test: _save releases it otherwise
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


@pytest.fixture(scope="module")
def design():
    return synthesize(load_scenario("small_ring"))


def test_gain_schedule_names_each_followers_entries(design, drawn, tmp_path):
    d = design
    grid, vals, _ = d.tables("interpolated")
    theta = {i: float(d.graphs.vartheta[i]) for i in range(1, d.scenario.N + 1)}
    out = tmp_path / "gain_schedule.png"
    plots.schedule_figure(grid, vals, d.points, d.corners, out, shape=(1, 2), followers=theta)
    assert out.stat().st_size > 0
    fig = drawn[-1]
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["$K_{i}$[1,1]", "$K_{i}$[1,2]"]
    distinct = len({round(v, 12) for v in theta.values()})
    for ax, entry in zip(axes, ("[1,1]", "[1,2]")):
        labels = [ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        curves = [lb for lb in labels if lb.endswith(entry)]
        assert len(curves) == distinct > 1  # one curve per distinct follower gain
        assert all(lb.startswith("$K_{") for lb in curves)
        # the window band: at the axis (at most 5 % of its height), behind the curves
        for patch in ax.patches:
            y0, y1 = patch.get_path().get_extents(patch.get_transform()).y0, \
                patch.get_path().get_extents(patch.get_transform()).y1
            box = ax.get_window_extent()
            assert (y1 - y0) <= 0.05 * box.height + 1
    assert "followers" in fig._suptitle.get_text()


@pytest.mark.parametrize("values, bound", [
    ([39.80 + 0.004 * k for k in range(10)], 290.7),  # far below the bound: annotated
    ([39.80 + 0.004 * k for k in range(10)], 39.9),   # near it: a line on the axis
    ([12.5] * 4, None),                               # equal values, no bound
])
def test_monte_carlo_axis_fits_the_draws(values, bound, drawn, tmp_path):
    plots.monte_carlo_figure(values, bound, tmp_path / "mc.png")
    ax = drawn[-1].axes[0]
    lo, hi = ax.get_xlim()
    assert lo <= min(values) and max(values) <= hi
    widths = [p.get_width() for p in ax.patches if p.get_height() > 0]
    assert widths and sum(widths) >= 0.2 * (hi - lo)  # the bars are visible
    assert ax.get_xlabel() == "cost J" and ax.get_ylabel() == "number of draws"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    if bound is None:
        assert not any("bound" in t for t in legend)
    elif bound > hi:  # far away: named with its value, not drawn off the axis
        assert any(f"{bound:.4g}" in t and "off scale" in t for t in legend)
        assert any(f"{bound:.4g}" in t.get_text() for t in ax.texts)
    else:
        assert lo <= bound <= hi and any(t.endswith(f"bound = {bound:.4g}") for t in legend)


def test_rho_and_delta_figure(design, drawn, tmp_path):
    sc = design.scenario
    delta = DeltaSchedule(sc)
    plots.rho_delta_figure(sc, tmp_path / "rho_delta.png", design_points=design.points)
    top, bottom = drawn[-1].axes
    assert top.get_ylabel() == r"$\rho(t)$" and bottom.get_xlabel() == "time t [s]"
    rho_line = top.get_lines()[0]
    assert np.allclose(rho_line.get_ydata(), sc.rho.value(rho_line.get_xdata()))
    assert len(top.get_lines()) == 1 + len(design.points)
    assert len(bottom.get_lines()) == delta.n_keys  # one per spring
    assert "random" in bottom.get_title() and "spring" in bottom.get_title()


def test_timing_figure_of_a_realtime_run(drawn, tmp_path):
    run = {"scenario": "small_ring", "period": 0.005, "late_controls": 7,
           "late_fraction": 0.0015,
           "windows": [{"t0": 0.0, "t1": 60.0, "late_controls": 3, "late_fraction": 0.001,
                        "latency_ms_p50": 0.4, "latency_ms_p99": 2.1},
                       {"t0": 60.0, "t1": 90.0, "late_controls": 4, "late_fraction": 0.002,
                        "latency_ms_p50": 0.5, "latency_ms_p99": 3.0}],
           "missed_per_agent": {"1": 2, "2": 0, "3": 5, "4": 0},
           "u_age_steps_max": {"1": 2, "2": 1, "3": 4, "4": 1}}
    assert plots.timing_figure(run, tmp_path / "timing.png") == str(tmp_path / "timing.png")
    lat, late, age = drawn[-1].axes
    assert lat.get_ylabel() == "latency [ms]" and len(lat.get_lines()) == 3  # p50 p99 h
    assert late.get_ylabel() == "late controls" and len(late.patches) == 4
    assert age.get_ylabel() == "u age max [steps]" and "max 4" in age.get_title()
    assert plots.timing_figure({"scenario": "x"}, tmp_path / "none.png") is None


def test_headway_is_delta_x_and_h_the_period(design, drawn, tmp_path):
    from lpv_core.simulate import simulate_sampled, tables_of

    res = simulate_sampled(design.scenario, *tables_of(design), horizon=0.5)
    plots._fig_relative_distances(res, tmp_path / "d.png", "")
    ax = drawn[-1].axes[0]
    assert r"\Delta x" in ax.get_ylabel() and "+ h" not in ax.get_ylabel()
    texts = [t.get_text() for t in drawn[-1].legends[0].get_texts()]
    assert any("headway" in t and r"\Delta x" in t for t in texts)


def test_simulate_draws_rho_and_delta_as_synth_does(drawn, monkeypatch, tmp_path):
    """`lpv simulate` writes rho_delta.png with the function `lpv synth` uses (no copy)."""
    from lpv_core.cli import main

    calls = []
    original = plots.rho_delta_figure

    def spy(sc, path, **kw):
        calls.append((sc.name, path.name, kw))
        return original(sc, path, **kw)

    monkeypatch.setattr(plots, "rho_delta_figure", spy)
    assert main(["synth", "small_ring", "--out", str(tmp_path / "s"), "-q"]) == 0
    assert main(["simulate", "--schedule", str(tmp_path / "s" / "schedule.json"),
                 "--out", str(tmp_path / "o"), "-q"]) == 0
    assert [c[:2] for c in calls] == [("small_ring", "rho_delta.png")] * 2
    assert calls[0][2] == calls[1][2]  # the same design points drawn
    assert (tmp_path / "o" / "rho_delta.png").is_file()
    import json

    sim = json.loads((tmp_path / "o" / "simulation.json").read_text())
    assert sim["figures"]["rho_delta"] == "rho_delta.png"
    top, bottom = next(f for f in reversed(drawn)
                       if f.axes[0].get_ylabel() == r"$\rho(t)$").axes
    assert bottom.get_xlabel() == "time t [s]" and len(bottom.get_lines()) > 0

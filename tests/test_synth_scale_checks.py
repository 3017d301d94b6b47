"""What ``lpv synth`` checks and writes at large N, computed a group of followers at a time.

The Lemma 1 grid check, the topology constants, the schedule's parsing and wire form and
the Delta(t) figure were rewritten so that their cost does not grow as a Python loop over
N followers (issue 30: ``lpv synth`` at N = 1000).  These tests hold each against its
node-by-node definition: the same floats, the same worst node, the same fields, and a
figure that stays readable with a thousand springs.  No clock is read.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from lpv_core import plots
from lpv_core.design import interpolation_check, synthesize
from lpv_core.errors import LPVError
from lpv_core.families import ring_chain
from lpv_core.gains import schedule_dict
from lpv_core.gaintable import GainTable, schedule_from_dict
from lpv_core.graphs import topology_constants
from lpv_core.lmi import pi_matrix
from lpv_core.model import DeltaSchedule
from lpv_core.scenario import scenario_from_dict
from lpv_core.wire import MODES, schedule_to_wire, schedule_to_wires


@pytest.fixture(scope="module")
def chain_design():
    """ring_chain with 12 followers: two block structures of Pi_i (pinned or not)."""
    return synthesize(scenario_from_dict(ring_chain(12), "ring_chain:12"))


def _grid_check_reference(d) -> dict:
    """interpolation_check as defined: every rho of its grid, every follower, one by one."""
    sc = d.scenario
    per = max(15, min(401, 40000 // max(sc.N, 1)))
    grid = set(np.linspace(sc.gamma[0], sc.gamma[1], per).tolist())
    grid.update(d.points)
    for lo, hi in d.corners:
        grid.update(np.linspace(lo, hi, 9).tolist())
    worst, where = -np.inf, (None, None)
    for r in sorted(grid):
        x, A = d.interp.x(r), sc.A(r)
        for i in range(1, sc.N + 1):
            e = float(np.linalg.eigvalsh(pi_matrix(d.lmi, i, x, A, 0.0, reduced=True)).max())
            if e > worst:
                worst, where = e, (r, i)
    return {"max_eig": worst, "worst": {"rho": where[0], "node": where[1]},
            "points": len(grid)}


def test_grid_check_is_the_node_by_node_one(chain_design):
    assert len(chain_design.lmi.groups()) == 2
    got = interpolation_check(chain_design)
    assert got == _grid_check_reference(chain_design)
    assert got["max_eig"] < 0


def test_grid_check_finds_a_violated_follower(chain_design):
    """One follower's LMI broken along the whole grid: the check names that follower."""
    d = copy.copy(chain_design)
    L = d.lmi.layout
    xs = [np.array(x, dtype=float) for x in d.interp.xs]
    for x in xs:
        x[L.c[7]] = -1.0  # unused by Upsilon_i: its check must not see it
        x[L.a0[12]] = -1.0  # follower 12 is coupled to the leader: -(1/nu_12,0) I -> +I
    d.interp = type(d.interp)(d.points, d.corners, xs)
    got = interpolation_check(d)
    assert got == _grid_check_reference(d)
    assert got["max_eig"] >= 1.0 and got["worst"]["node"] == 12


def _topology_dense(L: np.ndarray) -> tuple:
    """eq. (sigma.lambdahat) and zeta with Theta as a dense diagonal matrix."""
    vartheta = np.linalg.solve(L, np.ones(L.shape[0]))
    Ti = np.diag(1.0 / vartheta)
    M = Ti @ L + L.T @ Ti
    H = L.T @ Ti @ Ti @ L
    T = np.diag(vartheta)
    Z = T @ L @ L.T @ T
    return (vartheta, 0.5 * float(np.linalg.eigvalsh(0.5 * (M + M.T)).min()),
            float(np.linalg.eigvalsh(0.5 * (H + H.T)).max()),
            float(np.linalg.eigvalsh(0.5 * (Z + Z.T)).min()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_topology_constants_are_the_dense_products(seed):
    rng = np.random.default_rng(seed)
    N = 40
    A = np.zeros((N, N))
    for i in range(1, N):  # a spanning chain and random extra edges, every follower pinned
        A[i, i - 1] = 1.0
    A[rng.random((N, N)) < 0.05] = 1.0
    np.fill_diagonal(A, 0.0)
    L = np.diag(A.sum(axis=1)) - A + np.eye(N)
    got, want = topology_constants(L), _topology_dense(L)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1:] == want[1:] and got[1] > 0


def test_wire_forms_parsed_once_are_the_per_mode_ones(chain_design):
    raw = schedule_dict(chain_design)
    both = schedule_to_wires(raw)
    assert list(both) == list(MODES)
    for mode in MODES:  # NaN (no bound) compared as the text the digest is taken of
        assert json.dumps(both[mode], sort_keys=True) == \
            json.dumps(schedule_to_wire(raw, mode), sort_keys=True)
    with pytest.raises(LPVError, match="not one of"):
        schedule_to_wires(raw, ("interpolated", "bang-bang"))


@pytest.mark.parametrize("entry, kind", [(True, "a boolean"), ("1.5", "a string"),
                                         (None, "null")])
def test_a_table_entry_that_is_not_a_number_is_refused(chain_design, entry, kind):
    raw = schedule_dict(chain_design)
    raw["agents"][3]["switching"]["gains"][2] = entry
    with pytest.raises(LPVError, match=f"agents\\[3\\].switching.gains: expected a list of "
                                       f"numbers, got an entry that is {kind}"):
        schedule_from_dict(raw)


def test_gain_table_rows_are_the_table(chain_design):
    grid, values, _ = chain_design.tables("interpolated")
    tab = GainTable(grid, values, 1, 2)
    assert tab._g == [float(g) for g in grid]
    assert all(np.array_equal(r, v.reshape(1, 2)) for r, v in zip(tab._rows, values))
    assert tab._flat == [tuple(float(x) for x in v) for v in values]


def _bottom(drawn):
    return drawn[-1].axes[1]


@pytest.fixture
def drawn(monkeypatch):
    figs = []
    save = plots._save

    def keep(fig, path):
        figs.append(fig)
        fig.clear = lambda *a, **k: None
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def test_delta_figure_of_many_random_springs(drawn, tmp_path):
    """41 springs, each its own Delta(t): 12 drawn in the band of all, the title says so."""
    m = ring_chain(40)
    m["uncertainty"] = {"model": "random", "hold": 1.0, "seed": 3}
    sc = scenario_from_dict(m, "ring_chain:40")
    delta = DeltaSchedule(sc)
    plots.rho_delta_figure(sc, tmp_path / "rho_delta.png")
    ax = _bottom(drawn)
    assert delta.n_keys == 41 > plots.MAX_DELTA_CURVES
    assert len(ax.get_lines()) == plots.MAX_DELTA_CURVES
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() >= 0.0 and band.max() <= 1.0  # ||Delta|| <= 1 (eq. nb)
    assert "41 springs, 41 distinct curves, 12 drawn in the band of all" in ax.get_title()
    assert (tmp_path / "rho_delta.png").stat().st_size > 0


def test_delta_figure_draws_equal_springs_once(drawn, tmp_path):
    sc = scenario_from_dict(ring_chain(40), "ring_chain:40")  # nominal: Delta = I for all
    plots.rho_delta_figure(sc, tmp_path / "rho_delta.png")
    ax = _bottom(drawn)
    assert len(ax.get_lines()) == 1 and not ax.collections
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), 1.0)
    assert "41 springs, 1 distinct curve)" in ax.get_title()


def test_many_followers_are_one_collection_of_their_curves(tmp_path):
    """Beyond LINES_MAX_FOLLOWERS the curves are one LineCollection: the same colours and
    points (a staircase for a sampled run), above the grid, limits from finite values."""
    from matplotlib.collections import LineCollection

    from lpv_core import plot_style as ps

    N = ps.LINES_MAX_FOLLOWERS + 1
    t = np.linspace(0.0, 1.0, 7)
    Y = np.outer(t, np.arange(1.0, N + 1))
    Y[3, 5] = np.nan
    fig, axes = ps._new_figure(2)
    ps._plot_followers(axes[0, 0], t, Y)
    ps._plot_followers(axes[1, 0], t, Y, steps=True, ls="--")
    for ax in axes[:, 0]:
        assert not ax.get_lines() and len(ax.collections) == 1
        lc = ax.collections[0]
        assert isinstance(lc, LineCollection) and lc.get_zorder() == 2
        np.testing.assert_allclose(lc.get_colors(), np.array(ps._follower_colors(N)))
        lo, hi = ax.get_ylim()
        assert lo <= 0.0 and hi >= float(N)
    smooth, stairs = (ax.collections[0].get_segments() for ax in axes[:, 0])
    np.testing.assert_array_equal(smooth[4], np.column_stack([t, Y[:, 4]]))
    np.testing.assert_array_equal(stairs[4][:3], [[t[0], Y[0, 4]], [t[1], Y[0, 4]],
                                                  [t[1], Y[1, 4]]])
    assert len(stairs[4]) == 2 * len(t) - 1
    ps._agent_key(fig, axes[:, 0], N, leader=False)
    bar = fig.axes[-1]
    assert bar.get_ylabel() == "follower i" and bar.get_ylim() == (0.5, N + 0.5)
    ps._save(fig, tmp_path / "many.png")
    assert (tmp_path / "many.png").stat().st_size > 0

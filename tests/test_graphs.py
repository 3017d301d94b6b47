"""Graphs: partitions of Section 2.1, Assumption 1 and the constants of eq. (sigma.lambdahat)."""

from __future__ import annotations

import numpy as np
import pytest

from lpv_core.errors import GraphError, LPVError
from lpv_core.graphs import analyse_graphs, check_assumption1, topology_constants
from lpv_core.scenario import scenario_from_dict

PAPER_PINNED = [1, 8, 12, 15]


def _analyse(make_dict, N, comm_edges, pinned, coupling=None):
    return analyse_graphs(scenario_from_dict(
        make_dict(N=N, comm_edges=comm_edges, pinned=pinned, coupling=coupling), "g.yaml"))


def _chain(N):
    return [(k, k + 1) for k in range(1, N)]


# ----------------------------------------------------------------------------- Assumption 1


def test_chain_pinned_at_head_passes(make_dict):
    gd = _analyse(make_dict, 5, _chain(5), [1])
    assert np.all(gd.vartheta[1:] > 0)
    check_assumption1(5, _chain(5), [1])  # no exception


def test_chain_pinned_only_at_tail_fails_naming_a_node(make_dict):
    with pytest.raises(GraphError) as ei:
        _analyse(make_dict, 5, _chain(5), [5])
    msg = str(ei.value)
    assert isinstance(ei.value, LPVError)
    assert "\n" not in msg
    assert "Assumption 1" in msg
    assert "follower 1" in msg  # the tail reaches nobody; node 1 is not reached


def test_two_pinned_trees_fail_saying_why_and_joined_pass(make_dict):
    """docs/scenario.md's example: 1 -> 2 and 3 -> 4, both roots pinned, is two trees."""
    with pytest.raises(GraphError) as ei:
        check_assumption1(4, [(1, 2), (3, 4)], [1, 3])
    msg = str(ei.value)
    assert "pinned follower 3, reaches 2 of 4 followers, not follower 1" in msg
    assert "follower 1 is pinned itself" in msg and "several pinned trees" in msg
    check_assumption1(4, [(1, 2), (2, 3), (3, 4)], [1, 3])  # joined: one pinned root
    check_assumption1(4, [(1, 2), (2, 3), (1, 4)], [1])  # the passing example


def test_tree_with_unpinned_root_fails(make_dict):
    # 1 -> 2 -> 3 has a spanning tree, but its root 1 is not pinned
    with pytest.raises(GraphError, match="follower 1"):
        _analyse(make_dict, 3, _chain(3), [2])


def test_two_components_each_pinned_fail(make_dict):
    """The paper asks for ONE spanning tree rooted at a pinned node (Assumption 1).

    Two disjoint chains 1 -> 2 -> 3 and 4 -> 5 -> 6, pinned at 1 and at 4, contain no
    spanning tree, so the check rejects them -- although L0^c + G is then nonsingular with
    vartheta > 0 and sigma > 0: Assumption 1 as stated is stricter than what the
    constants need, and the library follows the paper.
    """
    edges = [(1, 2), (2, 3), (4, 5), (5, 6)]
    with pytest.raises(GraphError) as ei:
        _analyse(make_dict, 6, edges, [1, 4])
    assert "Assumption 1" in str(ei.value)
    assert any(f"follower {k}" in str(ei.value) for k in range(1, 7))
    # the constants themselves exist for this graph
    L = np.zeros((6, 6))
    for j, i in edges:
        L[i - 1, i - 1] += 1
        L[i - 1, j - 1] -= 1
    L[0, 0] += 1
    L[3, 3] += 1
    vt, sigma, _, _ = topology_constants(L)
    assert np.all(vt > 0) and sigma > 0


def test_root_need_not_be_node_one(make_dict):
    # 3 -> 1, 3 -> 2, 2 -> 4: spanning tree rooted at the pinned node 3
    gd = _analyse(make_dict, 4, [(3, 1), (3, 2), (2, 4)], [3])
    assert np.all(gd.vartheta[1:] > 0)


def test_cycle_pinned_anywhere_passes(make_dict):
    ring = _chain(5) + [(5, 1)]
    for r in range(1, 6):
        gd = _analyse(make_dict, 5, ring, [r])
        assert np.all(gd.vartheta[1:] > 0) and gd.sigma > 0


# ----------------------------------------------------------------------------- constants


def _random_rooted_graph(rng, N):
    """A random directed graph on 1..N containing a spanning tree rooted at a pinned node."""
    order = rng.permutation(np.arange(1, N + 1))
    edges = set()
    for k in range(1, N):  # random tree: each node hangs below an earlier one
        edges.add((int(order[rng.integers(0, k)]), int(order[k])))
    for _ in range(N):  # extra random edges
        j, i = rng.choice(np.arange(1, N + 1), 2, replace=False)
        edges.add((int(j), int(i)))
    extra = [int(v) for v in rng.choice(order[1:], rng.integers(0, N // 2 + 1), replace=False)]
    return sorted(edges), sorted({int(order[0])} | set(extra))


@pytest.mark.parametrize("seed", range(6))
def test_sigma_lambda_hat_match_definitions(make_dict, topo_ref, seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(3, 9))
    edges, pinned = _random_rooted_graph(rng, N)
    check_assumption1(N, edges, pinned)  # rooted at a pinned node by construction
    L_ref, vt_ref, sigma_ref, lam_ref = topo_ref(N, edges, pinned)
    assert np.all(vt_ref > 0)  # (L0c + G)^-1 1 > 0 does hold under Assumption 1
    if sigma_ref <= 0:
        # the paper's claim that sigma > 0 under Assumption 1 fails for this graph (see
        # test_star_graph_sigma_not_positive); the library must refuse, not go on
        with pytest.raises(GraphError, match="sigma"):
            _analyse(make_dict, N, edges, pinned)
        return
    gd = _analyse(make_dict, N, edges, pinned)

    G = np.diag(gd.g[1:])
    np.testing.assert_array_equal(gd.L0c + G, L_ref)
    np.testing.assert_array_equal(gd.L0c.sum(axis=1), np.zeros(N))  # Laplacian rows sum to 0
    assert gd.g[0] == 0 and set(np.flatnonzero(gd.g)) == set(pinned)
    for j, i in edges:
        assert j in gd.S_c[i]

    vt = gd.vartheta[1:]
    assert np.all(vt > 0)
    np.testing.assert_allclose(L_ref @ vt, np.ones(N), rtol=1e-12)
    np.testing.assert_allclose(vt, vt_ref, rtol=1e-12)
    assert gd.sigma > 0
    assert gd.sigma == pytest.approx(sigma_ref, rel=1e-10)
    assert gd.lambda_hat == pytest.approx(lam_ref, rel=1e-10)

    # sigma is the best constant of y' Theta^-1 L y >= sigma |y|^2 (used in eq. one trick1)
    Ti = np.diag(1.0 / vt)
    ys = rng.standard_normal((200, N))
    quad = np.einsum("ki,ij,kj->k", ys, Ti @ L_ref, ys)
    assert np.all(quad >= (gd.sigma - 1e-12) * np.sum(ys ** 2, axis=1))
    w, V = np.linalg.eigh(Ti @ L_ref + L_ref.T @ Ti)
    y = V[:, 0]
    assert y @ Ti @ L_ref @ y == pytest.approx(gd.sigma, rel=1e-9)
    # lambda_hat bounds |Theta^-1 L y|^2 <= lambda_hat |y|^2 (used in the cost bound)
    assert np.all(np.sum((ys @ (Ti @ L_ref).T) ** 2, axis=1)
                  <= (gd.lambda_hat + 1e-12) * np.sum(ys ** 2, axis=1))


def _star(N):
    return [(1, k) for k in range(2, N + 1)]


def test_star_graph_sigma_not_positive(make_dict, topo_ref):
    """Assumption 1 holds for the star 1 -> k (k = 2..N) pinned at 1, yet sigma <= 0 for N >= 9.

    The paper (Section 2.2, citing Zhang2012) asserts Theta^-1 (L0c + G) + (L0c + G)' Theta^-1
    > 0 under Assumption 1; here vartheta = (1, 2, ..., 2), and that matrix is
    [[2, -1/2 1'], [-1/2 1, I]] with lambda_min = (3 - sqrt(N))/2, i.e. sigma =
    (3 - sqrt(N))/4.  Theorem 1 needs sigma > 0, so the library must refuse such a graph.
    """
    for N in (4, 8):
        gd = _analyse(make_dict, N, _star(N), [1])
        assert gd.sigma > 0
        assert gd.sigma == pytest.approx(topo_ref(N, _star(N), [1])[2], rel=1e-10)
        assert gd.sigma == pytest.approx((3 - np.sqrt(N)) / 4, rel=1e-10)
    N = 10
    check_assumption1(N, _star(N), [1])  # Assumption 1 is satisfied
    _, vt, sigma_ref, _ = topo_ref(N, _star(N), [1])
    np.testing.assert_allclose(vt, [1.0] + [2.0] * (N - 1), rtol=1e-12)
    assert sigma_ref == pytest.approx((3 - np.sqrt(N)) / 4, rel=1e-10) and sigma_ref < 0
    with pytest.raises(GraphError, match="sigma"):
        _analyse(make_dict, N, _star(N), [1])


def test_star_graph_error_does_not_blame_assumption1(make_dict):
    with pytest.raises(GraphError) as ei:
        _analyse(make_dict, 10, _star(10), [1])
    assert "Assumption 1 must be violated" not in str(ei.value)


def test_coupling_partition(make_dict):
    C = [[1.0, 0.0]]
    coupling = [{"from": 0, "to": 1, "C": C}, {"from": 2, "to": 0, "C": C},
                {"from": 1, "to": 2, "C": C}, {"from": 3, "to": 2, "C": [[0.0, 1.0]]},
                {"from": 2, "to": 3, "C": C}]
    gd = _analyse(make_dict, 3, _chain(3), [1], coupling)
    assert list(gd.d) == [0, 1, 0, 0]
    assert list(gd.dbar) == [0, 0, 1, 0]
    assert gd.S_phi[2] == [1, 3] and gd.S_phi[1] == [] and gd.S_phi[3] == [2]
    assert gd.out_phi[1] == [2] and gd.out_phi[2] == [3] and gd.out_phi[3] == [2]
    np.testing.assert_array_equal(gd.C[(2, 3)], [[0.0, 1.0]])  # C_ij of edge (j, i) = 3 -> 2
    assert [gd.case(i) for i in (1, 2, 3)] == [3, 2, 4]


# ----------------------------------------------------------------------------- the paper graph


def test_paper_graph(paper_scenario, topo_ref):
    sc = paper_scenario
    gd = analyse_graphs(sc)
    N = sc.N
    L_ref, _, sigma_ref, lam_ref = topo_ref(N, sc.comm_edges, PAPER_PINNED)
    vt = gd.vartheta[1:]
    np.testing.assert_allclose(L_ref @ vt, np.ones(N), rtol=1e-12)
    assert np.all(vt > 0)
    # on the chain, row i of (L + G) vartheta = 1 reads
    # (1 + g_i) vartheta_i - vartheta_{i-1} = 1  (vartheta_0 := 0)
    expected, prev = [], 0.0
    for i in range(1, N + 1):
        g = 1.0 if i in PAPER_PINNED else 0.0
        has_pred = i > 1
        prev = (1.0 + (prev if has_pred else 0.0)) / ((1.0 if has_pred else 0.0) + g)
        expected.append(prev)
    np.testing.assert_allclose(vt, expected, rtol=1e-12)
    assert gd.sigma == pytest.approx(sigma_ref, rel=1e-10) and gd.sigma > 0
    assert gd.lambda_hat == pytest.approx(lam_ref, rel=1e-10)
    # ring coupling: only nodes 1 and 20 touch the leader, both ways (Cases 1 and 4 only)
    assert [i for i in range(1, N + 1) if gd.d[i]] == [1, N]
    assert [i for i in range(1, N + 1) if gd.dbar[i]] == [1, N]
    assert {gd.case(i) for i in range(1, N + 1)} == {1, 4}
    for i in range(1, N + 1):
        nb = [j for j in (i - 1, i + 1) if 1 <= j <= N]
        assert gd.S_phi[i] == nb and gd.out_phi[i] == nb

"""Theorem 1: Pi_i in all four cases against the Riccati inequality (ARI), and the solver.

The reference ARI below is written from eq. (ARI) of the paper directly in terms of the
scenario's coupling edges, independently of ``GraphData``'s neighbour lists and of
``lmi.ari_matrix``; the Schur complement of every Pi_i (errata 1: all cases) must equal it.
"""

from __future__ import annotations

import numpy as np
import pytest

from lpv_core.errors import InfeasibleError
from lpv_core.graphs import analyse_graphs
from lpv_core.lmi import (
    LMIData,
    affine_all,
    affine_coefficients,
    ari_matrix,
    ari_stack,
    pi_matrices,
    pi_matrix,
    pi_max_eigs,
    schur_complement,
)
from lpv_core.scenario import scenario_from_dict
from lpv_core.solver import solve_point, verify_point

RHO_EVAL = 0.4
BETA = 0.7
PAPER_RHO = 1.0
PAPER_BETA = 0.3111


# ----------------------------------------------------------------------------- helpers


def _random_scenario_dict(seed: int, N: int, n: int) -> dict:
    """N followers, state dimension n, p = m = 1, random A(rho), B1, B2, Q, R, C_ij.

    One node gets each of (d_i, dbar_i) = (1, 1), (0, 1), (1, 0); the others have no
    leader edge, and random follower-follower coupling edges (C_ij with 1 or 2 rows).
    """
    rng = np.random.default_rng(seed)
    nodes = [int(v) for v in rng.permutation(np.arange(1, N + 1))]
    both, only_to_leader, only_from_leader = nodes[:3]

    def C() -> list:
        return rng.standard_normal((int(rng.integers(1, 3)), n)).tolist()

    edges = [(0, both), (both, 0), (only_to_leader, 0), (0, only_from_leader)]
    for j in range(1, N + 1):
        for i in range(1, N + 1):
            if i != j and rng.random() < 0.35:
                edges.append((j, i))
    coupling = [{"from": j, "to": i, "C": C()} for j, i in edges]
    G = rng.standard_normal((n, n))
    return {
        "name": f"random_{seed}",
        "followers": N,
        "model": {"A": [rng.standard_normal((n, n)).tolist(),
                        rng.standard_normal((n, n)).tolist()],
                  "B1": rng.standard_normal((n, 1)).tolist(),
                  "B2": rng.standard_normal((n, 1)).tolist()},
        "coupling": {"edges": coupling},
        "communication": {"edges": [[k, k + 1] for k in range(1, N)], "pinned": [1, N]},
        "gamma": [-1.0, 1.0],
        "cost": {"Q": (G @ G.T + 0.5 * np.eye(n)).tolist(),
                 "R": [[float(rng.uniform(0.5, 2.0))]]},
        "initial_states": rng.standard_normal((N + 1, n)).tolist(),
    }


def _random_x(data: LMIData, rng: np.random.Generator) -> np.ndarray:
    """Y = Y' > 0 and positive reciprocals of all multipliers."""
    L = data.layout
    n = L.n
    G = rng.standard_normal((n, n))
    Y = G @ G.T / n + 0.5 * np.eye(n)
    x = rng.uniform(0.2, 3.0, L.size)
    x[: L.nY] = Y[np.triu_indices(n)]
    return x


def _edges(sc) -> dict:
    """{(j, i): C_ij} for every coupling edge (j, i) (node i influenced by node j)."""
    return {(e.src, e.dst): e.C for e in sc.coupling}


def paper_ari(sc, data: LMIData, sigma: float, lambda_hat: float, i: int, x: np.ndarray,
              A: np.ndarray, beta: float, reduced: bool = False) -> np.ndarray:
    """Left side of eq. (ARI) (eq. riccati inequality with variation1 when ``reduced``).

    Multipliers: nu_ij = 1/x[a(i,j)], mu_ij = 1/x[b(i,j)], pi_i = 1/x[c(i)],
    nu_i0 = 1/x[a0(i)], mu_0i = 1/x[b0(i)] (errata 2: the reciprocals are the variables).
    """
    L = data.layout
    E = _edges(sc)
    N, n = sc.N, sc.n
    Y = L.Y(x)
    BB = sc.B2 @ sc.B2.T
    Qbar = sigma ** 2 / lambda_hat * sc.Q
    S_i = [j for (j, k) in E if k == i and j != 0]          # S^phi_i
    out_i = [r for (k, r) in E if k == i and r != 0]        # j with i in S^phi_j
    dbar_nodes = [k for (k, r) in E if r == 0]              # k with dbar_k = 1
    nu = {j: 1.0 / x[L.a[(i, j)]] for j in S_i}
    mu = {j: 1.0 / x[L.b[(i, j)]] for j in S_i}
    mu_ji = {r: 1.0 / x[L.b[(r, i)]] for r in out_i}
    mu0 = {k: 1.0 / x[L.b0[k]] for k in dbar_nodes}
    pi_i = 1.0 / x[L.c[i]]

    out = A @ Y + Y @ A.T - sc.B1 @ np.linalg.inv(sc.R) @ sc.B1.T
    out += (sum(1 / nu[j] + 1 / mu[j] for j in S_i) + sum(1 / mu0[k] for k in dbar_nodes)) * BB
    inner = Qbar.copy()
    for j in S_i:
        inner += nu[j] * E[(j, i)].T @ E[(j, i)]            # nu_ij C_ij' C_ij
    for r in out_i:
        inner += mu_ji[r] * E[(i, r)].T @ E[(i, r)]         # mu_ji C_ji' C_ji, edge (i, j)
    if not reduced:
        out += beta ** 2 / pi_i * np.eye(n)
        inner += pi_i * np.eye(n)
    out += Y @ inner @ Y
    if (0, i) in E:                                         # d_i = 1
        nu0 = 1.0 / x[L.a0[i]]
        Ci0 = E[(0, i)]
        out += BB / nu0 + nu0 * Y @ Ci0.T @ Ci0 @ Y
    if (i, 0) in E:                                         # dbar_i = 1
        C0i = E[(i, 0)]
        out += N * mu0[i] * Y @ C0i.T @ C0i @ Y
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


CASES = [(0, 5, 2), (1, 6, 3), (2, 6, 2), (3, 5, 3)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"seed{c[0]}-N{c[1]}-n{c[2]}")
def random_problem(request):
    seed, N, n = request.param
    sc = scenario_from_dict(_random_scenario_dict(seed, N, n), f"random_{seed}.yaml")
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    return sc, gd, data, np.random.default_rng(100 + seed)


# ----------------------------------------------------------------------------- all four cases


def test_all_four_cases_occur(random_problem, topo_ref):
    sc, gd, data, _ = random_problem
    E = _edges(sc)
    cases = {}
    for i in range(1, sc.N + 1):
        d, dbar = int((0, i) in E), int((i, 0) in E)
        assert (gd.d[i], gd.dbar[i]) == (d, dbar)
        cases[(d, dbar)] = gd.case(i)
    assert cases == {(1, 1): 1, (0, 1): 2, (1, 0): 3, (0, 0): 4}
    _, _, sigma, lambda_hat = topo_ref(sc.N, sc.comm_edges, sc.pinned)
    np.testing.assert_allclose(data.Qbar, sigma ** 2 / lambda_hat * sc.Q, rtol=1e-12)


@pytest.mark.parametrize("reduced", [False, True], ids=["Pi", "Upsilon"])
def test_schur_complement_equals_ari(random_problem, topo_ref, reduced):
    sc, _, data, rng = random_problem
    _, _, sigma, lambda_hat = topo_ref(sc.N, sc.comm_edges, sc.pinned)
    A = sc.A(RHO_EVAL)
    n = sc.n
    seen = set()
    for _ in range(3):
        x = _random_x(data, rng)
        for i in range(1, sc.N + 1):
            M = pi_matrix(data, i, x, A, BETA, reduced=reduced)
            S = schur_complement(M, n)
            ref = paper_ari(sc, data, sigma, lambda_hat, i, x, A, BETA, reduced=reduced)
            lib = ari_matrix(data, i, x, A, BETA, reduced=reduced)
            assert _rel(S, ref) < 1e-9, (i, data.gd.case(i))
            assert _rel(lib, ref) < 1e-9, (i, data.gd.case(i))
            # Pi_i < 0  <=>  (D > 0 and) Schur < 0 : the verdicts agree
            assert (np.linalg.eigvalsh(M).max() < 0) == (np.linalg.eigvalsh(ref).max() < 0)
            seen.add(data.gd.case(i))
    assert seen == {1, 2, 3, 4}


def test_beta_enters_only_pi(random_problem):
    sc, _, data, rng = random_problem
    x = _random_x(data, rng)
    A = sc.A(RHO_EVAL)
    for i in range(1, sc.N + 1):
        U1 = pi_matrix(data, i, x, A, 0.1, reduced=True)
        U2 = pi_matrix(data, i, x, A, 5.0, reduced=True)
        np.testing.assert_array_equal(U1, U2)
        P1 = pi_matrix(data, i, x, A, 0.1)
        P2 = pi_matrix(data, i, x, A, 5.0)
        n = sc.n
        c = x[data.layout.c[i]]
        np.testing.assert_allclose(P2[:n, :n] - P1[:n, :n], c * (25.0 - 0.01) * np.eye(n),
                                   rtol=1e-12, atol=1e-12)


def test_pi_symmetric(random_problem):
    sc, _, data, rng = random_problem
    x = _random_x(data, rng)
    A = sc.A(RHO_EVAL)
    for reduced in (False, True):
        for i in range(1, sc.N + 1):
            M = pi_matrix(data, i, x, A, BETA, reduced=reduced)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-13 * np.abs(M).max())


def test_pi_affine_in_x(random_problem):
    sc, _, data, rng = random_problem
    A = sc.A(RHO_EVAL)
    x1, x2 = _random_x(data, rng), _random_x(data, rng)
    x0 = np.zeros(data.layout.size)
    for reduced in (False, True):
        for i in range(1, sc.N + 1):
            def P(x, i=i, reduced=reduced):
                return pi_matrix(data, i, x, A, BETA, reduced=reduced)
            P0 = P(x0)
            lhs = P(x1 + x2) - P0
            rhs = (P(x1) - P0) + (P(x2) - P0)
            np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * np.abs(rhs).max())
            np.testing.assert_allclose(P(2.5 * x1) - P0, 2.5 * (P(x1) - P0), rtol=1e-12,
                                       atol=1e-12 * np.abs(lhs).max())


def test_block_sizes_and_structure(random_problem):
    sc, gd, data, rng = random_problem
    E = _edges(sc)
    n, N = sc.n, sc.N
    L = data.layout
    x = _random_x(data, rng)
    A = sc.A(RHO_EVAL)
    for reduced in (False, True):
        for i in range(1, N + 1):
            ins = [j for (j, k) in E if k == i and j != 0]
            outs = [r for (k, r) in E if k == i and r != 0]
            expected = [n, n, sum(E[(j, i)].shape[0] for j in ins),
                        sum(E[(i, r)].shape[0] for r in outs)]
            # expected diagonal of each block after Z_i: -I, -Phi_i, -Omega_i, -Lambda_i, ...
            diag = [np.ones(n),
                    np.concatenate([[x[L.a[(i, j)]]] * E[(j, i)].shape[0] for j in ins]
                                   or [np.zeros(0)]),
                    np.concatenate([[x[L.b[(r, i)]]] * E[(i, r)].shape[0] for r in outs]
                                   or [np.zeros(0)])]
            if not reduced:
                expected.append(n)
                diag.append(np.full(n, x[L.c[i]]))
            if (0, i) in E:
                expected.append(E[(0, i)].shape[0])
                diag.append(np.full(E[(0, i)].shape[0], x[L.a0[i]]))
            if (i, 0) in E:
                expected.append(E[(i, 0)].shape[0])
                diag.append(np.full(E[(i, 0)].shape[0], x[L.b0[i]] / N))
            assert data.block_sizes(i, reduced=reduced) == expected
            M = pi_matrix(data, i, x, A, BETA, reduced=reduced)
            assert M.shape == (sum(expected), sum(expected))
            # the lower-right part is -diag(...) in exactly this block order
            lower = M[n:, n:]
            np.testing.assert_array_equal(lower, np.diag(np.diag(lower)))
            np.testing.assert_allclose(-np.diag(lower), np.concatenate(diag), rtol=1e-15)


# ----------------------------------------------------------------------------- the paper example


@pytest.fixture(scope="module")
def paper_problem(paper_scenario):
    sc = paper_scenario
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    e0 = sc.x0[0][None, :] - sc.x0[1:]
    W = e0.T @ e0
    return sc, gd, data, W


@pytest.fixture(scope="module")
def paper_solutions(paper_problem):
    sc, gd, data, W = paper_problem
    return {be: solve_point(data, sc.A(PAPER_RHO), PAPER_BETA, PAPER_RHO, W, gd.lambda_hat,
                            gd.sigma, backend=be)
            for be in ("clarabel", "cvxpy")}


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_paper_point_certificate(paper_problem, paper_solutions, topo_ref, backend):
    sc, gd, data, _ = paper_problem
    sol = paper_solutions[backend]
    assert sol.status == "optimal"
    assert sol.max_eig_pi < 0
    assert sol.max_eig_pi < -0.5e-6  # the margin Pi_i <= -1e-6 I is kept
    assert sol.max_eig_ari < 0
    assert sol.schur_mismatch < 1e-8
    # independent re-verification of the returned point
    L = data.layout
    np.testing.assert_array_equal(sol.Y, L.Y(sol.x))
    assert np.linalg.eigvalsh(sol.Y).min() > 0
    assert np.all(sol.x[L.nY:] > 0)  # every 1/nu, 1/mu, 1/pi is a positive multiplier
    _, _, sigma, lambda_hat = topo_ref(sc.N, sc.comm_edges, sc.pinned)
    A = sc.A(PAPER_RHO)
    eigs = [np.linalg.eigvalsh(pi_matrix(data, i, sol.x, A, PAPER_BETA)).max()
            for i in range(1, sc.N + 1)]
    assert max(eigs) == pytest.approx(sol.max_eig_pi, rel=1e-9)
    for i in range(1, sc.N + 1):
        ref = paper_ari(sc, data, sigma, lambda_hat, i, sol.x, A, PAPER_BETA)
        assert np.linalg.eigvalsh(ref).max() < 0


def test_paper_bound_backends_agree_and_match_theorem1(paper_problem, paper_solutions, topo_ref):
    sc, _, _, _ = paper_problem
    b1, b2 = paper_solutions["clarabel"].bound_thm1, paper_solutions["cvxpy"].bound_thm1
    assert b1 == pytest.approx(b2, rel=1e-4)
    _, _, sigma, lambda_hat = topo_ref(sc.N, sc.comm_edges, sc.pinned)
    for sol in paper_solutions.values():
        Yinv = np.linalg.inv(sol.Y)
        total = sum((sc.x0[0] - sc.x0[i]) @ Yinv @ (sc.x0[0] - sc.x0[i])
                    for i in range(1, sc.N + 1))
        assert sol.bound_thm1 == pytest.approx(lambda_hat / sigma ** 2 * total, rel=1e-9)


def test_paper_scaled_Y_violates_pi(paper_problem, paper_solutions):
    sc, _, data, _ = paper_problem
    sol = paper_solutions["clarabel"]
    L = data.layout
    A = sc.A(PAPER_RHO)
    x = sol.x.copy()
    x[: L.nY] *= 3.0  # Y -> 3 Y, multipliers kept
    eigs = [np.linalg.eigvalsh(pi_matrix(data, i, x, A, PAPER_BETA)).max()
            for i in range(1, sc.N + 1)]
    worst = int(np.argmax(eigs)) + 1
    assert eigs[worst - 1] > 0
    ari = ari_matrix(data, worst, x, A, PAPER_BETA)
    assert np.linalg.eigvalsh(ari).max() > 0  # the Riccati form flips with it


def test_paper_large_beta_infeasible(paper_problem):
    sc, gd, data, W = paper_problem
    with pytest.raises(InfeasibleError) as ei:
        solve_point(data, sc.A(PAPER_RHO), 5.0, PAPER_RHO, W, gd.lambda_hat, gd.sigma)
    exc = ei.value
    msg = str(exc)
    assert "\n" not in msg
    assert "rho" in msg and "node" in msg
    assert exc.rho == PAPER_RHO
    assert exc.node in range(1, sc.N + 1)
    assert f"node {exc.node}" in msg
    # the diagnosed largest feasible beta is consistent: half of it solves, twice fails
    assert exc.beta_feasible is not None and PAPER_BETA < exc.beta_feasible < 5.0
    ok = solve_point(data, sc.A(PAPER_RHO), 0.5 * exc.beta_feasible, PAPER_RHO, W,
                     gd.lambda_hat, gd.sigma)
    assert ok.max_eig_pi < 0 and ok.max_eig_ari < 0
    with pytest.raises(InfeasibleError):
        solve_point(data, sc.A(PAPER_RHO), 2.0 * exc.beta_feasible, PAPER_RHO, W,
                    gd.lambda_hat, gd.sigma, diagnose=False)


def test_paper_large_beta_infeasible_cvxpy(paper_problem):
    sc, gd, data, W = paper_problem
    with pytest.raises(InfeasibleError):
        solve_point(data, sc.A(PAPER_RHO), 5.0, PAPER_RHO, W, gd.lambda_hat, gd.sigma,
                    backend="cvxpy", diagnose=False)


# ----------------------------------------------------------------------------- batched checks


def _same_floats(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit, signs of zeros included."""
    return a.shape == b.shape and bool(np.array_equal(a, b)) and \
        bool(np.array_equal(np.signbit(a), np.signbit(b)))


@pytest.mark.parametrize("reduced", [False, True], ids=["Pi", "Upsilon"])
def test_batched_pi_and_ari_are_the_single_follower_ones(random_problem, reduced):
    """Every follower appears in exactly one group, with Pi_i and the ARI of pi_matrix."""
    sc, _, data, rng = random_problem
    A = sc.A(RHO_EVAL)
    x = _random_x(data, rng)
    seen = []
    for g, M in pi_matrices(data, x, A, BETA, reduced):
        ari = ari_stack(data, g, x, A, BETA, reduced)
        for r, i in enumerate(g.nodes.tolist()):
            seen.append(i)
            assert _same_floats(M[r], pi_matrix(data, i, x, A, BETA, reduced))
            assert _same_floats(ari[r], ari_matrix(data, i, x, A, BETA, reduced))
            assert _same_floats(schur_complement(M, sc.n)[r],
                                schur_complement(M[r], sc.n))
    assert sorted(seen) == list(range(1, sc.N + 1))
    eigs = [np.linalg.eigvalsh(pi_matrix(data, i, x, A, BETA, reduced)).max()
            for i in range(1, sc.N + 1)]
    np.testing.assert_array_equal(pi_max_eigs(data, x, A, BETA, reduced), eigs)


@pytest.mark.parametrize("reduced", [False, True], ids=["Pi", "Upsilon"])
def test_affine_all_is_affine_coefficients(random_problem, reduced):
    sc, _, data, _ = random_problem
    A = sc.A(RHO_EVAL)
    every = affine_all(data, A, BETA, reduced)
    assert sorted(every) == list(range(1, sc.N + 1))
    for i in range(1, sc.N + 1):
        M0, idx, coeffs = affine_coefficients(data, i, A, BETA, reduced)
        b0, bidx, bcoeffs = every[i]
        assert bidx == idx and len(bcoeffs) == len(coeffs)
        assert _same_floats(b0, M0)
        assert all(_same_floats(p, q) for p, q in zip(bcoeffs, coeffs))


def _verify_reference(data, x, A, beta):
    """verify_point written node by node (its definition before batching)."""
    n = data.layout.n
    worst, node, worst_ari, gap = -np.inf, 0, -np.inf, 0.0
    for i in range(1, data.gd.N + 1):
        M = pi_matrix(data, i, x, A, beta)
        e = float(np.linalg.eigvalsh(M).max())
        if e > worst:
            worst, node = e, i
        if np.all(-np.diag(M)[n:] > 0):
            ari = ari_matrix(data, i, x, A, beta)
            worst_ari = max(worst_ari, float(np.linalg.eigvalsh(ari).max()))
            S = schur_complement(M, n)
            gap = max(gap, float(np.linalg.norm(S - ari, 2) / max(1.0, np.linalg.norm(ari, 2))))
        else:
            worst_ari = np.inf
    return worst, node, worst_ari, gap


def test_verify_point_checks_every_follower(random_problem):
    """The batched check names the same worst node and values as the node-by-node one.

    A point made to violate one follower's LMI only (its 1/pi_i negative) is refused at
    that follower, whatever its group.
    """
    sc, _, data, rng = random_problem
    A = sc.A(RHO_EVAL)
    L = data.layout
    x = _random_x(data, rng)
    assert verify_point(data, x, A, BETA) == _verify_reference(data, x, A, BETA)
    for i in (1, sc.N):
        bad = x.copy()
        bad[L.c[i]] = -1.0  # -Lambda_i = +I on Pi_i's diagonal: lambda_max >= 1
        worst, node, ari, _ = verify_point(data, bad, A, BETA)
        assert (worst, node, ari) == _verify_reference(data, bad, A, BETA)[:3]
        assert worst >= 1.0 and ari == np.inf

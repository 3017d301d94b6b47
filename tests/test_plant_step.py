"""The plant's step (CoupledPlant.step): RK4 on the linear form against two references.

The step shared by the plant node and the sampled reference integrates eq. (all agents
dymamic) with u held, as x' = M(t) x + b on the flattened state (precomputed operators).
It is checked against a stage-by-stage RK4 written from :meth:`CoupledPlant.rhs` and the
integrand of eq. (cost function) (the same method, so equal to rounding), and against
the continuous-time solution (scipy's solve_ivp at tight tolerances).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import load_scenario


def _rk4_stagewise(plant: CoupledPlant, t: float, X: np.ndarray, U: np.ndarray,
                   h: float) -> tuple[np.ndarray, float]:
    """Classical RK4 of rhs() with the e'Qe integrand at each stage (no Delta jump inside)."""
    Q, R = plant.sc.Q, plant.sc.R

    def f(tt, XX):
        E = XX[0][None, :] - XX[1:]
        return plant.rhs(tt, XX, U), float(np.einsum("in,nm,im->", E, Q, E))

    k1, c1 = f(t, X)
    k2, c2 = f(t + h / 2, X + h / 2 * k1)
    k3, c3 = f(t + h / 2, X + h / 2 * k2)
    k4, c4 = f(t + h, X + h * k3)
    uRu = float(np.einsum("ip,pq,iq->", U[1:], R, U[1:]))
    return (X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
            h / 6 * (c1 + 2 * c2 + 2 * c3 + c4) + uRu * h)


def _inputs(sc, steps: int, seed: int = 0) -> np.ndarray:
    U = np.random.default_rng(seed).normal(size=(steps, sc.N + 1, sc.p))
    U[:, 0] = 0.0
    return U


@pytest.mark.parametrize("model", ["nominal", "constant"])
def test_step_equals_the_stagewise_rk4(model):
    sc = load_scenario("paper_example")
    plant = CoupledPlant(sc, DeltaSchedule.for_run(sc, model))
    h, steps = 0.005, 400
    X = Xr = np.array(sc.x0, dtype=float)
    J = Jr = 0.0
    for k, U in enumerate(_inputs(sc, steps)):
        X, dJ = plant.step(k * h, X, U, h)
        Xr, dJr = _rk4_stagewise(plant, k * h, Xr, U, h)
        J, Jr = J + dJ, Jr + dJr
    scale = np.abs(Xr).max()
    assert np.abs(X - Xr).max() <= 1e-12 * scale
    assert abs(J - Jr) <= 1e-12 * abs(Jr)
    assert np.isfinite(J) and J > 0


@pytest.mark.parametrize("model", ["nominal", "random"])
def test_step_follows_the_continuous_solution(model):
    """Held inputs, rho(t) and Delta(t) jumps inside steps: RK4's O(h^4) agreement."""
    sc = load_scenario("paper_example")
    delta = DeltaSchedule(sc, model=model, seed=5, overrides={"hold": 0.0123})
    plant = CoupledPlant(sc, delta)
    h, steps = 0.005, 200
    N1, n = sc.N + 1, sc.n
    X = np.array(sc.x0, dtype=float)
    z = np.concatenate([X.ravel(), [0.0]])
    J = 0.0
    for k, U in enumerate(_inputs(sc, steps, seed=1)):
        t = k * h
        X, dJ = plant.step(t, X, U, h)
        J += dJ

        # integrate piece by piece of Delta(t), as the step does
        cuts = [t, *delta.breakpoints(t, t + h), t + h]
        for a, b in zip(cuts[:-1], cuts[1:]):
            mid = (a + b) / 2
            G = plant.coupling_matrix(mid)

            def g(tt, zz, G=G, U=U):
                XX = zz[:-1].reshape(N1, n)
                A = sc.A(float(sc.rho.value(tt)))
                BU = U @ sc.B1.T
                BU[0] = 0.0
                dX = XX @ A.T + BU + (G @ XX.ravel()).reshape(XX.shape)
                return np.concatenate([dX.ravel(), [plant.running_cost(XX, U)]])

            z = solve_ivp(g, (a, b), z, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]
    Xc, Jc = z[:-1].reshape(N1, n), z[-1]
    assert np.abs(X - Xc).max() <= 1e-8 * np.abs(Xc).max()
    assert abs(J - Jc) <= 1e-8 * abs(Jc)
    if model == "random":
        assert delta.breakpoints(0.0, steps * h), "the test must cross Delta jumps"


def test_system_matrix_is_the_right_hand_side():
    """M(t) x + b reproduces rhs(t, X, U) (eq. all agents dymamic) on the flattened state."""
    sc = load_scenario("paper_example")
    plant = CoupledPlant(sc, DeltaSchedule(sc, model="constant", value=0.4))
    rng = np.random.default_rng(2)
    X = rng.normal(size=(sc.N + 1, sc.n))
    U = _inputs(sc, 1, seed=3)[0]
    for t in (0.0, 0.7, 2.9):
        b = U @ sc.B1.T
        b[0] = 0.0
        lhs = plant.system_matrix(t, plant.delta.key(t)) @ X.ravel() + b.ravel()
        assert np.allclose(lhs, plant.rhs(t, X, U).ravel(), rtol=0, atol=1e-13)


@pytest.mark.parametrize("model", ["nominal", "random"])
def test_held_pieces_are_steps_in_turn(model):
    """step_held (the realtime plant's and the delayed reference's split step) is step()
    piece after piece, and step() is step_held with one piece, both to rounding."""
    sc = load_scenario("paper_example")
    # random: Delta jumps inside the pieces too
    over = {"hold": 0.0013} if model == "random" else None
    plant = CoupledPlant(sc, DeltaSchedule(sc, model=model, seed=3, overrides=over))
    rng = np.random.default_rng(5)
    h = 0.005
    X = np.array(sc.x0, dtype=float)
    for k, (U0, U1) in enumerate(zip(_inputs(sc, 60, 1), _inputs(sc, 60, 2))):
        d = float(rng.uniform(0.0, h))
        t = k * h
        Xa, Ja = plant.step(t, X, U0, d)
        Xa, Jb = plant.step(t + d, Xa, U1, h - d)
        Xs, Js = plant.step_held(t, X, ((U0, d), (U1, h - d)))
        assert np.allclose(Xs, Xa, rtol=1e-13, atol=0) and Js == pytest.approx(Ja + Jb, rel=1e-13)
        X1, J1 = plant.step(t, X, U0, h)
        X2, J2 = plant.step_held(t, X, ((U0, h),))
        # the operator form (step) and the stagewise form (step_held): one RK4, to rounding
        assert np.allclose(X1, X2, rtol=1e-13, atol=1e-13 * np.abs(X2).max())
        assert J1 == pytest.approx(J2, rel=1e-13)
        X = Xs

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The compiled per-step kernels (lpv_core._kernels, issue 34): the numpy steps to rounding.

``CoupledPlant.step_held`` (the realtime plant's split step and the delayed reference's)
runs the Cython RK4 sub-interval; ``_step_held_numpy`` keeps the numpy form as the oracle.
``CoupledPlant.held`` and ``HeldStep.apply`` (the lockstep plant's step, and ``step``, the
sampled reference's) run its input-free and input parts; ``_step_numpy`` is their oracle.
Checked on a small network (dense coupling) and a large one (CSR), with Delta(t) jumping
inside the step (several sub-intervals), for every kind of rho(t); and that a fresh
process runs a step without compiling anything (the kernel is a built extension).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lpv_core import _kernels
from lpv_core.families import ring_chain
from lpv_core.model import CoupledPlant, DeltaSchedule
from lpv_core.scenario import load_scenario, scenario_from_dict

RHO_KINDS = {
    "cos": None,  # the family's own
    "constant": {"type": "constant", "value": 0.4},
    "ramp": {"type": "ramp", "start": -0.5, "rate": 0.1},
    "table": {"type": "table", "t": [0.0, 0.01, 0.02, 12.0], "rho": [0.1, -0.6, 0.9, 0.2]},
}


def _plant(N: int, rho=None, **uncertainty) -> CoupledPlant:
    doc = ring_chain(N)
    if uncertainty:
        doc["uncertainty"] = {**doc.get("uncertainty", {}), **uncertainty}
    if rho is not None:
        doc["rho"] = rho
    sc = scenario_from_dict(doc, f"ring_chain_{N}")
    return CoupledPlant(sc, DeltaSchedule(sc))


@pytest.mark.parametrize("N", [5, 300])
@pytest.mark.parametrize("unc", [{}, {"model": "random", "hold": 0.0013, "seed": 5}])
@pytest.mark.parametrize("rho", sorted(RHO_KINDS))
def test_the_compiled_split_step_is_the_numpy_step_to_rounding(N, unc, rho):
    plant = _plant(N, RHO_KINDS[rho], **unc)
    rng = np.random.default_rng(N)
    X = rng.standard_normal((N + 1, plant.sc.n))
    U0, U1 = (rng.standard_normal((N + 1, plant.sc.p)) for _ in range(2))
    for k in range(8):  # across Delta's jumps (random model: every 1.3 ms)
        t = 0.0007 + 0.005 * k
        pieces = ((U0, 0.0017), (U1, 0.0033))
        got, dJ = plant.step_held(t, X, pieces)
        want, dJw = plant._step_held_numpy(t, X, pieces)
        scale = np.max(np.abs(want))
        assert np.max(np.abs(got - want)) <= 1e-13 * scale
        assert dJ == pytest.approx(dJw, rel=1e-12, abs=1e-300)
        X = want


@pytest.mark.parametrize("N", [5, 300])
@pytest.mark.parametrize("rho", sorted(RHO_KINDS))
def test_the_one_call_step_is_the_sub_interval_path_bit_for_bit(N, rho):
    """rk4_held_step (Delta without jumps, rho closed form) runs the operations of the
    Python sub-interval path: the same state and cost, bit for bit, for any pieces."""
    one, general = _plant(N, RHO_KINDS[rho]), _plant(N, RHO_KINDS[rho])
    general._one_call = None
    assert (one._one_call is None) == (rho == "table")  # a table: the general path
    assert _plant(N, RHO_KINDS[rho], model="random", hold=0.0013)._one_call is None
    rng = np.random.default_rng(N + 1)
    X = Y = rng.standard_normal((N + 1, one.sc.n))
    for k in range(12):
        U0, U1 = (rng.standard_normal((N + 1, one.sc.p)) for _ in range(2))
        d = float(rng.uniform(0.0, 0.005))
        pieces = [((U1, 0.005),), ((U0, d), (U1, 0.005 - d)), ((U0, 0.0), (U1, 0.005))][k % 3]
        X, dJ = one.step_held(0.3 + 0.005 * k, X, pieces)
        Y, dJy = general.step_held(0.3 + 0.005 * k, Y, pieces)
        assert np.array_equal(X, Y) and dJ == dJy, k
    if one._one_call is None:
        return
    with pytest.raises(ValueError, match="sizes do not match"):  # a U of other agents
        _kernels.rk4_held_step(0.0, ((U0[:-1], 0.005),), *one._one_call, one._A_coeffs,
                               *one._csr(0), X, one._B1, one._R, one._Q, np.empty_like(X),
                               one._scratch(X.size), one._As3)


def test_the_tracking_error_and_distance_kernels_are_numpys_reductions():
    rng = np.random.default_rng(3)
    X = rng.standard_normal((7, 2))
    assert _kernels.tracking_error(X) == np.abs(X[1:] - X[0]).max()
    assert _kernels.adjacent_range(X, 0) == (np.diff(X[:, 0]).min(), np.diff(X[:, 0]).max())
    for bad in (np.nan, np.inf, -np.inf):
        Y = X.copy()
        Y[3, 1] = bad
        want = np.abs(Y[1:] - Y[0]).max()
        got = _kernels.tracking_error(Y)
        assert got == want or (np.isnan(got) and np.isnan(want)), bad
    Y = X.copy()
    Y[4, 0] = np.nan
    assert all(np.isnan(v) for v in _kernels.adjacent_range(Y, 0))  # as numpy's min, max
    Y[4, 0], Y[0, 1] = 0.0, np.nan  # x_0 NaN: every difference NaN, the check fails
    assert np.isnan(_kernels.tracking_error(Y))
    with pytest.raises(ValueError):
        _kernels.adjacent_range(X[:1], 0)


@pytest.mark.parametrize("N", [5, 300])
@pytest.mark.parametrize("unc", [{}, {"model": "random", "hold": 0.0013, "seed": 5}])
@pytest.mark.parametrize("rho", sorted(RHO_KINDS))
def test_the_compiled_held_step_is_the_numpy_step_to_rounding(N, unc, rho):
    """held + apply (the lockstep plant, prepared then applied) and step (the sampled
    reference) against the numpy form, over steps across Delta's jumps."""
    plant = _plant(N, RHO_KINDS[rho], **unc)
    rng = np.random.default_rng(N + 1)
    X = rng.standard_normal((N + 1, plant.sc.n))
    for k in range(8):
        t, U = 0.0007 + 0.005 * k, rng.standard_normal((N + 1, plant.sc.p))
        held = plant.held(t, X, 0.005)
        got, dJ = held.apply(U)
        want, dJw = plant._step_numpy(t, X, U, 0.005)
        scale = np.max(np.abs(want))
        assert np.max(np.abs(got - want)) <= 1e-13 * scale
        assert dJ == pytest.approx(dJw, rel=1e-12, abs=1e-300)
        # the reference's step is the same calls: equal bit for bit, not to rounding
        ref, dJr = plant.step(t, X, U, 0.005)
        assert np.array_equal(ref, got) and dJr == dJ
        # a prepared step applied to two inputs: each as if prepared for it alone
        other = rng.standard_normal(U.shape)
        assert np.array_equal(held.apply(other)[0], plant.step(t, X, other, 0.005)[0])
        X = want


def test_the_held_steps_input_part_is_linear_and_zero_for_no_input():
    """RK4 is linear in (x, u): with u = 0 the step is the input-free part alone, and the
    input's part scales with u (the split of CoupledPlant.held's Notes)."""
    plant = _plant(40)
    rng = np.random.default_rng(7)
    X = rng.standard_normal((41, plant.sc.n))
    U = rng.standard_normal((41, plant.sc.p))
    free = plant.held(0.003, X, 0.005)
    X0, _ = free.apply(np.zeros_like(U))
    X1, _ = free.apply(U)
    X2, _ = free.apply(2 * U)
    np.testing.assert_allclose(X2 - X0, 2 * (X1 - X0), rtol=1e-9, atol=1e-14)
    assert not np.allclose(X1, X0)  # the input acts
    Xz, _ = plant.held(0.003, np.zeros_like(X), 0.005).apply(np.zeros_like(U))
    assert not Xz.any()  # nothing from nothing


def test_the_kernel_refuses_arrays_of_other_sizes():
    plant = _plant(5)
    n, size = plant.sc.n, 6 * plant.sc.n
    ptr, idx, val = _kernels.csr_int32(plant.coupling_matrix(0.0))
    A = np.eye(n)
    x, U = np.zeros(size), np.zeros((6, plant.sc.p))
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.rk4_held_piece(0.001, A, A, A, ptr, idx, val, x, U, plant._B1, plant._R,
                                plant._Q, np.zeros(size - 1), np.zeros(9 * size))
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.rk4_held_piece(0.001, A, A, A, ptr, idx, val, x, U, plant._B1, plant._R,
                                plant._Q, np.zeros(size), np.zeros(size))
    S = np.zeros((4, size))
    with pytest.raises(ValueError, match="sizes do not match"):  # stages of another size
        _kernels.rk4_free_piece(0.001, A, A, A, ptr, idx, val, x, np.zeros((4, size - 1)),
                                np.zeros(size), np.zeros(4 * size))
    with pytest.raises(ValueError, match="sizes do not match"):  # too little scratch
        _kernels.rk4_free_piece(0.001, A, A, A, ptr, idx, val, x, S, np.zeros(size),
                                np.zeros(3 * size))
    with pytest.raises(ValueError, match="sizes do not match"):  # b of another size
        _kernels.rk4_input_piece(0.001, A, A, A, ptr, idx, val, x, np.zeros(size - 1), S,
                                 plant._Q, np.zeros(size), np.zeros(7 * size))
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.rk4_input_piece(0.001, A, A, A, ptr, idx, val, x, np.zeros(size), S,
                                 plant._Q, np.zeros(size), np.zeros(6 * size))


@pytest.mark.parametrize("K", [1, 2, 3, 5])
def test_the_compiled_A_of_rho_is_the_scenarios_bit_for_bit(K):
    """poly_matrices: A(rho) = sum_k rho^k A_k as Scenario.A(r) computes it, for each r."""
    sc = load_scenario("paper_example")
    rng = np.random.default_rng(K)
    sc.A_coeffs = [rng.normal(size=(sc.n, sc.n)) for _ in range(K)]
    rho = np.concatenate([rng.uniform(-3, 3, 40), [0.0, -0.0, 1.0, -1.0, 1e-300, 7.5]])
    out = np.empty((rho.size, sc.n, sc.n))
    _kernels.poly_matrices(rho, np.asarray(sc.A_coeffs), out)
    for r, A in zip(rho.tolist(), out):
        assert np.array_equal(A, sc.A(r)), r
    plant = CoupledPlant(sc)  # the plant's stage matrices are the same call
    stages = [[0.1, 0.2, 0.3], [-0.4, 0.5, 2.0]]
    got = plant._A_at(stages)
    assert got.shape == (6, sc.n, sc.n)
    assert all(np.array_equal(a, sc.A(r)) for a, r in zip(got, sum(stages, [])))
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.poly_matrices(rho, np.asarray(sc.A_coeffs), out[:-1])
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.poly_matrices(rho, np.zeros((0, sc.n, sc.n)), out)


def test_the_encoders_refuse_arrays_of_other_sizes():
    head = np.zeros((3, 20 + 8 * 2 + 8), dtype=np.uint8)
    with pytest.raises(ValueError, match="sizes do not match"):  # another n
        _kernels.encode_states(head, 1, 0, 0, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="sizes do not match"):  # another count
        _kernels.encode_states(head, 1, 0, 0, np.zeros((2, 2)))
    head = np.zeros((3, 20 + 8 * 1 + 16), dtype=np.uint8)
    ssec, snsec = np.zeros(3, dtype=np.int32), np.zeros(3, dtype=np.uint32)
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.encode_controls(head, 1, 0, 0, np.zeros((3, 2)), ssec, snsec)
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.encode_controls(head, 1, 0, 0, np.zeros((3, 1)), ssec[:2], snsec)
    assert len(_kernels.encode_controls(head, 1, 0, 0, np.zeros((3, 1)), ssec, snsec)) == 3


def _fresh_stdout(code: str) -> str:
    """Run ``code`` in a fresh Python process; return its stdout (it must succeed)."""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_the_kernel_is_a_built_extension_and_a_fresh_process_compiles_nothing():
    assert _kernels.__file__.endswith(".so"), _kernels.__file__
    built = Path(_kernels.__file__)
    def builds() -> dict:  # the extension and any C source or object beside it
        return {f: f.stat().st_mtime_ns for f in built.parent.iterdir()
                if f.suffix in (".so", ".c", ".o")}

    before = builds()
    code = ("import sys, numpy as np\n"
            "from lpv_core.model import CoupledPlant\n"
            "from lpv_core.scenario import load_scenario\n"
            "p = CoupledPlant(load_scenario('paper_example'))\n"
            "X = np.ones((p.sc.N + 1, p.sc.n)); U = np.zeros((p.sc.N + 1, p.sc.p))\n"
            "p.step_held(0.0, X, ((U, 0.002), (U, 0.003)))\n"
            "p.held(0.0, X, 0.005).apply(U)\n"
            # scipy imports the `cython` shadow module to see if it is there; a compile
            # needs the compiler's build machinery, a JIT its own package
            "bad = [m for m in sys.modules if m in ('Cython.Build', 'Cython.Compiler.Main', "
            "'pyximport', 'numba', 'distutils', 'setuptools')]\n"
            "print(bad)\n")
    assert _fresh_stdout(code) == "[]"
    assert builds() == before  # nothing built


def test_the_paper_examples_split_step_agrees_with_numpy_over_a_horizon():
    """A realtime-like run of 400 split steps: the trajectories stay together to rounding."""
    plant = CoupledPlant(load_scenario("paper_example"))
    sc = plant.sc
    X = np.array(sc.x0, dtype=float)
    Xn, J, Jn = X.copy(), 0.0, 0.0
    U = np.zeros((sc.N + 1, sc.p))
    for k in range(400):
        t = 0.005 * k
        U_new = -0.5 * (X - X[0])[:, :sc.p]  # some feedback, so the pieces differ
        X, dJ = plant.step_held(t, X, ((U, 0.0017), (U_new, 0.0033)))
        Xn, dJn = plant._step_held_numpy(t, Xn, ((U, 0.0017), (U_new, 0.0033)))
        J, Jn, U = J + dJ, Jn + dJn, U_new
    assert np.allclose(X, Xn, rtol=1e-10, atol=1e-12)
    assert J == pytest.approx(Jn, rel=1e-10)


def test_a_warmed_plant_imports_nothing_in_its_first_steps_and_steps_the_same():
    """CoupledPlant.warm (the plant calls it at configure): no import in the first lockstep
    or realtime step of a sparse network (N = 60; scipy.sparse was imported by step 0 at
    150+ ms), and the trajectory of a warmed plant is an unwarmed one's bit for bit."""
    code = ("import sys, numpy as np\n"
            "from lpv_core.families import ring_chain\n"
            "from lpv_core.model import CoupledPlant\n"
            "from lpv_core.scenario import scenario_from_dict\n"
            "sc = scenario_from_dict(ring_chain(60), 'ring_chain_60')\n"
            "p = CoupledPlant(sc)\n"
            "p.warm(0.005)\n"
            "before = set(sys.modules)\n"
            "X = np.ones((sc.N + 1, sc.n)); U = np.ones((sc.N + 1, sc.p))\n"
            "p.step(0.0, X, U, 0.005)\n"
            "p.step_held(0.0, X, ((U, 0.002), (U, 0.003)))\n"
            "print(sorted(set(sys.modules) - before))\n")
    assert _fresh_stdout(code) == "[]"
    warm, cold = _plant(60), _plant(60)
    warm.warm(0.005)
    X = np.random.default_rng(2).standard_normal((61, warm.sc.n))
    U = np.ones((61, warm.sc.p))
    for k in range(3):
        a, b = warm.step(0.005 * k, X, U, 0.005), cold.step(0.005 * k, X, U, 0.005)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]
        a = warm.step_held(0.005 * k, X, ((U, 0.002), (U, 0.003)))
        b = cold.step_held(0.005 * k, X, ((U, 0.002), (U, 0.003)))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]

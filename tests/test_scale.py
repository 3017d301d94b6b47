# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Scale without a stopwatch: the plant's step grows linearly in N, BLAS holds one thread.

Issue "scale": the held step ran RK4 on a dense [x | dx/du] block and M(t) was a dense
(N+1) n square matrix, O(N^3) a step.  These tests guard the complexity by what a step
allocates (tracemalloc: numpy reports its buffers), not by time: a dense (N+1) n square
matrix at N = 1000 is 32 MB, the linear step's working set a few hundred KB.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from lpv_core import model
from lpv_core.families import ring_chain
from lpv_core.model import CoupledPlant
from lpv_core.scenario import scenario_from_dict
from lpv_core.threads import BLAS_THREAD_VARS, OVERRIDE, hold_blas

ROOT = Path(__file__).resolve().parents[1]


def _plant(N: int, **unc) -> tuple[CoupledPlant, np.ndarray, np.ndarray]:
    data = ring_chain(N)
    if unc:
        data["uncertainty"] = unc
    sc = scenario_from_dict(data, f"ring_chain_{N}")
    rng = np.random.default_rng(N)
    X = sc.x0 + 0.1 * rng.standard_normal(sc.x0.shape)
    U = rng.standard_normal((N + 1, sc.p))
    return CoupledPlant(sc), X, U


def _peak(fn) -> int:
    """Peak bytes allocated while ``fn`` runs (tracemalloc: numpy's buffers included)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("kind", ["step", "step_held", "held"])
def test_a_step_allocates_linearly_in_the_followers(kind):
    peaks = {}
    for N in (250, 1000):
        plant, X, U = _plant(N)
        plant.step(0.0, X, U, 0.005)  # the coupling operator, built once per Delta piece
        calls = {"step": lambda p=plant, X=X, U=U: p.step(0.01, X, U, 0.005),
                 "step_held": lambda p=plant, X=X, U=U: p.step_held(
                     0.01, X, ((U, 0.002), (U, 0.003))),
                 "held": lambda p=plant, X=X: p.held(0.01, X, 0.005)}
        peaks[N] = _peak(calls[kind])
    state_bytes = 1001 * 2 * 8
    # linear: 4x the followers, about 4x the bytes (quadratic would be 16x)
    assert peaks[1000] <= 6 * peaks[250], peaks
    # and nothing near a (N+1) n square matrix (1000x the state's size here)
    assert peaks[1000] <= 60 * state_bytes, (peaks, state_bytes)


def test_the_coupling_operator_grows_with_the_edges():
    small, _, _ = _plant(200)
    large, _, _ = _plant(800)
    Gs, Gl = small.coupling_matrix(0.0), large.coupling_matrix(0.0)
    assert not isinstance(Gl, np.ndarray)  # sparse above DENSE_COUPLING_MAX
    assert Gl.nnz <= 4.5 * Gs.nnz  # 2 E blocks of n x n: the ring's edges, ~4x
    # at most two n x n blocks an edge (the diagonal blocks of a node's edges summed)
    assert Gl.nnz <= 2 * len(large.sc.coupling) * large.sc.n ** 2


@pytest.mark.parametrize("N", [20, 300])
@pytest.mark.parametrize("unc", [{}, {"model": "random", "hold": 0.002, "seed": 3}])
def test_the_step_is_rk4_of_the_dense_system(N, unc):
    """Dense below the threshold, sparse above: both the classical RK4 of x' = M x + b."""
    plant, X, U = _plant(N, **unc)
    t, h = 0.0011, 0.005
    got, dJ = plant.step(t, X, U, h)
    held, dJh = plant.step_held(t, X, ((U, h),))
    np.testing.assert_allclose(got, held, rtol=1e-12, atol=1e-12)
    assert dJ == pytest.approx(dJh, rel=1e-10)
    # the textbook RK4 on the dense M(t), sub-interval by sub-interval (Delta's jumps)
    b = U @ plant.sc.B1.T
    b[0] = 0.0
    x = X.ravel()
    cuts = [t, *plant.delta.breakpoints(t, t + h), t + h]
    for a, c in zip(cuts[:-1], cuts[1:]):
        dt, key = c - a, plant.delta.key((a + c) / 2)
        def M(s, key=key):
            return plant._operator(float(plant.sc.rho.value(s)), key)

        def f(s, z, key=key):
            A, G = M(s)
            return np.kron(np.eye(N + 1), A) @ z + G @ z + b.ravel()
        k1 = f(a, x)
        k2 = f(a + dt / 2, x + dt / 2 * k1)
        k3 = f(a + dt / 2, x + dt / 2 * k2)
        k4 = f(c, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(got.ravel(), x, rtol=1e-12, atol=1e-12)


def test_the_threshold_only_changes_the_storage(monkeypatch):
    plant, X, U = _plant(40)
    dense = plant.step(0.0, X, U, 0.005)
    monkeypatch.setattr(model, "DENSE_COUPLING_MAX", 0)
    sparse_plant = CoupledPlant(plant.sc)
    assert not isinstance(sparse_plant.coupling_matrix(0.0), np.ndarray)
    sparse = sparse_plant.step(0.0, X, U, 0.005)
    np.testing.assert_allclose(sparse[0], dense[0], rtol=1e-13, atol=1e-15)
    assert sparse[1] == pytest.approx(dense[1], rel=1e-12)


def test_hold_blas_sets_every_variable_and_honours_the_override():
    env = {"OMP_NUM_THREADS": "8"}
    hold_blas(env)
    assert all(env[v] == "1" for v in BLAS_THREAD_VARS)
    env = {OVERRIDE: "3"}
    hold_blas(env)
    assert all(env[v] == "3" for v in BLAS_THREAD_VARS)
    env = {OVERRIDE: "lots"}
    hold_blas(env)
    assert env["OPENBLAS_NUM_THREADS"] == "1"


_THREADS = ("import lpv_core.threads as t; t.hold_blas(); import numpy, os; "
            "numpy.ones((300, 300)) @ numpy.ones((300, 300)); "
            "print(len(os.listdir('/proc/self/task')))")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
def test_a_process_that_holds_blas_runs_numpy_on_one_thread():
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    env.pop(OVERRIDE, None)
    one = subprocess.run([sys.executable, "-c", _THREADS], capture_output=True, text=True,
                         env=env, timeout=120)
    assert one.returncode == 0 and int(one.stdout) == 1, one.stderr
    if (os.cpu_count() or 1) >= 2:  # the override reaches BLAS: the check can fail
        two = subprocess.run([sys.executable, "-c", _THREADS], capture_output=True,
                             text=True, env={**env, OVERRIDE: "2"}, timeout=120)
        assert two.returncode == 0 and int(two.stdout) >= 2, two.stdout


SCRIPTS = sorted(p for pkg in ("lpv_core", "gain_server", "agent_node", "plant_sim",
                               "lpv_recorder", "lpv_bringup")
                 for p in (ROOT / pkg / "scripts").glob("*"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_every_entry_script_holds_blas_before_any_other_import(script):
    body = ast.parse(script.read_text()).body
    stmts = [s for s in body if not isinstance(s, ast.Expr) or not isinstance(
        s.value, ast.Constant)]  # the docstring
    first_import, first_call = stmts[0], stmts[1]
    assert isinstance(first_import, ast.ImportFrom) and first_import.module == "lpv_core.threads"
    assert isinstance(first_call, ast.Expr) and ast.unparse(first_call) == "hold_blas()"


@pytest.mark.nodes
def test_two_hundred_followers_in_lockstep_equal_the_reference(tmp_path):
    """N = 200 live (the default deployment), J_live = J_reference bit for bit."""
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    import yaml

    scenario = tmp_path / "ring_chain_200.yaml"
    scenario.write_text(yaml.safe_dump(ring_chain(200)))
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", str(scenario), "--out",
           str(tmp_path / "run"), "--horizon", "0.05", "--no-record", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1200, cwd=ROOT)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["status"] == "done", (run.get("reason"), r.stderr[-2000:])
    assert run["steps"] == 10 and run["J_live"] == run["J_reference"]


def test_the_sampled_reference_computes_all_followers_at_once_bit_for_bit(monkeypatch):
    """simulate_sampled's ConsensusBatch (O(N) numpy a step) is consensus_control's loop."""
    from lpv_core import simulate
    from lpv_core.design import synthesize

    sc = scenario_from_dict(ring_chain(12), "ring_chain_12")
    tabs, nb, pin = simulate.tables_of(synthesize(sc))
    batch = simulate.simulate_sampled(sc, tabs, nb, pin, horizon=0.5, delay=0.0017)

    def refuse(*_a, **_k):
        raise ValueError("one follower at a time")

    monkeypatch.setattr(simulate, "ConsensusBatch", refuse)
    loop = simulate.simulate_sampled(sc, tabs, nb, pin, horizon=0.5, delay=0.0017)
    assert batch.J == loop.J and np.array_equal(batch.X, loop.X)
    assert np.array_equal(batch.U, loop.U)

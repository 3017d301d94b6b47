# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""eq. (controller) for a process's followers at once equals the per-follower protocol bit for bit.

The grouped agents answer with :class:`lpv_core.model.ConsensusBatch`; the sampled
reference calls :func:`lpv_core.model.consensus_control` per follower.  A lockstep live
run equals the reference exactly only if the two agree in every bit, on interpolated and
switching tables, rho inside and outside the grid, any graph, pinned or not.
"""

from __future__ import annotations

import numpy as np
import pytest

from lpv_core.gaintable import GainTable
from lpv_core.model import ConsensusBatch, consensus_control


def _case(rng, switching: bool, points: int):
    p, n = int(rng.integers(1, 4)), int(rng.integers(1, 5))
    followers, rows = int(rng.integers(1, 12)), int(rng.integers(2, 15))
    grid = np.sort(rng.uniform(-1.0, 1.0, size=points))
    if switching and points > 2:  # repeated points: the jumps of a switching table
        grid[2::3] = grid[1::3][: len(grid[2::3])]
        grid = np.sort(grid)
    tables = [GainTable(grid, rng.normal(size=(points, p * n)), p, n) for _ in range(followers)]
    own = [int(rng.integers(0, rows)) for _ in range(followers)]
    nbs = [[int(j) for j in rng.integers(0, rows, size=int(rng.integers(0, 5)))]
           for _ in range(followers)]
    leaders = [int(rng.integers(0, rows)) if rng.integers(0, 2) else None
               for _ in range(followers)]
    X = rng.normal(size=(rows, n)) * 10.0 ** rng.integers(-3, 4, size=(rows, 1))
    return tables, own, nbs, leaders, X


@pytest.mark.parametrize("switching", [False, True])
@pytest.mark.parametrize("points", [1, 2, 7])
def test_batch_equals_consensus_control_bit_for_bit(switching, points):
    rng = np.random.default_rng(10 * points + switching)
    for _ in range(60):
        tables, own, nbs, leaders, X = _case(rng, switching, points)
        batch = ConsensusBatch(tables, own, nbs, leaders)
        rows = [tuple(map(float, x)) for x in X]
        for rho in [*rng.uniform(-1.5, 1.5, size=6), *tables[0].grid[:3]]:
            U = batch.controls(float(rho), X)
            assert U.shape == (len(tables), tables[0].p)
            for i, (tab, o, nb, g) in enumerate(zip(tables, own, nbs, leaders)):
                ref = consensus_control(tab.K_rows(float(rho)), rows[o], [rows[j] for j in nb],
                                        g is not None, None if g is None else rows[g])
                assert tuple(U[i].tolist()) == ref  # == and the same bits below
                assert np.array_equal(U[i].view(np.int64), np.array(ref).view(np.int64))


def test_batch_refuses_tables_on_different_grids():
    a = GainTable(np.array([0.0, 1.0]), np.ones((2, 2)), 1, 2)
    b = GainTable(np.array([0.0, 0.5]), np.ones((2, 2)), 1, 2)
    with pytest.raises(ValueError, match="one grid"):
        ConsensusBatch([a, b], [0, 1], [[1], [0]], [None, None])


def test_no_term_gives_minus_zero_as_the_protocol():
    """An isolated follower's bracket is +0.0, so u = -(0.0) = -0.0 in both."""
    tab = GainTable(np.array([0.0]), np.array([[1.0, 2.0]]), 1, 2)
    U = ConsensusBatch([tab], [0], [[]], [None]).controls(0.3, np.array([[1.0, 1.0]]))
    assert np.signbit(U[0, 0]) and consensus_control([[1.0, 2.0]], (1.0, 1.0), [], False,
                                                     None) == (-0.0,)


def test_the_compiled_batch_is_the_numpy_form_and_refuses_rows_outside_the_states():
    """ConsensusBatch.controls runs lpv_core._kernels.consensus_batch: the numpy form's
    bits (gains, then consensus_controls), NaN rho included; a row beyond X is refused."""
    from lpv_core import _kernels
    from lpv_core.model import consensus_controls

    rng = np.random.default_rng(3)
    for _ in range(40):
        tables, own, nbs, leaders, X = _case(rng, bool(rng.integers(0, 2)), 5)
        batch = ConsensusBatch(tables, own, nbs, leaders)
        for rho in [*rng.uniform(-1.5, 1.5, size=4), float("nan")]:
            U = batch.controls(float(rho), X)
            ref = consensus_controls(batch.gains(float(rho)), X, batch._own, batch._terms)
            assert np.array_equal(U.view(np.int64), ref.view(np.int64)), rho
    small = np.zeros((batch.rows - 1, X.shape[1]))
    if batch.rows > 1:
        with pytest.raises(ValueError, match="outside the states"):
            batch.controls(0.1, small)
    with pytest.raises(ValueError, match="sizes do not match"):
        _kernels.consensus_batch(0.1, batch._grid, batch._T4, X, batch._own, batch._rows,
                                 np.empty((batch.size + 1, batch.p)))


@pytest.mark.parametrize("compiled", [True, False])
def test_a_hubs_serve_is_its_controls_encoded_with_each_followers_stamp(compiled):
    """ControlBlockEncoder.serve (lpv_core._kernels.serve_controls): the bytes of
    ConsensusBatch.controls then ControlBlockEncoder.encode with the stamps of each
    follower's own state row, in one call; the two calls where it is not compiled."""
    from lpv_ros.cdr_block import ControlBlockEncoder

    rng = np.random.default_rng(11)
    for _ in range(20):
        tables, own, nbs, leaders, X = _case(rng, bool(rng.integers(0, 2)), 5)
        batch = ConsensusBatch(tables, own, nbs, leaders)
        ids = [int(i) for i in rng.permutation(100)[:batch.size] + 1]
        enc = ControlBlockEncoder(ids, batch.p)
        enc.compiled = compiled
        sec = rng.integers(0, 2**31 - 1, size=len(X)).astype(np.int32)  # by row of X
        nsec = rng.integers(0, 10**9, size=len(X)).astype(np.uint32)
        rho, step = float(rng.uniform(-1.5, 1.5)), int(rng.integers(0, 2**40))
        got = enc.serve(batch, rho, X, step, 7, 8, sec, nsec)
        want = ControlBlockEncoder(ids, batch.p).encode(
            step, 7, 8, batch.controls(rho, X), sec[np.array(own)], nsec[np.array(own)])
        assert got == want
    if compiled:
        with pytest.raises(ValueError, match="sizes do not match"):  # stamps of other rows
            enc.serve(batch, rho, X, step, 7, 8, sec[:-1], nsec[:-1])

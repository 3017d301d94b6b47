# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The continuous simulation's controller for every follower at once (issue 30).

``simulate_continuous`` evaluates eq. (controller) at every evaluation of the ODE's right
side: follower by follower in Python (``controls_from``) that was 95 % of ``lpv simulate``
at N = 1000.  It now calls ``lpv_core.model.consensus_controls`` once for all followers;
these tests hold it to the per-follower definition bit for bit and keep the loop off the
per-follower path.
"""

from __future__ import annotations

import numpy as np
import pytest

import lpv_core as lpv
from lpv_core import simulate as sim
from lpv_core.families import ring_chain
from lpv_core.model import consensus_controls, consensus_terms
from lpv_core.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def design():
    return lpv.synthesize(scenario_from_dict(ring_chain(12), "ring_chain_12"))


def test_the_batch_is_the_protocol_bit_for_bit(design):
    sc, gd = design.scenario, design.graphs
    ids = range(1, sc.N + 1)
    own, terms = consensus_terms(list(ids), [list(gd.S_c[i]) for i in ids],
                                 [0 if gd.g[i] else None for i in ids])
    assert any(gd.g[i] for i in ids) and not all(gd.g[i] for i in ids)  # both kinds
    inv = np.asarray([gd.vartheta[i] for i in ids], dtype=float)[:, None, None]
    rng = np.random.default_rng(7)
    for mode in ("interpolated", "switching"):
        for _ in range(50):
            X = rng.normal(size=(sc.N + 1, sc.n)) * 10.0 ** rng.integers(-3, 3)
            rho = float(rng.uniform(-1.2, 1.2))  # beyond [-1, 1] too: the gains clamp
            K = design.K_base(rho, mode)
            want = sim.controls_from(sc, lambda i, _r, K=K: K / gd.vartheta[i], X, rho,
                                     gd.S_c, gd.g)
            assert np.array_equal(want[1:], consensus_controls(K[None] / inv, X, own, terms))


def test_the_continuous_loop_does_not_go_follower_by_follower(design, monkeypatch):
    """With the per-follower path made to fail, the continuous simulation still runs and
    gives the J it gave before (the same bits)."""
    before = lpv.summary(lpv.simulate_continuous(design, horizon=1.0))["J"]

    def per_follower(*_a, **_k):
        raise AssertionError("controls_from called")

    monkeypatch.setattr(sim, "controls_from", per_follower)
    assert lpv.summary(lpv.simulate_continuous(design, horizon=1.0))["J"] == before

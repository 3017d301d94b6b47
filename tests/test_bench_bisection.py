# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""bench/bench_scale.py's realtime bisections: where they land, and their runs in turn."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
bench_scale = pytest.importorskip("bench_scale")


def _land(threshold: int, sizes: list[int], resolution: float = 0.1) -> tuple[int, list[int]]:
    gen, tried = bench_scale.bisection(sizes, resolution), []
    N = next(gen)
    while True:
        tried.append(N)
        try:
            N = gen.send(N <= threshold)
        except StopIteration as done:
            return done.value, tried


@pytest.mark.parametrize("threshold", [0, 7, 20, 34, 49, 50, 62, 99, 150, 1000])
def test_the_bisection_lands_within_the_resolution_below_the_threshold(threshold):
    sizes = [20, 50, 100, 200]
    got, tried = _land(threshold, sizes)
    if threshold >= sizes[-1]:
        assert got == sizes[-1]
    elif threshold < 1:
        assert got is None
    else:
        assert got <= threshold
        assert threshold - got <= max(1, int(0.1 * got))  # within the resolution
    assert len(tried) == len(set(tried))  # no size is run twice


def test_the_floor_and_the_network_run_in_turn(monkeypatch, tmp_path):
    """Each network trial follows a floor trial (the host's phase drifts)."""
    order = []

    def fake(who, N, folder, a):
        order.append(who)
        return {"N": N, "held": N <= {"floor": 62, "network": 46}[who]}

    monkeypatch.setattr(bench_scale, "realtime_holds", fake)
    a = argparse.Namespace(resolution=0.1)
    got = bench_scale.largest_holding([50, 100, 200], {}, a, tmp_path)
    assert got["floor"]["largest_N"] == 62 and got["network"]["largest_N"] in (46, 47, 48, 49)
    n = min(order.count("floor"), order.count("network"))
    assert order[:2 * n] == ["floor", "network"] * n

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Scenario families of any size, for benchmarks and scale tests (as plain mappings)."""

from __future__ import annotations

__all__ = ["ring_chain"]


def ring_chain(N: int, omega: float = 1.0) -> dict:
    """Mass-spring-damper ring, communication chain 1 -> ... -> N, every 5th node pinned.

    The paper example's agents (m = 3, kbar(rho) = 2.4 - 1.4 rho, spring and damper 0.1)
    on a ring of N + 1 masses; rho(t) = cos(omega t).  A large ring is certified (q < 1)
    only for a slow enough rho(t): ``omega`` sets that rate (the benchmark's value is in
    ``bench/RESULTS.md``).

    Returns
    -------
    dict
        A scenario mapping for :func:`lpv_core.scenario.scenario_from_dict`.
    """
    return {
        "name": f"ring_chain_{N}", "followers": N,
        "msd": {"mass": 3.0, "kbar": [2.4, -1.4], "spring": 0.1, "damper": 0.1,
                "springs": "ring"},
        "communication": {"edges": [[i - 1, i] for i in range(2, N + 1)],
                          "pinned": list(range(1, N + 1, 5))},
        "gamma": [-1.0, 1.0], "rho": {"type": "cos", "omega": omega},
        "cost": {"Q": [[10.0, 0.0], [0.0, 100.0]], "R": [[0.001]]},
        "initial_states": [[0.5 if i == 0 else 0.5 - 0.3 * ((i * 37) % 11) / 10, 0.0]
                           for i in range(N + 1)],
        "design": {"points": [-1.0, -1 / 3, 1 / 3, 1.0]},
    }

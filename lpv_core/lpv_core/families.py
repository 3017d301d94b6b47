# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Scenario families of any size, for benchmarks, scale tests and ``NAME:N`` on the CLI.

Every family in :data:`FAMILIES` is a built-in scenario of any size N: ``ring_chain:50``
is :func:`ring_chain` with N = 50 wherever a scenario is named (``lpv synth ring_chain:50``,
``load_scenario("ring_chain:50")``); ``lpv scenarios`` lists them (docs/scenario.md).
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["ring_chain", "FAMILIES", "family_of"]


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


#: Family name -> (the function of N giving the scenario mapping, a one-line description,
#: the N ``lpv scenarios`` shows as an example).
FAMILIES: dict[str, tuple[Callable[[int], dict], str, int]] = {
    "ring_chain": (ring_chain, "the paper's agents on a ring of N + 1 masses, communication "
                   "chain 1 -> ... -> N, every 5th follower pinned, rho(t) = cos t", 50),
}


def family_of(spec: str) -> tuple[str, str] | None:
    """``("ring_chain", "50")`` for a spec ``"ring_chain:50"``; None if it names no family.

    The size is returned as written: the caller checks it (an integer within the limits).
    """
    name, sep, size = spec.partition(":")
    return (name, size) if sep and name in FAMILIES else None

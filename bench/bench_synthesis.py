"""Synthesis scaling benchmark: the paper example and ring/chain scenarios with N followers.

Prints, per scenario, the wall time of the whole design split into model build (LMI
coefficients), compile (conic data / cvxpy canonicalisation), Clarabel's own solve time
and verification, and the ratio of the whole design to Clarabel's solve time (target for
the paper example: <= 2).  The cvxpy path is timed on the paper example as the baseline.

Usage: python bench/bench_synthesis.py [N ...]     (default: 20 100 1000)
"""

from __future__ import annotations

import platform
import sys
import time

from lpv_core.design import synthesize
from lpv_core.scenario import load_scenario, scenario_from_dict


def ring_chain(N: int) -> dict:
    """Mass-spring-damper ring, communication chain 1 -> ... -> N, every 5th node pinned."""
    return {
        "name": f"ring_chain_{N}", "followers": N,
        "msd": {"mass": 3.0, "kbar": [2.4, -1.4], "spring": 0.1, "damper": 0.1,
                "springs": "ring"},
        "communication": {"edges": [[i - 1, i] for i in range(2, N + 1)],
                          "pinned": list(range(1, N + 1, 5))},
        "gamma": [-1.0, 1.0], "rho": {"type": "cos"},
        "cost": {"Q": [[10.0, 0.0], [0.0, 100.0]], "R": [[0.001]]},
        "initial_states": [[0.5 if i == 0 else 0.5 - 0.3 * ((i * 37) % 11) / 10, 0.0]
                           for i in range(N + 1)],
        "design": {"points": [-1.0, -1 / 3, 1 / 3, 1.0]},
    }


def run(sc, backend: str) -> dict:
    t0 = time.perf_counter()
    d = synthesize(sc, backend=backend, certify=False)
    wall = time.perf_counter() - t0
    tm = d.timings
    return {
        "scenario": sc.name, "N": sc.N, "backend": backend, "design_s": tm["design_seconds"],
        "build_s": tm["build"], "compile_s": tm["compile"], "solve_s": tm["solve"],
        "verify_s": tm["verify"], "wall_s": wall,
        "status": ",".join(sorted({s.status for s in d.solutions})),
        "max_eig_pi": max(s.max_eig_pi for s in d.solutions),
        "ratio": tm["design_seconds"] / tm["solve"],
    }


def main(argv: list[str]) -> None:
    sizes = [int(a) for a in argv] or [20, 100, 1000]
    print(f"# bench_synthesis  {time.strftime('%Y-%m-%d %H:%M')}  "
          f"{platform.processor() or platform.machine()}  python {platform.python_version()}")
    hdr = ("scenario", "N", "backend", "design_s", "build_s", "compile_s", "solve_s",
           "verify_s", "ratio", "status", "max_eig_pi")
    print(" | ".join(hdr))
    rows = [run(load_scenario("paper_example"), "clarabel"),
            run(load_scenario("paper_example"), "cvxpy")]
    for N in sizes:
        rows.append(run(scenario_from_dict(ring_chain(N), f"ring_chain_{N}"), "clarabel"))
    for r in rows:
        print(" | ".join([r["scenario"], str(r["N"]), r["backend"]]
                         + [f"{r[k]:.3f}" for k in hdr[3:9]] + [r["status"],
                                                                f"{r['max_eig_pi']:.2e}"]),
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

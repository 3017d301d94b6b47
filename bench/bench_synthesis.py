"""Synthesis scaling benchmark: the paper example and ring/chain scenarios with N followers.

Prints, per scenario, the wall time of the whole design split into model build (LMI
coefficients), compile (conic data / cvxpy canonicalisation), Clarabel's own solve time
and verification, and the ratio of the whole design to Clarabel's solve time (target for
the paper example: <= 2).  The cvxpy path is timed on the paper example as the baseline.

Then the certificate figures of issue 12: the Theorem 2 bound with the fixed 0.9 corner
fraction, with the corners chosen by the design (``design.corners: auto``, both rate
conditions) and with the design points searched (``design.points: auto``, budget 8), with
the extra design time of each (paper example; the N = 100 ring for the corners only).

Then (issue 23) the Theorem 2 design objective: per rate condition, the certified bounds
of the per-point design (``design.objective: bound``), of the joint design
(``design.objective: theorem2``) and of a single design point, with the design times of
both objectives measured in the same run (``design_s``: ``design_seconds``, what
``lpv synth`` reports; ``wall_s``: the whole ``synthesize`` with the certificate), for
the paper example (its 4 design points, and 8 and 12 equally spaced) and the N = 100 ring.

Usage: python bench/bench_synthesis.py [N ...]     (default: 20 100 1000)
       python bench/bench_synthesis.py --theorem2 [--repeat K] [--quick]   (issue 23 only)
"""

from __future__ import annotations

import copy
import dataclasses
import platform
import statistics
import sys
import time
from pathlib import Path

# the checkout's core first (as the tests import it), not an older installed copy
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lpv_core"))

from host import cpu_model  # noqa: E402

from lpv_core.design import synthesize  # noqa: E402
from lpv_core.families import ring_chain  # noqa: E402
from lpv_core.scenario import load_scenario, scenario_from_dict  # noqa: E402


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


def certificates(sc, search: bool) -> list[dict]:
    """Bounds with fixed and chosen corners (both rate conditions) and with searched points."""
    rows = []
    for cond in ("uniform", "pointwise"):
        sc.override_design(rate_condition=cond, corners="auto")
        d = synthesize(sc)
        c, ff = d.certificate, d.certificate["fixed_fraction"]
        rows.append({"scenario": sc.name, "N": sc.N, "rate_condition": cond,
                     "choice": "fixed 0.9", "M": len(d.points), "q": ff["q"],
                     "bound": ff["bound"], "extra_s": 0.0})
        rows.append({"scenario": sc.name, "N": sc.N, "rate_condition": cond,
                     "choice": "auto corners", "M": len(d.points), "q": c["q"],
                     "bound": c["bound"], "extra_s": d.timings["corners"],
                     "verified": c["verified"]})
        ff_u = ff["bound_uniform"]
        if ff_u is not None and c["bound"] is not None:
            rows[-1]["ratio"] = ff_u / c["bound"]
    if search:
        pts = sc.design.points
        sc.override_design(points="auto", max_points=8)
        t0 = time.perf_counter()
        d = synthesize(sc)
        wall = time.perf_counter() - t0
        c = d.certificate
        best4 = min((k for k in d.point_search["candidates"]
                     if k["bound"] is not None and len(k["points"]) > 1),
                    key=lambda k: k["bound"])
        rows.append({"scenario": sc.name, "N": sc.N, "rate_condition": "pointwise",
                     "choice": f"auto points ({len(d.point_search['candidates'])} candidates)",
                     "M": len(d.points), "q": c["q"], "bound": c["bound"], "extra_s": wall,
                     "verified": c["verified"]})
        rows.append({"scenario": sc.name, "N": sc.N, "rate_condition": "pointwise",
                     "choice": "best scheduled candidate (M > 1) of the search",
                     "M": len(best4["points"]), "q": best4["q"], "bound": best4["bound"],
                     "extra_s": wall, "points": best4["points"]})
        sc.override_design(points=pts)
    return rows


def _timed(sc, objective: str, cond: str, **changes) -> tuple[object, float, float]:
    """(design, wall seconds, CPU seconds of this process, all threads)."""
    sc = copy.copy(sc)
    sc.design = dataclasses.replace(sc.design, objective=objective, rate_condition=cond,
                                    **changes)
    t0, c0 = time.perf_counter(), time.process_time()
    d = synthesize(sc)
    return d, time.perf_counter() - t0, time.process_time() - c0


def theorem2_table(repeat: int = 2, quick: bool = False) -> None:
    """Issue 23: per-point, joint and single-point certificates; both objectives' times.

    ``quick``: the paper example's own points and the N = 100 ring only.
    """
    cases = [("paper_example", load_scenario("paper_example"), {}),
             ("paper_example, 8 points", load_scenario("paper_example"),
              {"points": None, "count": 8}),
             ("paper_example, 12 points", load_scenario("paper_example"),
              {"points": None, "count": 12}),
             ("ring_chain_100", scenario_from_dict(ring_chain(100, 0.365), "ring_chain_100"),
              {})]
    if quick:
        cases = [cases[0], cases[-1]]
    print("scenario | rate condition | M | per-point bound | joint bound (tau, q) | "
          "single-point bound | carried | verified | first-order d ln(bound)/d tau | "
          "design_s bound -> theorem2 (ratio) | wall_s bound -> theorem2 (ratio) | "
          "cpu_s bound -> theorem2 (ratio)")
    for name, sc, changes in cases:
        for cond in ("pointwise", "uniform"):
            t_b, t_t, w_b, w_t, c_b, c_t = [], [], [], [], [], []
            for _ in range(repeat):  # interleaved, so both see the same load
                db, wb, cb = _timed(sc, "bound", cond, **changes)
                dt, wt, ct = _timed(sc, "theorem2", cond, **changes)
                c_b.append(cb)
                c_t.append(ct)
                t_b.append(db.timings["design_seconds"])
                t_t.append(dt.timings["design_seconds"])
                w_b.append(wb)
                w_t.append(wt)
            c = dt.certificate
            o = c["objectives"]
            j = o["joint"]
            fo = dt.objective_search.get("first_order", {}).get("dlnbound_dtau")
            mb, mt = statistics.median(t_b), statistics.median(t_t)
            wb_, wt_ = statistics.median(w_b), statistics.median(w_t)
            cb_, ct_ = statistics.median(c_b), statistics.median(c_t)

            def b(v):
                return "n/a" if v is None else f"{v:.2f}"

            print(f"{name} | {cond} | {len(dt.points)} | {b(o['per_point'].get('bound'))} | "
                  f"{b(j.get('bound'))} ({j.get('tau', float('nan')):.3g}, "
                  f"{j.get('q', float('nan')):.3g}) | {b(o['single_point'].get('bound'))} | "
                  f"{o['carried']} | {c['verified']} | "
                  + ("-" if fo is None else f"{fo:+.3f}")
                  + f" | {mb:.2f} -> {mt:.2f} ({mt / mb:.2f}x) | "
                  f"{wb_:.2f} -> {wt_:.2f} ({wt_ / wb_:.2f}x) | "
                  f"{cb_:.2f} -> {ct_:.2f} ({ct_ / cb_:.2f}x)", flush=True)


def scheduled_gain_probe() -> None:
    """The paper example: what a gain that does vary with rho certifies (tau = TAU_PROBE)."""
    from lpv_core.design import place_corners, theorem2_certificate
    from lpv_core.joint import TAU_PROBE, JointSteps, joint_search

    for cond in ("pointwise", "uniform"):
        d, _, _ = _timed(load_scenario("paper_example"), "bound", cond)
        _, info = joint_search(d, JointSteps(theorem2_certificate, place_corners), probe=True)
        c = next(k for k in info["candidates"] if k["tau"] == TAU_PROBE)
        print(f"paper_example | {cond} | joint with tau = {TAU_PROBE:g} (gain varies with "
              f"rho, max norm(Y_s - Y_s+1) = {c['max_dY']:.4f}): q = {c['q']:.4f}, bound = "
              f"{c['bound']:.2f}", flush=True)


def main(argv: list[str]) -> None:
    print(f"# bench_synthesis  {time.strftime('%Y-%m-%d %H:%M')}  "
          f"{cpu_model()}  python {platform.python_version()}")
    if "--theorem2" in argv:
        k = argv.index("--repeat") + 1 if "--repeat" in argv else None
        theorem2_table(int(argv[k]) if k else 2, quick="--quick" in argv)
        scheduled_gain_probe()
        return
    sizes = [int(a) for a in argv] or [20, 100, 1000]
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
    print()
    print("scenario | N | rate condition | corners / points | M | q | bound | extra_s | "
          "verified | fixed-0.9 uniform bound / bound")
    crows = certificates(load_scenario("paper_example"), search=True)
    crows += certificates(scenario_from_dict(ring_chain(100, 0.365), "ring_chain_100"),
                          search=False)
    for r in crows:
        b = "n/a" if r["bound"] is None else f"{r['bound']:.2f}"
        print(f"{r['scenario']} | {r['N']} | {r['rate_condition']} | {r['choice']} | {r['M']} | "
              f"{r['q']:.4f} | {b} | {r['extra_s']:.3f} | {r.get('verified', '-')} | "
              + (f"{r['ratio']:.2f}x" if "ratio" in r else "-")
              + (f" | points {', '.join(f'{x:+.3f}' for x in r['points'])}"
                 if "points" in r else ""), flush=True)
    print()
    theorem2_table()
    scheduled_gain_probe()


if __name__ == "__main__":
    main(sys.argv[1:])

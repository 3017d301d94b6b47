# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv`` command line: the ROS-free verbs (synth, simulate, montecarlo, sampling, scenarios).

Errors in the user's input are reported as one line ``lpv: error: ...`` with exit code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .errors import LPVError

__all__ = ["main"]


def _progress(quiet: bool):
    def say(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)
    return say


def _design(args, say):
    from .design import synthesize
    from .scenario import load_scenario

    sc = load_scenario(args.scenario)
    if getattr(args, "objective", None):
        sc.design["objective"] = args.objective
    if getattr(args, "corner_fraction", None) is not None:
        if not 0 < args.corner_fraction < 1:
            raise LPVError("--corner-fraction must lie in (0, 1)")
        sc.design["corner_fraction"] = sc.design["corners"] = args.corner_fraction
    if getattr(args, "corners", None) is not None:  # 'auto' or a fixed fraction
        if args.corners != "auto":
            try:
                frac = float(args.corners)
            except ValueError:
                raise LPVError("--corners expects 'auto' or a fraction in (0, 1)") from None
            if not 0 < frac < 1:
                raise LPVError("--corners must be 'auto' or lie in (0, 1)")
            sc.design["corner_fraction"] = frac
        sc.design["corners"] = args.corners if args.corners == "auto" else frac
    if getattr(args, "rate_condition", None):
        sc.design["rate_condition"] = args.rate_condition
    if getattr(args, "points", None) == "auto":
        sc.design["points"] = "auto"
    if getattr(args, "max_points", None) is not None:
        sc.design["max_points"] = args.max_points
    say(f"scenario {sc.name} ({sc.source}): N = {sc.N} followers, "
        f"{len(sc.coupling)} coupling edges, {len(sc.comm_edges)} communication edges, "
        f"pinned {sc.pinned}")
    if getattr(args, "backend", None):
        sc.design["backend"] = args.backend
    return synthesize(sc, progress=say)


def _start(args):
    """Progress printer, the (created) output folder and the design of a scenario verb."""
    say = _progress(args.quiet)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return say, out, _design(args, say)


def cmd_synth(args) -> int:
    from .gains import schedule_dict
    from .report import report_markdown, synthesis_report, write_json

    say, out, d = _start(args)
    rep = synthesis_report(d, d.scenario.design["backend"], d.timings["design_seconds"])
    say("writing gain tables")
    key = None
    if getattr(args, "key_file", None):
        from .integrity import load_or_make_key

        key, created = load_or_make_key(args.key_file)
        if created:
            say(f"{args.key_file} did not exist: wrote a new random key (mode 0600)")
    write_json(out / "schedule.json", schedule_dict(d, key=key))
    write_json(out / "report.json", rep)
    (out / "report.md").write_text(report_markdown(rep))
    try:
        from .plots import schedule_figure

        grid, vals, _ = d.tables("interpolated")
        sgrid, svals, _ = d.tables("switching")
        schedule_figure(grid, vals, d.points, d.corners, out / "gain_schedule.png",
                        switching=(sgrid, svals), shape=(d.scenario.p, d.scenario.n))
    except ImportError:
        pass
    cert = d.certificate
    g = "guaranteed" if cert["guaranteed"] else f"NO guarantee ({cert['reason']})"
    print(f"{d.scenario.name}: {len(d.points)} design points solved and verified "
          f"(max eig Pi = {max(s.max_eig_pi for s in d.solutions):.3e}); eta = {cert['eta']:.4g}, "
          f"varrho = {cert['varrho']:.4g} (paper formula {cert['varrho_paper_formula']:.4g}), "
          f"q = {cert['q']:.4g}, bound = "
          f"{'n/a' if cert['bound'] is None else format(cert['bound'], '.4f')} "
          f"[{g}]; design {d.timings['design_seconds']:.2f} s -> {out}/schedule.json, report.json")
    ff = cert.get("fixed_fraction")
    if ff:
        print(f"corners {d.corner_choice['mode']} ({cert['rate_condition']} rate condition): "
              f"bound {_num(cert['bound'])} (uniform eq. TH3: {_num(cert['bound_uniform'])}); "
              f"fixed fraction {ff['fraction']:g} would give {_num(ff['bound'])} "
              f"(uniform: {_num(ff['bound_uniform'])})")
    return 0


def _num(v) -> str:
    return "n/a" if v is None else f"{v:.4f}"


def cmd_simulate(args) -> int:
    from .plots import paper_figures
    from .report import write_json
    from .simulate import open_loop, simulate_continuous, simulate_sampled, summary, tables_of

    say, out, d = _start(args)
    sc = d.scenario
    t0 = time.perf_counter()
    say(f"continuous closed loop, interpolated gains, [0, {sc.simulation['horizon']:g}] s")
    a = simulate_continuous(d, "interpolated")
    say("continuous closed loop, switching gains")
    b = simulate_continuous(d, "switching")
    say("open loop (accelerations without control)")
    o = open_loop(sc)
    say(f"sampled closed loop, zero-order hold at h = {1e3 * sc.simulation['period']:g} ms")
    tabs, nb, pn = tables_of(d, "interpolated")
    s = simulate_sampled(sc, tabs, nb, pn)
    sa, sb, ss = summary(a), summary(b), summary(s)
    bound = d.certificate.get("bound")
    res = {
        "scenario": sc.name, "scenario_hash": sc.content_hash(),
        "horizon": sc.simulation["horizon"], "uncertainty": sc.uncertainty,
        "J_interpolated": sa["J"], "J_switching": sb["J"], "J_sampled": ss["J"],
        "period": sc.simulation["period"], "bound": bound,
        "bound_paper_formula": d.certificate.get("bound_paper_formula"),
        "below_bound": bool(bound is not None and sa["J"] <= bound),
        "rel_distance_min": sa["rel_distance_min"], "rel_distance_max": sa["rel_distance_max"],
        "max_abs_u_interpolated": sa["max_abs_u"], "max_abs_u_switching": sb["max_abs_u"],
        "final_error_norm": sa["final_error_norm"],
        "sim_seconds": time.perf_counter() - t0,
    }
    write_json(out / "simulation.json", res)
    say("drawing the paper's figures")
    figs = paper_figures(a, b, o, out, title_prefix=f"{sc.name}: ")
    res["figures"] = figs
    write_json(out / "simulation.json", res)
    print(f"{sc.name}: J_interpolated = {sa['J']:.4f}, J_switching = {sb['J']:.4f}, "
          f"J_sampled(h={1e3 * sc.simulation['period']:g} ms) = {ss['J']:.4f}, bound = "
          f"{'n/a' if bound is None else f'{bound:.4f}'}; relative distance in "
          f"[{sa['rel_distance_min']:.4f}, {sa['rel_distance_max']:.4f}] m "
          f"-> {out}/simulation.json")
    return 0


def cmd_montecarlo(args) -> int:
    from .analysis import monte_carlo
    from .report import write_json

    say, out, d = _start(args)
    say(f"Monte Carlo: {args.draws} random piecewise-constant Delta(t) draws")
    res = monte_carlo(d, draws=args.draws, seed=args.seed, uclass=args.uclass, per=args.per,
                      hold=args.hold, progress=say)
    write_json(out / "montecarlo.json", res)
    try:
        from .plots import monte_carlo_figure

        monte_carlo_figure(res["J"], res["bound"], out / "montecarlo.png")
    except ImportError:
        pass
    b = res["bound"]
    print(f"{d.scenario.name}: J in [{res['J_min']:.4f}, {res['J_max']:.4f}] over {args.draws} "
          f"draws; bound {'n/a' if b is None else f'{b:.4f}'} "
          f"({'all below' if res['all_below_bound'] else 'NOT all below / no bound'}); "
          f"relative distance in [{res['rel_distance_min']:.4f}, {res['rel_distance_max']:.4f}] m")
    return 0


def cmd_sampling(args) -> int:
    from .analysis import sampling_check
    from .report import write_json

    say, out, d = _start(args)
    say("sampled-data check: largest control period h")
    res = sampling_check(d, tol=args.tol, progress=say)
    write_json(out / "sampling.json", res)

    def ms(h):
        return "none" if h is None else f"{1e3 * h:.2f} ms"

    print(f"{d.scenario.name}: sampled loop stable up to h = {ms(res['h_max_stable'])}, within "
          f"{100 * args.tol:g}% of continuous J up to h = {ms(res['h_max_within_tol'])}; "
          f"at h = {ms(res['period'])}: gap {100 * res['gap_at_period']:.3f}%")
    return 0


def cmd_run(args) -> int:
    try:
        from lpv_bringup.runner import RunError, run_from_args
    except ImportError:
        raise LPVError("`lpv run` needs the ROS 2 workspace: run `bash tools/setup.sh`, then "
                       "`source tools/ros_env.sh`") from None
    try:
        return run_from_args(args)
    except RunError as exc:
        raise LPVError(str(exc)) from None


# --- analyze (recorded runs) ------------------------------------------------------------
def cmd_analyze(args) -> int:
    """``lpv analyze BAG [BAG2]``: J, distances, inputs and figures of recorded runs."""
    from .analyze import analyze

    say = _progress(args.quiet)
    res = analyze(args.bags, args.out, scenario=args.scenario, namespace=args.namespace,
                  uncertainty=args.uncertainty, seed=args.seed, period=args.period,
                  figures=not args.no_figures, open_loop=not args.no_open_loop,
                  repair=args.repair, say=say)
    sw = (f", J_switching = {res['J_switching']:.6f}" if "J_switching" in res
          and res["J_switching"] != res["J"] else "")
    live = (f" (live {res['J_live']:.6f}, rel. diff {res['J_live_rel_diff']:.1e})"
            if "J_live" in res else "")
    print(f"{res['scenario']} ({res['mode']}, {res['steps']} steps, h = "
          f"{1e3 * res['period']:g} ms{'' if res['complete'] else ', INCOMPLETE'}): "
          f"J = {res['J']:.6f}{live}{sw}; relative distance in "
          f"[{res['rel_distance_min']:.4f}, {res['rel_distance_max']:.4f}] m, max |u| = "
          f"{res['max_abs_u']:.4g} -> {Path(args.out) / 'analysis.json'}")
    return 0
# --- end analyze -----------------------------------------------------------------------


def cmd_scenarios(args) -> int:
    from .scenario import builtin_scenarios, load_scenario

    for name in builtin_scenarios():
        sc = load_scenario(name)
        print(f"{name}: {sc.description or sc.name} (N = {sc.N})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpv", description="Gain-scheduled leader-follower tracking for interconnected "
        "LPV systems (Cheng & Ugrinovskii): offline synthesis, reference simulation, analysis.")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    def common(sp, out_default):
        sp.add_argument("scenario",
                        help="scenario YAML file or built-in name (e.g. paper_example)")
        sp.add_argument("--out", default=out_default,
                        help=f"output folder (default {out_default})")
        sp.add_argument("--backend", choices=["clarabel", "cvxpy"],
                        help="override design.backend: direct Clarabel conic data (the "
                             "default) or cvxpy")
        sp.add_argument("--objective", choices=["bound", "feasibility"],
                        help="override the scenario's LMI objective")
        sp.add_argument("--corner-fraction", type=float, dest="corner_fraction",
                        help="fixed centred corner fraction (same as --corners FRACTION)")
        sp.add_argument("--corners", help="'auto' (default: chosen for the smallest bound) or "
                        "a fixed centred fraction of each overlap")
        sp.add_argument("--rate-condition", choices=["pointwise", "uniform"],
                        dest="rate_condition", help="Theorem 2 rate condition (default pointwise)")
        sp.add_argument("--points", choices=["auto"],
                        help="search the design points (up to --max-points) for the best bound")
        sp.add_argument("--max-points", type=int, dest="max_points",
                        help="budget of design.points: auto (default 8)")
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress output")

    s = sub.add_parser("synth", help="design the gain schedule: schedule.json, report.json/.md",
                       description="Solve Theorem 1 at every design point, interpolate (Lemma 1), "
                       "certify (Theorem 2); write DIR/schedule.json, DIR/report.json, "
                       "DIR/report.md and DIR/gain_schedule.png.")
    common(s, "out")
    s.add_argument("--key", dest="key_file",
                   help="sign the schedule with this shared key file (HMAC-SHA256; a new "
                        "random key is written if FILE is missing): agents started with "
                        "the key accept only schedules signed with it")
    s.set_defaults(func=cmd_synth)
    s = sub.add_parser("simulate", help="reference simulation and the paper's figures",
                       description="Continuous closed loops (interpolated and switching), open "
                       "loop and the sampled loop; write DIR/simulation.json and the figures.")
    common(s, "out")
    s.set_defaults(func=cmd_simulate)
    s = sub.add_parser("montecarlo", help="J over random Delta(t) draws against the bound",
                       description="Monte Carlo over random piecewise-constant Delta(t).")
    common(s, "out")
    s.add_argument("--draws", type=int, default=10, help="number of draws (default 10)")
    s.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    s.add_argument("--class", dest="uclass", choices=["unit_interval", "unit_ball"],
                   help="Delta range [0, 1] or [-1, 1] (default: the scenario's)")
    s.add_argument("--per", choices=["spring", "edge"], help="one Delta per spring or per edge")
    s.add_argument("--hold", type=float, help="hold time of each draw [s]")
    s.set_defaults(func=cmd_montecarlo)
    s = sub.add_parser("sampling", help="largest control period h for the sampled loop",
                       description="Largest ZOH period h keeping the loop stable and J within "
                       "tol of the continuous J.")
    common(s, "out")
    s.add_argument("--tol", type=float, default=0.01, help="relative J tolerance (default 0.01)")
    s.set_defaults(func=cmd_sampling)
    s = sub.add_parser("run", help="the live ROS 2 network: gain server, plant, N agents",
                       description="Run a scenario as a live ROS 2 node network (lpv_bringup) "
                       "and write DIR/run.json.")
    try:
        from lpv_bringup.runner import build_parser as run_parser

        run_parser(s)
    except ImportError:  # without the workspace: parse enough to say what is missing
        s.add_argument("scenario")
        s.add_argument("rest", nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_run)
    # --- analyze ---
    s = sub.add_parser("analyze", help="analyse recorded run bags: J, distances, figures",
                       description="Read one or two rosbag2 bags of live runs (an interpolated "
                       "and a switching run), recompute J with the plant's integrator from the "
                       "recorded states and inputs, write DIR/analysis.json and the paper's "
                       "figures. A bag cut by a killed recorder is rebuilt with --repair.")
    s.add_argument("bags", nargs="+", metavar="BAG", help="bag directory (one or two)")
    s.add_argument("--out", default="out/analysis", help="output folder (default out/analysis)")
    s.add_argument("--scenario", help="scenario name or YAML (default: the gain schedule's)")
    s.add_argument("--namespace", help="namespace of the network's topics, if several")
    s.add_argument("--uncertainty", choices=["nominal", "constant", "random"],
                   help="Delta(t) model the plant overrode the scenario's with")
    s.add_argument("--seed", type=int, help="seed of the random Delta(t) (with --uncertainty)")
    s.add_argument("--period", type=float, help="control period h [s] (default: from stamps)")
    s.add_argument("--repair", action="store_true",
                   help="first rebuild bags that were not finalized (recorder killed)")
    s.add_argument("--no-figures", dest="no_figures", action="store_true",
                   help="numbers only")
    s.add_argument("--no-open-loop", dest="no_open_loop", action="store_true",
                   help="skip the 'without control' panel (a u = 0 reference simulation)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    s.set_defaults(func=cmd_analyze)
    # --- end analyze ---
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=cmd_scenarios)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``lpv``."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LPVError as exc:
        if args.debug:
            raise
        print(f"lpv: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lpv: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug or a numerical failure: one line unless --debug
        if args.debug:
            raise
        print(f"lpv: error: unexpected {type(exc).__name__}: {exc} (re-run with --debug for "
              "the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

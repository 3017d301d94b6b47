# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv`` command line: the core verbs and the verbs other packages plug in.

lpv_core defines the ROS-free verbs (synth, simulate, montecarlo, max-period, scenarios;
``sampling`` is the old name of max-period).
Other packages add verbs through the entry-point group :data:`VERB_GROUP`, as ros2cli and
colcon grow their commands: an entry point ``name = module:register`` names a callable
``register(subparsers) -> handler`` that adds the subparser ``name`` and returns the
function ``handler(args) -> int`` that runs it (lpv_bringup adds ``run``, lpv_recorder
``record``, lpv_analysis ``analyze``, lpv_bag ``repair`` this way).  lpv_core never
imports those packages; a verb whose plugin is not installed, or does not load, is one
line naming what to install.

Errors in the user's input are reported as one line ``lpv: error: ...`` with exit code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from importlib import metadata
from pathlib import Path

from .threads import hold_blas

hold_blas()  # `python -m lpv_core.cli` too: before anything below loads numpy

from . import stop_request  # noqa: E402
from .argtypes import OneLineParser, check_key_file, check_out_dir, integer, number  # noqa: E402
from .errors import LPVError  # noqa: E402
from .jsondata import finite_or_none as _finite  # noqa: E402
from .progress import cli_output, logger  # noqa: E402

__all__ = ["VERB_GROUP", "PLUGIN_VERBS", "add_plugin_verbs", "verb_needs", "build_parser", "main"]

#: Entry-point group of the verbs other packages add to ``lpv``.
VERB_GROUP = "lpv.verbs"
#: Verbs the project's other packages add, and the package that provides each (named in
#: the error when it is not installed).
PLUGIN_VERBS = {"run": "lpv_bringup", "analyze": "lpv_analysis", "repair": "lpv_bag",
                "record": "lpv_recorder"}
_INSTALL_HINT = ("build the ROS 2 workspace (bash tools/setup_ros.sh .venv) and `source "
                 "tools/ros_env.sh`")


def verb_needs(verb: str, exc: ImportError) -> LPVError:
    """The one-line error of a plugin verb whose handler's module does not import.

    A plugin registers its verb without importing what the verb runs on (rclpy, the bag
    libraries); its handler turns an :class:`ImportError` of those into this error.
    """
    return LPVError(f"`lpv {verb}` needs {exc.name or exc}, which does not import here: build "
                    "the workspace (bash tools/setup_ros.sh .venv) and `source "
                    "tools/ros_env.sh`")


_log = logger("cli")
#: Verbs that may draw into their ``--out`` folder, and so load matplotlib (``lpv run``'s
#: runner keeps its own, and its nodes', in OUT/logs/matplotlib already).
_DRAWING_VERBS = frozenset({"synth", "simulate", "montecarlo", "max-period", "sampling",
                            "analyze"})


def _keep_matplotlib(verb: str | None, args: argparse.Namespace) -> bool:
    """Point matplotlib's config and cache at ``OUT/logs/matplotlib`` unless the user chose.

    matplotlib reads ``MPLCONFIGDIR`` when it is first imported (after every input check,
    so nothing is made for a refused OUT) and would otherwise build its font cache in
    ``~/.cache/matplotlib``: a verb's folder holds everything it wrote, as a run's does.
    A user's own ``MPLCONFIGDIR`` is kept.

    Returns
    -------
    bool
        Whether it was set here (:func:`main` removes it again when the verb returns).
    """
    out = getattr(args, "out", None)
    if verb not in _DRAWING_VERBS or not out or "MPLCONFIGDIR" in os.environ:
        return False
    os.environ["MPLCONFIGDIR"] = str((Path(out) / "logs" / "matplotlib").resolve())
    return True


def _overrides(args) -> dict:
    """The ``design`` settings the command line overrides (validated again when applied)."""
    changes = {}
    if getattr(args, "objective", None):
        changes["objective"] = args.objective
    if getattr(args, "corner_fraction", None) is not None:
        if not 0 < args.corner_fraction < 1:
            raise LPVError("--corner-fraction must lie in (0, 1)")
        changes["corner_fraction"] = changes["corners"] = args.corner_fraction
    if getattr(args, "corners", None) is not None:  # 'auto' or a fixed fraction
        if args.corners == "auto":
            changes["corners"] = "auto"
        else:
            try:
                frac = float(args.corners)
            except ValueError:
                raise LPVError("--corners expects 'auto' or a fraction in (0, 1)") from None
            if not 0 < frac < 1:
                raise LPVError("--corners must be 'auto' or lie in (0, 1)")
            changes["corner_fraction"] = changes["corners"] = frac
    if getattr(args, "rate_condition", None):
        changes["rate_condition"] = args.rate_condition
    if getattr(args, "points", None) == "auto":
        changes["points"] = "auto"
    if getattr(args, "max_points", None) is not None:
        changes["max_points"] = args.max_points
    if getattr(args, "backend", None):
        changes["backend"] = args.backend
    return changes


def _scenario(args):
    """The scenario of a scenario verb with its design overrides (read and checked, no solve)."""
    from .limits import DEFAULT_LIMITS
    from .scenario import load_scenario

    sc = load_scenario(args.scenario,
                       limits=DEFAULT_LIMITS.with_overrides(getattr(args, "limit", None)))
    changes = _overrides(args)
    if changes:
        sc.override_design(**changes)
    return sc


def _design(args, sc=None):
    from .design import synthesize

    sc = _scenario(args) if sc is None else sc
    _log.info(f"scenario {sc.name} ({sc.source}): N = {sc.N} followers, "
              f"{len(sc.coupling)} coupling edges, {len(sc.comm_edges)} communication edges, "
              f"pinned {sc.pinned}")
    return synthesize(sc, solver_verbose=getattr(args, "solver_verbose", False))


def _start(args):
    """Progress output, the (created) output folder and the design of a scenario verb.

    Every input is checked before the folder is made and the first point is solved: the
    output folder, the scenario, its overrides and limits, and the key (``args.key``, set
    here: the key of an existing ``--key`` file, else None).
    """
    cli_output(args.quiet)
    out = check_out_dir(args.out)
    sc = _scenario(args)
    args.key = check_key_file(args.key_file) if getattr(args, "key_file", None) else None
    refuse_links(out)  # before anything is written there
    out.mkdir(parents=True, exist_ok=True)
    return _log.info, out, _design(args, sc)


def refuse_links(out: Path) -> None:
    """Refuse an output folder with a symbolic link inside (one line, exit 2).

    Raises
    ------
    LPVError
        Naming the first link and where it points.
    """
    from .jsondata import links_in

    links = links_in(out)
    if links:
        raise LPVError(f"{links[0]} is a symbolic link (to {os.readlink(links[0])}): lpv "
                       f"writes only regular files in its output folder; remove it"
                       + (f" and {len(links) - 1} more" if len(links) > 1 else ""))


#: What ``lpv synth --try-harder`` tries, in order, when the scenario's own design gives no
#: Theorem 2 guarantee: (the options as typed, the design settings they change).  Each is a
#: design choice that can change q of eq. (condition TH3) without changing the problem:
#: the design points (decision 14), then the joint objective (errata 4,
#: docs/theorem2-design.md), then both.  A slower rho(t) changes the problem: hint only.
TRY_HARDER = (("--points auto", {"points": "auto"}),
              ("--objective theorem2", {"objective": "theorem2"}),
              ("--points auto --objective theorem2", {"points": "auto",
                                                       "objective": "theorem2"}))


def _in_effect(settings, changes: dict) -> bool:
    """Whether every setting of ``changes`` already has that value in ``settings``."""
    return settings is not None and all(getattr(settings, k) == v for k, v in changes.items())


def guarantee_hints(cert: dict, settings=None) -> list[str]:
    """What could give a design without a Theorem 2 guarantee one, most promising first.

    Only what is not in effect already is named: the design options of
    :data:`TRY_HARDER` (the design points searched, the joint objective), the proof's
    rate condition if the uniform one is used, corners chosen if fixed, then a slower
    rho(t) (the largest sup abs(rho_dot) with q < 1, eq. condition TH3).

    Parameters
    ----------
    cert : dict
        The design's certificate (``Design.certificate``).
    settings : DesignSettings, optional
        The design settings in effect; None names every option.

    Returns
    -------
    list of str
        One clause per hint.
    """
    from .validate import MAX_DESIGN_POINTS

    hints = []
    for typed, changes in TRY_HARDER[:2]:
        if not _in_effect(settings, changes):
            hints.append(typed)
    if settings is not None and settings.points == "auto" \
            and settings.max_points < MAX_DESIGN_POINTS:
        hints.append(f"a larger --max-points (now {settings.max_points})")
    if settings is None or settings.rate_condition != "pointwise":
        hints.append("--rate-condition pointwise (the proof's rate condition along rho(t))")
    if settings is None or settings.corners != "auto":
        hints.append("--corners auto")
    limit = cert.get("rho_dot_limit")
    hints.append(f"rho(t) slower than sup|rho_dot| = {limit:.4g}, where q < 1"
                 if limit is not None and 0 < limit < float("inf") else "a slower rho(t)")
    return hints


def no_guarantee_hint(cert: dict, settings=None) -> str:
    """What could give a design without a Theorem 2 guarantee one, in a clause.

    Parameters
    ----------
    cert : dict
        The design's certificate.
    settings : DesignSettings, optional
        The design settings in effect: options already in effect are not named.

    Returns
    -------
    str
        ``"a guarantee may come from A, B or C"``, and where ``--try-harder`` has an
        option left to try, that it tries them in order.
    """
    hints = guarantee_hints(cert, settings)
    text = "a guarantee may come from " + (
        hints[0] if len(hints) == 1 else ", ".join(hints[:-1]) + " or " + hints[-1])
    if any(not _in_effect(settings, ch) for _, ch in TRY_HARDER):
        text += "; --try-harder tries the design options in order"
    return text


def _try_harder(args, d, say):
    """The first guaranteed design of :data:`TRY_HARDER`, or ``d``; and what was tried.

    Returns
    -------
    (Design, dict)
        The design kept, and ``{"default": ..., "attempts": [...], "took": typed or
        None}`` for report.json and schedule.json (how the schedule was made).
    """
    from .design import synthesize

    def outcome(dd):
        c = dd.certificate
        return {"guaranteed": bool(c["guaranteed"]), "q": c["q"], "bound": c["bound"],
                "design_points": list(dd.points)}

    made = {"default": outcome(d), "attempts": [], "took": None}
    for typed, changes in TRY_HARDER:
        if _in_effect(d.scenario.design, changes):
            continue  # already what the default design did
        sc = _scenario(args)
        sc.override_design(**changes)
        say(f"try-harder: {typed}")
        try:
            dd = synthesize(sc, solver_verbose=getattr(args, "solver_verbose", False))
        except LPVError as exc:  # e.g. Theorem 1 infeasible at a point it chose
            made["attempts"].append({"options": typed, "guaranteed": False,
                                     "error": str(exc)})
            continue
        made["attempts"].append({"options": typed, **outcome(dd)})
        if dd.certificate["guaranteed"]:
            made["took"] = typed
            return dd, made
    return d, made


def _check_own_proof(d, sched: dict, say) -> None:
    """The schedule about to be written, held against its proof as every reader will.

    The synthesis keeps a design point only by the proof's own test
    (:func:`lpv_core.proof.lmi_certified`), so this passes; it is the last word before
    anything is written: ``lpv synth`` never writes a schedule that
    :func:`lpv_core.proof.verify_proof` (the gain server, ``lpv run``, the agents) refuses.
    """
    from .proof import verify_proof

    try:
        got = verify_proof(d.scenario, sched, "the synthesized schedule")
    except LPVError as exc:
        raise LPVError(f"{exc}; the design does not pass its own proof check: nothing "
                       "written") from None
    say(f"schedule checked against its proof as its readers will (max eig Pi = "
        f"{got['max_eig_pi']:.3e}, {got['seconds']:.2f} s)")


def cmd_synth(args) -> int:
    from .gains import schedule_dict
    from .jsondata import write_text_atomic
    from .report import report_markdown, synthesis_report, write_json

    say, out, d = _start(args)
    made = None
    if args.try_harder and not d.certificate["guaranteed"]:
        d, made = _try_harder(args, d, say)
    rep = synthesis_report(d, d.scenario.design.backend, d.timings["design_seconds"])
    if made is not None:
        rep["try_harder"] = made
    say("writing gain tables")
    key = args.key  # checked before the solve; a missing key file is made only now
    if args.key_file and key is None:
        from .integrity import load_or_make_key

        key, created = load_or_make_key(args.key_file)
        if created:
            say(f"{args.key_file} did not exist: wrote a new random key (mode 0600)")
    sched = schedule_dict(d, key=key)
    if made is not None:  # how it was made, under the file digest (and signature)
        from .integrity import seal_schedule

        sched = seal_schedule({**sched, "try_harder": made}, key)
    _check_own_proof(d, sched, say)
    write_json(out / "schedule.json", sched)
    write_json(out / "report.json", rep)
    write_text_atomic(out / "report.md", report_markdown(rep))
    from .plots import rho_delta_figure, schedule_figure

    grid, vals, _ = d.tables("interpolated")
    sgrid, svals, _ = d.tables("switching")
    schedule_figure(grid, vals, d.points, d.corners, out / "gain_schedule.png",
                    switching=(sgrid, svals), shape=(d.scenario.p, d.scenario.n),
                    followers={i: float(d.graphs.vartheta[i])
                               for i in range(1, d.scenario.N + 1)})
    rho_delta_figure(d.scenario, out / "rho_delta.png", design_points=d.points)
    cert = d.certificate
    if cert["guaranteed"] and _finite(cert["bound"]) is not None:
        g = f"bound = {cert['bound']:.4f} [guaranteed]"
    else:  # no bound: the sentence says why and what may give one, never "n/a"
        why = "; ".join(w for w in (cert.get("reason"),
                                    no_guarantee_hint(cert, d.scenario.design)) if w)
        g = f"no Theorem 2 guarantee ({why})"
    if made is not None:
        tried = "; ".join(f"{a['options']}: " + ("guaranteed" if a["guaranteed"] else
                                                  a.get("error") or f"q = {a['q']:.4g}")
                          for a in made["attempts"])
        print(f"try-harder: the scenario's design has no guarantee (q = "
              f"{made['default']['q']:.4g}); tried {tried or 'nothing left to try'}; "
              + (f"took {made['took']}" if made["took"] else
                 "none is guaranteed: kept the scenario's design"))
    print(f"{d.scenario.name}: {len(d.points)} design points solved and verified "
          f"(max eig Pi = {max(s.max_eig_pi for s in d.solutions):.3e}); eta = "
          f"{_g(cert['eta'])}, varrho = {_g(cert['varrho'])} (paper formula "
          f"{_g(cert['varrho_paper_formula'])}), q = {_g(cert['q'])}, {g}; design "
          f"{d.timings['design_seconds']:.2f} s -> {out}/schedule.json, report.json")
    ff = cert.get("fixed_fraction")
    if ff:
        print(_corners_line(d.corner_choice["mode"], cert, ff))
    return 0


def _g(v, fmt: str = ".4g") -> str:
    """A number for a printed line: never 'nan' or 'inf'."""
    x = _finite(v)
    return "not finite" if x is None else format(x, fmt)


def _bound_words(bound, q) -> str:
    """A Theorem 2 bound, or that there is none and, where it says why, its q >= 1."""
    b = _finite(bound)
    if b is not None:
        return f"{b:.4f}"
    qq = _finite(q)
    return "no Theorem 2 guarantee" + (f" (q = {qq:.4g} >= 1)" if qq is not None and qq >= 1
                                       else "")


def _corners_line(mode: str, cert: dict, ff: dict) -> str:
    """``lpv synth``'s second line: the bound of the corners chosen beside the alternatives.

    The carried design's bound under its rate condition and the uniform one (eq.
    condition TH3), and those of the fixed-fraction corners; where none is guaranteed the
    line says so once, with the q of each (a guarantee needs q < 1), never "n/a".
    """
    head = f"corners {mode} ({cert['rate_condition']} rate condition): "
    rows = [(cert.get("bound"), cert.get("q")), (cert.get("bound_uniform"),
                                                  cert.get("q_uniform")),
            (ff.get("bound"), ff.get("q")), (ff.get("bound_uniform"), ff.get("q_uniform"))]
    frac = f"fixed fraction {ff['fraction']:g}"
    if all(_finite(b) is None for b, _ in rows):
        q = [_g(q) for _, q in rows]
        return (head + f"no Theorem 2 guarantee (q = {q[0]}; uniform eq. TH3: q = {q[1]}); "
                f"{frac}: none either (q = {q[2]}; uniform: q = {q[3]}); a guarantee needs "
                "q < 1")
    w = [_bound_words(b, q) for b, q in rows]
    first = f"bound {w[0]}" if _finite(rows[0][0]) is not None else w[0]
    return (head + f"{first} (uniform eq. TH3: {w[1]}); {frac} would give {w[2]} "
            f"(uniform: {w[3]})")


def _scheduled_design(args):
    """``lpv simulate --schedule FILE``: the design the schedule's proof gives, checked.

    The scenario is the one given (its hash must be the schedule's) or the one the
    schedule carries; the gains are held against their proof (:func:`lpv_core.proof.
    proved_design`); nothing is solved.
    """
    from .gains import load_schedule
    from .proof import proved_design

    cli_output(args.quiet)
    out = check_out_dir(args.out)
    if _overrides(args):
        raise LPVError("--schedule FILE fixes the design: drop the design options "
                       "(--corners, --points, --objective, ...) or synthesize anew")
    sc = _scenario(args) if args.scenario else None
    sched = load_schedule(args.schedule)  # digests first: one line for a damaged file
    d, checked = proved_design(sched.raw, args.schedule, scenario=sc)
    refuse_links(out)
    out.mkdir(parents=True, exist_ok=True)
    _log.info(f"using --schedule {args.schedule} (scenario {d.scenario.name}, hash "
              f"{d.scenario.content_hash()[:12]}, proof checked in {checked['seconds']:.2f} s, "
              "no synthesis)")
    return _log.info, out, d


def cmd_simulate(args) -> int:
    from .report import write_json
    from .simulate import open_loop, simulate_continuous, simulate_sampled, summary, tables_of

    if args.schedule:
        say, out, d = _scheduled_design(args)
    elif args.scenario:
        say, out, d = _start(args)
    else:
        raise LPVError("give a scenario (a YAML file or a built-in name) or --schedule FILE")
    # after the checks: matplotlib makes its cache folder
    from .plots import paper_figures, rho_delta_figure
    sc = d.scenario
    t0 = time.perf_counter()
    say(f"continuous closed loop, interpolated gains, [0, {sc.simulation.horizon:g}] s")
    a = simulate_continuous(d, "interpolated")
    say("continuous closed loop, switching gains")
    b = simulate_continuous(d, "switching")
    say("open loop (accelerations without control)")
    o = open_loop(sc)
    say(f"sampled closed loop, zero-order hold at h = {1e3 * sc.simulation.period:g} ms")
    tabs, nb, pn = tables_of(d, "interpolated")
    s = simulate_sampled(sc, tabs, nb, pn)
    sa, sb, ss = summary(a), summary(b), summary(s)
    bound = d.certificate.get("bound")
    res = {
        "scenario": sc.name, "scenario_hash": sc.content_hash(),
        "horizon": sc.simulation.horizon, "uncertainty": sc.uncertainty,
        "J_interpolated": sa["J"], "J_switching": sb["J"], "J_sampled": ss["J"],
        "period": sc.simulation.period, "bound": bound,
        "bound_paper_formula": d.certificate.get("bound_paper_formula"),
        "below_bound": bool(bound is not None and sa["J"] <= bound),
        "rel_distance_min": sa["rel_distance_min"], "rel_distance_max": sa["rel_distance_max"],
        "max_abs_u_interpolated": sa["max_abs_u"], "max_abs_u_switching": sb["max_abs_u"],
        "final_error_norm": sa["final_error_norm"],
        "sim_seconds": time.perf_counter() - t0,
        "schedule": str(args.schedule) if args.schedule else None,
    }
    write_json(out / "simulation.json", res)
    say("drawing the paper's figures")
    figs = paper_figures(a, b, o, out, title_prefix=f"{sc.name}: ")
    # rho(t) in Gamma and the Delta(t) the loops ran with, as `lpv synth` draws it
    rho_delta_figure(sc, out / "rho_delta.png", design_points=d.points)
    figs["rho_delta"] = "rho_delta.png"
    res["figures"] = figs
    write_json(out / "simulation.json", res)
    print(f"{sc.name}: J_interpolated = {sa['J']:.4f}, J_switching = {sb['J']:.4f}, "
          f"J_sampled(h={1e3 * sc.simulation.period:g} ms) = {ss['J']:.4f}, "
          f"{'no Theorem 2 guarantee' if _finite(bound) is None else f'bound = {bound:.4f}'}"
          f"; relative distance in "
          f"[{sa['rel_distance_min']:.4f}, {sa['rel_distance_max']:.4f}] m "
          f"-> {out}/simulation.json")
    return 0


def _analysis(args, heading: str, run, filename: str):
    """Design, then run one analysis of it and write its JSON: (out, design, result)."""
    from .report import write_json

    _, out, d = _start(args)
    _log.info(heading)
    res = run(d)
    write_json(out / filename, res)
    return out, d, res


def cmd_montecarlo(args) -> int:
    from .analysis import monte_carlo

    out, d, res = _analysis(
        args, f"Monte Carlo: {args.draws} random piecewise-constant Delta(t) draws",
        lambda d: monte_carlo(d, draws=args.draws, seed=args.seed, uclass=args.uclass,
                              per=args.per, hold=args.hold), "montecarlo.json")
    from .plots import monte_carlo_figure

    monte_carlo_figure(res["J"], res["bound"], out / "montecarlo.png")
    b = res["bound"]
    versus = ("no Theorem 2 guarantee, so no bound to compare with" if _finite(b) is None
              else f"bound {b:.4f} ({'all below' if res['all_below_bound'] else 'NOT all below'})")
    print(f"{d.scenario.name}: J in [{res['J_min']:.4f}, {res['J_max']:.4f}] over {args.draws} "
          f"draws; {versus}; "
          f"relative distance in [{res['rel_distance_min']:.4f}, {res['rel_distance_max']:.4f}] m")
    return 0


def cmd_max_period(args) -> int:
    """``lpv max-period``: the largest ZOH period h of the sampled loop (sampling.json)."""
    from .analysis import sampling_check

    _, d, res = _analysis(args, "sampled-data check: largest control period h",
                          lambda d: sampling_check(d, tol=args.tol), "sampling.json")

    def ms(h):
        return "none" if h is None else f"{1e3 * h:.2f} ms"

    print(f"{d.scenario.name}: sampled loop stable up to h = {ms(res['h_max_stable'])}, within "
          f"{100 * args.tol:g}% of continuous J up to h = {ms(res['h_max_within_tol'])}; "
          f"at h = {ms(res['period'])}: gap {100 * res['gap_at_period']:.3f}%")
    return 0


def cmd_scenarios(args) -> int:
    """``lpv scenarios``: the built-in scenarios, then the families of any size (NAME:N)."""
    from .scenario import builtin_scenarios, load_scenario, scenario_families

    for name in builtin_scenarios():
        sc = load_scenario(name)
        print(f"{name}: {sc.description or sc.name} (N = {sc.N})")
    for name, (desc, example) in scenario_families().items():
        print(f"{name}:N: {desc} (any N, e.g. {name}:{example})")
    return 0


def _scenario_arguments(sp: argparse.ArgumentParser, out_default: str,
                        optional: bool = False) -> None:
    """The arguments every scenario verb takes: scenario, output, design overrides."""
    sp.add_argument("scenario", nargs="?" if optional else None,
                    help="scenario YAML file or built-in name (e.g. paper_example)"
                    + ("; with --schedule: default the schedule's own" if optional else ""))
    sp.add_argument("--out", default=out_default,
                    help=f"output folder (default {out_default})")
    sp.add_argument("--backend", choices=["clarabel", "cvxpy"],
                    help="override design.backend: direct Clarabel conic data (the "
                         "default) or cvxpy")
    sp.add_argument("--objective", choices=["bound", "theorem2", "feasibility"],  # OBJECTIVES
                    help="override the scenario's LMI objective")
    sp.add_argument("--corner-fraction", type=number(0.0, 1.0, lo_open=True),
                    dest="corner_fraction",
                    help="fixed centred corner fraction (same as --corners FRACTION)")
    sp.add_argument("--corners", help="'auto' (default: chosen for the smallest bound) or "
                    "a fixed centred fraction of each overlap")
    sp.add_argument("--rate-condition", choices=["pointwise", "uniform"],
                    dest="rate_condition", help="Theorem 2 rate condition (default pointwise)")
    sp.add_argument("--points", choices=["auto"],
                    help="search the design points (up to --max-points) for the best bound")
    sp.add_argument("--max-points", type=integer(1, 64), dest="max_points",
                    help="budget of design.points: auto (default 8)")
    sp.add_argument("--limit", action="append", metavar="NAME=VALUE",
                    help="raise (or lower) an input limit, e.g. max_followers=5000 "
                         "(repeatable; names and defaults: docs/scenario.md, Limits)")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    sp.add_argument("--solver-verbose", action="store_true", dest="solver_verbose",
                    help="print Clarabel's iteration log of every design point")


def _core_verbs(sub: argparse._SubParsersAction) -> None:
    """Add the ROS-free verbs of lpv_core."""
    s = sub.add_parser("synth", help="design the gain schedule: schedule.json, report.json/.md",
                       description="Solve Theorem 1 at every design point, interpolate (Lemma 1), "
                       "certify (Theorem 2); write DIR/schedule.json, DIR/report.json, "
                       "DIR/report.md, DIR/gain_schedule.png and DIR/rho_delta.png.")
    _scenario_arguments(s, "out")
    s.add_argument("--try-harder", action="store_true", dest="try_harder",
                   help="if the design has no Theorem 2 guarantee, try --points auto, "
                        "then --objective theorem2, then both, and keep the first "
                        "guaranteed design (report.json and schedule.json: try_harder)")
    s.add_argument("--key", dest="key_file",
                   help="sign the schedule with this shared key file (HMAC-SHA256; a new "
                        "random key is written if FILE is missing): agents started with "
                        "the key accept only schedules signed with it")
    s.set_defaults(func=cmd_synth)
    s = sub.add_parser("simulate", help="reference simulation and the paper's figures",
                       description="Continuous closed loops (interpolated and switching), open "
                       "loop and the sampled loop; write DIR/simulation.json, the paper's "
                       "figures and DIR/rho_delta.png (rho(t) in Gamma, Delta(t) per spring). "
                       "With --schedule FILE the gains of that schedule.json are simulated "
                       "(its proof checked, no synthesis; the scenario it carries unless one "
                       "is given).")
    _scenario_arguments(s, "out", optional=True)
    s.add_argument("--schedule", metavar="FILE",
                   help="simulate this schedule.json of `lpv synth` (digests, scenario hash "
                        "and proof checked) instead of synthesizing")
    s.set_defaults(func=cmd_simulate)
    s = sub.add_parser("montecarlo", help="J over random Delta(t) draws against the bound",
                       description="Monte Carlo over random piecewise-constant Delta(t).")
    _scenario_arguments(s, "out")
    s.add_argument("--draws", type=integer(1, 100_000), default=10,
                   help="number of draws (default 10)")
    s.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="first seed (default 0)")
    s.add_argument("--class", dest="uclass", choices=["unit_interval", "unit_ball"],
                   help="Delta range [0, 1] or [-1, 1] (default: the scenario's)")
    s.add_argument("--per", choices=["spring", "edge"], help="one Delta per spring or per edge")
    s.add_argument("--hold", type=number(0.0, 1e6, lo_open=True, unit="s"),
                   help="hold time of each draw [s]")
    s.set_defaults(func=cmd_montecarlo)
    s = sub.add_parser("max-period", aliases=["sampling"],
                       help="largest control period h for the sampled loop",
                       description="Largest ZOH period h keeping the loop stable and J within "
                       "tol of the continuous J; writes DIR/sampling.json (`lpv sampling` is "
                       "the old name of this verb).")
    _scenario_arguments(s, "out")
    s.add_argument("--tol", type=number(0.0, 1.0, lo_open=True), default=0.01,
                   help="relative J tolerance (default 0.01)")
    s.set_defaults(func=cmd_max_period)
    s = sub.add_parser("scenarios", help="list the built-in scenarios and families (NAME:N)",
                       description="The built-in scenarios, usable by name, and the "
                       "families of any size, usable as NAME:N (docs/scenario.md).")
    s.set_defaults(func=cmd_scenarios)


def build_parser(plugins: bool = True) -> argparse.ArgumentParser:
    """The ``lpv`` parser: the core verbs, and the plugin verbs unless ``plugins`` is False.

    Parameters
    ----------
    plugins : bool, optional
        Load the :data:`VERB_GROUP` entry points (default True).

    Returns
    -------
    argparse.ArgumentParser
        Its default ``unavailable_verbs`` maps the verbs that cannot run here to the reason.
    """
    p = OneLineParser(
        prog="lpv", description="Gain-scheduled leader-follower tracking for interconnected "
        "LPV systems (Cheng & Ugrinovskii): offline synthesis, reference simulation, analysis.")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    _core_verbs(sub)
    unavailable = add_plugin_verbs(sub) if plugins else {}
    p.set_defaults(unavailable_verbs=unavailable)
    if unavailable:
        p.epilog = (f"not available here: {', '.join(sorted(unavailable))} "
                    "(`lpv VERB` says what to install)")
    return p


def add_plugin_verbs(subparsers: argparse._SubParsersAction) -> dict[str, str]:
    """Add the verbs of every installed :data:`VERB_GROUP` entry point.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``lpv`` subparsers; a plugin's ``register(subparsers)`` adds its verb there and
        returns its handler.  Core verbs and verbs added earlier win over duplicates.

    Returns
    -------
    dict
        Verb -> one-line reason, for every verb that cannot run here: a plugin that does not
        load (a missing dependency such as rclpy), and the known :data:`PLUGIN_VERBS`
        whose package is not installed.
    """
    unavailable: dict[str, str] = {}
    for ep in sorted(metadata.entry_points(group=VERB_GROUP), key=lambda e: e.name):
        if ep.name in subparsers.choices or ep.name in unavailable:
            continue
        dist = getattr(ep.dist, "name", None) or ep.value.split(".")[0]
        try:
            handler = ep.load()(subparsers)
            if ep.name not in subparsers.choices or not callable(handler):
                raise TypeError(f"{ep.value} did not add the subparser {ep.name!r} and "
                                "return its handler")
        except Exception as exc:  # a broken plugin must not break the core verbs
            unavailable[ep.name] = (f"`lpv {ep.name}` (from {dist}) does not load here: "
                                    f"{type(exc).__name__}: {' '.join(str(exc).split())}; "
                                    f"{_INSTALL_HINT}")
            continue
        subparsers.choices[ep.name].set_defaults(func=handler)
    for verb, pkg in PLUGIN_VERBS.items():
        if verb not in subparsers.choices and verb not in unavailable:
            unavailable[verb] = (f"`lpv {verb}` is not installed: it comes with the package "
                                 f"{pkg}; {_INSTALL_HINT}")
    return unavailable


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``lpv``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0, 2 for bad input or an unavailable verb, 1 for an unexpected error.
    """
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser()
    verb = next((a for a in argv if not a.startswith("-")), None)
    unavailable = parser.get_default("unavailable_verbs")
    if verb in unavailable:
        print(f"lpv: error: {unavailable[verb]}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    mpl_set = _keep_matplotlib(verb, args)
    try:
        # signals handled as usual from here; one recorded while starting is delivered now
        stop_request.hand_over()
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
    finally:
        if mpl_set:
            os.environ.pop("MPLCONFIGDIR", None)


if __name__ == "__main__":
    sys.exit(main())

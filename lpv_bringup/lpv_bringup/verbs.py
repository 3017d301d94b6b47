# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv`` verbs of lpv_bringup (entry points): ``run``, ``analyze``, ``repair``, ``record``.

Each ``register_<verb>(subparsers)`` is an entry point of the group ``lpv.verbs``
(:data:`lpv_core.cli.VERB_GROUP`, declared in setup.py): it adds the verb's subparser and
returns the handler ``handler(args) -> int``.  Registering imports neither rclpy nor the
bag libraries; a handler imports what its verb needs and turns a missing module into one
line (:class:`~lpv_core.errors.LPVError`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from lpv_core.argtypes import check_out_dir, integer, period_seconds
from lpv_core.errors import LPVError
from lpv_core.progress import cli_output

__all__ = ["register_run", "register_analyze", "register_repair", "register_record"]

Handler = Callable[[argparse.Namespace], int]


def _needs(verb: str, exc: ImportError) -> LPVError:
    """The one-line error of a verb whose module does not import."""
    return LPVError(f"`lpv {verb}` needs {exc.name or exc}, which does not import here: build "
                    "the workspace (bash tools/setup_ros.sh .venv) and `source "
                    "tools/ros_env.sh`")


def register_run(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv run`` (the live network, :mod:`lpv_bringup.runner`); return its handler."""
    from .options import build_parser

    s = subparsers.add_parser(
        "run", help="the live ROS 2 network: gain server, plant, N agents",
        description="Run a scenario as a live ROS 2 node network (lpv_bringup), record it "
        "into DIR/bag and write DIR/run.json and the analysis of the bag.")
    build_parser(s)
    return _run


def _run(args: argparse.Namespace) -> int:
    from .runner import RunError, run_from_args

    try:
        return run_from_args(args)
    except RunError as exc:
        raise LPVError(str(exc)) from None


def register_analyze(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv analyze BAG [BAG2]`` (:func:`lpv_bringup.analyze.analyze`); return its handler."""
    s = subparsers.add_parser(
        "analyze", help="analyse recorded run bags: J, distances, figures",
        description="Read one or two rosbag2 bags of live runs (an interpolated and a "
        "switching run), recompute J with the plant's integrator from the recorded states "
        "and inputs, write DIR/analysis.json and the paper's figures. A bag cut by a killed "
        "recorder is rebuilt with --repair.")
    s.add_argument("bags", nargs="+", metavar="BAG", help="bag directory (one or two)")
    s.add_argument("--out", default="out/analysis", help="output folder (default out/analysis)")
    s.add_argument("--scenario", help="scenario name or YAML (default: the gain schedule's)")
    s.add_argument("--namespace", help="namespace of the network's topics, if several")
    s.add_argument("--uncertainty", choices=["nominal", "constant", "random"],
                   help="Delta(t) model the plant overrode the scenario's with")
    s.add_argument("--seed", type=integer(0, 2**32 - 1),
                   help="seed of the random Delta(t) (with --uncertainty)")
    s.add_argument("--period", type=period_seconds,
                   help="control period h [s] (default: from stamps)")
    s.add_argument("--repair", action="store_true",
                   help="first rebuild bags that were not finalized (recorder killed), as "
                        "`lpv repair` does")
    s.add_argument("--no-figures", dest="no_figures", action="store_true",
                   help="numbers only")
    s.add_argument("--no-open-loop", dest="no_open_loop", action="store_true",
                   help="skip the 'without control' panel (a u = 0 reference simulation)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return _analyze


def _analyze(args: argparse.Namespace) -> int:
    check_out_dir(args.out)  # before the bag libraries are imported and a bag is read
    try:
        from .analyze import analyze
    except ImportError as exc:
        raise _needs("analyze", exc) from None
    cli_output(args.quiet)
    res = analyze(args.bags, args.out, scenario=args.scenario, namespace=args.namespace,
                  uncertainty=args.uncertainty, seed=args.seed, period=args.period,
                  figures=not args.no_figures, open_loop=not args.no_open_loop,
                  repair=args.repair)
    sw = (f", J_switching = {res['J_switching']:.6f}" if "J_switching" in res
          and res["J_switching"] != res["J"] else "")
    live = (f" (live {res['J_live']:.6f}, rel. diff {res['J_live_rel_diff']:.1e})"
            if "J_live" in res else "")
    print(f"{res['scenario']} ({res['mode']}, {res['steps']} steps, h = "
          f"{1e3 * res['period']:g} ms{'' if res['complete'] else ', INCOMPLETE'}): "
          f"J = {res['J']:.6f}{live}{sw}; relative distance in "
          f"[{res['rel_distance_min']:.4f}, {res['rel_distance_max']:.4f}] m, max |u| = "
          f"{res['max_abs_u']:.4g} -> {Path(args.out) / 'analysis.json'}")
    for label, run in res["runs"].items():  # which steps are missing, and why
        if run.get("incomplete_reason"):
            print(f"INCOMPLETE ({label}, {run['bag']}): {run['incomplete_reason']}")
    return 0


def register_repair(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv repair BAG ...`` (:mod:`lpv_bringup.bag_repair`); return its handler."""
    s = subparsers.add_parser(
        "repair", help="rebuild bags that were not finalized (recorder killed)",
        description="Rebuild a rosbag2 MCAP bag cut short (a recorder killed before it "
        "finalized the bag): every complete chunk into a new, finalized bag with a fresh "
        "metadata.yaml; the cut file is kept as <name>.truncated. A bag that reads is left "
        "alone.")
    s.add_argument("bags", nargs="+", metavar="BAG", help="bag directory")
    s.add_argument("--no-backup", dest="backup", action="store_false",
                   help="delete the cut file instead of keeping it as <name>.truncated")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return _repair


def _repair(args: argparse.Namespace) -> int:
    try:
        from .bag_repair import repair_bag
    except ImportError as exc:
        raise _needs("repair", exc) from None
    cli_output(args.quiet)
    for bag in args.bags:
        r = repair_bag(bag, backup=args.backup)
        if r["repaired"]:
            print(f"{bag}: repaired, {r['messages']} messages from {r['chunks']} complete "
                  f"chunks ({r['dropped_bytes']} bytes of a cut chunk dropped)")
        else:
            print(f"{bag}: finalized, nothing to repair")
    return 0


def register_record(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv record BAG`` (``ros2 run lpv_bringup record``); return its handler."""
    s = subparsers.add_parser(
        "record", help="record the network's topics into a bag (until Ctrl-C)",
        description="Record the live network's topics into a rosbag2 bag (MCAP) with the "
        "recorder node of lpv_bringup; SIGINT/SIGTERM drains and finalizes the bag.")
    s.add_argument("output", nargs="?", default="",
                   help="bag directory to create (default rosbag2_<time>)")
    s.add_argument("--num-followers", type=integer(-1, 1 << 20), default=-1,
                   dest="num_followers",
                   help="N (default: learn it from the gain schedule)")
    s.add_argument("--ready-file", default="", dest="ready_file",
                   help="file written once the subscriptions exist")
    s.add_argument("--counts-file", default="", dest="counts_file",
                   help="JSON of received and written messages per topic, at the end")
    return _record


def _record(args: argparse.Namespace) -> int:
    try:
        from .recorder import main
    except ImportError as exc:
        raise _needs("record", exc) from None
    params = {"output": args.output, "num_followers": args.num_followers,
              "ready_file": args.ready_file, "counts_file": args.counts_file}
    ros_args = ["--ros-args"]
    for k, v in params.items():
        if v != "":  # '' is every string parameter's default
            ros_args += ["-p", f"{k}:={v}"]
    return main(ros_args)

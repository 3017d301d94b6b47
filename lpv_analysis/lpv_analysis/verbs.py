# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv analyze`` verb of lpv_analysis (an entry point).

``register_analyze(subparsers)`` is an entry point of the group ``lpv.verbs``
(:data:`lpv_core.cli.VERB_GROUP`, declared in setup.py): it adds the verb's subparser and
returns the handler ``handler(args) -> int``.  Registering imports no bag library; the
handler imports what the verb needs and turns a missing module into one line
(:func:`lpv_core.cli.verb_needs`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from lpv_core.argtypes import check_out_dir, integer, period_seconds
from lpv_core.cli import verb_needs
from lpv_core.progress import cli_output

__all__ = ["register_analyze"]

Handler = Callable[[argparse.Namespace], int]


def register_analyze(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv analyze BAG [BAG2]`` (:func:`lpv_analysis.analyze.analyze`): its handler."""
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
        raise verb_needs("analyze", exc) from None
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

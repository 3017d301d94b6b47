# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv`` verb of lpv_bringup (an entry point): ``run``.

``register_run(subparsers)`` is an entry point of the group ``lpv.verbs``
(:data:`lpv_core.cli.VERB_GROUP`, declared in setup.py): it adds the verb's subparser and
returns the handler ``handler(args) -> int``.  Registering imports no rclpy; the handler
imports the runner.  ``lpv record`` comes with lpv_recorder, ``lpv analyze`` with
lpv_analysis, ``lpv repair`` with lpv_bag.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from lpv_core.errors import LPVError

__all__ = ["register_run"]

Handler = Callable[[argparse.Namespace], int]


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

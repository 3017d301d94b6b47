# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv record`` verb of lpv_recorder (an entry point).

``register_record(subparsers)`` is an entry point of the group ``lpv.verbs``
(:data:`lpv_core.cli.VERB_GROUP`, declared in setup.py): it adds the verb's subparser and
returns the handler ``handler(args) -> int``.  Registering imports no rclpy; the handler
imports the recorder and turns a missing module into one line
(:func:`lpv_core.cli.verb_needs`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from lpv_core.argtypes import integer
from lpv_core.cli import verb_needs

__all__ = ["register_record"]

Handler = Callable[[argparse.Namespace], int]


def register_record(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv record BAG`` (``ros2 run lpv_recorder record``); return its handler."""
    s = subparsers.add_parser(
        "record", help="record the network's topics into a bag (until Ctrl-C)",
        description="Record the live network's topics into a rosbag2 bag (MCAP) with the "
        "recorder node of lpv_recorder; SIGINT/SIGTERM drains and finalizes the bag.")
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
        raise verb_needs("record", exc) from None
    params = {"output": args.output, "num_followers": args.num_followers,
              "ready_file": args.ready_file, "counts_file": args.counts_file}
    ros_args = ["--ros-args"]
    for k, v in params.items():
        if v != "":  # '' is every string parameter's default
            ros_args += ["-p", f"{k}:={v}"]
    return main(ros_args)

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``lpv repair`` verb of lpv_bag (an entry point).

``register_repair(subparsers)`` is an entry point of the group ``lpv.verbs``
(:data:`lpv_core.cli.VERB_GROUP`, declared in setup.py): it adds the verb's subparser and
returns the handler ``handler(args) -> int``.  Registering imports no bag library; the
handler imports what the verb needs and turns a missing module into one line
(:func:`lpv_core.cli.verb_needs`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from lpv_core.cli import verb_needs
from lpv_core.progress import cli_output

__all__ = ["register_repair"]

Handler = Callable[[argparse.Namespace], int]


def register_repair(subparsers: argparse._SubParsersAction) -> Handler:
    """Add ``lpv repair BAG ...`` (:mod:`lpv_bag.bag_repair`); return its handler."""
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
        raise verb_needs("repair", exc) from None
    cli_output(args.quiet)
    for bag in args.bags:
        r = repair_bag(bag, backup=args.backup)
        if r["repaired"]:
            print(f"{bag}: repaired, {r['messages']} messages from {r['chunks']} complete "
                  f"chunks ({r['dropped_bytes']} bytes of a cut chunk dropped)")
        else:
            print(f"{bag}: finalized, nothing to repair")
    return 0

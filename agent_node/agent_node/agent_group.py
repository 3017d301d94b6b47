# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Several followers in one process: ``agent_group --ids 1-10`` hosts agent_1 .. agent_10.

Each follower is the same :class:`agent_node.agent_node.AgentNode` (its own node, own
subscriptions: the graph is the one of one-process-per-follower), all spun by one
executor. On a machine with few cores this trades process isolation for fewer context
switches per step (see bench/RESULTS.md); ``lpv run --agents-per-process K`` uses it.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

from agent_node.agent_node import AgentNode

__all__ = ["parse_ids", "main"]


def parse_ids(text: str) -> list[int]:
    """Follower ids from ``"1-5,8,10-12"``."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    if not ids or min(ids) < 1 or len(set(ids)) != len(ids):
        raise ValueError(f"--ids {text!r}: expected distinct follower ids >= 1, e.g. 1-10")
    return ids


def main(args: list[str] | None = None) -> int:
    """Run the followers given by ``--ids`` until shut down."""
    argv = sys.argv if args is None else args
    own = rclpy.utilities.remove_ros_args(argv)[1:]
    ap = argparse.ArgumentParser(prog="agent_group", description=__doc__.split("\n")[0])
    ap.add_argument("--ids", required=True, help="follower ids, e.g. 1-10 or 1,3,5")
    ap.add_argument("--mode", default="interpolated", help="gain schedule mode")
    opts = ap.parse_args(own)
    try:
        ids = parse_ids(opts.ids)
    except ValueError as exc:
        print(f"agent_group: error: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    nodes: list[AgentNode] = []
    try:
        for i in ids:
            node = AgentNode(f"agent_{i}", parameter_overrides=[
                Parameter("agent_id", value=i), Parameter("mode", value=opts.mode)])
            if node.error is not None:
                return 1
            nodes.append(node)
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

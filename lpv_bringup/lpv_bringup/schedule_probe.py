# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Count the deliveries of the latched gain schedule on one host (a probe node).

``python -m lpv_bringup.schedule_probe OUT``:

A small rclpy node (``schedule_probe``) subscribed to ``gain_schedule`` with the latched
QoS of the agents (reliable, transient_local, depth 1).  Every delivery's wall time goes
into the JSON file OUT (rewritten at each one): ``{"deliveries": [t, ...], "digests":
[...], "writers": [[t, matched schedule writers], ...]}`` (at every change of the count,
polled every 50 ms).  :mod:`lpv_bringup.netns` runs it on the host whose link it cuts: once the
participants' leases expire during the cut they forget each other, and after the restore
discovery matches them again and the gain server delivers its latched schedule again, as
it does to the agents of that host (which keep their table when the digest is the same).
SIGINT/SIGTERM end it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from lpv_core.jsondata import write_json_atomic


def main(argv: list | None = None) -> int:
    """Run the probe until a signal."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m lpv_bringup.schedule_probe OUT.json", file=sys.stderr)
        return 2
    out = Path(argv[0])
    from rclpy.node import Node

    from lpv_msgs.msg import GainSchedule
    from lpv_ros import spin
    from lpv_ros.qos import profile
    from lpv_ros.topics import GAIN_SCHEDULE, SCHEDULE_QOS

    stopper = spin.init()
    node = Node("schedule_probe")
    seen = {"deliveries": [], "digests": [], "writers": []}

    def save() -> None:
        write_json_atomic(out, seen)

    def got(msg) -> None:
        seen["deliveries"].append(time.time())
        seen["digests"].append(str(msg.digest))
        save()

    sub = node.create_subscription(GainSchedule, GAIN_SCHEDULE, got, profile(SCHEDULE_QOS))

    def watch() -> None:  # matched schedule writers: [wall time, count] at every change
        n = sub.get_publisher_count()
        if not seen["writers"] or seen["writers"][-1][1] != n:
            seen["writers"].append([time.time(), n])
            save()

    node.create_timer(0.05, watch)
    spin.run_node(stopper, node, kind="single")
    return 0


if __name__ == "__main__":
    sys.exit(main())

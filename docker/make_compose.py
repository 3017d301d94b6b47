# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Write docker/compose.yaml with one agent service per follower: python make_compose.py N."""

import sys
from pathlib import Path


def main() -> None:
    """Append agent_1..agent_N services to the gain server and plant services."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    here = Path(__file__).resolve().parent
    head = (here / "compose.yaml").read_text().split("  agent_1:")[0].rstrip() + "\n"
    agents = "".join(
        f"  agent_{i}:\n    <<: *node\n    command: [\"ros2\", \"run\", \"agent_node\", "
        f"\"agent_node\", \"--ros-args\", \"-p\", \"agent_id:={i}\"]\n" for i in range(1, n + 1))
    (here / "compose.yaml").write_text(head + agents)


if __name__ == "__main__":
    main()

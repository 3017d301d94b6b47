# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Write docker/compose.yaml: one service per node (python docker/make_compose.py [N] [--out F]).

The services are the gain server, the plant and one agent per follower, each
``ros2 run <pkg> <exe> --ros-args -p ...`` with the nodes' parameters as ``lpv run`` sets
them (lockstep; the plant writes its result into the shared volume ``/data``).  Every
container gets ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (discovery on
the compose network) and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (shared memory does not work
between containers that do not share /dev/shm; UDP only, as across machines).
"""

from __future__ import annotations

import argparse
from pathlib import Path

SCENARIO = "paper_example"
DOMAIN_ID = 42

HEAD = """\
# A multi-container network: gain server, plant and agents in separate containers on one
# bridge network (discovery across containers: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, UDP
# only). Generated for N = {n} by docker/make_compose.py; regenerate for another N:
#   python docker/make_compose.py {n}
#   docker compose -f docker/compose.yaml up --build
# Untested here (no Docker engine on the project's machines): see docs/deployment.md.
x-node: &node
  image: lpv-tracking
  build: {{context: .., dockerfile: docker/Dockerfile}}
  environment:
    ROS_DOMAIN_ID: "{domain}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4
  volumes: ["lpv-data:/data"]
volumes:
  lpv-data: {{}}
services:
"""


def node_params(n: int, scenario: str = SCENARIO) -> dict:
    """The services' ``ros2 run`` commands: {service: (pkg, exe, {param: value})}."""
    out = {
        "gain_server": ("gain_server", "gain_server",
                        {"scenario": scenario, "mode": "interpolated", "executor": "waitset"}),
        "plant_sim": ("plant_sim", "plant_sim",
                      {"scenario": scenario, "timing": "lockstep", "timeout": 5.0,
                       "start_when_matched": True, "start_timeout": 300.0,
                       "result_file": "/data/plant_result.json", "exit_on_done": True,
                       "executor": "waitset"}),
    }
    for i in range(1, n + 1):
        out[f"agent_{i}"] = ("agent_node", "agent_node",
                             {"agent_id": i, "mode": "interpolated", "executor": "waitset",
                              "report_file": f"/data/agents/agent_{i}.json"})
    return out


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def command(service: str, pkg: str, exe: str, params: dict) -> list[str]:
    """``ros2 run pkg exe --ros-args -r __node:=service -p k:=v ...``."""
    cmd = ["ros2", "run", pkg, exe, "--ros-args", "-r", f"__node:={service}"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={_value(v)}"]
    return cmd


def render(n: int) -> str:
    """The compose file for N followers."""
    text = HEAD.format(n=n, domain=DOMAIN_ID)
    for name, (pkg, exe, params) in node_params(n).items():
        cmd = ", ".join(f'"{c}"' for c in command(name, pkg, exe, params))
        text += f"  {name}:\n    <<: *node\n    command: [{cmd}]\n"
    return text


def main(argv: list | None = None) -> None:
    """Write the compose file (default docker/compose.yaml) for N (default 20) followers."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("n", nargs="?", type=int, default=20, help="followers (default 20)")
    ap.add_argument("--out", help="output file (default docker/compose.yaml)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "compose.yaml"
    out.write_text(render(args.n))


if __name__ == "__main__":
    main()

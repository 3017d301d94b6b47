"""Scale of the live network: N = 50, 100, 200 followers in lockstep, default deployment.

The ring/chain family (lpv_core.families.ring_chain, every 5th follower pinned) in the
default deployment of `lpv run` (one process per follower up to N = 20, then the followers
spread over at most 20 agent_group processes): start-up time until the plant's ready file,
lockstep steps/s, J_live against the sampled reference, CPU per step, peak RSS.

Usage (after `source tools/ros_env.sh`):
    python bench/bench_scale.py [N ...] [--horizon 1.0]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import yaml

from lpv_bringup.runner import run_network
from lpv_core.families import ring_chain


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("N", type=int, nargs="*", default=[50, 100, 200])
    ap.add_argument("--horizon", type=float, default=1.0)
    args = ap.parse_args()
    print(f"# bench_scale  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  "
          f"{os.cpu_count()} cores")
    print("| N | agent processes | start-up to ready [s] | steps/s | J rel. diff | "
          "CPU ms/step (agents, plant) | peak RSS agent process / plant [MB] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for N in args.N:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"ring_chain_{N}.yaml"
            path.write_text(yaml.safe_dump(ring_chain(N)))
            t0 = time.perf_counter()
            run = run_network(str(path), Path(tmp) / "run", horizon=args.horizon,
                              quiet=True, record=False, start_timeout=300.0)
            wall = time.perf_counter() - t0
        cpu = run["cpu_seconds_per_step"]
        agents = [v for k, v in run["processes"].items() if k.startswith("agent")]
        print(f"| {N} | {len(agents)} | {run['startup_seconds']:.1f} | "
              f"{run['steps_per_second']:.0f} | {run['J_rel_diff']:.1e} | "
              f"{1e3 * cpu['agent']['cpu_seconds_per_step']:.2f}, "
              f"{1e3 * cpu['plant']['cpu_seconds_per_step']:.2f} | "
              f"{max(a['peak_rss_mb'] for a in agents):.0f} / "
              f"{run['processes']['plant_sim']['peak_rss_mb']:.0f} | {wall:.0f} |", flush=True)


if __name__ == "__main__":
    main()

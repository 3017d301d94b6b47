"""Live network benchmark: the paper example as 20 agent processes + plant + gain server.

Runs `lpv run` (lpv_bringup.runner.run_network) twice on the project's ROS 2 workspace:
lockstep (steps per second, the J_live = J_reference check) and realtime at 200 Hz
(missed steps, p50/p99 sensing-to-actuation latency, J against the sampled reference at the
same period), and prints CPU seconds and peak RSS per process.

Usage (after `source tools/ros_env.sh`):
    python bench/bench_network.py [--horizon-lockstep 2.0] [--horizon-realtime 12.0]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time

from lpv_bringup.runner import run_network


def show(run: dict) -> None:
    procs = run["processes"]
    agents = [v for k, v in procs.items() if k.startswith("agent")]
    print(f"  status {run['status']}, steps {run['steps']}, wall {run['wall_seconds']:.1f} s "
          f"(plant loop {run['plant_wall_seconds']:.2f} s), "
          f"steps/s {run['steps_per_second']:.1f}")
    print(f"  J_live {run['J_live']:.6f}  J_reference {run['J_reference']:.6f}  "
          f"rel diff {run['J_rel_diff']:.3e}")
    print(f"  missed steps {run['missed_steps']}, latency p50 {run['latency_ms_p50']} ms, "
          f"p99 {run['latency_ms_p99']} ms")
    print(f"  peak RSS MB: agents max {max(a['peak_rss_mb'] for a in agents):.1f} / median "
          f"{statistics.median(a['peak_rss_mb'] for a in agents):.1f}, plant "
          f"{procs['plant_sim']['peak_rss_mb']:.1f}, gain server "
          f"{procs['gain_server']['peak_rss_mb']:.1f}")
    print(f"  CPU s: agents total {sum(a['cpu_seconds'] for a in agents):.1f}, plant "
          f"{procs['plant_sim']['cpu_seconds']:.1f}, gain server "
          f"{procs['gain_server']['cpu_seconds']:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--horizon-lockstep", type=float, default=2.0)
    ap.add_argument("--horizon-realtime", type=float, default=12.0)
    args = ap.parse_args()
    print(f"# bench_network  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  "
          f"python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        print(f"lockstep, h = 5 ms, horizon {args.horizon_lockstep} s")
        show(run_network("paper_example", tmp, timing="lockstep",
                         horizon=args.horizon_lockstep, quiet=True))
        print(f"realtime 200 Hz, horizon {args.horizon_realtime} s")
        show(run_network("paper_example", tmp, timing="realtime", period=0.005,
                         horizon=args.horizon_realtime, quiet=True))


if __name__ == "__main__":
    main()

"""Soak: the paper example in realtime for ten minutes, recorder on, per-minute figures.

Late controls and latency percentiles per minute (the plant's ``windows``), RSS of every
process when the network was ready and at the end (target: no growth beyond 5 %), and
whether the bag is complete.

Usage (after `source tools/ros_env.sh`):
    python bench/bench_soak.py [--minutes 10] [--agents-per-process 0] [--period 0.005]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

from lpv_bringup.runner import run_network


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--agents-per-process", type=int, default=0, dest="app")
    ap.add_argument("--period", type=float, default=0.005)
    args = ap.parse_args()
    print(f"# bench_soak  {time.strftime('%Y-%m-%d %H:%M')}  {platform.machine()}  "
          f"{os.cpu_count()} cores, {args.minutes:g} min, h = {1e3 * args.period:g} ms, "
          f"agents per process {args.app or 'default'}")
    with tempfile.TemporaryDirectory() as tmp:
        run = run_network("paper_example", tmp, timing="realtime", period=args.period,
                          horizon=60.0 * args.minutes, quiet=True,
                          agents_per_process=args.app, analyze_bag=False)
    print(f"status {run['status']}: {run.get('reason')}")
    print(f"J_live {run['J_live']}, J_reference {run['J_reference']:.6f}, "
          f"J_reference_delayed {run['J_reference_delayed']}")
    print(f"bag: {run.get('bag_messages')} of {run.get('bag_expected')} messages, missing "
          f"{sum((run.get('bag_missing') or {}).values())}")
    print("| minute | late controls | late % | latency p50 [ms] | latency p99 [ms] |")
    print("|---|---|---|---|---|")
    for k, w in enumerate(run["windows"]):
        p50, p99 = w["latency_ms_p50"], w["latency_ms_p99"]
        print(f"| {k + 1} | {w['late_controls']} | {100 * w['late_fraction']:.3f} | "
              f"{'n/a' if p50 is None else f'{p50:.2f}'} | "
              f"{'n/a' if p99 is None else f'{p99:.2f}'} |")
    # the plant's end is its own figure at its last step (rss_mb_last_step): its
    # end-of-run analysis allocates temporaries after the loop ended (rss_mb_end)
    print("| process | RSS at start [MB] | RSS at end [MB] | growth | RSS after the run [MB] |")
    print("|---|---|---|---|---|")
    worst = 0.0
    for name, p in sorted(run["processes"].items()):
        a, b = p.get("rss_mb_start"), p.get("rss_mb_last_step") or p.get("rss_mb_end")
        g = (b - a) / a if a else None
        worst = max(worst, g or 0.0)
        print(f"| {name} | {a} | {b} | {'n/a' if g is None else f'{100 * g:+.1f} %'} | "
              f"{p.get('rss_mb_end')} |")
    print(f"largest RSS growth {100 * worst:+.1f} % (target <= 5 %)")


if __name__ == "__main__":
    main()

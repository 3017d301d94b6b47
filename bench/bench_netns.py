# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Link faults on one follower host: `python bench/bench_netns.py [--horizon T] [--out DIR]`.

Realtime runs of the paper example over 3 namespaced hosts (lpv_bringup.netns: plant and
gain server on host 0, followers 1-10 on host 1, 11-20 on host 2, one agent_group process
per host, UDP only), with added delay or loss on host 2's link (both directions: tc netem,
or the userspace relay where the kernel has no netem).  Prints a markdown table (late
controls overall and on host 2, latency percentiles, J against the reference and the
reference with the median delay) and writes DIR/netns_bench.json and
DIR/netns_delay.png (J and the late fraction against the added round trip, with the
period h and the sampled-data limit of `lpv sampling`).  Needs root and iproute2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

#: (label, link options) of the rows.
CASES = [
    ("no fault (veth)", {}),
    ("relay, +0 ms", {"emulator": "relay"}),
    ("+1 ms each way", {"delay_ms": 1.0}),
    ("+2 ms each way", {"delay_ms": 2.0}),
    ("+3 ms each way", {"delay_ms": 3.0}),
    ("+5 ms each way", {"delay_ms": 5.0}),
    ("+7 ms each way", {"delay_ms": 7.0}),
    ("1 % loss each way", {"loss_pct": 1.0}),
    ("5 % loss each way", {"loss_pct": 5.0}),
]
SAMPLING_LIMIT_MS = 13.6  # `lpv sampling paper_example`: largest stable period


def main() -> int:
    """Run the cases; print the table; write the JSON and the figure."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--horizon", type=float, default=2.0)
    ap.add_argument("--out", default="out/bench_netns")
    ap.add_argument("--only", help="comma-separated row numbers (0-based)")
    args = ap.parse_args()
    from lpv_bringup import netns
    from lpv_bringup.runner import run_network

    ok, why = netns.available()
    if not ok:
        print(f"bench_netns: {why}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    pick = [int(x) for x in args.only.split(",")] if args.only else range(len(CASES))
    for n in pick:
        label, link = CASES[n]
        with tempfile.TemporaryDirectory(dir=out) as tmp:
            run = run_network("paper_example", tmp, timing="realtime", horizon=args.horizon,
                              quiet=True, record=False, agents_per_process=0, hosts=3,
                              link={"host": 2, **link} if link else None)
        late = run["missed_per_agent"] or {}
        k = max(1, run["steps"] or 0)
        row = {"case": label, **link, "status": run["status"], "steps": run["steps"],
               "late_fraction": run["late_fraction"],
               "late_host1": sum(late.get(str(i), 0) for i in range(1, 11)) / (10 * k),
               "late_host2": sum(late.get(str(i), 0) for i in range(11, 21)) / (10 * k),
               "latency_ms_p50": run["latency_ms_p50"], "latency_ms_p99": run["latency_ms_p99"],
               "latency_ms_max": run["latency_ms_max"], "J_live": run["J_live"],
               "J_reference": run["J_reference"],
               "J_reference_delayed": run["J_reference_delayed"],
               "emulator": (run["hosts"]["link"].get("2") or {}).get("emulator"),
               "load_avg_1min": os.getloadavg()[0]}
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    (out / "netns_bench.json").write_text(json.dumps(rows, indent=1) + "\n")

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    print("| case | status | late (all) | late host 2 | latency p50 / p99 / max [ms] | "
          "J_live | J_reference | J_reference_delayed |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['status']} | {100 * r['late_fraction']:.1f} % | "
              f"{100 * r['late_host2']:.1f} % | {f(r['latency_ms_p50'], '.2f')} / "
              f"{f(r['latency_ms_p99'], '.2f')} / {f(r['latency_ms_max'], '.1f')} | "
              f"{f(r['J_live'], '.4g')} | {f(r['J_reference'], '.4f')} | "
              f"{f(r['J_reference_delayed'], '.4g')} |")
    _plot(rows, out / "netns_delay.png", args.horizon)
    return 0


def _plot(rows: list, path: Path, T: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [r for r in rows if "loss_pct" not in r and r["J_live"] is not None]
    pts.sort(key=lambda r: r.get("delay_ms", 0.0))
    x = [2 * r.get("delay_ms", 0.0) for r in pts]
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(x, [r["J_live"] for r in pts], "o-", label="J_live")
    ax.axhline(pts[0]["J_reference"], color="k", lw=0.8, ls=":", label="J_reference")
    ax.set_xlabel("added round-trip delay on host 2's link [ms]")
    ax.set_ylabel(f"J over [0, {T:g}] s")
    ax2 = ax.twinx()
    ax2.plot(x, [100 * r["late_host2"] for r in pts], "s--", color="tab:red",
             label="late, host 2 [%]")
    ax2.set_ylabel("late controls of host 2 [%]")
    ax2.set_ylim(-5, 105)
    ax.axvline(5.0, color="tab:gray", ls="--", lw=1)
    ax.text(5.0, ax.get_ylim()[1], " h = 5 ms", va="top", fontsize=8)
    ax.axvline(SAMPLING_LIMIT_MS, color="tab:green", ls="--", lw=1)
    ax.text(SAMPLING_LIMIT_MS, ax.get_ylim()[1], " sampled-data limit 13.6 ms", va="top",
            fontsize=8, rotation=90, ha="right")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="center left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())

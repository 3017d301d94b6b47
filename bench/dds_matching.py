# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""How long a pub/sub pair takes to match on a fresh domain, alone and in company.

Why was DDS endpoint matching slower inside the test suite than alone (issue 29)?  Each
condition runs in a fresh Python process: a publisher and a subscriber, each in a
participant (rclpy Context) of its own on a fresh domain, and the time from the first
node's creation until both sides count the other matched (``get_subscription_count``,
``get_publisher_count``: the DDS matched counts, no executor needed).  Conditions:

``alone``        nothing else in the process;
``live20``       20 other contexts (a node with a publisher and a subscriber each, on
                 other domains) alive in the process, as tests leave them;
``shut20``       the same 20 created and shut down before;
``crowd20``      20 participants of another process on the measured domain;
``load``         ``alone`` with two busy-looping processes on the host's cores;
``remote``       the publisher in another process, on the domain before the subscriber
                 (as a run's nodes before the suite's observer), 20 more participants of
                 that process beside it; the time is the subscriber's alone;
``remote_live20`` ``remote`` with 20 contexts alive in the subscriber's process;
``remote_load``  ``remote`` with the busy loops.

With ``--profile lpv`` the participants use the run's Fast DDS profile
(:func:`lpv_ros.topics.fastdds_profile`: announcements every 0.5 s), else Fast DDS's
defaults.  Times are figures of this host, not bounds: nothing asserts on them.

Usage: ``python bench/dds_matching.py [--reps 10] [--profile default|lpv]``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONDITIONS = ("alone", "live20", "shut20", "crowd20", "load", "remote", "remote_live20",
              "remote_load")


def _context(domain: int):
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    return ctx


def _pair_seconds(domain: int) -> float:
    """Seconds from the publisher's node to both sides matched (two participants)."""
    import rclpy
    from std_msgs.msg import String

    t0 = time.perf_counter()
    ca, cb = _context(domain), _context(domain)
    na = rclpy.create_node("probe_pub", context=ca)
    nb = rclpy.create_node("probe_sub", context=cb)
    pub = na.create_publisher(String, "probe", 10)
    sub = nb.create_subscription(String, "probe", lambda _m: None, 10)
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        time.sleep(0.001)
        if time.perf_counter() - t0 > 60.0:
            return float("nan")
    dt = time.perf_counter() - t0
    for node, ctx in ((na, ca), (nb, cb)):
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return dt


def _sub_seconds(domain: int) -> float:
    """Seconds from a subscriber's node to its matching a publisher already there."""
    import rclpy
    from std_msgs.msg import String

    t0 = time.perf_counter()
    ctx = _context(domain)
    node = rclpy.create_node("probe_sub", context=ctx)
    sub = node.create_subscription(String, "probe", lambda _m: None, 10)
    while sub.get_publisher_count() < 1:
        time.sleep(0.001)
        if time.perf_counter() - t0 > 60.0:
            return float("nan")
    dt = time.perf_counter() - t0
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return dt


def _company(count: int, domains: list[int]) -> list:
    """``count`` contexts with a node, a publisher and a subscriber, on ``domains``."""
    import rclpy
    from std_msgs.msg import String

    out = []
    for k in range(count):
        ctx = _context(domains[k % len(domains)])
        node = rclpy.create_node(f"other_{k}", context=ctx)
        node.create_publisher(String, f"t{k}", 10)
        node.create_subscription(String, f"t{k}", lambda _m: None, 10)
        out.append((node, ctx))
    return out


def measure(condition: str, reps: int, crowd_domain: int | None) -> list[float]:
    """One condition in this process: ``reps`` pairs, each on a fresh domain."""
    import rclpy

    used = set() if crowd_domain is None else {crowd_domain}
    pick = [d for d in range(1, 200) if d not in used]
    random.shuffle(pick)
    kept = []
    if condition in ("live20", "shut20", "remote_live20"):
        kept = _company(20, pick[reps:reps + 20])
        if condition == "shut20":
            for node, ctx in kept:
                node.destroy_node()
                rclpy.shutdown(context=ctx)
            kept = []
    if condition.startswith("remote"):
        return [_sub_seconds(crowd_domain) for _ in range(reps)]
    domains = [crowd_domain] * reps if crowd_domain is not None else pick[:reps]
    return [_pair_seconds(d) for d in domains]


def _child(condition: str, reps: int, env: dict, crowd_domain: int | None = None) -> list:
    args = [sys.executable, __file__, "--child", condition, "--reps", str(reps)]
    if crowd_domain is not None:
        args += ["--domain", str(crowd_domain)]
    p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=900)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-2000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--profile", choices=["default", "lpv"], default="default")
    ap.add_argument("--child", choices=CONDITIONS)
    ap.add_argument("--domain", type=int)
    ap.add_argument("--crowd", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.crowd:  # 20 participants on --domain (and the probe's publisher) until EOF
        import rclpy
        from std_msgs.msg import String

        kept = _company(20, [args.domain])
        probe = rclpy.create_node("probe_pub", context=kept[0][1])
        probe.create_publisher(String, "probe", 10)
        print("ready", flush=True)
        sys.stdin.read()
        return 0
    if args.child:
        print(json.dumps(measure(args.child, args.reps, args.domain)))
        return 0
    env = dict(os.environ)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    with tempfile.TemporaryDirectory() as tmp:
        if args.profile == "lpv":
            from lpv_ros.topics import use_fastdds_profile

            use_fastdds_profile(env, Path(tmp) / "fastdds.xml")
        results = {}
        for cond in CONDITIONS:
            helpers, domain = [], None
            if cond in ("load", "remote_load"):
                helpers = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                           for _ in range(os.cpu_count() or 2)]
            if cond == "crowd20" or cond.startswith("remote"):
                domain = random.randint(201, 230)
                crowd = subprocess.Popen([sys.executable, __file__, "--crowd", "--domain",
                                          str(domain)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True, env=env)
                assert crowd.stdout.readline().strip() == "ready"
                helpers.append(crowd)
            try:
                got = _child({"load": "alone", "crowd20": "alone",
                              "remote_load": "remote"}.get(cond, cond), args.reps, env, domain)
            finally:
                for h in helpers:
                    if h.stdin:
                        h.stdin.close()
                    h.kill()  # our own helpers, by their Popen handle
                    h.wait()
            ok = [g for g in got if g == g]
            results[cond] = {"median": statistics.median(ok) if ok else None,
                             "max": max(ok) if ok else None, "min": min(ok) if ok else None,
                             "timeouts": len(got) - len(ok), "all": got}
            print(f"{cond:8s} median {results[cond]['median']:.3f} s, min "
                  f"{results[cond]['min']:.3f}, max {results[cond]['max']:.3f} "
                  f"({len(ok)} pairs, {len(got) - len(ok)} unmatched after 60 s)", flush=True)
    print(json.dumps({"profile": args.profile, "reps": args.reps, "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

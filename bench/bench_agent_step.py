# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""CPU of one agent-step: real agent_node processes fed by a stand-in plant, in lockstep.

The live network's lockstep rate and real-time tail are set by what an agent process
costs per step (20 of them share 2 cores).  This benchmark isolates that cost: a gain
server and a stand-in plant run in this process, ``--agents K`` real ``agent_node``
processes (followers 1..K of the paper example, as ``lpv run`` starts them) answer; the
stand-in publishes each step's rho and states (CDR bytes prebuilt once) and waits for
every control, ``--steps`` times.  Printed: the agents' main-thread and process CPU per
step (their own reports, sampled from the first served step), the round trip per step,
and a per-call profile of one agent's hot path (``--profile``: cProfile in the agent,
written to ``<out>/agent_<i>.prof``).

    python bench/bench_agent_step.py                 # 1 agent, 3000 steps
    python bench/bench_agent_step.py --agents 20     # the default deployment's agents
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=1, help="agent processes (followers 1..K)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", action="store_true", help="agents SCHED_BATCH (lpv run's "
                    "lockstep default)")
    ap.add_argument("--profile", action="store_true", help="run agent 1 under cProfile and "
                    "print its hottest calls per step")
    ap.add_argument("--out", default=None, help="folder for reports (default: a temp dir)")
    args = ap.parse_args()

    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as impl

    from gain_server.gain_server_node import GainServer
    from lpv_bringup.runner import _batch, find_executable
    from lpv_core.design import synthesize
    from lpv_core.gains import schedule_dict
    from lpv_core.scenario import load_scenario
    from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
    from lpv_ros import qos, topics
    from lpv_ros.cdr import RhoEncoder, StateEncoder

    out = Path(args.out or tempfile.mkdtemp(prefix="bench_agent_step_"))
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario("paper_example")
    ids = list(range(1, min(args.agents, sc.N) + 1))
    sched = schedule_dict(synthesize(sc))
    (out / "schedule.json").write_text(json.dumps(sched))
    reads = sorted({j for a in sched["agents"] if a["id"] in ids
                    for j in (a["id"], *a["neighbors"], *([0] if a["pinned"] else []))})

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 101)), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    topics.use_fastdds_profile(env, out / "fastdds.xml")  # as lpv run
    os.environ.update(env)

    rclpy.init()
    node = rclpy.create_node("plant_sim")
    server = GainServer(parameter_overrides=[rclpy.parameter.Parameter(
        "schedule_file", value=str(out / "schedule.json"))])
    exe = find_executable("agent_node", "agent_node")
    prof = out / "agent_1.prof"

    def cmd(i: int) -> list[str]:
        pre = [sys.executable, "-m", "cProfile", "-o", str(prof)] if (
            args.profile and i == 1) else []
        return [*pre, str(exe)]

    procs = [subprocess.Popen(
        [*cmd(i), "--ros-args", "-r", f"__node:=agent_{i}", "-p", f"agent_id:={i}",
         "-p", "executor:=waitset", "-p", f"report_file:={out / f'agent_{i}.json'}"],
        env=env, stdout=subprocess.DEVNULL, stderr=open(out / f"agent_{i}.log", "w"),
        preexec_fn=_batch if args.batch else None) for i in ids]
    wq, rq = qos.profile(topics.DATA_WRITER_QOS), qos.profile(topics.DATA_QOS)
    state_pubs = {j: node.create_publisher(AgentState, topics.state_topic(j), wq)
                  for j in reads}
    rho_pub = node.create_publisher(SchedulingParameter, topics.RHO, wq)
    subs = [node.create_subscription(ControlInput, topics.control_topic(i), lambda _m: None,
                                     rq, raw=True) for i in ids]
    encs = {j: StateEncoder(j, sc.n) for j in reads}
    rho_enc = RhoEncoder()
    ws = impl.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)

    # the schedule out, every agent matched on every topic
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor()
    ex.add_node(server)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if (all(s.get_publisher_count() >= 1 for s in subs)
                and rho_pub.get_subscription_count() >= len(ids)
                and all(p.get_subscription_count() >= 1 for p in state_pubs.values())):
            break
    else:
        print("agents not matched after 60 s", file=sys.stderr)
        return 1
    time.sleep(0.5)
    rtt = []
    for k in range(args.steps):
        t0 = time.perf_counter()
        rho_pub.publish(rho_enc.encode(k, 0, 0, 0.5, 0.0))  # the plant's order: rho, states
        for j, pub in state_pubs.items():
            pub.publish(encs[j].encode(k, 0, 0, (0.01 * j, 0.001 * k)))
        got = 0
        while got < len(subs):
            ws.clear_entities()
            for s in subs:
                ws.add_subscription(s.handle)
            ws.wait(int(1e9))
            for s in subs:
                while s.handle.take_message(ControlInput, True) is not None:
                    got += 1
        rtt.append(time.perf_counter() - t0)
        ex.spin_once(timeout_sec=0.0)
    for p in procs:
        p.send_signal(signal.SIGINT)
    for p in procs:
        p.wait(timeout=10)
    reports = [json.loads((out / f"agent_{i}.json").read_text()) for i in ids]
    main_us = [r["main_thread_cpu_seconds_per_step"] * 1e6 for r in reports]
    proc_us = [r["cpu_seconds_per_step"] * 1e6 for r in reports]
    rtt.sort()
    print(json.dumps({
        "agents": len(ids), "steps": args.steps, "batch": args.batch,
        "main_thread_us_per_step": round(statistics.mean(main_us), 1),
        "process_us_per_step": round(statistics.mean(proc_us), 1),
        "round_trip_ms_p50": round(rtt[len(rtt) // 2] * 1e3, 3),
        "round_trip_ms_p99": round(rtt[int(len(rtt) * 0.99)] * 1e3, 3),
        "steps_per_second": round(len(rtt) / sum(rtt), 1),
        "controls": [r["controls_published"] for r in reports][:3],
    }))
    if args.profile:
        import pstats

        st = pstats.Stats(str(prof))
        rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:30]
        print(f"agent 1 under cProfile: per step (of {args.steps}), by own time")
        for (file, line, fn), (_cc, nc, tt, ct, _callers) in rows:
            print(f"  {nc / args.steps:6.2f} calls {tt / args.steps * 1e6:7.2f} us own "
                  f"{ct / args.steps * 1e6:7.2f} us cum  {Path(file).name}:{line} {fn}")
        total = sum(v[1] for v in st.stats.values())
        print(f"  {total / args.steps:.0f} Python calls per step in all")
    server.destroy_node()
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

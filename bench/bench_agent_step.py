# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""CPU of one agent-step: real agent processes fed by a stand-in plant, beside their floor.

The live network's lockstep rate and real-time tail are set by what the agent processes
cost per step.  This benchmark isolates that cost: a gain server and a stand-in plant run
in this process and publish each step's rho and states (CDR bytes prebuilt once, rho
first, then the states by id, as the plant does); the agents answer, followers 1..K of the
paper example as ``lpv run`` starts them: one ``agent_node`` process each, or with
``--group`` all in one ``agent_group --shared-inputs`` process (the hub).  With
``--floor`` the same stand-in first drives the floor's agents (``bench_floor.py --role
agent``: one rcl wait set, raw takes, a prebuilt control) for the same followers and
process layout, and the ratio is printed; ``--repeat`` alternates them.

CPU is read from ``/proc/<pid>/task/*/schedstat`` (every thread of every agent process,
nanoseconds on a CPU) over the measured steps, after ``--warmup`` steps, and printed per
agent-step (process CPU / (steps x K)), also by thread kind (main, dds.ev, dds.shm, ...).
``--period`` paces the stand-in as the realtime plant (a step every period, whether or not
every control came); 0 is lockstep (the next step once every control of this one arrived).
``--profile`` runs the (first) agent process under cProfile, ``--py-spy`` samples it with
py-spy instead (less distortion) and prints the hottest frames. ``--sources DIR`` also
runs the agents from another checkout's ``agent_node`` and ``lpv_ros`` source folders
(variant ``sources``), in turn with these (an A/B in one invocation, both against the same
floor).

    python bench/bench_agent_step.py                          # 1 agent, 3000 steps
    python bench/bench_agent_step.py --agents 20 --group --floor --period 0.005
    python bench/bench_agent_step.py --agents 20 --group --py-spy
"""

from __future__ import annotations

import argparse
import collections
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

HERE = Path(__file__).resolve().parent


def thread_cpu_ns(pid: int) -> collections.Counter:
    """Nanoseconds on a CPU of process ``pid``'s threads by kind: main, dds.ev, dds.shm, ..."""
    out: collections.Counter = collections.Counter()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            comm = (task / "comm").read_text().strip()
            ns = int((task / "schedstat").read_text().split()[0])
        except (OSError, IndexError, ValueError):  # a thread that just ended
            continue
        kind = "main" if task.name == str(pid) else ".".join(comm.split(".")[:2])
        out[kind] += ns
    return out


class StandIn:
    """The stand-in plant: writers of rho and the states, readers of the controls."""

    def __init__(self, ids: list[int], reads: list[int], n: int) -> None:
        import rclpy

        from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
        from lpv_ros import qos, rclpy_private, topics
        from lpv_ros.cdr import RhoEncoder, StateEncoder

        self.node = rclpy.create_node("plant_sim")
        wq, rq = qos.profile(topics.DATA_WRITER_QOS), qos.profile(topics.DATA_QOS)
        self.state_pubs = {j: self.node.create_publisher(AgentState, topics.state_topic(j), wq)
                           for j in reads}
        self.rho_pub = self.node.create_publisher(SchedulingParameter, topics.RHO, wq)
        self.subs = [self.node.create_subscription(
            ControlInput, topics.control_topic(i), lambda _m: None, rq, raw=True)
            for i in ids]
        self.encs = {j: StateEncoder(j, n) for j in reads}
        self.rho_enc = RhoEncoder()
        self.ws = rclpy_private.wait_set(len(self.subs), self.node.context)
        self.handles = [rclpy_private.subscription_handle(s) for s in self.subs]
        self.takes = [rclpy_private.raw_taker(s) for s in self.subs]
        self.msg_type = ControlInput
        self.wait_ready = rclpy_private.wait_ready

    def matched(self, rho_readers: int, state_readers: dict[int, int]) -> bool:
        """Whether every control writer and the expected readers are matched."""
        return (all(s.get_publisher_count() >= 1 for s in self.subs)
                and self.rho_pub.get_subscription_count() >= rho_readers
                and all(self.state_pubs[j].get_subscription_count() >= k
                        for j, k in state_readers.items()))

    def unmatched(self) -> bool:
        """Whether the previous agents have left (no reader, no control writer)."""
        return (self.rho_pub.get_subscription_count() == 0
                and all(s.get_publisher_count() == 0 for s in self.subs))

    def publish(self, k: int) -> None:
        """Publish step k as the plant does: rho, then the states by id."""
        self.rho_pub.publish(self.rho_enc.encode(k, 0, 0, 0.5, 0.0))
        for j, pub in self.state_pubs.items():
            pub.publish(self.encs[j].encode(k, 0, 0, (0.01 * j, 0.001 * k)))

    def take(self, timeout_s: float) -> int:
        """Wait at most ``timeout_s`` for controls; return how many were taken."""
        self.wait_ready(self.ws, self.handles, int(max(0.0, timeout_s) * 1e9))
        got = 0
        for take in self.takes:
            while take(self.msg_type, True) is not None:
                got += 1
        return got


def _commands(kind: str, args, ids: list[int], out: Path) -> list[list[str]]:
    """The agent processes of one variant (``floor`` or ``agents``)."""
    if kind in ("floor", "lean"):
        floor = [sys.executable, str(HERE / "bench_floor.py"), "--role", "agent", "--reliable"]
        if kind == "lean":
            floor += ["--lean", str(out / "schedule.json")]
        groups = [ids] if args.group else [[i] for i in ids]
        return [[*floor, "--ids", ",".join(map(str, g))] for g in groups]
    if args.group:
        return [[sys.executable, "-m", "agent_node.agent_group", "--ids", f"{ids[0]}-{ids[-1]}",
                 "--shared-inputs", "--executor", "waitset", "--report-dir", str(out)]]
    return [[sys.executable, "-m", "agent_node.agent_node", "--ros-args", "-r",
             f"__node:=agent_{i}", "-p", f"agent_id:={i}", "-p", "executor:=waitset",
             "-p", f"report_file:={out / f'agent_{i}.json'}"] for i in ids]


def _preexec(batch: bool):
    def run() -> None:
        if batch:
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    return run


def _sampler(args, kind: str, pid: int, out: Path) -> list[str] | None:
    """The command that samples the variant's first process over the measured steps."""
    if args.py_spy and kind != "floor":
        return ["py-spy", "record", "--pid", str(pid), "--format", "raw", "--rate", "997",
                "--nonblocking", "--output", str(out / f"{kind}.pyspy.txt")]
    if args.perf:
        return ["perf", "record", "-F", "1999", "-g", "-o", str(out / f"{kind}.perf.data"),
                "-p", str(pid)]
    return None


def _drive(plant: StandIn, server_exe, args, n_agents: int, measure) -> tuple[int, list, float]:
    """Run warmup + measured steps; ``measure()`` at the first measured one.

    Returns the controls received over the measured steps, the lockstep round trips and
    the measured wall time.
    """
    got, rtt, t_start = 0, [], 0.0
    for k in range(args.warmup + args.steps):
        if k == args.warmup:
            measure()
            t_start = time.perf_counter()
        t0 = time.perf_counter()
        plant.publish(k)
        n = 0
        if args.period > 0:  # realtime: take what came until the next step is due
            due = (t_start + (k - args.warmup + 1) * args.period if k >= args.warmup
                   else t0 + args.period)
            while time.perf_counter() < due:
                n += plant.take(due - time.perf_counter())
        else:  # lockstep: every control of this step
            while n < n_agents:
                n += plant.take(1.0)
                if time.perf_counter() - t0 > 10.0:
                    raise RuntimeError(f"step {k}: {n} of {n_agents} controls in 10 s")
            rtt.append(time.perf_counter() - t0)
        if k >= args.warmup:
            got += n
        server_exe.spin_once(timeout_sec=0.0)
    return got, rtt[args.warmup:], time.perf_counter() - t_start


def _stop(procs: list, spy, plant: StandIn, server_exe) -> None:
    """Stop the sampler and the agents; wait until their endpoints have left."""
    if spy is not None:
        spy.send_signal(signal.SIGINT)
        spy.wait(timeout=30)
    for p in procs:
        p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:  # a loaded host: do not lose the figures for it
            p.kill()
            p.wait()
    deadline = time.monotonic() + 20
    while not plant.unmatched() and time.monotonic() < deadline:
        server_exe.spin_once(timeout_sec=0.05)


def run_variant(kind: str, args, plant: StandIn, server_exe, ids: list[int],
                readers: tuple[int, dict[int, int]], env: dict, out: Path) -> dict:
    """Start the variant's processes, drive warmup + measured steps, stop them; a row."""
    cmds = _commands(kind, args, ids, out)
    if args.profile and kind == "agents":
        cmds[0][1:1] = ["-m", "cProfile", "-o", str(out / "agents.prof")]
    with open(out / f"{kind}.log", "a") as log:
        procs = [subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=log,
                                  preexec_fn=_preexec(args.batch)) for c in cmds]
    deadline = time.monotonic() + 60
    while not plant.matched(*readers):
        server_exe.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            for p in procs:
                p.kill()
            raise RuntimeError(f"{kind}: agents not matched after 60 s (see {kind}.log)")
    time.sleep(0.5)
    spy, threads0 = [], []

    def measure() -> None:
        threads0.extend(thread_cpu_ns(p.pid) for p in procs)
        sampler = _sampler(args, kind, procs[0].pid, out)
        if sampler:
            spy.append(subprocess.Popen(sampler, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL))

    try:
        got, rtt, wall = _drive(plant, server_exe, args, len(ids), measure)
        threads: collections.Counter = collections.Counter()
        for p, t0 in zip(procs, threads0):
            threads.update(thread_cpu_ns(p.pid))
            threads.subtract(t0)
        cpu_ns = sum(threads.values())
        _stop(procs, spy[0] if spy else None, plant, server_exe)
    finally:  # never leave agents behind (they would answer the next variant's steps)
        for p in [*procs, *spy]:
            if p.poll() is None:
                p.kill()
                p.wait()
    row = {"variant": kind, "agents": len(ids), "processes": len(procs),
           "steps": args.steps, "period": args.period,
           "us_per_agent_step": round(cpu_ns / 1e3 / (args.steps * len(ids)), 2),
           "ms_per_step": round(cpu_ns / 1e6 / args.steps, 4),
           "steps_per_second": round(args.steps / wall, 1),
           "controls_received": got,
           "us_per_agent_step_by_thread": {k: round(v / 1e3 / (args.steps * len(ids)), 2)
                                           for k, v in threads.most_common()}}
    if rtt:
        rtt.sort()
        row["round_trip_ms_p50"] = round(rtt[len(rtt) // 2] * 1e3, 3)
        row["round_trip_ms_p99"] = round(rtt[int(len(rtt) * 0.99)] * 1e3, 3)
    return row


def print_cprofile(path: Path, steps: int, agents: int) -> None:
    """The hottest calls of a cProfile dump, per agent-step, by own time."""
    import pstats

    st = pstats.Stats(str(path))
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:30]
    per = steps * agents
    print(f"agent process under cProfile: per agent-step (of {steps} x {agents}), by own time")
    for (file, line, fn), (_cc, nc, tt, ct, _callers) in rows:
        print(f"  {nc / per:6.2f} calls {tt / per * 1e6:7.2f} us own "
              f"{ct / per * 1e6:7.2f} us cum  {Path(file).name}:{line} {fn}")


def print_perf(path: Path, kind: str) -> None:
    """CPU samples of a variant's process by shared object and by symbol (perf report)."""
    for sort in ("dso", "dso,sym"):
        r = subprocess.run(["perf", "report", "-i", str(path), "--stdio", "--no-children",
                            "--sort", sort, "--percent-limit", "0.7", "-g", "none"],
                           capture_output=True, text=True)
        rows = [ln for ln in r.stdout.splitlines() if ln.strip() and not ln.startswith("#")]
        print(f"{kind} process under perf, by {sort}:")
        for ln in rows[:40]:
            print("  " + ln.strip())


def print_pyspy(path: Path, kind: str) -> None:
    """The hottest frames of a py-spy raw (collapsed stacks) file: own and inclusive."""
    own: collections.Counter = collections.Counter()
    incl: collections.Counter = collections.Counter()
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack:
            continue
        n = int(count)
        frames = stack.split(";")
        total += n
        own[frames[-1]] += n
        for f in set(frames):
            incl[f] += n
    print(f"{kind} process under py-spy: {total} samples of its busy threads")
    for title, counter in (("own", own), ("inclusive", incl)):
        print(f"  by {title} samples:")
        for frame, n in counter.most_common(25):
            print(f"    {100 * n / max(total, 1):5.1f} %  {frame}")


def build_parser() -> argparse.ArgumentParser:
    """The benchmark's command line."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=1, help="followers 1..K")
    ap.add_argument("--group", action="store_true",
                    help="all K in one agent_group --shared-inputs process (the hub)")
    ap.add_argument("--floor", action="store_true",
                    help="also drive bench_floor's agents for the same followers; print ratio")
    ap.add_argument("--repeat", type=int, default=1, help="alternate floor/agents this often")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=200, help="steps before measuring")
    ap.add_argument("--period", type=float, default=0.0,
                    help="a step every PERIOD s as the realtime plant (0: lockstep)")
    ap.add_argument("--batch", action="store_true", help="agents SCHED_BATCH (lpv run's "
                    "lockstep default)")
    ap.add_argument("--profile", action="store_true", help="run the (first) agent process "
                    "under cProfile and print its hottest calls per agent-step")
    ap.add_argument("--py-spy", action="store_true", help="sample the (first) agent process "
                    "with py-spy over the measured steps and print its hottest frames")
    ap.add_argument("--perf", action="store_true", help="sample the (first) agent process "
                    "with perf (CPU samples: Python, Fast DDS, kernel) and print a summary")
    ap.add_argument("--lean", action="store_true",
                    help="also run the floor's agents decoding, computing u and encoding "
                         "(bench_floor.py --lean: what a lean step loop could reach)")
    ap.add_argument("--sources", default=None, metavar="DIR",
                    help="also run the agents from DIR/agent_node and DIR/lpv_ros (another "
                         "checkout), in turn with these")
    ap.add_argument("--out", default=None, help="folder for reports (default: a temp dir)")
    return ap


def _network(args, out: Path) -> tuple[list[int], list[int], tuple, dict, int]:
    """Schedule file, followers, the states they read, readers to wait for, environments."""
    from lpv_core.design import synthesize
    from lpv_core.gains import schedule_dict
    from lpv_core.scenario import load_scenario
    from lpv_ros import topics

    sc = load_scenario("paper_example")
    ids = list(range(1, min(args.agents, sc.N) + 1))
    sched = schedule_dict(synthesize(sc))
    (out / "schedule.json").write_text(json.dumps(sched))
    needs = {a["id"]: {a["id"], *a["neighbors"], *([0] if a["pinned"] else [])}
             for a in sched["agents"] if a["id"] in ids}
    reads = sorted(set().union(*needs.values()))
    # readers the stand-in waits for: one per topic with the hub, else one per agent
    state_readers = {j: 1 if args.group else sum(j in s for s in needs.values())
                     for j in reads}
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 101)), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    topics.use_fastdds_profile(env, out / "fastdds.xml")  # as lpv run
    os.environ.update(env)
    envs = {"floor": env, "agents": env, **({"lean": env} if args.lean else {})}
    if args.sources:
        src = Path(args.sources)
        envs["sources"] = dict(env, PYTHONPATH=os.pathsep.join(
            [str(src / "agent_node"), str(src / "lpv_ros"), env.get("PYTHONPATH", "")]))
    return ids, reads, (1 if args.group else len(ids), state_readers), envs, sc.n


def _print_profiles(args, out: Path, kinds, n_agents: int) -> None:
    if args.profile:
        # the profiled process hosts every follower with --group, else follower 1
        print_cprofile(out / "agents.prof", args.steps + args.warmup,
                       n_agents if args.group else 1)
    for kind in kinds if args.py_spy else ():
        if (out / f"{kind}.pyspy.txt").exists():
            print_pyspy(out / f"{kind}.pyspy.txt", kind)
    for kind in kinds if args.perf else ():
        print_perf(out / f"{kind}.perf.data", kind)


def main() -> int:
    args = build_parser().parse_args()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gain_server.gain_server_node import GainServer

    out = Path(args.out or tempfile.mkdtemp(prefix="bench_agent_step_"))
    out.mkdir(parents=True, exist_ok=True)
    ids, reads, readers, envs, n = _network(args, out)
    rclpy.init()
    plant = StandIn(ids, reads, n)
    server = GainServer(parameter_overrides=[rclpy.parameter.Parameter(
        "schedule_file", value=str(out / "schedule.json"))])
    exe = SingleThreadedExecutor()
    exe.add_node(server)
    rows: dict[str, list[dict]] = collections.defaultdict(list)
    try:
        for _ in range(args.repeat):
            for kind in [k for k in ("floor", "lean", "agents", "sources") if k in envs
                         and (k != "floor" or args.floor)]:
                row = run_variant(kind, args, plant, exe, ids, readers, envs[kind], out)
                rows[kind].append(row)
                print(json.dumps(row), flush=True)
    finally:
        server.destroy_node()
        plant.node.destroy_node()
        rclpy.shutdown()
    summary = {k: statistics.median(r["us_per_agent_step"] for r in v) for k, v in rows.items()}
    if "floor" in summary:
        summary["ratio"] = round(summary["agents"] / summary["floor"], 3)
        if "sources" in summary:
            summary["sources_ratio"] = round(summary["sources"] / summary["floor"], 3)
        if "lean" in summary:
            summary["lean_ratio"] = round(summary["lean"] / summary["floor"], 3)
    print(json.dumps({"median_us_per_agent_step": summary, "group": args.group,
                      "agents": len(ids), "period": args.period, "out": str(out)}))
    _print_profiles(args, out, list(rows), len(ids))
    return 0


if __name__ == "__main__":
    sys.exit(main())

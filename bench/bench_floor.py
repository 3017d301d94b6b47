# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The floor of the live network: the same processes and messages with no work at all.

Every process here is the least an rclpy process can do for its role, with no
executor: an "agent" blocks in one rcl wait set on its last input (the plant publishes
rho, then the states by id, as lpv's), takes it, rho and its other states (raw bytes)
and publishes a control prebuilt once (only its step changes); the "plant" takes every
control at its tick and publishes the clock, rho and the states prebuilt the same way;
the "recorder" takes everything every 10 ms.  Same topics, QoS, communication graph,
message sizes and Fast DDS profile as ``lpv run paper_example``.  What this network
cannot do, the real one cannot either: its figures are what this machine and Fast DDS
allow a Python network.

    python bench/bench_floor.py                       # realtime 200 Hz, 1 process/follower
    python bench/bench_floor.py --group               # every follower in one process
    python bench/bench_floor.py --lockstep            # steps/s
    python bench/bench_floor.py --lockstep --batch    # ... SCHED_BATCH, as lpv run
    python bench/bench_floor.py --no-recorder --h 0.001
    python bench/bench_floor.py --group --rr 10 --lean-plant   # + the plant's physics

Prints one JSON line per run: late fraction, latency p50/p99/max [ms] (plant's publish
of the states to the DDS arrival of each control), steps/s, CPU ms per step per kind.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROLE_ENV = "LPV_FLOOR_ROLE"


def _graph(name: str):
    from lpv_core.scenario import load_scenario

    sc = load_scenario(name)
    nbrs = {i: sorted({i, *[j for (j, k) in sc.comm_edges if k == i],
                       *([0] if i in sc.pinned else [])}) for i in range(1, sc.N + 1)}
    return sc, nbrs


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class _Proc:
    """One rclpy context and node, raw endpoints, a wait set loop."""

    def __init__(self, name: str, reliable_readers: bool) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from lpv_ros import qos, rclpy_private, topics

        prio = int(os.environ.get("LPV_FLOOR_FIFO", "0"))
        prio = {"recorder": 0}.get(name, prio) if prio else 0
        rr = int(os.environ.get("LPV_FLOOR_RR", "0"))
        if rr:  # every process, the recorder too, as lpv run's realtime default
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(rr))
        elif prio:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        elif os.environ.get("LPV_FLOOR_BATCH") == "1" and name != "recorder":
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))  # as lpv run
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.rclpy, self.private, self.topics = rclpy, rclpy_private, topics
        self.node = rclpy.create_node(name)
        from lpv_ros.shards import shards_of  # as lpv's nodes: 256 endpoints a participant

        self.shards, self._readers, self._writers = shards_of(self.node), 0, 0
        self.data_qos = qos.profile(topics.DATA_QOS if reliable_readers else
                                    topics.QosSpec(depth=10, reliable=False))
        self.pub_qos = qos.profile(topics.DATA_WRITER_QOS)
        self.stop = False
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, *_):
        self.stop = True

    def sub(self, msg_type, topic, profile=None):
        node = self.shards.node_for(self._readers)
        self._readers += 1
        return node.create_subscription(msg_type, self.shards.topic_for(node, topic),
                                        lambda _m: None, profile or self.data_qos, raw=True)

    def pub(self, msg_type, topic, profile):
        """A writer, in the participant lpv's node would put it in (lpv_ros.shards)."""
        node = self.shards.node_for(self._writers)
        self._writers += 1
        return node.create_publisher(msg_type, self.shards.topic_for(node, topic), profile)

    def waitset(self, subs):
        """An rcl wait set for ``subs`` and the C objects :meth:`wait` adds to it."""
        return (self.private.wait_set(len(subs), self.node.context),
                [self.private.subscription_handle(s) for s in subs])

    def wait(self, ws, timeout_ns: int) -> None:
        self.private.wait_ready(*ws, timeout_ns)

    def taker(self, sub):
        """The reader's raw take (``lpv_ros.rclpy_private.raw_taker``)."""
        return self.private.raw_taker(sub)

    def report(self, **kw) -> None:
        print("FLOOR " + json.dumps({"cpu_s": _cpu(), **kw}), flush=True)


def _serialized(msg) -> bytearray:
    from rclpy.serialization import serialize_message

    return bytearray(serialize_message(msg))


def agent_main(ids: list[int], reliable: bool, lean: str = "") -> None:
    from lpv_msgs.msg import AgentState, SchedulingParameter

    sc, nbrs = _graph(os.environ.get("LPV_FLOOR_SCENARIO", "paper_example"))
    p = _Proc(f"agent_{ids[0]}" if len(ids) == 1 else f"agents_{ids[0]}_{ids[-1]}", reliable)
    T = p.topics
    rho = p.sub(SchedulingParameter, T.RHO)
    keys = sorted({j for i in ids for j in nbrs[i]})
    states = [p.sub(AgentState, T.state_topic(j)) for j in keys]
    # as lpv's agents: woken by the last input the plant publishes (rho first, then the
    # states by id: the highest id read), the others taken then (key None: rho)
    wake, drained = states[-1], [(p.taker(rho), SchedulingParameter, None)] + [
        (p.taker(s), AgentState, j) for s, j in zip(states[:-1], keys[:-1])]
    make = _lean_serve if lean else _floor_serve
    answer = make(p, sc, ids, drained, keys[-1], lean)
    count = [0, None]
    ws, take_wake = p.waitset([wake]), p.taker(wake)
    while not p.stop:
        p.wait(ws, 100_000_000)
        got = take_wake(AgentState, True)
        if got is not None:
            if count[1] is None:
                count[1] = _cpu()
            answer(got[0])
            count[0] += 1
    p.report(role="agent", steps=count[0], cpu_steps_s=_cpu() - (count[1] or _cpu()))


def _floor_serve(p, sc, ids: list[int], drained: list, wake_key: int, _lean: str):
    """The floor's answer to a step: take the other inputs, publish prebuilt controls."""
    from lpv_msgs.msg import ControlInput

    pubs = [p.pub(ControlInput, p.topics.control_topic(i), p.pub_qos) for i in ids]
    bufs = [_serialized(ControlInput(id=i, u=[0.0] * sc.p)) for i in ids]
    step_off = len(bufs[0]) - 8 - 8  # ...step (uint64), state_stamp (8 bytes) at the end

    def serve(data: bytes) -> None:
        step = struct.unpack_from("<Q", data, len(data) - 8)[0]  # last in both types
        for take, t, _key in drained:
            while take(t, True) is not None:
                pass
        for pub, buf in zip(pubs, bufs):
            struct.pack_into("<Q", buf, step_off, step)
            pub.publish(bytes(buf))

    return serve


def _lean_serve(p, sc, ids: list[int], drained: list, wake_key: int, schedule_file: str):
    """The floor's agent doing the least a real one must: decode, eq. (controller), encode.

    Every input it takes is decoded (``lpv_ros.cdr``), u_i is computed from K_i(rho) of
    ``schedule_file`` (:meth:`lpv_core.gaintable.GainTable.K_rows`,
    :func:`lpv_core.model.consensus_control`, as the agent node) and encoded with the
    state's stamp; no step buffer, no checks, no bookkeeping.  Beside the floor and the
    agent node it shows what a lean per-step loop could reach at best.
    """
    from lpv_core.gains import load_schedule
    from lpv_core.model import consensus_control
    from lpv_msgs.msg import ControlInput
    from lpv_ros.cdr import ControlEncoder, StateDecoder, decode_rho

    sched = load_schedule(schedule_file, verify=False)
    dec = StateDecoder(sc.n)
    agents = []
    for i in ids:
        a = sched.agent(i)
        agents.append((p.pub(ControlInput, p.topics.control_topic(i), p.pub_qos),
                       ControlEncoder(i, sc.p), a.tables["interpolated"].K_rows, i,
                       a.neighbors, a.pinned))
    values: dict = {}

    def serve(data: bytes) -> None:
        for take, t, key in drained:
            got = take(t, True)
            while got is not None:
                if key is None:
                    values["rho"] = decode_rho(got[0])[1]
                else:
                    values[key] = dec.decode(got[0])
                got = take(t, True)
        values[wake_key] = dec.decode(data)
        r = values["rho"]
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        for pub, enc, K_rows, i, nb, pinned in agents:
            step, _id, ssec, snsec, xi = values[i]
            u = consensus_control(K_rows(r), xi, [values[j][4] for j in nb], pinned,
                                  values[0][4] if pinned else None)
            pub.publish(enc.encode(step, sec, nsec, u, ssec, snsec))

    return serve


def recorder_main() -> None:
    from rosgraph_msgs.msg import Clock

    from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter

    sc, _ = _graph(os.environ.get("LPV_FLOOR_SCENARIO", "paper_example"))
    p = _Proc("recorder", True)
    T = p.topics
    from lpv_ros import qos

    prof = qos.profile(T.RECORD_QOS)
    subs = [(p.sub(SchedulingParameter, T.RHO, prof), SchedulingParameter),
            (p.sub(Clock, T.CLOCK, prof), Clock)]
    subs += [(p.sub(AgentState, T.state_topic(j), prof), AgentState) for j in range(sc.N + 1)]
    subs += [(p.sub(ControlInput, T.control_topic(j), prof), ControlInput)
             for j in range(1, sc.N + 1)]
    takes = [(p.taker(s), t) for s, t in subs]
    n = 0
    cpu0 = None
    while not p.stop:
        time.sleep(0.01)
        for take, t in takes:
            while take(t, True) is not None:
                n += 1
                if cpu0 is None:
                    cpu0 = _cpu()
    p.report(role="recorder", messages=n, cpu_steps_s=_cpu() - (cpu0 or _cpu()))


class _LeanPhysics:
    """The plant's physics and nothing else: the least a real plant must add to its floor.

    Each control's u is decoded into the step's U; integrating is lpv_core's step
    (lockstep: u held, :meth:`CoupledPlant.step`; realtime: the previous u until the
    median arrival, the new one after, :meth:`CoupledPlant.step_held`, as lpv's plant);
    the states go out encoded at once (:class:`lpv_ros.cdr_block.StateBlockEncoder`).  No
    checks, no records, no limits: what is left between this and lpv's plant is ours.
    """

    def __init__(self, sc, h: float) -> None:
        from lpv_core.model import CoupledPlant, DeltaSchedule
        from lpv_ros.cdr_block import StateBlockEncoder

        self.h = h
        self.plant = CoupledPlant(sc, DeltaSchedule(sc))
        self.X = np.array(sc.x0, dtype=float)
        self.U = np.zeros((sc.N + 1, sc.p))
        self.U_prev = self.U.copy()
        self._u = struct.Struct(f"<{sc.p}d")
        self._enc = StateBlockEncoder(range(sc.N + 1), sc.n)

    def take(self, i: int, data: bytes) -> None:
        self.U[i] = self._u.unpack_from(data, 20)  # header 4, sec, nsec, id, len: 16

    def integrate(self, k: int, latencies) -> None:
        t = k * self.h
        if latencies is None:
            self.X, _ = self.plant.step(t, self.X, self.U, self.h)
            return
        arrived = latencies[np.isfinite(latencies)]
        d = min(max(float(np.median(arrived)) if arrived.size else 0.0, 0.0), self.h)
        pieces = ([(self.U_prev, d)] if d > 0 else []) + ([(self.U, self.h - d)]
                                                          if d < self.h else [])
        self.X, _ = self.plant.step_held(t, self.X, pieces)
        self.U_prev[:] = self.U

    def encode(self, k: int) -> list[bytes]:
        t_ns = round(k * self.h * 1e9)
        return self._enc.encode(k, t_ns // 1_000_000_000, t_ns % 1_000_000_000, self.X)


def plant_main(h: float, seconds: float, lockstep: bool, recorder: bool,
               lean: bool = False) -> None:
    from rosgraph_msgs.msg import Clock

    from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
    from lpv_ros import qos

    sc, nbrs = _graph(os.environ.get("LPV_FLOOR_SCENARIO", "paper_example"))
    N = sc.N
    p = _Proc("plant_sim", True)
    T = p.topics
    state_pubs = [p.pub(AgentState, T.state_topic(j), p.pub_qos) for j in range(N + 1)]
    rho_pub = p.node.create_publisher(SchedulingParameter, T.RHO, p.pub_qos)
    clock_pub = p.node.create_publisher(Clock, T.CLOCK, qos.profile(T.CLOCK_QOS))
    ctrl = [p.sub(ControlInput, T.control_topic(i), p.pub_qos) for i in range(1, N + 1)]
    sbufs = [_serialized(AgentState(id=j, x=[0.0] * sc.n)) for j in range(N + 1)]
    rbuf = _serialized(SchedulingParameter())
    cbuf = _serialized(Clock())
    group = os.environ.get("LPV_FLOOR_GROUP") == "1"
    readers = {j: (min(1, sum(j in v for v in nbrs.values())) if group else
                   sum(j in v for v in nbrs.values())) + recorder for j in range(N + 1)}
    rho_readers = (1 if group else N) + recorder
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:  # network ready: every endpoint matched
        if (all(c.get_publisher_count() >= 1 for c in ctrl)
                and rho_pub.get_subscription_count() >= rho_readers
                and all(pub.get_subscription_count() >= readers[j]
                        for j, pub in enumerate(state_pubs))):
            break
        time.sleep(0.05)
    else:
        p.report(role="plant", error="network not ready")
        return
    time.sleep(1.0)
    steps = int(round(seconds / h))
    pub_wall = np.zeros(steps + 1)
    lat = np.full((steps + 1, N), np.nan)
    on_time = np.zeros((steps + 1, N), bool)
    ws, ctrl_takes = p.waitset(ctrl), [p.taker(c) for c in ctrl]

    physics = _LeanPhysics(sc, h) if lean else None

    def publish(k: int) -> None:
        pub_wall[k] = time.time_ns() * 1e-9
        struct.pack_into("<i", cbuf, 4, k)  # the clock, rho, then the states by id (as lpv)
        clock_pub.publish(bytes(cbuf))
        struct.pack_into("<Q", rbuf, len(rbuf) - 8, k)
        rho_pub.publish(bytes(rbuf))
        if physics is not None:  # the states integrated, encoded at once
            for pub, data in zip(state_pubs, physics.encode(k)):
                pub.publish(data)
            return
        for pub, buf in zip(state_pubs, sbufs):
            struct.pack_into("<Q", buf, len(buf) - 8, k)
            pub.publish(bytes(buf))

    def drain(deadline_step: int) -> int:
        n = 0
        for i, take in enumerate(ctrl_takes):
            while True:
                got = take(ControlInput, True)
                if got is None:
                    break
                data, info = got
                k = struct.unpack_from("<Q", data, len(data) - 16)[0]
                if k <= steps:
                    lat[k, i] = info["received_timestamp"] * 1e-9 - pub_wall[k]
                    on_time[k, i] = k >= deadline_step - 1
                if physics is not None:
                    physics.take(i + 1, data)
                n += 1
        return n

    cpu0 = _cpu()
    t0 = time.monotonic()
    if lockstep:
        for k in range(steps):
            publish(k)
            sent = time.monotonic()
            while not p.stop and not np.isfinite(lat[k]).all():
                p.wait(ws, 100_000_000)
                drain(k + 1)
                if time.monotonic() - sent > 1.0:  # as lpv's plant: a control lost to a
                    publish(k)  # reader that matched late; the agents answer it again
                    sent = time.monotonic()
            if physics is not None:
                physics.integrate(k, None)
    else:
        for k in range(steps):
            delay = t0 + k * h - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            drain(k)
            if physics is not None and k:  # step k-1 with its controls as they came
                physics.integrate(k - 1, lat[k - 1])
            publish(k)
        time.sleep(max(0.0, t0 + steps * h - time.monotonic()))
        drain(steps)
    wall = time.monotonic() - t0
    cpu = _cpu() - cpu0
    ms = lat[:steps][np.isfinite(lat[:steps])] * 1e3
    late = int((~on_time[:steps]).sum()) if not lockstep else 0
    p.report(role="plant", steps=steps, wall_s=wall, steps_per_s=steps / wall,
             late=late, late_fraction=late / (steps * N),
             p50=float(np.percentile(ms, 50)), p99=float(np.percentile(ms, 99)),
             max=float(ms.max()), cpu_steps_s=cpu)


def coordinate(a: argparse.Namespace) -> dict:
    sc, _ = _graph(a.scenario)
    env = dict(os.environ, LPV_FLOOR_SCENARIO=a.scenario, LPV_FLOOR_GROUP=str(int(a.group)),
               LPV_FLOOR_FIFO=str(a.fifo), LPV_FLOOR_RR=str(a.rr), LPV_FLOOR_EXECUTOR=a.executor,
               LPV_FLOOR_BATCH=str(int(a.batch)))
    import tempfile

    from lpv_ros.topics import use_fastdds_profile

    with tempfile.TemporaryDirectory(prefix="floor_") as tmp:
        use_fastdds_profile(env, Path(tmp) / "fastdds.xml")  # as lpv run
        return _run_floor(a, sc, env)


def _run_floor(a: argparse.Namespace, sc, env: dict) -> dict:
    me = [sys.executable, os.path.abspath(__file__)]
    groups = [list(range(1, sc.N + 1))] if a.group else [[i] for i in range(1, sc.N + 1)]
    rel = [] if a.best_effort else ["--reliable"]
    procs = [subprocess.Popen(me + ["--role", "agent", "--ids", ",".join(map(str, g))] + rel,
                              env=env, stdout=subprocess.PIPE, text=True) for g in groups]
    if a.recorder:
        procs.append(subprocess.Popen(me + ["--role", "recorder"], env=env,
                                      stdout=subprocess.PIPE, text=True))
    plant = subprocess.Popen(me + ["--role", "plant", "--h", str(a.h), "--seconds",
                                   str(a.seconds)] + (["--lockstep"] if a.lockstep else [])
                             + (["--recorder"] if a.recorder else [])
                             + (["--lean-plant"] if a.lean_plant else []),
                             env=env, stdout=subprocess.PIPE, text=True)
    out = {}
    reports = []
    try:
        out = _report(plant.communicate(timeout=a.seconds * 20 + 120)[0])
    finally:
        for q in [plant, *procs]:
            if q.poll() is None:
                q.send_signal(signal.SIGTERM)
        for q in procs:
            try:
                reports.append(_report(q.communicate(timeout=30)[0]))
            except subprocess.TimeoutExpired:
                q.kill()
                q.communicate()
    steps = max(1, out.get("steps", 1))
    cpu = {"plant": out.get("cpu_steps_s", float("nan")) / steps * 1e3}
    for kind in ("agent", "recorder"):
        rs = [r for r in reports if r.get("role") == kind]
        if rs:
            cpu[kind] = sum(r["cpu_steps_s"] for r in rs) / steps * 1e3
    row = {"timing": "lockstep" if a.lockstep else "realtime", "h": a.h, "fifo": a.fifo,
           "rr": a.rr,
           "batch": a.batch,
           "executor": a.executor,
           "agents_per_process": sc.N if a.group else 1, "recorder": a.recorder,
           "lean_plant": a.lean_plant,
           "readers": "best_effort" if a.best_effort else "reliable",
           **{k: out.get(k) for k in ("steps_per_s", "late", "late_fraction", "p50", "p99",
                                      "max", "error")},
           "cpu_ms_per_step": cpu, "cores": sum(cpu.values()) / (a.h * 1e3)}
    return row


def _report(text: str) -> dict:
    for line in (text or "").splitlines():
        if line.startswith("FLOOR "):
            return json.loads(line[6:])
    return {}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--role", choices=["agent", "plant", "recorder"])
    ap.add_argument("--ids", default="")
    ap.add_argument("--lean", default="", metavar="SCHEDULE",
                    help="role agent: decode, compute u from this schedule and encode "
                         "(bench_agent_step.py --lean)")
    ap.add_argument("--lean-plant", action="store_true",
                    help="the plant also does its physics: decodes u, integrates with "
                         "lpv_core's step, encodes the states (what a plant must add)")
    ap.add_argument("--reliable", action="store_true")
    ap.add_argument("--scenario", default="paper_example")
    ap.add_argument("--h", type=float, default=0.005)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--group", action="store_true")
    ap.add_argument("--executor", choices=["waitset"], default="waitset",
                    help="agents block in one rcl wait set")
    ap.add_argument("--fifo", type=int, default=0, metavar="PRIO",
                    help="run every process SCHED_FIFO at this priority (0: normal)")
    ap.add_argument("--rr", type=int, default=0, metavar="PRIO",
                    help="run every process SCHED_RR at this priority, as lpv run's "
                         "realtime default (0: normal)")
    ap.add_argument("--batch", action="store_true",
                    help="agents and plant SCHED_BATCH (lpv run's lockstep default)")
    ap.add_argument("--best-effort", action="store_true",
                    help="agents and plant read best effort (writers stay reliable)")
    ap.add_argument("--recorder", dest="recorder", action="store_true", default=None)
    ap.add_argument("--no-recorder", dest="recorder", action="store_false")
    a = ap.parse_args()
    if a.role == "agent":
        agent_main([int(x) for x in a.ids.split(",")], a.reliable, a.lean)
    elif a.role == "recorder":
        recorder_main()
    elif a.role == "plant":
        plant_main(a.h, a.seconds, a.lockstep, bool(a.recorder), a.lean_plant)
    else:
        a.recorder = (not a.lockstep) if a.recorder is None else a.recorder
        print(json.dumps(coordinate(a)), flush=True)


if __name__ == "__main__":
    main()

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""CPU per message of the bag recorder: its write path alone, and beside the floor's.

Two measurements, both by process CPU time (user + system, every thread), never wall:

``write path``
    The recorder node (``lpv_recorder.recorder.BagRecorder``, in this process, no DDS
    traffic) is fed the message mix of one step of ``paper_example`` (rho, clock, 21
    states, 20 controls: 43 messages, CDR bytes as the plant and agents publish them)
    through its own drain: the steps of each ``DRAIN_SECONDS`` at 200 Hz are handed to
    its ``drain()`` as its drained subscriptions would (the take itself replaced by a
    list), and its chunks are flushed every ``flush_period`` of steps as its main loop
    does (the first drain, which makes the bag's topics, and the bag's closing are not
    timed).  Printed: CPU microseconds per message and milliseconds per step of
    everything the recorder does with a message after the take, and beside it what
    ``mcap.writer.Writer.add_message`` alone costs per message (the mcap library's own
    per-message path).
``end to end``
    A publisher process sends the same mix at 200 Hz for ``--seconds`` (prebuilt CDR,
    the network's QoS and Fast DDS profile, a random domain) to one reader process: the
    floor's recorder (``bench/bench_floor.py --role recorder``: takes every message raw
    every 10 ms and does nothing with it) or the real recorder (``python -m
    lpv_recorder.recorder``, as ``lpv run`` starts it).  The reader's process CPU is read
    from ``/proc`` when the publisher starts and when it ends; printed per message taken
    and per step, with the ratio of the recorder to the floor.  ``--repeat`` alternates
    the two.

    python bench/bench_recorder.py                       # both, 20 s end to end
    python bench/bench_recorder.py --write-path          # the write path only
    python bench/bench_recorder.py --tree DIR            # another source tree's recorder

Every process runs the ``lpv_core``, ``lpv_ros``, ``lpv_bag`` and ``lpv_recorder`` sources
of this checkout (first on PYTHONPATH), or of the tree given with ``--tree`` (e.g. an older
commit's files, for a before/after; a tree from before lpv_recorder runs
``lpv_bringup.recorder``).  Prints one JSON line per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The network's control period [s].
H = 0.005


def _source_env(tree: Path) -> dict:
    """The environment with the Python packages of source tree ``tree`` first."""
    env = dict(os.environ)
    paths = [str(tree / pkg) for pkg in ("lpv_recorder", "lpv_bringup", "lpv_bag", "lpv_core",
                                         "lpv_ros")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    return env


def recorder_module(tree: Path) -> str:
    """The recorder's module in source tree ``tree`` (lpv_bringup's before lpv_recorder)."""
    return ("lpv_recorder.recorder" if (tree / "lpv_recorder" / "lpv_recorder").is_dir()
            else "lpv_bringup.recorder")


def _mix(num_followers: int = 20) -> list[tuple[str, str, bytearray, int]]:
    """One step's messages: (topic, ROS type, CDR bytes, offset of the step field)."""
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
    from lpv_ros import topics as T

    def cdr(msg) -> bytearray:
        return bytearray(serialize_message(msg))

    rho = cdr(SchedulingParameter())
    out = [("/" + T.RHO, "lpv_msgs/msg/SchedulingParameter", rho, len(rho) - 8),
           ("/" + T.CLOCK, "rosgraph_msgs/msg/Clock", cdr(Clock()), -1)]
    for j in range(num_followers + 1):
        b = cdr(AgentState(id=j, x=[0.0] * 2))
        out.append(("/" + T.state_topic(j), "lpv_msgs/msg/AgentState", b, len(b) - 8))
    for j in range(1, num_followers + 1):
        b = cdr(ControlInput(id=j, u=[0.0]))
        out.append(("/" + T.control_topic(j), "lpv_msgs/msg/ControlInput", b, len(b) - 16))
    return out


def _stamped(buf: bytearray, offset: int, step: int) -> bytes:
    """The message of ``step`` (its step field set)."""
    if offset >= 0:
        struct.pack_into("<Q", buf, offset, step)
    return bytes(buf)


# ------------------------------------------------------------------------ write path
def write_path(steps: int, out: Path, module: str) -> dict:
    """CPU per message of the recorder's write path, in this process (see the module doc).

    ``module`` is the recorder's module (:func:`recorder_module`).
    """
    import importlib

    import rclpy
    from rclpy.parameter import Parameter

    rec = importlib.import_module(module)

    mix = _mix()
    per_drain = max(1, round(rec.DRAIN_SECONDS / H))  # steps per drain, as the recorder
    batches = []
    t0 = time.time_ns()
    for k0 in range(0, steps, per_drain):
        batches.append([(topic, _stamped(buf, off, k), t0 + k * 5_000_000 + j * 1000)
                        for k in range(k0, min(steps, k0 + per_drain))
                        for j, (topic, _t, buf, off) in enumerate(mix)])

    class Replay(rec.DrainedInputs):
        """The recorder's drained inputs, whose takes return the prepared batch."""

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self.keys: dict[str, object] = {}
            self.batch: list = []

        def subscribe(self, msg_type, topic, qos, key):
            self.keys[topic] = key
            return super().subscribe(msg_type, topic, qos, key)

        def drain(self, handler, ready=None) -> int:
            keys = self.keys
            for topic, data, stamp in self.batch:
                handler(keys[topic], data, stamp)
            return len(self.batch)

    saved = rec.DrainedInputs
    rec.DrainedInputs = Replay
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(100, 230))
    try:
        node = rec.BagRecorder(context=ctx, parameter_overrides=[
            Parameter("output", value=str(out / "write_path")),
            Parameter("num_followers", value=20)])
        inputs = node._inputs
        per_flush = max(1, round(node.flush_period / H / per_drain))  # drains per flush
        inputs.batch = batches[0]
        node.drain()  # the bag's topics are made at their first messages: not measured
        cpu0 = time.process_time()
        for b, batch in enumerate(batches[1:], start=1):
            inputs.batch = batch
            node.drain()
            if (b + 1) % per_flush == 0:
                node.flush()
        node.flush()
        cpu = time.process_time() - cpu0
        node.close()  # once per bag (summary, metadata.yaml): not timed
        written = sum(node.counts()["written"].values())
        node.destroy_node()
    finally:
        rec.DrainedInputs = saved
        rclpy.shutdown(context=ctx)
    n = steps * len(mix)
    assert written == n, f"the bag holds {written} of {n} messages"
    timed = n - len(batches[0])
    return {"measure": "write path", "recorder": rec.__file__, "messages": n,
            "messages_per_step": len(mix), "cpu_us_per_message": cpu / timed * 1e6,
            "cpu_ms_per_step": cpu / timed * len(mix) * 1e3,
            "mcap_add_message_us_per_message": _mcap_add_message(batches, mix, out, per_flush)}


def _mcap_add_message(batches: list, mix: list, out: Path, per_flush: int) -> float:
    """CPU per message of the mcap library's Writer.add_message (uncompressed chunks)."""
    from mcap.writer import CompressionType, Writer

    with open(out / "mcap_only.mcap", "wb") as fh:
        w = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.NONE)
        w.start(profile="ros2")
        sid = w.register_schema("x", "ros2msg", b"")
        ids = {topic: w.register_channel(topic, "cdr", sid) for topic, *_ in mix}
        n = 0
        cpu0 = time.process_time()
        for b, batch in enumerate(batches):
            for topic, data, stamp in batch:
                w.add_message(ids[topic], stamp, data, stamp)
            n += len(batch)
            if (b + 1) % per_flush == 0:
                w.flush()
        w.finish()
        cpu = time.process_time() - cpu0
    return cpu / n * 1e6


# ------------------------------------------------------------------------ end to end
def publisher_main(seconds: float, h: float) -> None:
    """Publish the mix every ``h`` for ``seconds``; START and END lines on stdout."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter
    from lpv_ros import qos
    from lpv_ros import topics as T

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("plant_sim")
    cls = {"lpv_msgs/msg/SchedulingParameter": SchedulingParameter,
           "rosgraph_msgs/msg/Clock": Clock, "lpv_msgs/msg/AgentState": AgentState,
           "lpv_msgs/msg/ControlInput": ControlInput}
    mix = _mix()
    pubs = [node.create_publisher(cls[typ], topic, qos.profile(
        T.CLOCK_QOS if topic.endswith(T.CLOCK) else T.DATA_WRITER_QOS))
        for topic, typ, _b, _o in mix]
    deadline = time.monotonic() + 60
    read = [p for p, m in zip(pubs, mix) if not m[0].endswith(T.CLOCK)]  # the floor: no clock
    while not all(p.get_subscription_count() >= 1 for p in read):  # the reader matched
        if time.monotonic() > deadline:
            print("ERROR not matched", flush=True)
            return
        time.sleep(0.05)
    time.sleep(1.0)  # and has matched every writer back (reliable, volatile)
    steps = int(round(seconds / h))
    print("START", flush=True)
    t0 = time.monotonic()
    for k in range(steps):
        delay = t0 + k * h - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for pub, (_topic, _typ, buf, off) in zip(pubs, mix):
            pub.publish(_stamped(buf, off, k))
    print(f"END {steps} {len(mix)}", flush=True)
    time.sleep(0.5)  # the reader takes the last steps before it is stopped
    node.destroy_node()
    rclpy.try_shutdown()


def _cpu_of(stat: Path) -> float:
    """CPU time [s] (user + system) of a /proc stat file."""
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_cpu(pid: int) -> tuple[float, float]:
    """CPU time [s] of a process (every thread) and of its main thread, from /proc."""
    return _cpu_of(Path(f"/proc/{pid}/stat")), _cpu_of(Path(f"/proc/{pid}/task/{pid}/stat"))


def _one_reader(kind: str, a: argparse.Namespace, env: dict, tmp: Path, run: int) -> dict:
    """Publisher and one reader process (``floor`` or ``recorder``); the reader's CPU."""
    me = [sys.executable, os.path.abspath(__file__)]
    if kind == "floor":
        cmd = [sys.executable, str(Path(a.tree) / "bench" / "bench_floor.py"), "--role",
               "recorder"]
    else:
        bag = tmp / f"bag_{run}"
        counts = tmp / f"counts_{run}.json"
        cmd = [sys.executable, "-m", recorder_module(Path(a.tree)), "--ros-args",
               "-p", f"output:={bag}", "-p", "num_followers:=20",
               "-p", f"ready_file:={tmp / f'ready_{run}.json'}",
               "-p", f"counts_file:={counts}", "-p", "executor:=waitset"]
    reader = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    pub = subprocess.Popen(me + ["--role", "publisher", "--seconds", str(a.seconds)], env=env,
                           stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    row: dict = {"measure": "end to end", "reader": kind}
    try:
        cpu0 = None
        for line in pub.stdout:
            if line.startswith("START"):
                cpu0 = _proc_cpu(reader.pid)
            elif line.startswith("END") and cpu0 is not None:
                time.sleep(0.3)  # the reader's last drain
                cpu, main = (b - a for a, b in zip(cpu0, _proc_cpu(reader.pid)))
                steps, per_step = map(int, line.split()[1:])
                row.update(steps=steps, cpu_ms_per_step=cpu / steps * 1e3,
                           main_thread_cpu_ms_per_step=main / steps * 1e3)
            elif line.startswith("ERROR"):
                row["error"] = line.strip()
        pub.wait(timeout=30)
    finally:
        for p in (pub, reader):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        try:
            reader.wait(timeout=60)
        except subprocess.TimeoutExpired:
            reader.kill()
            reader.wait()
    if kind == "recorder" and "steps" in row:
        got = json.loads(counts.read_text())
        row["messages"] = sum(got["written"].values())
        row["complete"] = row["messages"] == row["steps"] * per_step
    elif "steps" in row:
        row["messages"] = row["steps"] * (per_step - 1)  # the floor does not read /clock
    if "steps" in row:
        row["cpu_us_per_message"] = row["cpu_ms_per_step"] / row["messages"] * 1e3 * row[
            "steps"]
    return row


def end_to_end(a: argparse.Namespace) -> list[dict]:
    """Floor and recorder, alternately ``a.repeat`` times each; one row per run."""
    from lpv_ros.topics import use_fastdds_profile

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        env = dict(_source_env(Path(a.tree)), ROS_DOMAIN_ID=str(random.randint(100, 230)),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        use_fastdds_profile(env, Path(tmp) / "fastdds.xml")  # as lpv run
        for run in range(a.repeat):
            for kind in ("floor", "recorder"):
                row = _one_reader(kind, a, env, Path(tmp), run)
                print(json.dumps(row), flush=True)
                rows.append(row)
    for kind in ("floor", "recorder"):
        per = [r["cpu_ms_per_step"] for r in rows if r["reader"] == kind and "steps" in r]
        if per:
            print(json.dumps({"measure": "end to end, median", "reader": kind,
                              "cpu_ms_per_step": sorted(per)[len(per) // 2]}), flush=True)
    fl = [r["cpu_ms_per_step"] for r in rows if r["reader"] == "floor" and "steps" in r]
    rc = [r["cpu_ms_per_step"] for r in rows if r["reader"] == "recorder" and "steps" in r]
    if fl and rc:
        print(json.dumps({"measure": "end to end", "recorder_over_floor":
                          sorted(rc)[len(rc) // 2] / sorted(fl)[len(fl) // 2]}), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--role", choices=["publisher", "write-path"])
    ap.add_argument("--seconds", type=float, default=20.0, help="end to end: seconds at 200 Hz")
    ap.add_argument("--steps", type=int, default=4000, help="write path: steps fed")
    ap.add_argument("--repeat", type=int, default=1, help="end to end: runs of each reader")
    ap.add_argument("--write-path", action="store_true", help="only the write path")
    ap.add_argument("--tree", default=str(ROOT),
                    help="the source tree whose recorder (and floor) is measured")
    ap.add_argument("--module", default="lpv_recorder.recorder",
                    help="write path: the recorder's module (set by the parent from --tree)")
    a = ap.parse_args()
    if a.role == "publisher":
        publisher_main(a.seconds, H)
        return
    if a.role == "write-path":
        with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
            print(json.dumps(write_path(a.steps, Path(tmp), a.module)), flush=True)
        return
    # the write path in a child process: the recorder imported from --source
    subprocess.run([sys.executable, os.path.abspath(__file__), "--role", "write-path",
                    "--steps", str(a.steps), "--module", recorder_module(Path(a.tree))],
                   env=_source_env(Path(a.tree)), check=True)
    if not a.write_path:
        end_to_end(a)


if __name__ == "__main__":
    main()

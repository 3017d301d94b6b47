# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Run capture and analysis: the recorder process, `lpv analyze`, the repair of a killed bag.

Bags of a real lockstep trajectory (the sampled reference of paper_example over 0.2 s,
serialized as the plant publishes it) are written with rosbags' own Writer (MCAP and
sqlite3) and analysed; the recorder runs as a separate process fed by an rclpy publisher
in this process, stopped with SIGINT mid-run or killed with SIGKILL.
"""

from __future__ import annotations

import json
import os
import random
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rosbags", reason="rosbags is not installed (requirements/ros-jazzy.txt)")
pytest.importorskip("mcap", reason="mcap is not installed (requirements/ros-jazzy.txt)")

from rosbags.rosbag2 import Reader, StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from lpv_bag.bag_repair import repair_bag, scan_mcap  # noqa: E402
from lpv_bag.bag_types import add_msg_types  # noqa: E402
from lpv_bag.bag_writer import BagWriter, qos_dict  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MSG_SRC = ROOT / "lpv_msgs" / "msg"
HORIZON = 0.2
#: Bound of a wait for the recorder (matching its publishers, flushing a chunk): reached
#: only if it hangs, whatever the host's load; no speed target (speed is in bench/).
HANG_GUARD = 120.0


# ---------------------------------------------------------------------------------------
# a real lockstep trajectory and its messages
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def design():
    """The paper example's synthesized schedule (about 3 s)."""
    from lpv_core.design import synthesize
    from lpv_core.scenario import load_scenario

    return synthesize(load_scenario("paper_example"))


@pytest.fixture(scope="module")
def runs(design):
    """Sampled (ZOH) runs with both gain modes and the wire schedule of each."""
    from lpv_core.gains import schedule_dict
    from lpv_core.simulate import simulate_sampled, tables_of
    from lpv_core.wire import schedule_to_wire

    sc = design.scenario
    raw = schedule_dict(design)
    out = {}
    for mode in ("interpolated", "switching"):
        tabs, nb, pn = tables_of(design, mode)
        res = simulate_sampled(sc, tabs, nb, pn, horizon=HORIZON, mode=mode, record_every=1)
        out[mode] = (res, schedule_to_wire(raw, mode))
    return sc, out


def _stamp(k: int, h: float) -> tuple[int, int]:
    ns = round(k * h * 1e9)  # as the plant stamps step k
    return ns // 1_000_000_000, ns % 1_000_000_000


def run_messages(sc, res, wire):
    """(topic, type, fields) of a lockstep run in publishing order, types as rosbags names.

    Step k publishes clock, rho and every state; every follower's control of step k
    follows; the final state K has no controls (as plant_sim does).
    """
    h = res.period
    yield "/gain_schedule", "lpv_msgs/msg/GainSchedule", {"wire": wire}
    steps = len(res.t) - 1
    for k in range(steps + 1):
        sec, nsec = _stamp(k, h)
        t = k * h
        yield "/clock", "rosgraph_msgs/msg/Clock", {"stamp": (sec, nsec)}
        yield "/rho", "lpv_msgs/msg/SchedulingParameter", {
            "stamp": (sec, nsec), "rho": float(sc.rho.value(t)),
            "rho_dot": float(sc.rho.derivative(t)), "step": k}
        for i in range(sc.N + 1):
            yield f"/agent_{i}/state", "lpv_msgs/msg/AgentState", {
                "stamp": (sec, nsec), "id": i, "x": res.X[k, i].copy(), "step": k}
        if k < steps:
            for i in range(1, sc.N + 1):
                yield f"/agent_{i}/control", "lpv_msgs/msg/ControlInput", {
                    "stamp": (sec, nsec), "id": i, "u": res.U[k, i].copy(), "step": k,
                    "state_stamp": (sec, nsec)}


def rosbags_message(store, typ: str, f: dict):
    """Build a message with the rosbags typestore."""
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]

    def stamp(v):
        return Time(sec=int(v[0]), nanosec=int(v[1]))

    if typ == "lpv_msgs/msg/GainSchedule":
        w = f["wire"]
        agents = [T["lpv_msgs/msg/AgentGains"](
            id=a["id"], neighbors=np.array(a["neighbors"], dtype=np.uint32),
            pinned=a["pinned"], vartheta=a["vartheta"],
            rho_grid=np.array(a["rho_grid"]), gains=np.array(a["gains"])) for a in w["agents"]]
        return T[typ](stamp=stamp((0, 0)), scenario=w["scenario"],
                      scenario_hash=w["scenario_hash"], n=w["n"], p=w["p"],
                      num_followers=w["num_followers"], rho_min=w["rho_min"],
                      rho_max=w["rho_max"], design_points=np.array(w["design_points"]),
                      corner_points=np.array(w["corner_points"]), mode=w["mode"],
                      rho_dot_max=w["rho_dot_max"], performance_bound=w["performance_bound"],
                      table_rel_error=w["table_rel_error"], agents=agents,
                      digest=w["digest"], signature=w["signature"],
                      proof=w.get("proof", ""))
    if typ == "rosgraph_msgs/msg/Clock":
        return T[typ](clock=stamp(f["stamp"]))
    fields = {k: (stamp(v) if k.endswith("stamp") else v) for k, v in f.items()}
    return T[typ](**fields)


def source_typestore():
    """Jazzy store plus lpv_msgs from the repository's .msg files (no install needed)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    add_msg_types(store, "lpv_msgs", MSG_SRC)
    return store


def write_bag(path: Path, sc, res, wire, storage: StoragePlugin) -> int:
    """Write a run with rosbags' Writer, independently of the recorder; return the count."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    store = source_typestore()
    inf = QosTime(9223372036, 854775807)

    def qos(durability):
        return [Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, durability, inf, inf,
                    QosLiveliness.AUTOMATIC, inf, False)]

    conns = {}
    count = 0
    t0 = 1_700_000_000_000_000_000
    with Writer(path, version=9, storage_plugin=storage) as w:
        for j, (topic, typ, f) in enumerate(run_messages(sc, res, wire)):
            if topic not in conns:
                dur = (QosDurability.TRANSIENT_LOCAL if topic == "/gain_schedule"
                       else QosDurability.VOLATILE)
                conns[topic] = w.add_connection(topic, typ, typestore=store,
                                                offered_qos_profiles=qos(dur))
            data = store.serialize_cdr(rosbags_message(store, typ, f), typ)
            w.write(conns[topic], t0 + 10_000 * j, data)
            count += 1
    return count


@pytest.fixture(scope="module")
def bags(runs, tmp_path_factory):
    """An interpolated run in MCAP and a switching run in sqlite3 storage."""
    sc, rr = runs
    d = tmp_path_factory.mktemp("bags")
    a, b = d / "interp", d / "switch"
    write_bag(a, sc, *rr["interpolated"], StoragePlugin.MCAP)
    write_bag(b, sc, *rr["switching"], StoragePlugin.SQLITE3)
    return a, b


def source_env() -> dict:
    """The environment with the repository's packages first on PYTHONPATH."""
    env = dict(os.environ)
    paths = [str(ROOT / pkg) for pkg in ("lpv_core", "lpv_bag", "lpv_analysis", "lpv_ros",
                                         "lpv_recorder", "lpv_bringup")]
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    return env


def run_lpv(*args) -> tuple[int, str, str]:
    """Run the `lpv` CLI in a subprocess (a clean interpreter, as a user would)."""
    env = source_env()
    r = subprocess.run([sys.executable, "-m", "lpv_core.cli", *map(str, args)],
                       capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)
    return r.returncode, r.stdout, r.stderr


def check_bag(bag: Path) -> dict[str, int]:
    """Read a bag the project wrote with rosbags and with the mcap library; both must agree.

    The metadata is Jazzy's rosbag2 version 9 with per-topic counts and offered QoS (the
    schedule latched); mcap's reader decodes every message with mcap-ros2-support from
    the schema stored in the file.  Returns the message count per topic.
    """
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["ros_distro"] == "jazzy"
    assert info["storage_identifier"] == "mcap"
    meta = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    declared = {name: t["message_count"] for name, t in meta.items()}
    assert sum(declared.values()) == info["message_count"]
    for name, t in meta.items():
        qos = t["topic_metadata"]["offered_qos_profiles"]
        assert qos and t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
        want = "transient_local" if name.endswith("/gain_schedule") else "volatile"
        assert {q["durability"] for q in qos} == {want}, name
    with Reader(bag) as r:
        by_rosbags: dict[str, int] = {}
        for c, _t, _raw in r.messages():
            by_rosbags[c.topic] = by_rosbags.get(c.topic, 0) + 1
    by_mcap: dict[str, int] = {}
    for f in info["relative_file_paths"]:
        with open(bag / f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _s, channel, _m, decoded in reader.iter_decoded_messages():
                assert decoded is not None
                by_mcap[channel.topic] = by_mcap.get(channel.topic, 0) + 1
    assert by_rosbags == by_mcap == {k: v for k, v in declared.items() if v}
    return by_mcap


def png_size(path: Path) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", path
    return struct.unpack(">II", head[16:24])


# ---------------------------------------------------------------------------------------
# analysis of independently written bags
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def analysis(bags, tmp_path_factory):
    """`lpv analyze` of both bags (figures included)."""
    out = tmp_path_factory.mktemp("analysis")
    rc, so, se = run_lpv("analyze", bags[0], bags[1], "--out", out, "-q")
    assert rc == 0, se
    return out, json.loads((out / "analysis.json").read_text()), so


def test_analysis_keys_and_counts(analysis, runs):
    """A rosbags-written bag (MCAP and sqlite3) reads through `lpv analyze` by topic and type."""
    out, res, stdout = analysis
    sc, rr = runs
    for key in ("J", "J_switching", "rel_distance_min", "rel_distance_max", "max_abs_u",
                "control_jumps", "messages", "duration", "runs"):
        assert key in res, key
    steps = len(rr["interpolated"][0].t) - 1
    assert res["messages"]["/agent_0/state"] == steps + 1
    assert res["messages"]["/agent_20/control"] == steps
    assert res["messages"]["/gain_schedule"] == 1
    assert sorted(res["control_jumps"]) == sorted(str(i) for i in range(1, sc.N + 1))
    assert res["complete"] and res["steps"] == steps
    assert res["period"] == pytest.approx(sc.simulation.period, rel=1e-12)
    assert res["runs"]["interpolated"]["storage"] == "mcap"
    assert res["runs"]["switching"]["storage"] == "sqlite3"
    qos = res["runs"]["interpolated"]["qos"]["/gain_schedule"][0]
    assert qos["durability"] == "transient_local"
    assert "J = " in stdout


def test_analysis_matches_the_lockstep_cost(analysis, runs):
    """J recomputed from the recorded x_k, u_k equals the sampled reference's J (1e-6)."""
    _, res, _ = analysis
    _sc, rr = runs
    J_i, J_s = rr["interpolated"][0].J, rr["switching"][0].J
    assert res["J"] == pytest.approx(J_i, rel=1e-6)
    assert res["J_switching"] == pytest.approx(J_s, rel=1e-6)
    assert res["state_residual_max"] < 1e-12  # the states follow the plant model exactly
    ref = rr["interpolated"][0]
    assert res["max_abs_u"] == pytest.approx(float(np.abs(ref.U[:-1]).max()), rel=1e-12)
    rd = ref.rel_distance
    assert res["rel_distance_min"] == pytest.approx(float(rd.min()), rel=1e-12)
    assert res["rel_distance_max"] == pytest.approx(float(rd.max()), rel=1e-12)
    jump1 = float(np.abs(np.diff(ref.U[:-1, 1, :], axis=0)).max())
    assert res["control_jumps"]["1"] == pytest.approx(jump1, rel=1e-12)


def test_analysis_figures(analysis):
    """Every figure is a real PNG of plausible size, the comparison one included."""
    out, res, _ = analysis
    names = set(res["figures"].values())
    assert {"tracking_errors.png", "trajectories.png", "relative_distances.png",
            "control_signals.png", "accelerations.png", "comparison.png"} <= names
    for name in names:
        path = out / name
        assert path.stat().st_size > 10_000, name
        w, h = png_size(path)
        assert w >= 400 and h >= 300, (name, w, h)


def test_single_switching_bag_sets_j_switching(bags, tmp_path):
    """One bag of a switching run: J_switching is its J (the schedule says switching)."""
    rc, _, se = run_lpv("analyze", bags[1], "--out", tmp_path, "--no-figures", "-q")
    assert rc == 0, se
    res = json.loads((tmp_path / "analysis.json").read_text())
    assert res["mode"] == "switching" and res["J_switching"] == res["J"]


def _one_line_error(rc: int, stderr: str, *words: str) -> None:
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("lpv: error: "), stderr
    for w in words:
        assert w in lines[0], (w, stderr)


def test_bad_input_is_one_line(tmp_path, runs):
    """Not a bag, no metadata, garbage metadata, foreign types: one line, no traceback."""
    rc, _, se = run_lpv("analyze", tmp_path / "missing", "--out", tmp_path / "o", "-q")
    _one_line_error(rc, se, "no such file")
    (tmp_path / "file.txt").write_text("hello")
    rc, _, se = run_lpv("analyze", tmp_path / "file.txt", "--out", tmp_path / "o", "-q")
    _one_line_error(rc, se, "not a bag")
    (tmp_path / "empty").mkdir()
    rc, _, se = run_lpv("analyze", tmp_path / "empty", "--out", tmp_path / "o", "-q")
    _one_line_error(rc, se, "metadata.yaml")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    rc, _, se = run_lpv("analyze", tmp_path / "garbage", "--out", tmp_path / "o", "-q")
    _one_line_error(rc, se, "not a readable bag")
    # a bag whose agent topics carry some other type
    from rosbags.typesys import get_types_from_msg

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("float64 value", "other_msgs/msg/Thing"))
    with Writer(tmp_path / "foreign", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/agent_0/state", "other_msgs/msg/Thing", typestore=store)
        w.write(c, 1, store.serialize_cdr(store.types["other_msgs/msg/Thing"](value=1.0),
                                          "other_msgs/msg/Thing"))
    rc, _, se = run_lpv("analyze", tmp_path / "foreign", "--out", tmp_path / "o", "-q")
    _one_line_error(rc, se, "no agent_<i>/state topics")


def test_scenario_hash_must_match(bags, tmp_path):
    """A scenario other than the one the schedule was made for is refused (one line)."""
    src = ROOT / "lpv_core" / "lpv_core" / "scenarios" / "paper_example.yaml"
    text = src.read_text().replace("horizon: 12.0", "horizon: 11.0")
    assert text != src.read_text()
    (tmp_path / "other.yaml").write_text(text)
    rc, _, se = run_lpv("analyze", bags[0], "--out", tmp_path / "o", "--no-figures",
                        "--scenario", tmp_path / "other.yaml", "-q")
    _one_line_error(rc, se, "not the one the run's schedule was made for")


def _add_run_topic(w: BagWriter, store, topic: str, typ: str):
    """Add a topic of the run to ``w`` as the recorder does (gain_schedule latched)."""
    latched = topic == "/gain_schedule"
    return w.add_topic(topic, typ, store.generate_msgdef(typ, ros_version=2)[0],
                       store.hash_rihs01(typ),
                       [qos_dict(depth=1 if latched else 1000,
                                 durability="transient_local" if latched else "volatile")])


def _write_run_bag(runs, bag: Path, split_seconds: float = 0.0, t0: int = 1000,
                   dt: int = 1, flush_every: int = 0) -> list:
    """The run's messages (at t0 + j dt ns) into a BagWriter of small chunks, as the
    recorder writes them (flushed every ``flush_every`` messages); the (topic, CDR) list."""
    sc, rr = runs
    res, wire = rr["interpolated"]
    store = source_typestore()
    w = BagWriter(bag, chunk_size=4096, split_seconds=split_seconds)
    topics, written = {}, []
    for j, (topic, typ, f) in enumerate(run_messages(sc, res, wire)):
        if topic not in topics:
            topics[topic] = _add_run_topic(w, store, topic, typ)
        data = store.serialize_cdr(rosbags_message(store, typ, f), typ)
        w.write(topics[topic], t0 + j * dt, data)
        written.append((topic, data))
        if flush_every and j % flush_every == flush_every - 1:
            w.flush()
    w.close()
    return written


def _write_split_bag(runs, bag: Path, split_seconds: float) -> list:
    """The run's messages 10 ms apart, flushed every 0.1 s, into files of split_seconds."""
    return _write_run_bag(runs, bag, split_seconds, t0=10**9, dt=10**7, flush_every=10)


def test_split_bag_reads_as_one(runs, tmp_path):
    """A recording split into files (bounded writer memory) reads back whole and in order."""
    bag = tmp_path / "split"
    written = _write_split_bag(runs, bag, split_seconds=1.0)
    files = sorted(bag.glob("*.mcap"), key=lambda f: int(f.stem.rsplit("_", 1)[1]))
    assert len(files) >= 3 and files[0].name == "split_0.mcap"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f.name for f in files]
    assert sum(f["message_count"] for f in meta["files"]) == len(written)
    assert all(f["duration"]["nanoseconds"] < 1.2e9 for f in meta["files"])
    with Reader(bag) as r:
        got = [(c.topic, bytes(d)) for c, _t, d in r.messages()]
    assert got == written
    assert sum(check_bag(bag).values()) == len(written)


def test_repair_split_bag_with_a_cut_last_file(runs, tmp_path):
    """Killed while writing its third file: the finished files and the cut one's chunks."""
    bag = tmp_path / "cutsplit"
    written = _write_split_bag(runs, bag, split_seconds=1.0)
    files = sorted(bag.glob("*.mcap"), key=lambda f: int(f.stem.rsplit("_", 1)[1]))
    in_finished = sum(len(scan_mcap(f).messages) for f in files[:-1])
    last = files[-1]
    raw = last.read_bytes()
    last.write_bytes(raw[: int(0.5 * len(raw))])
    (bag / "metadata.yaml").unlink()
    rep = repair_bag(bag)
    assert rep["repaired"] and 0 < rep["messages"] < len(written)
    with Reader(bag) as r:
        got = [(c.topic, bytes(d)) for c, _t, d in r.messages()]
    assert got == written[:rep["messages"]]
    assert in_finished > 0 and rep["messages"] > in_finished  # and the cut file's chunks


def test_repair_cut_mcap_keeps_complete_chunks(runs, tmp_path):
    """A bag cut inside a chunk (as by SIGKILL) is rebuilt from every complete chunk."""
    sc, rr = runs
    res, wire = rr["interpolated"]
    bag = tmp_path / "cut"
    written = _write_run_bag(runs, bag)
    assert sum(check_bag(bag).values()) == len(written)
    mcap = bag / "cut_0.mcap"
    raw = mcap.read_bytes()
    mcap.write_bytes(raw[: int(0.6 * len(raw))])  # killed in the middle of a chunk
    (bag / "metadata.yaml").unlink()
    rc, _, se = run_lpv("analyze", bag, "--out", tmp_path / "o", "--no-figures", "-q")
    _one_line_error(rc, se, "not finalized", "--repair")
    rep = repair_bag(bag)
    n = rep["messages"]
    assert rep["repaired"] and rep["dropped_bytes"] > 0 and rep["chunks"] > 1
    assert 0 < n < len(written)
    with Reader(bag) as r:
        got = [(c.topic, bytes(d)) for c, _t, d in r.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert got == written[:n]  # every message of every complete chunk, nothing else
    assert qos["/gain_schedule"][0].durability.name == "TRANSIENT_LOCAL"
    assert sum(check_bag(bag).values()) == n
    rc, _, se = run_lpv("analyze", bag, "--out", tmp_path / "o", "--no-figures", "-q")
    assert rc == 0, se
    out = json.loads((tmp_path / "o" / "analysis.json").read_text())
    assert out["steps"] < len(res.t) - 1 and out["J"] < res.J  # a shorter run, gap-free


def test_writer_records_check_out(runs, tmp_path):
    """Messages written one by one and appended in batches (as the recorder does) make one
    MCAP file whose records check out: every chunk's CRC, message indexes that point at
    their messages, statistics and chunk indexes that count them."""
    from mcap.reader import make_reader
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    sc, rr = runs
    res, wire = rr["interpolated"]
    store = source_typestore()
    w = BagWriter(tmp_path / "b", chunk_size=2048)
    channels, times, data = w.message_buffers()
    topics, written = {}, []
    for j, (topic, typ, f) in enumerate(run_messages(sc, res, wire)):
        if topic not in topics:
            topics[topic] = _add_run_topic(w, store, topic, typ)
        cdr = bytes(store.serialize_cdr(rosbags_message(store, typ, f), typ))
        if j % 3:  # the recorder's path: appended to the open chunk, committed per batch
            channels.append(topics[topic].channel)
            times.append(1000 + j)
            data.append(cdr)
            if j % 3 == 2:
                w.commit()
        else:
            w.write(topics[topic], 1000 + j, cdr)
        written.append((topic, 1000 + j, cdr))
        if j % 100 == 99:
            w.flush()
    counts = w.close()
    per_topic = {t: sum(1 for m in written if m[0] == t) for t in topics}
    assert counts == per_topic
    assert check_bag(tmp_path / "b") == per_topic
    name = {t.channel: t.name for t in topics.values()}
    indexed, chunk, in_chunk = [], None, []
    with open(tmp_path / "b" / "b_0.mcap", "rb") as fh:
        for r in StreamReader(fh, emit_chunks=True, validate_crcs=True).records:
            if isinstance(r, Chunk):
                chunk = r
                in_chunk.append(set())
            elif isinstance(r, MessageIndex):
                in_chunk[-1].add(r.channel_id)
                for t, offset in r.records:
                    opcode, length, cid, _seq, log_time = struct.unpack_from(
                        "<BQHIQ", chunk.data, offset)
                    assert (opcode, cid, log_time) == (0x05, r.channel_id, t)
                    indexed.append((name[cid], t, chunk.data[offset + 31:offset + 9 + length]))
        fh.seek(0)
        summary = make_reader(fh).get_summary()
    assert sorted(indexed, key=lambda m: m[1]) == written  # each message indexed once
    assert summary.statistics.message_count == len(written)
    assert {name[c]: n for c, n in summary.statistics.channel_message_counts.items()} == per_topic
    assert [set(c.message_index_offsets) for c in summary.chunk_indexes] == in_chunk
    assert len(in_chunk) > 10


def test_writer_refuses_a_message_of_no_topic(tmp_path):
    """A message appended for a channel id that no topic was added for is an error."""
    from lpv_core.errors import LPVError

    w = BagWriter(tmp_path / "b")
    channels, times, data = w.message_buffers()
    channels.append(w.new_channel_id())
    times.append(1)
    data.append(b"\x00\x01\x00\x00")
    with pytest.raises(LPVError, match="no topic"):
        w.flush()
    for buf in (channels, times, data):
        buf.clear()
    assert w.close() == {}


# ---------------------------------------------------------------------------------------
# the recorder process
# ---------------------------------------------------------------------------------------
@pytest.fixture
def ros():
    """rclpy and lpv_msgs, or skip; a private context on a random localhost domain."""
    rclpy = pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed")
    pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup_ros.sh)")
    from lpv_bag.bag_types import msg_dir

    if msg_dir("lpv_msgs") is None:
        pytest.skip("lpv_msgs .msg files are not installed (source tools/ros_env.sh)")
    domain = random.randint(170, 230)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fake_network", context=ctx)
    try:
        yield node, domain
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def rclpy_message(typ: str, f: dict):
    """The same message as :func:`rosbags_message`, as the nodes build it with rclpy."""
    import array

    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    from lpv_msgs.msg import (
        AgentGains,
        AgentState,
        ControlInput,
        GainSchedule,
        SchedulingParameter,
    )

    def stamp(v):
        return Time(sec=int(v[0]), nanosec=int(v[1]))

    if typ.endswith("GainSchedule"):
        w = f["wire"]
        m = GainSchedule()
        for k in ("scenario", "scenario_hash", "mode"):
            setattr(m, k, w[k])
        for k in ("n", "p", "num_followers"):
            setattr(m, k, int(w[k]))
        for k in ("rho_min", "rho_max", "rho_dot_max", "performance_bound", "table_rel_error"):
            setattr(m, k, float(w[k]))
        m.design_points = array.array("d", w["design_points"])
        m.corner_points = array.array("d", w["corner_points"])
        m.agents = [AgentGains(id=a["id"], neighbors=array.array("I", a["neighbors"]),
                               pinned=a["pinned"], vartheta=a["vartheta"],
                               rho_grid=array.array("d", a["rho_grid"]),
                               gains=array.array("d", a["gains"])) for a in w["agents"]]
        return m
    if typ.endswith("Clock"):
        return Clock(clock=stamp(f["stamp"]))
    if typ.endswith("SchedulingParameter"):
        return SchedulingParameter(stamp=stamp(f["stamp"]), rho=f["rho"], rho_dot=f["rho_dot"],
                                   step=f["step"])
    if typ.endswith("AgentState"):
        return AgentState(stamp=stamp(f["stamp"]), id=f["id"],
                          x=array.array("d", f["x"].tobytes()), step=f["step"])
    return ControlInput(stamp=stamp(f["stamp"]), id=f["id"], u=array.array("d", f["u"].tobytes()),
                        step=f["step"], state_stamp=stamp(f["state_stamp"]))


class FakeNetwork:
    """Publishers of every topic of the network, with the plant's and gain server's QoS."""

    def __init__(self, node, sc) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from lpv_msgs.msg import AgentState, ControlInput, GainSchedule, SchedulingParameter

        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        data = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        cls = {"GainSchedule": GainSchedule, "Clock": Clock, "AgentState": AgentState,
               "SchedulingParameter": SchedulingParameter, "ControlInput": ControlInput}
        topics = [("/gain_schedule", "GainSchedule", latched), ("/clock", "Clock", data),
                  ("/rho", "SchedulingParameter", data)]
        topics += [(f"/agent_{i}/state", "AgentState", data) for i in range(sc.N + 1)]
        topics += [(f"/agent_{i}/control", "ControlInput", data) for i in range(1, sc.N + 1)]
        self.pubs = {t: node.create_publisher(cls[c], t, q) for t, c, q in topics}
        self.sent: dict[str, list[bytes]] = {t: [] for t in self.pubs}

    def wait_matched(self, proc, ready: Path, timeout: float = HANG_GUARD) -> None:
        """Poll until both ends matched on every topic (no fixed sleeps).

        The publishers must see the recorder's subscriptions and the recorder must report
        (in its ready file) a matched publisher on each topic: a reliable volatile reader
        drops what a writer sends before the reader has matched that writer.
        """
        deadline = time.monotonic() + timeout
        want = set(self.pubs)
        while True:
            assert proc.poll() is None, "recorder exited early"
            assert time.monotonic() < deadline, "recorder did not match in time"
            if all(p.get_subscription_count() >= 1 for p in self.pubs.values()):
                try:
                    if want <= set(json.loads(ready.read_text())["matched"]):
                        return
                except (OSError, ValueError, KeyError):
                    pass
            time.sleep(0.02)  # polling the graph and the recorder's ready file

    def decoded(self, topic: str, raws: list[bytes]) -> list:
        """Messages from CDR bytes (compared by content: CDR padding bytes are arbitrary)."""
        from rclpy.serialization import deserialize_message

        return [deserialize_message(r, self.pubs[topic].msg_type) for r in raws]

    def publish(self, topic: str, typ: str, f: dict) -> None:
        """Publish one message and remember its CDR bytes."""
        from rclpy.serialization import serialize_message

        msg = rclpy_message(typ, f)
        self.pubs[topic].publish(msg)
        self.sent[topic].append(serialize_message(msg))


def ready_path(bag: Path) -> Path:
    """The recorder's ready file beside the bag."""
    return bag.parent / f"{bag.name}.ready"


def start_recorder(bag: Path, domain: int, *params: str) -> subprocess.Popen:
    """The recorder as its own process (`python -m lpv_recorder.recorder`) from the sources."""
    env = source_env()
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "lpv_recorder.recorder", "--ros-args", "-p", f"output:={bag}",
           "-p", f"ready_file:={ready_path(bag)}", *sum((["-p", p] for p in params), [])]
    log = open(bag.parent / f"{bag.name}.log", "w")  # noqa: SIM115 - closed by the caller
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            stdin=subprocess.DEVNULL)


def bag_raw(bag: Path) -> dict[str, list[bytes]]:
    """Raw CDR bytes per topic, in bag order."""
    out: dict[str, list[bytes]] = {}
    with Reader(bag) as r:
        for c, _t, raw in r.messages():
            out.setdefault(c.topic, []).append(bytes(raw))
    return out


def _finish(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def test_recorder_sigint_keeps_everything(ros, runs, tmp_path):
    """SIGINT mid-run: every message published before the signal is in the bag, unchanged."""
    node, domain = ros
    sc, rr = runs
    res, wire = rr["interpolated"]
    bag = tmp_path / "rec"
    counts_file = tmp_path / "counts.json"
    proc = start_recorder(bag, domain, f"num_followers:={sc.N}", "flush_period:=0.1",
                          f"counts_file:={counts_file}")
    try:
        net = FakeNetwork(node, sc)
        net.wait_matched(proc, ready_path(bag))
        msgs = list(run_messages(sc, res, wire))
        cut = 1 + 8 * (2 + sc.N + 1 + sc.N)  # the schedule and 8 full steps (345 messages)
        for topic, typ, f in msgs[:cut]:
            net.publish(topic, typ, f)
        before = {t: list(v) for t, v in net.sent.items()}
        proc.send_signal(signal.SIGINT)
        for topic, typ, f in msgs[cut:cut + 120]:  # the run goes on during the drain
            net.publish(topic, typ, f)
        assert _finish(proc) == 0, (bag.parent / "rec.log").read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert (bag / "metadata.yaml").is_file()
    got = bag_raw(bag)
    for topic, sent in before.items():
        if not sent:
            continue
        rec = net.decoded(topic, got.get(topic, []))
        # nothing published before SIGINT was lost, and nothing else is in the bag
        assert rec[:len(sent)] == net.decoded(topic, sent), topic
        assert rec == net.decoded(topic, net.sent[topic][:len(rec)]), topic
    assert sum(len(v) for v in before.values()) == cut >= 200
    in_bag = check_bag(bag)
    counts = json.loads(counts_file.read_text())
    assert set(counts) == {"received", "written"}
    # relative names; /diagnostics is subscribed beside the network's topics
    assert set(counts["written"]) == {t.lstrip("/") for t in net.pubs} | {"diagnostics"}
    assert counts["received"] == counts["written"]
    assert {t: n for t, n in counts["written"].items() if n} == {
        t.lstrip("/"): n for t, n in in_bag.items()}
    with Reader(bag) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
        digests = {c.topic: c.digest for c in r.connections}
    assert qos["/gain_schedule"][0].durability.name == "TRANSIENT_LOCAL"
    assert qos["/agent_3/state"][0].durability.name == "VOLATILE"
    from lpv_msgs.msg import AgentState  # noqa: F401  (the hash rosidl gave the publisher)

    pub_hash = node.get_publishers_info_by_topic("/agent_3/state")[0].topic_type_hash
    assert digests["/agent_3/state"] == str(pub_hash)


def _flushed(mcap: Path) -> int:
    """Messages in complete chunks of a recorder's MCAP file so far."""
    from lpv_core.errors import LPVError

    try:
        return len(scan_mcap(mcap).messages)
    except (OSError, LPVError):  # not created yet, or the magic not yet written out
        return 0


def test_recorder_sigkill_is_repairable(ros, runs, tmp_path):
    """SIGKILL: no metadata.yaml; `lpv analyze --repair` recovers every flushed chunk.

    The schedule is published before the recorder starts: its transient_local
    subscription still gets it.
    """
    node, domain = ros
    sc, rr = runs
    res, wire = rr["interpolated"]
    bag = tmp_path / "killed"
    net = FakeNetwork(node, sc)
    msgs = list(run_messages(sc, res, wire))
    net.publish(*msgs[0])  # the latched schedule, before the recorder even exists
    proc = start_recorder(bag, domain, f"num_followers:={sc.N}", "flush_period:=0.05",
                          "chunk_size:=8192")
    try:
        net.wait_matched(proc, ready_path(bag))
        for topic, typ, f in msgs[1:]:
            net.publish(topic, typ, f)
        mcap = bag / f"{bag.name}_0.mcap"
        deadline = time.monotonic() + HANG_GUARD
        while _flushed(mcap) < len(msgs):
            assert proc.poll() is None and time.monotonic() < deadline, "not flushed"
            time.sleep(0.05)  # polling the file for the recorder's periodic flush
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not (bag / "metadata.yaml").exists()
    scan = scan_mcap(mcap)
    assert not scan.finalized and scan.chunks > 1
    rc, _, se = run_lpv("analyze", bag, "--out", tmp_path / "o", "--no-figures", "-q")
    _one_line_error(rc, se, "--repair")
    rc, so, se = run_lpv("analyze", "--repair", bag, "--out", tmp_path / "o", "--no-figures")
    assert rc == 0, se
    assert "repaired" in se
    out = json.loads((tmp_path / "o" / "analysis.json").read_text())
    assert out["J"] == pytest.approx(res.J, rel=1e-6) and out["complete"]
    assert out["messages"]["/agent_0/state"] == len(res.t)
    got = bag_raw(bag)
    bad = {t: (len(got.get(t, [])), len(v)) for t, v in net.sent.items()
           if net.decoded(t, got.get(t, [])) != net.decoded(t, v)}
    assert not bad, bad
    assert sum(check_bag(bag).values()) == len(msgs)
    assert (bag / f"{mcap.name}.truncated").is_file()
    assert repair_bag(bag)["repaired"] is False  # a finalized bag is left alone


# ---------------------------------------------------------------------------------------
# the bag of a live run
# ---------------------------------------------------------------------------------------
def test_live_run_bag_reads_everywhere_and_replays_j_live(tmp_path):
    """`lpv run` records by default: the bag reads with both libraries, J_bag == J_live."""
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed")
    from lpv_bringup.runner import RunError, find_executable

    try:
        for pkg, exe in (("gain_server", "gain_server"), ("agent_node", "agent_group"),
                         ("plant_sim", "plant_sim"), ("lpv_recorder", "record")):
            find_executable(pkg, exe)
    except RunError as exc:
        pytest.skip(str(exc))
    domain = random.randint(231, 232)  # apart from the other tests' domains
    rc, so, se = run_lpv("run", "paper_example", "--out", tmp_path, "--horizon", "0.1",
                         "--agents-per-process", "10", "--domain-id", domain, "-q")
    assert rc == 0, se[-2000:]
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["bag"] and run["J_bag"] == pytest.approx(run["J_live"], rel=1e-9)
    counts = check_bag(Path(run["bag"]))
    steps = run["steps"]
    assert counts["/gain_schedule"] == 1 and counts["/agent_0/state"] == steps + 1
    assert counts["/agent_20/control"] >= steps  # (the agents also answer the last state)

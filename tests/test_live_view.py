# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The live view (lpv_live): its derived channels, `lpv run --live`, a headless client.

The derived channels are checked without ROS on a sampled run of a small scenario; then a
lockstep run of the paper example with ``--live 0`` is watched by a headless WebSocket
client (the ``websockets`` package) speaking Foxglove's protocol: the advertised
channels and their schemas, /agent_1/state decoded with the project's CDR decoder against
the bag of the same run, the latched gain schedule, and /lpv/cost up to the run's J.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
#: Bound of every wait on the run or the client: reached only if something hangs (the
#: host's load makes a wait longer, never a failure).
HANG_SECONDS = 120.0
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


# ---------------------------------------------------------------------------------------
# the derived channels, without ROS
# ---------------------------------------------------------------------------------------
@pytest.fixture
def sampled(tmp_path, make_dict):
    """A small scenario, constant gains and its sampled run with every step recorded."""
    from lpv_core.gaintable import GainTable
    from lpv_core.scenario import load_scenario
    from lpv_core.simulate import simulate_sampled

    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(make_dict(N=3, n=2)))
    sc = load_scenario(path)
    K = np.array([[0.4, 0.2]])
    tables = {i: GainTable(np.array([-1.0, 1.0]), np.vstack([K.ravel()] * 2), 1, 2)
              for i in range(1, 4)}
    nb = {1: [], 2: [1], 3: [2]}
    pn = {1: True, 2: False, 3: False}
    h, T = 0.01, 1.0
    res = simulate_sampled(sc, tables, nb, pn, period=h, horizon=T, record_every=1)
    return sc, tables, nb, pn, h, T, res


def _feed(d, res, steps, drop=(), per_call=1):
    """Every message of a sampled run, ``per_call`` steps per feed, shuffled; the outputs."""
    out = []
    rng = np.random.default_rng(3)
    N = res.X.shape[1] - 1
    for k0 in range(0, steps + 1, per_call):
        rho, st, co = [], [], []
        for k in range(k0, min(steps + 1, k0 + per_call)):
            if ("rho", 0, k) not in drop:
                rho.append((k, 1_000_000 * k))
            st += [(k, i) for i in range(N + 1) if ("x", i, k) not in drop]
            if k < steps:
                co += [(k, i) for i in range(1, N + 1) if ("u", i, k) not in drop]
        st = [st[j] for j in rng.permutation(len(st))]
        co = [co[j] for j in rng.permutation(len(co))]
        ks, ids = (np.array([a[j] for a in st], dtype=int) for j in (0, 1))
        cks, cids = (np.array([a[j] for a in co], dtype=int) for j in (0, 1))
        d.feed(rho=(np.array([k for k, _ in rho]), np.array([t for _, t in rho])),
               states=(ks, ids, res.X[ks, ids]),
               controls=(cks, cids, res.U[cks, cids], 1_000_000 * cks + 500_000))
        out += d.advance(settle=True)
    return out


def test_derived_cost_is_the_sampled_j(sampled):
    """J(t) summed from x_k and u_k, all steps of a drain at once, ends at the sampled J."""
    from lpv_live.derived import Derived, reference_costs

    sc, tables, nb, pn, h, T, res = sampled
    steps = int(round(T / h))
    ref = reference_costs(sc, tables, nb, pn, h, T, "interpolated")
    assert ref[-1] == pytest.approx(res.J, rel=1e-12) and np.all(np.diff(ref) >= 0)
    d = Derived(sc, h, steps, bound=12.5, reference=ref)
    out = _feed(d, res, steps)
    cost = [m for name, m in out if name == "/lpv/cost"]
    assert [m["step"] for m in cost] == list(range(steps))
    assert cost[-1]["J"] == pytest.approx(res.J, rel=1e-12)
    assert cost[-1]["complete"] and cost[-1]["bound"] == 12.5 and d.lost == 0
    assert all(m["J_reference"] == ref[m["step"] + 1] for m in cost)
    err = [m for name, m in out if name == "/lpv/tracking_error"]
    assert len(err) == steps + 1
    X = res.X[7]
    assert err[7]["error"] == pytest.approx(np.linalg.norm(X[1:] - X[0], axis=1).tolist())
    assert err[7]["distance"] == pytest.approx((X[1:, 0] - X[:-1, 0] + 1.0).tolist())
    timing = [m for name, m in out if name == "/lpv/timing"]
    assert timing[3]["latency_ms"] == pytest.approx([0.5] * 3)
    assert timing[-1]["late_controls"] == 0  # lockstep: never judged late


def test_batch_step_is_the_plant_s_step(sampled):
    """BatchStep integrates many steps at once as CoupledPlant.step, one at a time.

    With a random Delta(t) too (the steps in which it jumps are the plant's own), and with
    a network whose coupling is a sparse matrix (ring_chain:50).
    """
    from lpv_core.model import CoupledPlant, DeltaSchedule
    from lpv_core.scenario import load_scenario
    from lpv_live.stepcost import BatchStep

    small = sampled[0]
    rng = np.random.default_rng(5)
    for sc, delta in ((small, None), (small, DeltaSchedule(small, model="random", seed=2)),
                      (load_scenario("ring_chain:50"), None)):
        plant = CoupledPlant(sc, delta)
        h, B = 0.01, 200
        t = 0.003 + h * np.arange(B)
        X = rng.normal(size=(B, sc.N + 1, sc.n))
        U = rng.normal(size=(B, sc.N + 1, sc.p))
        Xn, dJ = BatchStep(plant)(t, X, U, h)
        for b in range(B):
            x, j = plant.step(float(t[b]), X[b], U[b], h)
            assert Xn[b] == pytest.approx(x, rel=1e-12, abs=1e-14)
            assert dJ[b] == pytest.approx(j, rel=1e-12)


def test_derived_channels_are_one_message_per_drain(sampled):
    """A drain of many steps gives one message per channel, about every step of it.

    J and the late controls are summed over every step, the extremes taken over all of
    them; the per-follower arrays are the newest step's.
    """
    from lpv_live.derived import Derived

    sc, _t, _n, _p, h, T, res = sampled
    steps = int(round(T / h))
    whole = _feed(Derived(sc, h, steps), res, steps)
    d = Derived(sc, h, steps)
    out = _feed(d, res, steps, per_call=10)
    names = [name for name, _m in out]
    drains = -(-(steps + 1) // 10)
    assert names.count("/lpv/timing") == drains  # the last drain: the final state alone
    assert names.count("/lpv/cost") == drains - 1
    cost = [m for name, m in out if name == "/lpv/cost"]
    assert [m["step"] for m in cost] == [min(k + 9, steps - 1) for k in range(0, steps, 10)]
    assert sum(m["steps"] for m in cost) == steps
    assert cost[-1]["J"] == pytest.approx([m for n, m in whole if n == "/lpv/cost"][-1]["J"],
                                          rel=1e-12)
    err = [m for name, m in out if name == "/lpv/tracking_error"]
    assert err[2]["step"] == 29 and err[2]["steps"] == 10
    E = np.linalg.norm(res.X[20:30, 1:] - res.X[20:30, :1], axis=2)
    assert err[2]["error_max"] == pytest.approx(E.max())
    assert err[2]["error"] == pytest.approx(E[-1].tolist())
    D = res.X[20:30, 1:, 0] - res.X[20:30, :-1, 0] + 1.0
    assert (err[2]["distance_min"], err[2]["distance_max"]) == pytest.approx((D.min(), D.max()))


def test_derived_holds_a_missing_control_and_skips_a_missing_state(sampled):
    """A lost u is held from the step before, a lost state skips its step: both said."""
    from lpv_live.derived import WINDOW, Derived

    sc, _t, _n, _p, h, T, res = sampled
    steps = int(round(T / h))
    d = Derived(sc, h, steps, realtime=True)
    out = _feed(d, res, steps, drop={("u", 2, 5), ("x", 1, 9)})
    cost = [m for name, m in out if name == "/lpv/cost"]
    assert steps - WINDOW > 9  # both decided within the run
    # step 5 waits for its u until the states of WINDOW later steps are in, then it and
    # the complete steps after it are summed in one go, up to 9, which waits in turn
    at = next(j for j, m in enumerate(cost) if m["step"] > 4)
    assert [m["step"] for m in cost[:at]] == [0, 1, 2, 3, 4]
    assert (cost[at]["step"], cost[at]["steps"]) == (8, 4)
    assert (cost[at + 1]["step"], cost[at + 1]["steps"]) == (9 + WINDOW, WINDOW)  # 9 skipped
    assert sum(m["steps"] for m in cost) == steps - 1 and cost[-1]["step"] == steps - 1
    assert cost[-1]["held"] == 1 and cost[-1]["skipped"] == 1 and not cost[-1]["complete"]
    assert d.lost == 2  # the two messages dropped
    assert cost[-1]["J"] != pytest.approx(res.J, rel=1e-12)
    timing = {m["step"]: m for name, m in out if name == "/lpv/timing"}
    assert timing[8]["steps"] == 4  # steps 5..8
    assert timing[8]["missing"] == 1 and timing[8]["late"] == 1  # realtime: late as well
    assert timing[8]["u_age_steps_max"] == 1 and timing[8]["u_age_steps"][1] == 0


def test_lost_messages_count_from_the_first_one(sampled):
    """Steps before the view's first message are skipped (J incomplete) but not lost."""
    from lpv_live.derived import Derived

    sc, _t, _n, _p, h, T, res = sampled
    steps = int(round(T / h))
    early = {(kind, i, k) for k in range(5) for kind, i in
             [("rho", 0)] + [("x", i) for i in range(4)] + [("u", i) for i in range(1, 4)]}
    d = Derived(sc, h, steps)
    out = _feed(d, res, steps, drop=early | {("x", 2, 30)})
    cost = [m for name, m in out if name == "/lpv/cost"]
    assert cost[-1]["skipped"] == 6 and d.lost == 1


def test_json_of_a_diverged_run_has_no_nan():
    """Non-finite numbers go out as null (JSON has no inf or NaN)."""
    from lpv_live.server import LiveServer

    data = LiveServer.json_bytes({"J": float("inf"), "e": [1.0, float("nan")]})
    assert json.loads(data) == {"J": None, "e": [1.0, None]}


# ---------------------------------------------------------------------------------------
# the server's queue per client, without ROS
# ---------------------------------------------------------------------------------------
def _subscribe_all(ws) -> None:
    """Read the server's greeting up to its advertisement; subscribe to every channel."""
    while True:
        msg = json.loads(ws.recv(timeout=HANG_SECONDS))
        if msg.get("op") == "advertise":
            break
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]}))


def test_a_slow_client_has_its_messages_dropped_and_counted_alone():
    """A client that stops reading: its queue closes, its drops are counted, not the other's.

    Both clients subscribe to one channel; one reads everything, the other nothing after
    subscribing.  Messages go out in rounds the reader keeps up with; once the silent
    client's socket buffers and its queue (queue_bytes) are full, the view drops its
    messages and counts them for it alone, by the address it connected from.
    """
    pytest.importorskip("websockets", reason="websockets is not installed (requirements)")
    from websockets.sync.client import connect

    from lpv_live.server import FRAME_BYTES, LiveServer

    server = LiveServer("127.0.0.1", 0, backlog=65536, queue_bytes=1 << 20)
    try:
        ch = server.ros_channel("/blob", "std_msgs/msg/String", "string data")
        url = server.url()
        stack = contextlib.ExitStack()
        slow = stack.enter_context(connect(url, subprotocols=SUBPROTOCOLS, max_size=None,
                                           max_queue=1))
        fast = stack.enter_context(connect(url, subprotocols=SUBPROTOCOLS, max_size=None))
        got = []

        def read() -> None:
            try:
                for frame in fast:
                    if isinstance(frame, bytes) and frame[0] == 1:
                        got.append(len(frame))
            except Exception:  # noqa: BLE001 - closed at the end
                pass

        _subscribe_all(slow)
        _subscribe_all(fast)
        threading.Thread(target=read, daemon=True).start()
        assert wait_for(lambda: len(server.subscriptions) == 2, HANG_SECONDS)
        server.poll(read=True)
        by_address = {c["address"]: c for c in server.state()["per_client"]}
        slow_at = "{}:{}".format(*slow.local_address[:2])
        fast_at = "{}:{}".format(*fast.local_address[:2])
        assert set(by_address) == {slow_at, fast_at}  # each client's own socket
        assert all(c["watched"] for c in by_address.values())
        data = bytes(20000)
        sent = 0

        def slow_dropped() -> int:
            return next(c for c in server.state()["per_client"]
                        if c["address"] == slow_at)["dropped"]

        while slow_dropped() == 0 and sent < 5000:  # 100 MB: never reached
            for _ in range(20):
                server.send(ch, data, sent)
                sent += 1
            assert wait_for(lambda n=sent: len(got) == n, HANG_SECONDS), "the reader fell behind"
            server.poll(read=True)
        for _ in range(50):  # more while its queue is closed: all of them dropped
            server.send(ch, data, sent)
            sent += 1
        assert wait_for(lambda: len(got) == sent, HANG_SECONDS)
        state = server.state()
        per = {c["address"]: c for c in state["per_client"]}
        assert per[slow_at]["dropped"] >= 50 and per[slow_at]["closed"] == 1
        assert per[slow_at]["dropped_bytes"] == per[slow_at]["dropped"] * (
            len(data) + FRAME_BYTES)
        assert per[fast_at]["dropped"] == 0 and per[fast_at]["closed"] == 0
        assert got == [len(data) + 13] * sent  # every message, whole (opcode, ids, time)
        assert state["slow_clients"] == 1 and state["dropped"] == per[slow_at]["dropped"]
        stack.close()
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------
# lpv run --live
# ---------------------------------------------------------------------------------------
def test_live_option_parses():
    """``--live`` alone is port 8765, ``--live 0`` a free port; a bad port is refused."""
    from lpv_bringup.errors import RunError
    from lpv_bringup.options import RunOptions, build_parser

    p = build_parser()
    assert p.parse_args(["paper_example"]).live is None
    assert p.parse_args(["paper_example", "--live"]).live == 8765
    args = p.parse_args(["paper_example", "--live", "0", "--live-host", "0.0.0.0"])
    assert (args.live, args.live_host) == (0, "0.0.0.0")
    with pytest.raises(SystemExit):
        p.parse_args(["paper_example", "--live", "70000"])
    with pytest.raises(RunError):
        RunOptions("paper_example", live=70000)


def test_a_live_view_exit_costs_the_run_nothing():
    """A live view that exited is in process_events but the run stays done."""
    from lpv_bringup.run_report import judge

    ev = {"name": "live_view", "kind": "live_view", "code": 1, "wall_seconds": 1.0,
          "action": "left down"}
    run = {"J_live": 1.0, "bag": None, "integrity_events": [], "process_events": [ev]}
    assert judge(run, {"status": "done"}, 0) == ("done", None)
    run["process_events"].append({**ev, "name": "agents_1_20", "kind": "agent"})
    status, reason = judge(run, {"status": "done"}, 0)
    assert status == "degraded" and reason.startswith("1 process exits, first: agents_1_20")


def _live_built() -> bool:
    return any(Path(pre, "lib", "lpv_live", "live_view").is_file()
               for pre in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if pre)


def wait_for(predicate, timeout: float, alive=None) -> bool:
    """True once ``predicate()`` holds; False after ``timeout`` s or once ``alive()`` fails."""
    deadline = time.monotonic() + timeout
    gate = threading.Event()
    while not predicate():
        if time.monotonic() > deadline or (alive is not None and not alive()):
            return False
        gate.wait(0.05)
    return True


class Client:
    """A headless Foxglove WebSocket client: channels, subscriptions, messages by topic."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.ws = None
        self.channels: dict[str, dict] = {}
        self.sub_topic: dict[int, str] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.lock = threading.Lock()
        self.opened = threading.Event()
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()
        assert self.opened.wait(HANG_SECONDS) and self.ws is not None, "no connection"

    def _read(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None,
                         open_timeout=HANG_SECONDS) as ws:
                self.ws = ws
                self.opened.set()
                self._frames(ws)
        except Exception:  # noqa: BLE001 - refused or gone: the waits say so
            pass
        finally:
            self.opened.set()
            self.closed.set()

    def _frames(self, ws) -> None:
        try:
            for frame in ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        with self.lock:
                            self.channels.update({c["topic"]: c for c in msg["channels"]})
                    continue
                if frame[0] != 1:  # 1: message data (subscription id, log time, payload)
                    continue
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                with self.lock:
                    topic = self.sub_topic.get(sub)
                    self.messages.setdefault(topic, []).append((log_time, frame[13:]))
        except Exception:  # noqa: BLE001 - the server went away: the run is over
            pass
        finally:
            self.closed.set()

    def subscribe(self, topics: list[str]) -> None:
        """Subscribe to the advertised channels of ``topics``."""
        subs = []
        with self.lock:
            for k, topic in enumerate(topics, start=len(self.sub_topic) + 1):
                self.sub_topic[k] = topic
                subs.append({"id": k, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        """The messages of ``topic`` so far: (log time, payload)."""
        with self.lock:
            return list(self.messages.get(topic, []))

    def close(self) -> None:
        """Close the connection."""
        self.ws.close()
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def watched_run(tmp_path_factory):
    """A lockstep run of the paper example with ``--live 0``, watched by a :class:`Client`.

    Once the runner has started the live view and the agents it is held (SIGSTOP to the
    runner alone: the nodes run on), the client connects to the URL of the view's ready
    file, subscribes, and waits for the view to report the subscriptions on
    /lpv/live_view; then the runner goes on and starts the plant, which in lockstep waits
    for the view's readers before step 0.  So the client has every message of the run.
    """
    if not _live_built():
        pytest.skip("lpv_live is not built (tools/setup_ros.sh)")
    pytest.importorskip("websockets", reason="websockets is not installed (requirements)")
    out = tmp_path_factory.mktemp("live_view")
    logs = out / "logs"
    domain = random.randint(161, 200)
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out", str(out),
           "--horizon", "0.5", "--live", "0", "--domain-id", str(domain), "--timeout", "120"]
    client = None
    with open(out.parent / f"{out.name}.stdout", "w+") as so:
        p = subprocess.Popen(cmd, stdout=so, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        held = False
        try:
            from lpv_bringup.readiness import read_json

            def started() -> bool:
                procs = (read_json(logs / "pids.json") or {}).get("processes", {})
                return "live_view" in procs and any(n.startswith("agent") for n in procs)

            assert wait_for(started, HANG_SECONDS, alive=lambda: p.poll() is None)
            os.kill(p.pid, signal.SIGSTOP)
            held = True
            assert wait_for(lambda: read_json(logs / "live_view.ready") is not None,
                            HANG_SECONDS), "the live view never got ready"
            url = read_json(logs / "live_view.ready")["url"]
            client = Client(url)
            wanted = ["/agent_1/state", "/lpv/cost", "/lpv/live_view", "/gain_schedule"]
            assert wait_for(lambda: set(wanted) <= set(client.channels), HANG_SECONDS)
            client.subscribe(wanted)

            def subscribed() -> bool:  # the view's own report of the subscriptions
                got = client.received("/lpv/live_view")
                return bool(got) and json.loads(got[-1][1])["subscriptions"] >= len(wanted)

            assert wait_for(subscribed, HANG_SECONDS), "the view never saw the subscriptions"
        finally:
            if held:
                os.kill(p.pid, signal.SIGCONT)
            try:
                p.wait(timeout=600)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGINT)
                p.wait(timeout=60)
        if client is not None:
            client.closed.wait(HANG_SECONDS)  # the view stops with the run
            client.close()
        so.seek(0)
        output = so.read()
    yield p.returncode, output, out, client, url


def test_run_prints_the_url_and_reports_the_view(watched_run):
    """The run is done; its first lines print the URL; run.json names the view's kind."""
    rc, output, out, _client, url = watched_run
    assert rc == 0, output
    lines = output.splitlines()
    at = next(k for k, line in enumerate(lines) if "live view: ws://" in line)
    assert url in lines[at] and at < next(k for k, line in enumerate(lines)
                                          if "computing the sampled reference" in line)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["live_view"]["url"] == url
    assert run["cpu_seconds_per_step"]["live_view"]["processes"] == 1
    assert run["process_events"] == [] and run["integrity_events"] == []
    summary = run["live_view"]["summary"]
    # the view reads the per-step topics best effort (LIVE_QOS: it never slows the
    # network), so a loaded host may lose one to it: counted and said, not prevented
    # (the counting: test_lost_messages_* above); the log line carries the same count
    assert summary["clients_seen"] == 1 and summary["steps_summed"] > 0
    lost = summary["dds_lost"]
    assert isinstance(lost, int) and 0 <= lost < summary["steps_summed"]
    assert f"{lost} per-step messages lost by DDS" in (out / "logs" / "live_view.log").read_text()


def test_channels_and_schemas(watched_run):
    """Every topic of the network is advertised as CDR with its ros2msg schema."""
    _rc, _o, _out, client, _u = watched_run
    ch = client.channels
    for i in range(21):
        assert f"/agent_{i}/state" in ch
    for i in range(1, 21):
        c = ch[f"/agent_{i}/control"]
        assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg")
        assert c["schemaName"] == "lpv_msgs/msg/ControlInput"
    s = ch["/agent_1/state"]
    assert (s["encoding"], s["schemaEncoding"], s["schemaName"]) == (
        "cdr", "ros2msg", "lpv_msgs/msg/AgentState")
    assert "float64[] x" in s["schema"] and "MSG: builtin_interfaces/Time" in s["schema"]
    assert ch["/rho"]["schemaName"] == "lpv_msgs/msg/SchedulingParameter"
    assert ch["/clock"]["schemaName"] == "rosgraph_msgs/msg/Clock"
    assert ch["/gain_schedule"]["schemaName"] == "lpv_msgs/msg/GainSchedule"
    for topic in ("/lpv/tracking_error", "/lpv/cost", "/lpv/timing", "/lpv/live_view"):
        assert (ch[topic]["encoding"], ch[topic]["schemaEncoding"]) == ("json", "jsonschema")
    assert {"J", "bound", "J_reference"} <= set(json.loads(ch["/lpv/cost"]["schema"])[
        "properties"])


def test_agent_state_is_the_bag_s(watched_run):
    """/agent_1/state, decoded by lpv_ros.cdr, is the recorded trajectory at every step."""
    from lpv_bag.bag_reader import read_bag
    from lpv_ros.cdr import StateDecoder

    _rc, _o, out, client, _u = watched_run
    bag = read_bag(out / "bag")
    index = {int(k): j for j, k in enumerate(bag.state_steps)}
    got = [StateDecoder(2).decode(data) for _t, data in client.received("/agent_1/state")]
    assert sorted(step for step, *_ in got) == list(range(101))
    for step, ident, _sec, _nsec, x in got:
        assert ident == 1
        assert list(x) == bag.X[index[step]][1].tolist()


def test_latched_schedule_reaches_a_late_subscriber(watched_run):
    """The client subscribed after the schedule went out, and still has it."""
    from rclpy.serialization import deserialize_message

    from lpv_msgs.msg import GainSchedule

    _rc, _o, _out, client, _u = watched_run
    got = client.received("/gain_schedule")
    assert got
    msg = deserialize_message(got[0][1], GainSchedule)
    assert msg.scenario == "paper_example" and msg.num_followers == 20


def test_cost_rises_to_the_run_s_j(watched_run):
    """/lpv/cost is non-decreasing, below the bound, and ends at J_live within rounding."""
    _rc, _o, out, client, _u = watched_run
    run = json.loads((out / "run.json").read_text())
    cost = [json.loads(data) for _t, data in client.received("/lpv/cost")]
    # one message per drain, about every step summed since the previous one
    assert sum(m["steps"] for m in cost) == run["steps"] == cost[-1]["step"] + 1
    assert all(a["step"] < b["step"] for a, b in zip(cost, cost[1:]))
    J = [m["J"] for m in cost]
    assert all(b >= a for a, b in zip(J, J[1:]))
    assert J[-1] == pytest.approx(run["J_live"], rel=1e-9)
    assert cost[-1]["complete"] and cost[-1]["bound"] == pytest.approx(run["bound"])
    assert J[-1] <= cost[-1]["bound"]
    ref = cost[-1]["J_reference"]
    assert ref is None or ref == pytest.approx(run["J_reference"], rel=1e-9)


def test_layout_names_what_the_view_serves(watched_run):
    """Every path of docs/foxglove-layout.json is an advertised channel and its field."""
    _rc, _o, _out, client, _u = watched_run
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    paths += [cfg["topicPath"] for cfg in layout["configById"].values() if "topicPath" in cfg]
    assert len(paths) > 10
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in client.channels, path
        schema = client.channels[topic]["schema"]
        name = field.split("[")[0]
        if client.channels[topic]["encoding"] == "json" and name:
            assert name in json.loads(schema)["properties"], path
        elif name:
            assert f" {name}" in schema, path

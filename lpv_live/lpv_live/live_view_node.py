# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The live view: the network's topics and derived channels on a Foxglove WebSocket.

Run it as ``ros2 run lpv_live live_view --ros-args -p port:=8765`` (``lpv run --live``
starts it), then open ``ws://HOST:PORT`` in Foxglove (docs/live-view.md).  It only
subscribes: it publishes nothing on the network's topics, so the plant's foreign-writer
watch never sees it, and it runs in its own process at normal priority, never in the
run's real-time policy.

Every topic of the graph (or those named by ``topics``) becomes a channel carrying the
CDR bytes DDS delivered (``raw=True`` subscriptions: nothing is deserialized and encoded
again), with the topic's ``ros2msg`` definition as its schema.  The derived channels
``/lpv/tracking_error``, ``/lpv/cost`` and ``/lpv/timing`` (:mod:`lpv_live.derived`) and
the view's own state ``/lpv/live_view`` are JSON.

QoS: the per-step topics are read best effort (depth :data:`LIVE_QOS`): a best-effort
reader costs a reliable writer no acknowledgements and no resends, so the plant's
writers spend nothing on the view beyond the send; a sample the view loses (it is
starved of CPU for longer than its queue) is counted (``dds_lost``) and the derived
channels say so.  ``gain_schedule`` is read latched (reliable, transient local), as every
node reads it.

ROS parameters (typed, read-only, read once at start): :data:`PARAMETERS`
(``--help``).  The main loop takes every queued message every :data:`DRAIN_SECONDS`
(no wake per message), as the recorder does: per message one take of its CDR bytes and
one hand-over to the server per subscribed client, nothing decoded or built; the
per-step messages of the drain are then decoded as one block per type
(:mod:`lpv_ros.cdr`) and the derived channels advanced once, every step summed in one
pass (:mod:`lpv_live.derived`): they are sent once per drain.  The server never
blocks: a client that cannot keep up has its messages dropped, and counted, by the view
(:mod:`lpv_live.server`).
"""

from __future__ import annotations

import fnmatch
import gc
import os
import socket
import sys
import threading
import time
from collections import deque
from functools import partial
from importlib import import_module
from itertools import repeat
from operator import itemgetter

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from lpv_core.errors import LPVError
from lpv_ros import spin
from lpv_ros.cdr import RHO_SIZE, CdrError, ControlDecoder, StateDecoder, decode_rho
from lpv_ros.cdr_block import ControlBlockDecoder, StateBlockDecoder
from lpv_ros.drain import DrainedInputs
from lpv_ros.node_base import Once, write_report
from lpv_ros.node_help import help_requested
from lpv_ros.params import Param, declare, help_text
from lpv_ros.qos import profile
from lpv_ros.rclpy_private import raw_taker
from lpv_ros.topics import (
    CLOCK,
    GAIN_SCHEDULE,
    RHO,
    SCHEDULE_QOS,
    QosSpec,
    hand_run_profile,
    network_topics,
    parse_topic,
)

from .derived import (
    COST_SCHEMA,
    LIVE_VIEW_SCHEMA,
    TIMING_SCHEMA,
    TRACKING_SCHEMA,
    Derived,
    reference_costs,
)
from .server import FRAME_BYTES, QUEUE_BYTES, LiveServer

__all__ = ["LiveView", "PARAMETERS", "LIVE_QOS", "main"]

#: The view's readers of every topic but ``gain_schedule``: best effort (no cost to a
#: reliable writer), volatile, 1000 samples (5 s at 200 Hz, 0.5 s at 2 kHz lockstep).
LIVE_QOS = QosSpec(depth=1000, reliable=False, transient_local=False)
#: Seconds between two drains of every topic (20 steps at 200 Hz): the messages of the
#: network reach the clients within this.  Each drain costs besides its messages an empty
#: take per topic and a burst of hand-overs: 0.1 s costs the view 15 % less CPU per step
#: than 0.05 s (bench/bench_live.py, the main thread's CPU by thread).
DRAIN_SECONDS = 0.1
#: Seconds between two updates of the derived channels (10 Hz, 20 steps at 200 Hz): each
#: sends one message about every step summed since the previous one.
DERIVED_SECONDS = 0.1
#: Seconds between two looks at the graph for new topics.
GRAPH_SECONDS = 2.0
#: Seconds between two turns of the executor (the node's parameter services).
SERVICE_SECONDS = 0.5
#: Seconds between two ``/lpv/live_view`` messages.
STATUS_SECONDS = 1.0
#: Topics never forwarded: ROS's own.
_SKIP = ("/rosout", "/parameter_events")
#: The derived channels (JSON) and their schemas.
DERIVED = {"/lpv/tracking_error": TRACKING_SCHEMA, "/lpv/cost": COST_SCHEMA,
           "/lpv/timing": TIMING_SCHEMA}

#: The node's ROS parameters (read-only): declared, printed by --help and installed as
#: config/live_view.yaml from this one table.
PARAMETERS = (
    Param("port", 8765, "WebSocket port; 0: a free one (the log and ready_file say which)",
          low=0, high=65535),
    Param("host", "127.0.0.1", "address to bind: 127.0.0.1 this host only, 0.0.0.0 every "
                               "interface"),
    Param("topics", ["*"], "topics to forward: names or patterns relative to the namespace "
                           "('*': every topic of the graph)"),
    Param("num_followers", -1, "N: subscribe to the network's topics at once (-1: as they "
                               "appear in the graph)", low=-1),
    Param("scenario", "", "scenario (built-in name or YAML) of the derived channels; '': the "
                          "gain schedule's"),
    Param("timing", "lockstep", "the plant's timing: late controls are judged in realtime "
                                "only", choices=("lockstep", "realtime")),
    Param("period", 0.0, "control period h [s]; 0: the scenario's", low=0.0),
    Param("horizon", 0.0, "horizon [s]; 0: the scenario's", low=0.0),
    Param("uncertainty", "", "the plant's Delta(t) model ('': the scenario's)"),
    Param("seed", 0, "seed of the plant's random Delta(t) (with uncertainty)", low=0),
    Param("reference", True, "compute the sampled reference's J(t) once the schedule is in"),
    Param("queue_bytes", QUEUE_BYTES, "bytes a client may have waiting before the view drops "
                                      "its messages (counted per client)", low=1),
    Param("backlog", 65536, "the server's own outbox per client [messages], a backstop that "
                            "drops its oldest", low=1),
    Param("ready_file", "", "JSON {url, port, host, topics} written once subscribed"),
    Param("summary_file", "", "JSON summary written at the end"),
)
#: What a user adds after the installed parameter file.
CONFIG_EXAMPLE = "-p port:=8765 -p host:=0.0.0.0"


def _message_class(ros_type: str) -> type:
    pkg, kind, name = ros_type.split("/")
    return getattr(import_module(f"{pkg}.{kind}"), name)


#: What the drain does with a topic's messages besides forwarding them.
OTHER, STATE, CONTROL, RHO_KIND, SCHEDULE = range(5)
_KINDS = {"state": STATE, "control": CONTROL, "rho": RHO_KIND, "gain_schedule": SCHEDULE}
_NO_ROUTE = ((), ())
#: A take's CDR bytes and message info, and the info's DDS times.
_FIRST, _SECOND = itemgetter(0), itemgetter(1)
_SOURCE, _RECEIVED = itemgetter("source_timestamp"), itemgetter("received_timestamp")
#: The CDR little-endian encapsulation header (00 01) read as a little-endian uint16.
_CDR_LE = 0x0100
#: A SchedulingParameter's CDR bytes (the layout of lpv_ros.cdr, little endian).
_RHO_RECORD = np.dtype([("enc", "<u2"), ("opt", "<u2"), ("sec", "<i4"), ("nsec", "<u4"),
                        ("rho", "<f8"), ("rho_dot", "<f8"), ("step", "<u8")])


class LiveView(Node):
    """Forward the network's topics to a Foxglove WebSocket and derive J, errors, timing.

    See the module docstring for what it does and :data:`PARAMETERS` for its parameters.

    Parameters
    ----------
    node_name : str, optional
        The node's name (default ``live_view``).
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Raises
    ------
    LPVError
        A parameter out of range, or the scenario does not load.
    """

    def __init__(self, node_name: str = "live_view", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.params = p = declare(self, PARAMETERS)  # a refused value: one ParameterError
        self.once = Once(self.get_logger())
        from lpv_bag.bag_types import make_typestore

        self.typestore = make_typestore()
        self.patterns = [t for t in p["topics"] if t] or ["*"]
        self.inputs = DrainedInputs(self)
        #: subscribed topic -> (take, msg type, channel, its id, what the drain does)
        self._subs: dict[str, tuple] = {}
        self._entries: list[tuple] = []
        self.forwarded = 0
        #: the per-step messages taken since the last derive: states, controls and their
        #: source times, rho and its source times
        self._kept: tuple[list, list, list, list, list] = ([], [], [], [], [])
        self._derive_next = 0.0
        self.derived: Derived | None = None
        self.scenario = None
        self._decoders: tuple | None = None
        self._schedule_seen = False
        self._status_next = 0.0
        self._graph_next = 0.0
        self._ready_written = False
        if p["scenario"]:
            self._set_scenario(p["scenario"])
        self.server = LiveServer(p["host"], p["port"], p["backlog"], p["queue_bytes"])
        self.url = self.server.url(_shown_host(p["host"]))
        self._derived_channels = {}
        for topic, schema in DERIVED.items():
            ch = self.server.json_channel(topic, schema)
            self._derived_channels[topic] = (ch, ch.id())
        self.status_channel = self.server.json_channel("/lpv/live_view", LIVE_VIEW_SCHEMA)
        self.get_logger().info(f"live view: {self.url} (Foxglove: open a connection, "
                               "Foxglove WebSocket)")
        names = [GAIN_SCHEDULE, RHO, CLOCK]
        if p["num_followers"] >= 0:
            names = network_topics(p["num_followers"])
        for name in names:
            self._want(self.resolve_topic_name(name), None)
        self.poll_graph()

    # ------------------------------------------------------------------ scenario
    def _set_scenario(self, name: str, expected_hash: str | None = None) -> bool:
        """Load the scenario of the derived channels (once); False if it does not fit."""
        from lpv_core.model import DeltaSchedule
        from lpv_core.scenario import load_scenario

        if self.scenario is not None:
            return True
        try:
            sc = load_scenario(name)
        except LPVError as exc:
            self.get_logger().warning(f"scenario {name!r} does not load ({exc}): no derived "
                                      "channels")
            return False
        if expected_hash and sc.content_hash() != expected_hash:
            self.get_logger().warning(f"scenario {sc.name} is not the schedule's (hash): no "
                                      "derived channels; pass its file as `scenario`")
            return False
        p = self.params
        h = p["period"] or sc.simulation.period
        T = p["horizon"] or sc.simulation.horizon
        self.scenario, self.h, self.T = sc, float(h), float(T)
        self.delta = DeltaSchedule.for_run(sc, p["uncertainty"] or None, p["seed"])
        self.derived = Derived(sc, h, int(round(T / h)), self.delta,
                               realtime=p["timing"] == "realtime")
        self._decoders = (StateBlockDecoder(sc.n), ControlBlockDecoder(sc.p),
                          StateDecoder(sc.n), ControlDecoder(sc.p))
        return True

    def _schedule(self, data: bytes) -> None:
        """Take the gain schedule: N, the scenario, the bound and the reference's J(t)."""
        from rclpy.serialization import deserialize_message

        from lpv_msgs.msg import GainSchedule

        try:
            msg = deserialize_message(data, GainSchedule)
        except Exception as exc:  # noqa: BLE001 - a foreign schedule: forwarded, not used
            self.once("schedule", f"gain_schedule does not decode ({exc})")
            return
        if self._schedule_seen:
            return
        self._schedule_seen = True
        for name in network_topics(int(msg.num_followers)):
            self._want(self.resolve_topic_name(name), None)
        if not self._set_scenario(self.params["scenario"] or msg.scenario, msg.scenario_hash):
            return
        self.derived.bound = float(msg.performance_bound)
        if self.derived.bound != self.derived.bound:  # NaN: no certified bound
            self.derived.bound = None
        if self.params["reference"]:  # before the plant starts, in an `lpv run`
            threading.Thread(target=self._reference, args=(msg,), daemon=True,
                             name="reference").start()

    def _reference(self, msg) -> None:
        """Compute the sampled reference's J(t) from the schedule's own tables (a thread)."""
        from lpv_core.wire import agent_from_wire

        try:  # this thread only: niced, it yields to the drain and to the run
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (OSError, AttributeError):
            pass
        sc = self.scenario
        try:
            tables, nb, pn = {}, {}, {}
            for a in msg.agents:
                nb[a.id], pn[a.id], tables[a.id] = agent_from_wire(
                    a.id, list(a.neighbors), a.pinned, list(a.rho_grid), list(a.gains),
                    sc.n, sc.p, sc.N)
            J = reference_costs(sc, tables, nb, pn, self.h, self.T, msg.mode, self.delta)
        except Exception as exc:  # noqa: BLE001 - the view goes on without it
            self.get_logger().warning(f"no reference J(t): {type(exc).__name__}: {exc}")
            return
        self.derived.reference = J
        self.get_logger().info(f"reference J(T) = {J[-1]:.6g}")

    # ------------------------------------------------------------------ subscriptions
    def _relative(self, topic: str) -> str:
        ns = self.get_namespace().rstrip("/")
        return topic[len(ns) + 1:] if topic.startswith(ns + "/") else topic.lstrip("/")

    def _forwarded(self, topic: str) -> bool:
        """Whether ``topic`` (absolute) is one the view forwards."""
        if topic in _SKIP or any(part.startswith("_") for part in topic.split("/")):
            return False  # ROS's own and hidden topics (the plant's probe writer)
        rel = self._relative(topic)
        return any(fnmatch.fnmatchcase(rel, pat) or fnmatch.fnmatchcase(topic, pat)
                   for pat in self.patterns)

    def _want(self, topic: str, ros_type: str | None) -> None:
        """Subscribe to ``topic`` (type from the network's, else ``ros_type``)."""
        if topic in self._subs or ("refused", topic) in self.once or not self._forwarded(topic):
            return
        parsed = parse_topic(self._relative(topic))
        kind = parsed[2] if parsed is not None and not parsed[0] else None
        if kind is not None:
            from lpv_bag.bag_types import NETWORK_TYPES

            ros_type = NETWORK_TYPES[kind]
        if ros_type is None:
            return
        try:
            cls = _message_class(ros_type)
            definition, _ = self.typestore.generate_msgdef(ros_type, ros_version=2)
        except Exception as exc:  # noqa: BLE001 - a type this host cannot read: skipped
            self.once(("refused", topic), f"{topic}: type {ros_type} not forwarded ({exc})")
            return
        latched = kind == "gain_schedule"
        spec = SCHEDULE_QOS if latched else LIVE_QOS
        channel = self.server.ros_channel(topic, ros_type, definition, latched)
        sub = self.inputs.subscribe(cls, topic, profile(spec), topic)
        # take(): the next queued message (CDR bytes, DDS times), None once empty
        entry = (partial(raw_taker(sub), cls, True), channel, channel.id(),
                 _KINDS.get(kind, OTHER) if kind is not None else OTHER)
        self._subs[topic] = entry
        self._entries = [*self._entries, entry]

    def poll_graph(self) -> None:
        """Subscribe to the topics that appeared in the graph (e.g. ``/diagnostics``)."""
        self._graph_next = time.monotonic() + GRAPH_SECONDS
        for topic, types in self.get_topic_names_and_types():
            if types and topic not in self._subs:
                self._want(topic, types[0])
        if not self._ready_written and self.params["ready_file"] and (
                self.params["num_followers"] < 0 or len(self._subs) >= len(
                    network_topics(self.params["num_followers"]))):
            self._ready_written = True
            write_report(self.params["ready_file"], {
                "url": self.url, "port": self.server.port, "host": self.params["host"],
                "topics": sorted(self._subs)})

    # ------------------------------------------------------------------ the loop
    def drain(self, derive: bool | None = None) -> int:
        """Forward every queued message; every :data:`DERIVED_SECONDS`, the derived channels.

        Per message: its take (CDR bytes and DDS times) and, once every queue is taken,
        its hand-over to each open client subscribed to its channel, nothing else (the
        hand-overs of a drain come in one burst: the server's writer is woken once, not
        once per message); the per-step messages are kept (bytes, source times) for
        :meth:`derive`.  ``derive``: now (True), not now (False), when due (None).

        Returns
        -------
        int
            Messages taken.
        """
        server = self.server
        server.poll()
        routes = server.routes
        states, controls, c_src, rhos, r_src = self._kept
        sends = []  # (channel's log, client ids, bytes, receive times)
        n = forwarded = 0
        for take, channel, cid, kind in self._entries:
            got = list(iter(take, None))  # every queued message, taken in C
            if not got:
                continue
            m = len(got)
            n += m
            if kind == SCHEDULE:
                for data, info in got:
                    server.log_latched(channel, data, info["received_timestamp"])
                    self._schedule(data)
                continue
            datas = list(map(_FIRST, got))
            if kind == STATE:
                states += datas
            elif kind == CONTROL:
                controls += datas
                c_src += map(_SOURCE, map(_SECOND, got))
            elif kind == RHO_KIND:
                rhos += datas
                r_src += map(_SOURCE, map(_SECOND, got))
            opened, closed = routes.get(cid, _NO_ROUTE)
            if not (opened or closed):
                continue
            framed = sum(map(len, datas)) + m * FRAME_BYTES
            for c in closed:
                c.dropped += m
                c.dropped_bytes += framed
            if opened:
                for c in opened:
                    c.handed += framed
                sends.append((channel.base.log, [c.id for c in opened], datas,
                              list(map(_RECEIVED, map(_SECOND, got)))))
                forwarded += m
        for log, ids, datas, times in sends:
            for c in ids:
                deque(map(log, datas, times, repeat(c, len(datas))), maxlen=0)
        self.forwarded += forwarded
        now = time.monotonic()
        if derive or (derive is None and now >= self._derive_next):
            self._derive_next = now + DERIVED_SECONDS
            self.derive()
        return n

    def derive(self) -> None:
        """Decode the per-step messages kept since the last call and advance the derived.

        One block per type (:mod:`lpv_ros.cdr`'s layouts), every step that became
        complete summed in one pass, one message per derived channel.
        """
        states, controls, c_src, rhos, r_src = self._kept
        self._kept = ([], [], [], [], [])
        fed = {}
        if rhos:
            fed["rho"] = self._rho(rhos, r_src)
        if self._decoders is not None:
            if states:
                fed["states"] = self._block(states, self._decoders[0], self._decoders[2])
            if controls:
                fed["controls"] = self._block(controls, self._decoders[1], self._decoders[3],
                                              np.array(c_src, dtype=np.int64))
        d = self.derived
        if d is not None and fed:
            d.feed(**fed)
            d.tracking = self._derived_channels["/lpv/tracking_error"][1] in self.server.routes
            self._send(d.advance(settle=True), time.time_ns())

    @staticmethod
    def _rho(datas: list[bytes], src: list[int]) -> tuple:
        """Decode rho messages: (steps, source times)."""
        m = len(datas)
        if (np.fromiter(map(len, datas), dtype=np.int64, count=m) == RHO_SIZE).all():
            rec = np.frombuffer(b"".join(datas), dtype=_RHO_RECORD)
            if (rec["enc"] == _CDR_LE).all():
                return rec["step"].astype(np.int64), np.array(src, dtype=np.int64)
        steps, times = [], []  # one is not the expected layout: one by one, skipping it
        for data, t in zip(datas, src):
            try:
                steps.append(decode_rho(data)[0])
            except CdrError:
                continue
            times.append(t)
        return np.array(steps, dtype=np.int64), np.array(times, dtype=np.int64)

    @staticmethod
    def _block(datas: list[bytes], block, one, times: np.ndarray | None = None) -> tuple:
        """Decode states (or controls) in one block: (steps, ids, vectors[, times]).

        One record array over the joined bytes when every message has the record's size
        and is the expected layout; else one by one, a wrong one skipped.
        """
        m = len(datas)
        field = "x" if isinstance(block, StateBlockDecoder) else "u"
        rec = None
        if (np.fromiter(map(len, datas), dtype=np.int64, count=m) == block.size).all():
            rec = np.frombuffer(b"".join(datas), dtype=block.dtype)
            if not ((rec["enc"] == _CDR_LE).all() and (rec["len"] == block.m).all()):
                rec = None
        if rec is not None:
            steps, ids = rec["step"].astype(np.int64), rec["id"].astype(np.int64)
            vec = rec[field]
        else:  # one of them is not the expected layout: one by one, skipping it
            got, keep = [], np.zeros(m, dtype=bool)
            for j, data in enumerate(datas):
                try:
                    got.append(one.decode(data))
                except CdrError:
                    continue
                keep[j] = True
            at = 4 if field == "x" else 2
            steps = np.array([g[0] for g in got], dtype=np.int64)
            ids = np.array([g[1] for g in got], dtype=np.int64)
            vec = np.array([g[at] for g in got], dtype=float).reshape(len(got), -1)
            if times is not None:
                times = times[keep]
        return (steps, ids, vec) if times is None else (steps, ids, vec, times)

    @property
    def dds_lost(self) -> int:
        """Per-step messages of the summed steps the view never got (0 without a scenario)."""
        return 0 if self.derived is None else self.derived.lost

    def _send(self, out: list, log_time: int) -> None:
        """Hand derived messages to their channels (encoded only for a subscribed one)."""
        routes = self.server.routes
        for name, msg in out:
            ch, cid = self._derived_channels[name]
            if cid in routes:
                self.server.send(ch, self.server.json_bytes(msg), log_time, cid)

    def housekeeping(self) -> None:
        """Drain, look at the graph, send the view's own state: the loop's periodic work."""
        self.drain()
        now = time.monotonic()
        if now >= self._graph_next:
            self.poll_graph()
        if now >= self._status_next:
            self._status_next = now + STATUS_SECONDS
            if self.status_channel.id() in self.server.routes:
                self.server.send(self.status_channel, self.server.json_bytes(self.state()),
                                 time.time_ns())

    def state(self) -> dict:
        """Return the view's state: clients, forwarded and lost messages, slow clients, J."""
        d = self.derived
        return {**self.server.state(), "forwarded": self.forwarded, "dds_lost": self.dds_lost,
                "topics": len(self._subs), "url": self.url,
                "J": None if d is None else d.J,
                "steps_summed": 0 if d is None else d.next_step}

    def close(self) -> dict:
        """Stop the server; write and return the summary."""
        summary = self.state()
        self.server.stop()
        if self.params["summary_file"]:
            write_report(self.params["summary_file"], summary)
        return summary

    def destroy_node(self) -> None:
        """Destroy the view's subscriptions and the node."""
        self.inputs.destroy()
        super().destroy_node()


def _shown_host(host: str) -> str:
    """Return the host a client connects to: this machine's name for a wildcard bind."""
    return socket.gethostname() if host in ("0.0.0.0", "::", "") else host


def main(args: list[str] | None = None) -> int:
    """Serve until SIGINT/SIGTERM; exit 0 (2 for a bad parameter)."""
    argv = sys.argv[1:] if args is None else args
    if help_requested(argv):
        print(help_text("ros2 run lpv_live live_view", PARAMETERS,
                        "Serves the network's topics and derived channels to Foxglove over "
                        "a WebSocket (docs/live-view.md)."))
        return 0
    stop = spin.Stopper().install()  # SIGINT/SIGTERM stop the loop (also while starting)
    hand_run_profile()  # the run's Fast DDS profile, unless one is named
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    status = 0
    try:
        try:
            node = LiveView()
        except (LPVError, RuntimeError) as exc:  # RuntimeError: the port is taken
            print(f"live_view: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()  # the parameter services
        executor.add_node(node)
        gc.collect()
        gc.freeze()
        next_cold = 0.0
        while not stop.count and rclpy.ok():
            time.sleep(DRAIN_SECONDS)
            node.housekeeping()
            if time.monotonic() >= next_cold:
                next_cold = time.monotonic() + SERVICE_SECONDS
                executor.spin_once(timeout_sec=0.0)
        node.drain(derive=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            s = node.close()
            node.get_logger().info(
                f"live view closed: {s['forwarded']} messages forwarded to "
                f"{s['clients_seen']} clients, {s['slow_clients']} slow clients "
                f"({s['dropped']} messages dropped), {s['dds_lost']} per-step messages "
                "lost by DDS")
            for c in s["per_client"]:
                if c["dropped"] or c["sdk_full"]:
                    node.get_logger().info(
                        f"client {c['id']} ({c['address']}): {c['dropped']} messages "
                        f"({c['dropped_bytes']} bytes) dropped, its queue closed "
                        f"{c['closed']} times; full server outbox reported {c['sdk_full']} "
                        "times")
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        stop.restore()
    return status


if __name__ == "__main__":
    sys.exit(main())

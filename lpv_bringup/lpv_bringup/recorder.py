# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The bag recorder: the network's topics into a rosbag2 directory (MCAP), without rosbag2.

Run it as ``ros2 run lpv_bringup record --ros-args -p output:=DIR [-p ...]`` (``lpv run``
starts it by default).  It subscribes with ``raw=True``, so the CDR bytes rclpy receives
go to the bag untouched (nothing is deserialized), and writes them with rosbags: a real
rosbag2 directory (``metadata.yaml`` version 9 and one MCAP file, Jazzy's default storage)
whose message definitions and type hashes come from the installed ``.msg`` files
(``lpv_msgs`` through ``get_package_share_directory``) registered into rosbags' Jazzy
typestore.  The QoS profiles the publishers offer (``get_publishers_info_by_topic``) are
stored per topic, so a latched topic (``gain_schedule``: transient_local) replays latched;
the recorder's own subscription matches the publisher's durability, so a recorder started
late still gets the latched schedule.

ROS parameters (all typed, read once at start):

``output`` (string, ``''``)
    Bag directory to create; ``''``: ``rosbag2_<YYYY_MM_DD-HH_MM_SS>`` in the working
    directory (as ``ros2 bag record``).  It must not exist yet.
``topics`` (string array, unset)
    Topics to record (relative names resolve in the node's namespace).  Unset: the
    network's topics ``gain_schedule``, ``rho``, ``clock``, ``agent_<i>/state`` for
    i = 0..N and ``agent_<i>/control`` for i = 1..N.
``num_followers`` (int, -1)
    N for the default topics.  -1: learn it from the gain schedule and from the topics
    that appear in the graph (subscribing as they are discovered).
``chunk_size`` (int, 65536)
    Bytes after which the current MCAP chunk is written out.
``flush_period`` (double, 0.2)
    Seconds after which a non-empty chunk is written out and flushed anyway, so a killed
    recorder loses at most this much.
``drain_time`` (double, 0.3)
    On SIGINT/SIGTERM, keep taking messages until none came for this long (at most
    ``drain_max``) before closing, so nothing published before the signal is lost.
``drain_max`` (double, 10.0)
    Upper bound of the drain [s] (a recorder that fell behind works off its queue).  A
    second signal closes at once.
``ready_file`` (string, ``''``)
    Written once the subscriptions exist (JSON: ``bag``, subscribed ``topics``,
    ``matched``: those whose subscription has matched a publisher, ``pending``: named
    topics whose type is not known yet) and rewritten whenever that changes; ``lpv run``
    waits for it before starting the plant, a test waits for ``matched``.

Shutdown: SIGINT or SIGTERM drains and finalizes the bag (MCAP summary and
``metadata.yaml``).  A bag cut by SIGKILL has no ``metadata.yaml``; every complete chunk
is recovered with ``lpv analyze --repair BAG`` (see :func:`lpv_core.bag.repair_bag`).
"""

from __future__ import annotations

import json
import re
import signal
import sys
import time
from datetime import datetime
from importlib import import_module
from pathlib import Path

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from lpv_core.bag import LPV_TYPES, make_typestore
from lpv_core.errors import LPVError

__all__ = ["BagRecorder", "LATCHED_QOS", "DATA_QOS", "default_topics", "main"]

#: Subscription QoS of ``gain_schedule``: matches the gain server's latched publisher.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Subscription QoS of every other topic: reliable, volatile, deep queue.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
_AGENT_TOPIC = re.compile(r"agent_(\d+)/(state|control)")
_GRAPH_POLL_SECONDS = 0.1


def default_topics(num_followers: int) -> list[str]:
    """The network's topics (relative names) for N followers.

    Parameters
    ----------
    num_followers : int
        N; agent 0 is the leader.

    Returns
    -------
    list of str
        ``gain_schedule``, ``rho``, ``clock``, ``agent_<i>/state`` (i = 0..N) and
        ``agent_<i>/control`` (i = 1..N).
    """
    out = ["gain_schedule", "rho", "clock"]
    out += [f"agent_{i}/state" for i in range(num_followers + 1)]
    out += [f"agent_{i}/control" for i in range(1, num_followers + 1)]
    return out


def _known_type(name: str) -> str | None:
    """The ROS type of a network topic from its (relative or absolute) name."""
    last = name.rstrip("/").rsplit("/", 1)[-1]
    if last in ("state", "control") and _AGENT_TOPIC.search(name):
        return LPV_TYPES[last]
    return LPV_TYPES.get(last) if last in ("gain_schedule", "rho", "clock") else None


def _message_class(ros_type: str):
    """Import the Python class of ``pkg/msg/Name``."""
    pkg, kind, name = ros_type.split("/")
    return getattr(import_module(f"{pkg}.{kind}"), name)


def _duration_qos(d):
    from rosbags.interfaces import QosTime

    ns = int(d.nanoseconds)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _bag_qos(profile):
    """An rclpy QoSProfile as rosbags' Qos (what metadata.yaml stores)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
    )

    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               _duration_qos(profile.deadline), _duration_qos(profile.lifespan),
               QosLiveliness(int(profile.liveliness)),
               _duration_qos(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class BagRecorder(Node):
    """Subscribe raw to the chosen topics and write every message to an MCAP rosbag2 bag.

    See the module docstring for the parameters.  The bag's connection of a topic is
    created at its first message, with the QoS profiles its publishers offer at that time.

    Parameters
    ----------
    node_name : str
        Name of the node.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, node_name: str = "recorder", **kwargs) -> None:
        super().__init__(node_name, **kwargs)

        def declare(name, default, text):
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=text, read_only=True)).value

        output = declare("output", "", "bag directory to create ('': rosbag2_<time>)")
        topics = declare("topics", Parameter.Type.STRING_ARRAY,
                         "topics to record (unset: the network's topics)")
        self.num_followers = declare("num_followers", -1,
                                     "N for the default topics (-1: discover)")
        self.chunk_size = declare("chunk_size", 65536, "bytes per MCAP chunk")
        self.flush_period = declare("flush_period", 0.2, "seconds between chunk flushes")
        self.drain_time = declare("drain_time", 0.3, "quiet time before closing [s]")
        self.drain_max = declare("drain_max", 10.0, "longest drain on shutdown [s]")
        self.ready_file = declare("ready_file", "", "file written once subscribed")
        if not output:
            output = datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.path = Path(output)
        self.explicit = list(topics) if topics else None
        self.discover = self.explicit is None and self.num_followers < 0
        self.typestore = make_typestore(required=True)
        self.messages = 0
        self.counts: dict[str, int] = {}
        self._subs: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._conns: dict[str, object] = {}
        self._pending: list[str] = []
        self._warned: set[str] = set()
        self._last_flush = time.monotonic()
        self._last_poll = -1.0
        self._ready_state = None
        from rosbags.rosbag2 import StoragePlugin, Writer

        if self.path.exists():
            raise LPVError(f"output {self.path} exists already: choose a new bag directory")
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_custom_data("recorder", "lpv_bringup/record")
        self.writer.open()
        self._storage = self.writer.storage
        if not hasattr(self._storage, "close_chunk"):  # another rosbags: no small chunks
            self.get_logger().warning("this rosbags has no McapWriter.close_chunk: chunks are "
                                      "written every 1 MiB only")
        wanted = self.explicit or ["gain_schedule", "rho", "clock"]
        if self.num_followers >= 0 and self.explicit is None:
            wanted = default_topics(self.num_followers)
        for name in wanted:
            self._want(name)
        self._poll_graph()
        self.get_logger().info(f"recording {len(self._subs)} topics to {self.path}"
                               + (" (discovering agent topics)" if self.discover else ""))

    # ------------------------------------------------------------------ subscriptions
    def _want(self, name: str) -> None:
        topic = self.resolve_topic_name(name)
        if topic in self._subs or topic in self._pending:
            return
        ros_type = _known_type(topic)
        if ros_type is None:
            self._pending.append(topic)  # type from the graph once a publisher appears
            return
        self._subscribe(topic, ros_type)

    def _offered(self, topic: str) -> list:
        return [i for i in self.get_publishers_info_by_topic(topic)
                if i.node_name != self.get_name() or i.node_namespace != self.get_namespace()]

    def _subscribe(self, topic: str, ros_type: str) -> None:
        try:
            cls = _message_class(ros_type)
        except (ImportError, AttributeError, ValueError):
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().error(f"{topic}: message type {ros_type} is not importable: "
                                        "not recorded")
            return
        if ros_type not in self.typestore.fielddefs:
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().error(f"{topic}: no definition of {ros_type} (install its "
                                        "package's .msg files): not recorded")
            return
        qos = LATCHED_QOS if topic.endswith("/gain_schedule") else DATA_QOS
        offered = [i.qos_profile for i in self._offered(topic)]
        if offered:  # adapt to the publishers, as rosbag2 does
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 1000,
                             reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                          else ReliabilityPolicy.RELIABLE),
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                         else DurabilityPolicy.VOLATILE))
        self._types[topic] = ros_type
        self.counts[topic] = 0
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, topic=topic: self.message_callback(topic, data), qos,
            raw=True)

    def _poll_graph(self) -> None:
        """Subscribe to what the graph now makes known.

        Pending topics whose type has appeared, and (while discovering) every agent topic
        of the namespace.
        """
        self._last_poll = time.monotonic()
        if not self._pending and not self.discover:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in list(self._pending):
            types = graph.get(topic)
            if types:
                self._pending.remove(topic)
                self._subscribe(topic, types[0])
        if self.discover:
            ns = self.get_namespace().rstrip("/")
            for topic in graph:
                rest = topic[len(ns) + 1:] if topic.startswith(ns + "/") else None
                if rest and _AGENT_TOPIC.fullmatch(rest):
                    self._want(topic)

    def _learn_followers(self, data: bytes) -> None:
        """Read N from the gain schedule (the only message ever deserialized)."""
        from rclpy.serialization import deserialize_message

        from lpv_msgs.msg import GainSchedule

        try:
            n = int(deserialize_message(data, GainSchedule).num_followers)
        except Exception as exc:  # a foreign schedule: keep discovering from the graph
            self.get_logger().warning(f"gain_schedule does not decode ({exc})")
            return
        self.num_followers = n
        for name in default_topics(n):
            self._want(name)
        self.discover = False
        self.get_logger().info(f"gain schedule: N = {n}; recording all agent topics")

    # ------------------------------------------------------------------ writing
    def _connection(self, topic: str):
        ros_type = self._types[topic]
        offered = self._offered(topic)
        profiles = [_bag_qos(i.qos_profile) for i in offered]
        if not profiles:  # the publisher left already: store what we subscribed with
            profiles = [_bag_qos(self._subs[topic].qos_profile)]
        have = self.typestore.hash_rihs01(ros_type)
        for i in offered:
            theirs = getattr(i, "topic_type_hash", None)
            if theirs is not None and str(theirs).startswith("RIHS01_") and str(theirs) != have:
                self.get_logger().warning(f"{topic}: publisher {i.node_name} has type hash "
                                          f"{theirs}, the installed definition {have}")
        return self.writer.add_connection(topic, ros_type, typestore=self.typestore,
                                          offered_qos_profiles=profiles)

    def message_callback(self, topic: str, data: bytes) -> None:
        """Write one message's CDR bytes, stamped with the receive time."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self._connection(topic)
        self.writer.write(conn, time.time_ns(), data)
        self.messages += 1
        self.counts[topic] += 1
        if self.discover and topic.endswith("/gain_schedule"):
            self._learn_followers(data)
        chunk = getattr(self._storage, "chunk", None)
        if chunk is not None and chunk.bio.tell() >= self.chunk_size:
            self.flush()

    def flush(self) -> None:
        """Write the pending chunk (if it holds a message) and flush the file."""
        self._last_flush = time.monotonic()
        st = self._storage
        if st is None or not hasattr(st, "close_chunk"):
            return
        if st.chunk.msgs:
            st.close_chunk()
            st.bio.flush()

    def housekeeping(self) -> None:
        """Periodic work of the main loop: flush chunks, poll the graph, signal readiness."""
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
        if now - self._last_poll >= _GRAPH_POLL_SECONDS:
            self._poll_graph()
            if self.ready_file:
                self._write_ready()

    def _write_ready(self) -> None:
        """(Re)write the ready file: bag, topics subscribed, matched and still pending."""
        matched = sorted(t for t, sub in self._subs.items() if sub.get_publisher_count() > 0)
        state = (sorted(self._subs), matched, sorted(self._pending))
        if state == self._ready_state:
            return
        self._ready_state = state
        path = Path(self.ready_file)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps({"bag": str(self.path), "topics": state[0],
                                   "matched": matched, "pending": state[2]}))
        tmp.replace(path)

    def close(self) -> dict:
        """Finalize the bag (MCAP summary, metadata.yaml); return the counts per topic."""
        if self._storage is not None:
            self.writer.close()
            self._storage = None
        return dict(self.counts)


class _Stop:
    """SIGINT/SIGTERM flag: the first asks for a drained stop, the second for an at-once one."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum, frame) -> None:
        self.count += 1


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then drain, finalize the bag and exit 0."""
    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    status = 0
    try:
        try:
            node = BagRecorder()
        except LPVError as exc:
            print(f"record: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.count and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            node.housekeeping()
        # Drain: take what is queued or still in flight until quiet (or the bound).
        start = last_change = time.monotonic()
        seen = node.messages
        while stop.count < 2 and rclpy.ok():
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if node.messages != seen:
                seen, last_change = node.messages, now
            if now - last_change >= node.drain_time or now - start >= node.drain_max:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # still finalize what was recorded
        print(f"record: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            counts = node.close()
            node.get_logger().info(f"bag {node.path} closed: {sum(counts.values())} messages "
                                   f"on {sum(1 for c in counts.values() if c)} topics")
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
    return status


if __name__ == "__main__":
    sys.exit(main())

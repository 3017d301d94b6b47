# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The bag recorder: the network's topics into a rosbag2 directory (MCAP), without rosbag2.

Run it as ``ros2 run lpv_recorder record --ros-args -p output:=DIR [-p ...]`` or ``lpv
record DIR`` (``lpv run`` starts it by default).  It subscribes with ``raw=True``, so the
CDR bytes rclpy receives go to the bag untouched (nothing is deserialized), with the QoS
of :mod:`lpv_ros.topics` (``SCHEDULE_QOS`` for the latched ``gain_schedule``, so a
recorder started late still gets it; ``RECORD_QOS`` for the per-step topics), and writes
them with :class:`~lpv_bag.bag_writer.BagWriter`: a rosbag2 directory (Jazzy's
``metadata.yaml`` version 9 and MCAP files) whose message definitions and type hashes
come from the installed ``.msg`` files (:func:`lpv_bag.bag_types.make_typestore`).
The QoS profiles the publishers offer (``get_publishers_info_by_topic``) are stored per
topic, so ``gain_schedule`` replays latched.  The node is named ``recorder``
(:data:`lpv_ros.topics.RECORDER_NODE`): the plant waits for that reader on every topic.

ROS parameters (all typed and read-only, read once at start):

``output`` (string, ``''``)
    Bag directory to create; ``''``: ``rosbag2_<YYYY_MM_DD-HH_MM_SS>`` in the working
    directory (as ``ros2 bag record``).  It must not exist yet.
``topics`` (string array, unset)
    Topics to record (relative names resolve in the node's namespace).  Unset: the
    network's topics (:func:`lpv_ros.topics.network_topics`) and ``/diagnostics``.
``num_followers`` (int, -1)
    N for the default topics.  -1: learn it from the gain schedule and from the topics
    that appear in the graph (subscribing as they are discovered).
``chunk_size`` (int, 262144)
    Bytes after which the current MCAP chunk is written out.
``flush_period`` (double, 0.2)
    Seconds after which a non-empty chunk is written out and flushed anyway, so a killed
    recorder loses at most this much.
``max_bagfile_duration`` (double, 60.0)
    Seconds of messages per MCAP file (``<bag>_0.mcap``, ``<bag>_1.mcap``, ...; rosbag2's
    splitting): the MCAP writer holds the index of every chunk of its open file in
    memory, so without splitting a recorder grows by ~40 kB/s at 200 Hz.  0: one file.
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
``counts_file`` (string, ``''``)
    Written when the bag is finalized: JSON ``{"received": {topic: count}, "written":
    {topic: count}}`` with topic names relative to the node's namespace (``rho``,
    ``agent_3/state``), every subscribed topic listed; ``''``: none.
``executor`` (string, ``waitset``)
    Accepted as every node's (:data:`lpv_ros.topics.EXECUTORS`); the recorder takes
    every topic itself in either case, its executor only serves the parameter services
    (every :data:`lpv_ros.spin.COLD_SECONDS`).

Cost per message: the recorder wakes every :data:`DRAIN_SECONDS` (no wake per message),
takes every queued message of every topic and appends its channel, DDS receive time
and CDR bytes to the open chunk (:meth:`BagRecorder.drain`: three list appends); the
chunk's records and indexes are built once per chunk
(:class:`~lpv_bag.bag_writer.McapFile`).

Shutdown: SIGINT or SIGTERM drains and finalizes the bag (MCAP summary and
``metadata.yaml``).  A bag cut by SIGKILL has no ``metadata.yaml``; every complete chunk
is recovered with ``lpv analyze --repair BAG`` (:func:`lpv_bag.bag_repair.repair_bag`).
"""

from __future__ import annotations

import gc
import sys
import time
from datetime import datetime
from importlib import import_module
from pathlib import Path

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from lpv_bag.bag_types import NETWORK_TYPES, SCENARIO_KEYS, make_typestore
from lpv_bag.bag_writer import CHUNK_SIZE, BagWriter, qos_dict
from lpv_core.errors import LPVError
from lpv_core.jsondata import write_json_atomic
from lpv_ros import spin
from lpv_ros.drain import DrainedInputs
from lpv_ros.matches import MatchReporter
from lpv_ros.node_help import help_requested, parameters_help
from lpv_ros.qos import profile
from lpv_ros.topics import (
    CLOCK,
    DIAGNOSTICS,
    DIAGNOSTICS_TYPE,
    GAIN_SCHEDULE,
    RECORD_QOS,
    RECORDER_NODE,
    RHO,
    SCHEDULE_QOS,
    network_topics,
    parse_topic,
)

__all__ = ["BagRecorder", "main"]

_GRAPH_POLL_SECONDS = 0.1
#: Seconds between two drains of every topic: 20 ms holds 4 steps at 200 Hz (20 at 1 kHz),
#: far below the RECORD_QOS depth of 1000 per topic.  Each drain costs, besides its
#: messages, one wake-up and one empty take per topic: 20 ms instead of 10 ms halves
#: that (measured with bench/bench_recorder.py: main-thread CPU per step at the floor's).
DRAIN_SECONDS = 0.02


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _bag_qos(q: QoSProfile) -> dict:
    """An rclpy QoSProfile as the bag's metadata stores it."""
    return qos_dict(q.history.name.lower(), q.depth, q.reliability.name.lower(),
                    q.durability.name.lower(), _duration(q.deadline), _duration(q.lifespan),
                    q.liveliness.name.lower(), _duration(q.liveliness_lease_duration),
                    q.avoid_ros_namespace_conventions)


def _ro(text: str) -> ParameterDescriptor:
    """A read-only parameter descriptor with a description."""
    return ParameterDescriptor(description=text, read_only=True)


def _message_class(ros_type: str) -> type:
    """Import the Python class of ``pkg/msg/Name``."""
    pkg, kind, name = ros_type.split("/")
    return getattr(import_module(f"{pkg}.{kind}"), name)


class BagRecorder(Node):
    """Subscribe raw to the network's topics and write every message to an MCAP rosbag2 bag.

    See the module docstring for the parameters.  The bag's topic is created at its first
    message, with the QoS profiles its publishers offer at that time.

    Parameters
    ----------
    node_name : str, optional
        Name of the node (default ``recorder``, which the plant waits for).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    LPVError
        If the output exists or lpv_msgs is not installed.
    """

    def __init__(self, node_name: str = RECORDER_NODE, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        output, topics, chunk_size, split = self._read_parameters()
        if not output:
            output = datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.path = Path(output)
        self.explicit = list(topics) if topics else None
        self.discover = self.explicit is None and self.num_followers < 0
        self.typestore = make_typestore(required=True)
        # every topic is taken in batches (lpv_ros.drain)
        self._inputs = DrainedInputs(self)
        #: messages taken so far (every topic)
        self.messages = 0
        self._init_bookkeeping()
        self.writer = BagWriter(self.path, chunk_size=chunk_size, split_seconds=split,
                                custom_data={"recorder": "lpv_recorder/record"})
        self._take = self._taker()
        self._reporter = MatchReporter(self)  # its readers' matches, for a hand-run plant
        self._subscribe_initial()
        self.get_logger().info(f"recording {len(self._subs)} topics to {self.path}"
                               + (" (discovering agent topics)" if self.discover else ""))

    def _read_parameters(self) -> tuple:
        """Declare and read the parameters; (output, topics, chunk_size, split) and attributes."""
        params = self.declare_parameters("", [
            (name, Parameter.Type.STRING_ARRAY if default is None else default, _ro(text))
            for name, default, text in PARAMETERS])
        (output, topics, self.num_followers, chunk_size, self.flush_period, split,
         self.drain_time, self.drain_max, self.ready_file, self.counts_file,
         self.executor_kind) = (p.value for p in params)
        if self.executor_kind not in spin.EXECUTORS:
            raise LPVError(f"parameter executor = {self.executor_kind!r} is not one of "
                           f"{', '.join(spin.EXECUTORS)}")
        return output, topics, chunk_size, split

    def _init_bookkeeping(self) -> None:
        """The empty tables of subscriptions, channels and topics, and the timers' origins."""
        self._subs: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._channel: dict[str, int] = {}  # subscribed topic -> its bag channel id
        self._topic_of: dict[int, str] = {}
        self._topics: dict[int, object] = {}  # channel id -> BagTopic, from its first message
        self._unseen: set[int] = set()  # channels whose topic is not in the bag yet
        self._late: dict[str, int] = {}  # messages taken after the bag was closed
        self._schedules: set[int] = set()  # channels of gain_schedule topics
        self._schedule_seen = b""  # the last gain schedule read (its scenario is in custom_data)
        self._pending: list[str] = []
        self._warned: set[str] = set()
        self._last_flush = time.monotonic()
        self._last_poll = -1.0
        self._ready_state = None
        self._matched: set[str] = set()  # topics whose reader has matched a writer

    def _subscribe_initial(self) -> None:
        """Subscribe to the named (or the network's) topics and to what the graph knows."""
        wanted = self.explicit or [GAIN_SCHEDULE, RHO, CLOCK]
        if self.num_followers >= 0 and self.explicit is None:
            wanted = network_topics(self.num_followers)
        for name in wanted:
            self._want(name)
        if self.explicit is None:  # every node process's 1 Hz DiagnosticArray, beside them
            self._subscribe(self.resolve_topic_name(DIAGNOSTICS), DIAGNOSTICS_TYPE)
        self._poll_graph()

    # ------------------------------------------------------------------ subscriptions
    def _relative(self, topic: str) -> str:
        """A topic name relative to the node's namespace (``agent_3/state``)."""
        ns = self.get_namespace().rstrip("/")
        return topic[len(ns) + 1:] if topic.startswith(ns + "/") else topic

    def _want(self, name: str) -> None:
        topic = self.resolve_topic_name(name)
        if topic in self._subs or topic in self._pending:
            return
        parsed = parse_topic(self._relative(topic))
        if parsed is None or parsed[0]:
            self._pending.append(topic)  # type from the graph once a publisher appears
            return
        self._subscribe(topic, NETWORK_TYPES[parsed[2]])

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
        spec = SCHEDULE_QOS if self._relative(topic) == GAIN_SCHEDULE else RECORD_QOS
        self._types[topic] = ros_type
        channel = self.writer.new_channel_id()
        self._channel[topic] = channel
        self._topic_of[channel] = topic
        self._unseen.add(channel)
        self._late[topic] = 0
        if spec is SCHEDULE_QOS:
            self._schedules.add(channel)  # read: its scenario to the metadata, N if discovering
        # taken in batches with their DDS receive times, no wake per message (lpv_ros.drain)
        self._subs[topic] = self._inputs.subscribe(cls, topic, profile(spec), channel)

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
            for topic in graph:
                parsed = parse_topic(self._relative(topic))
                if parsed is not None and not parsed[0] and parsed[1] is not None:
                    self._want(topic)

    def _read_schedule(self, data: bytes) -> None:
        """Read a gain schedule, the only message ever deserialized.

        Its scenario goes into the bag's metadata, and N from it while discovering.
        """
        from rclpy.serialization import deserialize_message

        from lpv_msgs.msg import GainSchedule

        if data == self._schedule_seen:  # latched: the same message again
            return
        self._schedule_seen = data
        try:
            msg = deserialize_message(data, GainSchedule)
        except Exception as exc:  # a foreign schedule: keep discovering from the graph
            self.get_logger().warning(f"gain_schedule does not decode ({exc})")
            return
        self.writer.custom_data.update(scenario_metadata(msg))
        if self.discover:
            self._learn_followers(int(msg.num_followers))

    def _learn_followers(self, n: int) -> None:
        """Subscribe every topic of a network of N followers."""
        self.num_followers = n
        for name in network_topics(n):
            self._want(name)
        self.discover = False
        self.get_logger().info(f"gain schedule: N = {n}; recording all agent topics")

    # ------------------------------------------------------------------ writing
    def _taker(self):
        """The drain's handler: a message's channel, receive time and bytes into the chunk."""
        channels, times, data = self.writer.message_buffers()
        add_channel, add_time, add_data = channels.append, times.append, data.append

        def take(channel: int, cdr: bytes, received_ns: int) -> None:
            add_channel(channel)
            add_time(received_ns)
            add_data(cdr)

        return take

    def _count_late(self, channel: int, _cdr: bytes, _received_ns: int) -> None:
        self._late[self._topic_of[channel]] += 1

    def _add_topics(self, channels) -> None:
        """Add the bag topic of each channel of ``channels`` that has none yet."""
        for channel in self._unseen.intersection(channels):
            self._unseen.discard(channel)
            self._topics[channel] = self._bag_topic(self._topic_of[channel])

    def _bag_topic(self, topic: str):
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
        msgdef, _ = self.typestore.generate_msgdef(ros_type, ros_version=2)
        return self.writer.add_topic(topic, ros_type, msgdef, have, profiles,
                                     channel=self._channel[topic])

    def destroy_node(self) -> None:
        """Destroy the recorder and its drained inputs."""
        self._inputs.destroy()
        super().destroy_node()

    def drain(self) -> int:
        """Write every message queued on every topic, stamped by DDS at receipt.

        Returns
        -------
        int
            Messages taken.
        """
        if self.writer.closed:
            n = self._inputs.drain(self._count_late)
        else:
            n = self._inputs.drain(self._take)
            if n:
                channels, _times, data = self.writer.message_buffers()
                if self._unseen:  # a topic's first messages: its channel before the chunk
                    self._add_topics(channels[-n:])
                if self._schedules:
                    for i in range(len(channels) - n, len(channels)):
                        if channels[i] in self._schedules:
                            self._read_schedule(data[i])
                self.writer.commit()
        self.messages += n
        return n

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the file."""
        self._last_flush = time.monotonic()
        self.writer.flush()

    def housekeeping(self) -> None:
        """Periodic work of the main loop: flush chunks, poll the graph, signal readiness."""
        self.drain()
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
        if now - self._last_poll >= _GRAPH_POLL_SECONDS:
            self._poll_graph()
            self._report_matched()

    def _report_matched(self) -> None:
        """Say what the readers matched: on ``_matched`` and in the ready file (if set).

        Matched: a topic whose reader has matched a writer (this reader's own side of the
        match, a DDS count: no graph search) at some poll; a topic once matched is not
        counted again (at N = 1000, 2005 counts ten times a second were a tenth of a core).
        A plant started by hand waits for this report before step 0
        (:mod:`lpv_ros.matches`); ``lpv run`` waits for the ready file.
        """
        seen = self._matched
        before = len(seen)
        for t, sub in self._subs.items():
            if t not in seen and sub.get_publisher_count() > 0:
                seen.add(t)
        if len(seen) != before or self._reporter.last is None:
            self._reporter.report(reading=(self._relative(t) for t in seen))
        if self.ready_file:
            self._write_ready()

    def _write_ready(self) -> None:
        """(Re)write the ready file: bag, topics subscribed, matched and still pending."""
        matched = sorted(self._matched)
        state = (sorted(self._subs), matched, sorted(self._pending))
        if state == self._ready_state:
            return
        self._ready_state = state
        write_json_atomic(Path(self.ready_file), {"bag": str(self.path), "topics": state[0],
                                            "matched": matched, "pending": state[2]})

    def counts(self) -> dict:
        """Messages received and written per topic (relative names).

        Returns
        -------
        dict
            ``{"received": {topic: count}, "written": {topic: count}}`` over every
            subscribed topic: every message taken is written, but for those taken after
            the bag was closed (received only) and those of the open chunk (written at
            the next flush).
        """
        written = {t.name: t.count for t in self.writer.topics.values()}
        buffered = dict.fromkeys(self._late, 0)
        for channel in self.writer.message_buffers()[0]:
            buffered[self._topic_of[channel]] += 1
        topics = sorted(self._late)
        return {"received": {self._relative(t): written.get(t, 0) + buffered[t] + self._late[t]
                             for t in topics},
                "written": {self._relative(t): written.get(t, 0) for t in topics}}

    def close(self) -> dict:
        """Finalize the bag (MCAP summary, metadata.yaml) and write the counts file.

        Returns
        -------
        dict
            Messages written per topic (absolute names).
        """
        written = self.writer.close()
        if self.counts_file:
            write_json_atomic(Path(self.counts_file), self.counts())
        return written


#: The recorder's ROS parameters: (name, default, description); None: a string array, unset.
PARAMETERS = (
    ("output", "", "bag directory to create ('': rosbag2_<time>)"),
    ("topics", None, "topics to record (unset: the network's topics)"),
    ("num_followers", -1, "N for the default topics (-1: discover)"),
    ("chunk_size", CHUNK_SIZE, "bytes per MCAP chunk"),
    ("flush_period", 0.2, "seconds between chunk flushes"),
    ("max_bagfile_duration", 60.0, "seconds per MCAP file (a new file after; 0: one file)"),
    ("drain_time", 0.3, "quiet time before closing [s]"),
    ("drain_max", 10.0, "longest drain on shutdown [s]"),
    ("ready_file", "", "file written once subscribed"),
    ("counts_file", "", "JSON of received and written counts, at the end"),
    ("executor", spin.DEFAULT_EXECUTOR,
     "accepted as every node's: the recorder drains its topics in any case"),
)


def scenario_metadata(msg) -> dict:
    """The bag's ``custom_data`` of a GainSchedule: the scenario its proof carries.

    Parameters
    ----------
    msg : lpv_msgs.msg.GainSchedule
        A received schedule.

    Returns
    -------
    dict
        :data:`~lpv_bag.bag_types.SCENARIO_KEYS` -> string: name and hash always, the
        effective scenario (canonical JSON) when the proof carries one.
    """
    import json

    out = {SCENARIO_KEYS["name"]: str(msg.scenario), SCENARIO_KEYS["hash"]: str(msg.scenario_hash)}
    try:
        carried = json.loads(msg.proof).get("scenario") if msg.proof else None
    except (ValueError, AttributeError, RecursionError):
        carried = None  # not ours to judge here: the analysis checks the proof
    if isinstance(carried, dict):
        out[SCENARIO_KEYS["scenario"]] = json.dumps(carried, sort_keys=True,
                                                    separators=(",", ":"))
    return out


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then drain, finalize the bag and exit 0."""
    argv = sys.argv[1:] if args is None else args
    if help_requested(argv):
        print(parameters_help("ros2 run lpv_recorder record", PARAMETERS,
                              "Records the network's topics into a rosbag2 bag (MCAP)."))
        return 0
    # SIGINT/SIGTERM only counted: the first asks for a drained stop, the second for an
    # at-once one (a signal that came while the executable was starting counts too)
    stop = spin.Stopper().install()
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
        # every topic is taken by the drain, every DRAIN_SECONDS; the executor (parameter
        # services) is served every COLD_SECONDS
        executor = spin.make_executor(node.executor_kind)
        executor.add_node(node)
        serve_cold = _cold_server(executor)
        gc.collect()
        gc.freeze()  # what setup made is never scanned again by the collector
        _record(node, stop, serve_cold)
        _drain_until_quiet(node, stop, serve_cold)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # still finalize what was recorded
        print(f"record: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        _finish(node, executor, stop)
    return status


def _cold_server(executor):
    """A callable serving the executor's (parameter) work at most every COLD_SECONDS."""
    cold = spin.WaitLoop(executor, tuple)
    next_cold = 0.0

    def serve_cold() -> None:
        nonlocal next_cold
        if time.monotonic() >= next_cold:
            next_cold = time.monotonic() + spin.COLD_SECONDS
            cold.service()

    return serve_cold


def _record(node: BagRecorder, stop: spin.Stopper, serve_cold) -> None:
    """The main loop: drain and housekeep every DRAIN_SECONDS until a signal."""
    while not stop.count and rclpy.ok():
        time.sleep(DRAIN_SECONDS)
        node.housekeeping()
        serve_cold()


def _drain_until_quiet(node: BagRecorder, stop: spin.Stopper, serve_cold) -> None:
    """Take what is queued or still in flight until quiet (or the bound, or a 2nd signal)."""
    start = last_change = time.monotonic()
    seen = node.messages
    while stop.count < 2 and rclpy.ok():
        time.sleep(0.02)
        node.drain()
        serve_cold()
        now = time.monotonic()
        if node.messages != seen:
            seen, last_change = node.messages, now
        if now - last_change >= node.drain_time or now - start >= node.drain_max:
            break


def _finish(node: BagRecorder | None, executor, stop: spin.Stopper) -> None:
    """Finalize the bag, tear down the executor, node and context, restore the handlers."""
    if node is not None:
        counts = node.close()
        node.get_logger().info(f"bag {node.path} closed: {sum(counts.values())} messages "
                               f"on {sum(1 for c in counts.values() if c)} topics")
    if executor is not None:
        executor.shutdown()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    stop.restore()


if __name__ == "__main__":
    sys.exit(main())

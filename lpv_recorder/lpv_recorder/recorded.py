# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What the recorder records: its subscriptions, their bag channels and topics, the counts.

:class:`RecordedTopics` holds, per subscribed topic, its type, its bag channel (reserved
when the subscription is made), the bag topic (made at the topic's first message, with
the QoS profiles its publishers offer then) and the messages taken after the bag was
closed; it subscribes to the topics the graph makes known (a named topic's type once a
publisher appears; while discovering, every agent topic of the namespace).
:func:`scenario_metadata` is the bag's ``custom_data`` of a gain schedule.
"""

from __future__ import annotations

import json
from importlib import import_module

from rclpy.qos import QoSProfile

from lpv_bag.bag_types import NETWORK_TYPES, SCENARIO_KEYS
from lpv_bag.bag_writer import qos_dict
from lpv_ros.qos import profile
from lpv_ros.topics import GAIN_SCHEDULE, RECORD_QOS, SCHEDULE_QOS, network_topics, parse_topic

__all__ = ["RecordedTopics", "bag_qos", "message_class", "scenario_metadata"]


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def bag_qos(q: QoSProfile) -> dict:
    """An rclpy QoSProfile as the bag's metadata stores it."""
    return qos_dict(q.history.name.lower(), q.depth, q.reliability.name.lower(),
                    q.durability.name.lower(), _duration(q.deadline), _duration(q.lifespan),
                    q.liveliness.name.lower(), _duration(q.liveliness_lease_duration),
                    q.avoid_ros_namespace_conventions)


def message_class(ros_type: str) -> type:
    """Import the Python class of ``pkg/msg/Name``."""
    pkg, kind, name = ros_type.split("/")
    return getattr(import_module(f"{pkg}.{kind}"), name)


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
    out = {SCENARIO_KEYS["name"]: str(msg.scenario), SCENARIO_KEYS["hash"]: str(msg.scenario_hash)}
    try:
        carried = json.loads(msg.proof).get("scenario") if msg.proof else None
    except (ValueError, AttributeError, RecursionError):
        carried = None  # not ours to judge here: the analysis checks the proof
    if isinstance(carried, dict):
        out[SCENARIO_KEYS["scenario"]] = json.dumps(carried, sort_keys=True,
                                                    separators=(",", ":"))
    return out


class RecordedTopics:
    """The recorder's subscriptions, each with its bag channel and (once seen) bag topic.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder (names, graph, logger).
    inputs : lpv_ros.drain.DrainedInputs
        Where the subscriptions are made (taken in batches, no wake per message).
    writer : lpv_bag.bag_writer.BagWriter
        The bag (channel ids, topics).
    typestore : rosbags typestore
        Definitions and type hashes of the recorded types.
    once : lpv_ros.node_base.Once
        Says a refused topic once.
    discover : bool
        Subscribe to every agent topic the graph shows (N not known yet).
    """

    def __init__(self, node, inputs, writer, typestore, once, discover: bool) -> None:
        self.node, self.inputs, self.writer = node, inputs, writer
        self.typestore, self.once = typestore, once
        #: subscribe to the agent topics as they appear (until N is known)
        self.discover = discover
        self.subs: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.channel: dict[str, int] = {}  # subscribed topic -> its bag channel id
        self.topic_of: dict[int, str] = {}
        self.bag_topics: dict[int, object] = {}  # channel id -> BagTopic, from its 1st message
        self.unseen: set[int] = set()  # channels whose topic is not in the bag yet
        self.late: dict[str, int] = {}  # messages taken after the bag was closed
        self.schedules: set[int] = set()  # channels of gain_schedule topics
        self.pending: list[str] = []  # named topics whose type is not known yet

    def relative(self, topic: str) -> str:
        """A topic name relative to the node's namespace (``agent_3/state``)."""
        ns = self.node.get_namespace().rstrip("/")
        return topic[len(ns) + 1:] if topic.startswith(ns + "/") else topic

    def want(self, name: str) -> None:
        """Subscribe to ``name`` (its type from the network's, else once the graph has it)."""
        topic = self.node.resolve_topic_name(name)
        if topic in self.subs or topic in self.pending:
            return
        parsed = parse_topic(self.relative(topic))
        if parsed is None or parsed[0]:
            self.pending.append(topic)  # type from the graph once a publisher appears
            return
        self.subscribe(topic, NETWORK_TYPES[parsed[2]])

    def subscribe(self, topic: str, ros_type: str) -> None:
        """Subscribe to ``topic`` and reserve its bag channel (a type we cannot record: said)."""
        try:
            cls = message_class(ros_type)
        except (ImportError, AttributeError, ValueError):
            self.once(topic, f"{topic}: message type {ros_type} is not importable: not "
                      "recorded", level="error")
            return
        if ros_type not in self.typestore.fielddefs:
            self.once(topic, f"{topic}: no definition of {ros_type} (install its package's "
                      ".msg files): not recorded", level="error")
            return
        spec = SCHEDULE_QOS if self.relative(topic) == GAIN_SCHEDULE else RECORD_QOS
        self.types[topic] = ros_type
        channel = self.writer.new_channel_id()
        self.channel[topic] = channel
        self.topic_of[channel] = topic
        self.unseen.add(channel)
        self.late[topic] = 0
        if spec is SCHEDULE_QOS:
            self.schedules.add(channel)  # read: its scenario to the metadata, N if discovering
        # taken in batches with their DDS receive times, no wake per message (lpv_ros.drain)
        self.subs[topic] = self.inputs.subscribe(cls, topic, profile(spec), channel)

    def poll_graph(self) -> None:
        """Subscribe to what the graph now makes known.

        Pending topics whose type has appeared, and (while discovering) every agent topic
        of the namespace.
        """
        if not self.pending and not self.discover:
            return
        graph = dict(self.node.get_topic_names_and_types())
        for topic in list(self.pending):
            types = graph.get(topic)
            if types:
                self.pending.remove(topic)
                self.subscribe(topic, types[0])
        if self.discover:
            for topic in graph:
                parsed = parse_topic(self.relative(topic))
                if parsed is not None and not parsed[0] and parsed[1] is not None:
                    self.want(topic)

    def learn_followers(self, n: int) -> None:
        """Subscribe every topic of a network of N followers (discovery ends)."""
        for name in network_topics(n):
            self.want(name)
        self.discover = False

    # ------------------------------------------------------------------ bag topics
    def add_topics(self, channels) -> None:
        """Add the bag topic of each channel of ``channels`` that has none yet."""
        for channel in self.unseen.intersection(channels):
            self.unseen.discard(channel)
            self.bag_topics[channel] = self._bag_topic(self.topic_of[channel])

    def prepare(self, topics) -> None:
        """Add the bag topic of each of ``topics`` whose writers the graph shows already.

        Called as the topics' readers match, before the run's first step: the channel
        and schema records and the graph look-up of a topic's offered QoS then cost
        nothing at its first message.  Measured: realtime at N = 20, the recorder's
        first messages of 45 topics (at the run's real-time priority) made steps 0-9
        late (0.7-0.8 % of the controls of a 5 s run), none without the recorder.  A
        topic whose writers the graph does not show yet is added at its first message,
        as before.
        """
        for topic in topics:
            channel = self.channel.get(topic)
            if channel is None or channel not in self.unseen:
                continue
            offered = self._offered(topic)
            if offered:
                self.unseen.discard(channel)
                self.bag_topics[channel] = self._bag_topic(topic, offered)

    def _offered(self, topic: str) -> list:
        node = self.node
        return [i for i in node.get_publishers_info_by_topic(topic)
                if i.node_name != node.get_name() or i.node_namespace != node.get_namespace()]

    def _bag_topic(self, topic: str, offered: list | None = None):
        ros_type = self.types[topic]
        offered = self._offered(topic) if offered is None else offered
        profiles = [bag_qos(i.qos_profile) for i in offered]
        if not profiles:  # the publisher left already: store what we subscribed with
            profiles = [bag_qos(self.subs[topic].qos_profile)]
        have = self.typestore.hash_rihs01(ros_type)
        for i in offered:
            theirs = getattr(i, "topic_type_hash", None)
            if theirs is not None and str(theirs).startswith("RIHS01_") and str(theirs) != have:
                self.node.get_logger().warning(f"{topic}: publisher {i.node_name} has type "
                                               f"hash {theirs}, the installed definition {have}")
        msgdef, _ = self.typestore.generate_msgdef(ros_type, ros_version=2)
        return self.writer.add_topic(topic, ros_type, msgdef, have, profiles,
                                     channel=self.channel[topic])

    def count_late(self, channel: int, _cdr: bytes, _received_ns: int) -> None:
        """The drain's handler once the bag is closed: the message is counted, not written."""
        self.late[self.topic_of[channel]] += 1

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
        buffered = dict.fromkeys(self.late, 0)
        for channel in self.writer.message_buffers()[0]:
            buffered[self.topic_of[channel]] += 1
        topics = sorted(self.late)
        return {"received": {self.relative(t): written.get(t, 0) + buffered[t] + self.late[t]
                             for t in topics},
                "written": {self.relative(t): written.get(t, 0) for t in topics}}

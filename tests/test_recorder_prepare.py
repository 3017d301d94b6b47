# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The recorder adds a topic to the bag as its reader matches, not at its first message.

Measured (bench/RESULTS.md): in a realtime run the recorder's work at the first message
of every topic (the graph look-up of the offered QoS, the schema and channel records), at
the run's real-time priority, made the first steps' controls late.  RecordedTopics.prepare
adds the bag topics of matched topics whose writers the graph shows; the others still
come at their first message, and nothing is added twice.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
from rclpy.qos import QoSProfile  # noqa: E402

from lpv_bag.bag_types import make_typestore  # noqa: E402
from lpv_recorder.recorded import RecordedTopics  # noqa: E402


class _Info:
    def __init__(self) -> None:
        self.node_name, self.node_namespace = "plant_sim", "/"
        self.qos_profile = QoSProfile(depth=100)
        self.topic_type_hash = None


class _Node:
    """The recorder node's graph: writers known for some topics only."""

    def __init__(self, known: set[str]) -> None:
        self.known, self.looks = known, 0

    def get_name(self) -> str:
        return "recorder"

    def get_namespace(self) -> str:
        return "/"

    def resolve_topic_name(self, name: str) -> str:
        return name if name.startswith("/") else "/" + name

    def get_publishers_info_by_topic(self, topic: str) -> list:
        self.looks += 1
        return [_Info()] if topic in self.known else []


class _Sub:
    qos_profile = QoSProfile(depth=1000)


class _Inputs:
    def subscribe(self, *_args):
        return _Sub()


class _Writer:
    def __init__(self) -> None:
        self.added: list[str] = []
        self._next = 1

    def new_channel_id(self) -> int:
        self._next += 1
        return self._next - 1

    def add_topic(self, name, *_args, channel=None):
        assert name not in self.added, f"{name} added twice"
        self.added.append(name)
        return (name, channel)


def test_matched_topics_with_known_writers_are_added_before_their_first_message():
    node, writer = _Node({"/agent_1/state"}), _Writer()
    topics = RecordedTopics(node, _Inputs(), writer, make_typestore(required=True),
                            lambda *a, **k: None, discover=False)
    topics.want("agent_1/state")
    topics.want("agent_2/state")
    a, b = topics.channel["/agent_1/state"], topics.channel["/agent_2/state"]
    topics.prepare(["/agent_1/state", "/agent_2/state"])
    assert writer.added == ["/agent_1/state"]  # the graph shows no writer of agent_2 yet
    assert a in topics.bag_topics and a not in topics.unseen and b in topics.unseen
    topics.add_topics([a, b])  # the first messages of both: only agent_2's is new
    assert writer.added == ["/agent_1/state", "/agent_2/state"]
    assert not topics.unseen
    looks = node.looks
    topics.prepare(["/agent_1/state", "/agent_2/state"])  # nothing left to prepare
    assert node.looks == looks and len(writer.added) == 2

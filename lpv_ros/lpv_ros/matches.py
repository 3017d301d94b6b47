# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Each node's own side of the run's matches, reported on ``_matched`` for a plant started by hand.

DDS matches a writer and a reader on each side on its own: the plant's writer of a state
topic may have matched the recorder's reader while that reader has not matched the
writer yet (what is published meanwhile is lost to it, measured: up to 900 steps of the
README's hand-run network), and the plant cannot see the other side, nor whether an
agent's control writer has matched the recorder.  ``lpv run`` learns both from files
(``lpv_bringup.readiness``); a plant started by hand learns them from ``_matched``
(:data:`lpv_ros.topics.MATCHED`, latched): the recorder reports its readers that have
matched a writer, each agent process the fewest readers its control writers have
matched (:class:`MatchReporter`), and the plant keeps the newest report of each node
(:class:`MatchBoard`) and waits on them (``plant_sim.readiness.NetworkGate``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from lpv_msgs.msg import EndpointMatches
from lpv_ros.qos import profile
from lpv_ros.topics import MATCHED, MATCHED_QOS

__all__ = ["MatchReport", "MatchReporter", "MatchBoard"]


@dataclass(frozen=True)
class MatchReport:
    """One node's report (:class:`lpv_msgs.msg.EndpointMatches`) as plain data."""

    node: str
    reading: frozenset[str] = frozenset()  # topics (relative) whose reader matched a writer
    followers: tuple[int, ...] = ()  # the followers whose control writers the node holds
    control_readers_min: int = 0  # the fewest readers one of those writers has matched


class MatchReporter:
    """Publish this node's :class:`MatchReport` on ``_matched`` whenever it changes.

    Parameters
    ----------
    node : rclpy.node.Node
        The reporting node; its name goes into every report.
    """

    def __init__(self, node) -> None:
        self.node = node
        self.publisher = node.create_publisher(EndpointMatches, MATCHED, profile(MATCHED_QOS))
        self.last: MatchReport | None = None
        #: reports published (each a change)
        self.published = 0

    def report(self, reading: Iterable[str] = (), followers: Sequence[int] = (),
               control_readers_min: int = 0) -> bool:
        """Publish the report if it differs from the last one; return whether it did."""
        now = MatchReport(self.node.get_name(), frozenset(reading),
                          tuple(int(i) for i in followers), max(0, int(control_readers_min)))
        if now == self.last:
            return False
        self.publisher.publish(EndpointMatches(
            node=now.node, reading=sorted(now.reading), followers=list(now.followers),
            control_readers_min=now.control_readers_min))
        self.last = now
        self.published += 1
        return True


class MatchBoard:
    """The newest :class:`MatchReport` of every node on ``_matched`` (the plant's side).

    Its reader keeps ``reporters`` samples: the topic has one latched sample per writer,
    and a reader that joins gets all of them at once; with depth 1 (the writers') each
    overwrote the last in the reader's queue, so a plant started after the recorder and an
    agent process kept only one of their reports and waited for the other for ever
    (measured: 2 of 3 runs of tests/test_network_multiprocess.py at one point).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that subscribes (its executor delivers the reports).
    reporters : int
        The most nodes that may report (every follower alone, the recorder, a few more).
    """

    def __init__(self, node, reporters: int = 64) -> None:
        self.reports: dict[str, MatchReport] = {}
        spec = replace(MATCHED_QOS, depth=max(MATCHED_QOS.depth, int(reporters)))
        self.subscription = node.create_subscription(EndpointMatches, MATCHED, self.take,
                                                     profile(spec))

    def take(self, msg: EndpointMatches) -> None:
        """Keep ``msg`` as its node's newest report."""
        self.reports[msg.node] = MatchReport(msg.node, frozenset(msg.reading),
                                             tuple(int(i) for i in msg.followers),
                                             int(msg.control_readers_min))

    def control_readers(self) -> dict[int, int]:
        """Follower -> the readers its control writer has matched, by the newest reports."""
        out: dict[int, int] = {}
        for r in self.reports.values():
            for i in r.followers:
                out[i] = max(out.get(i, 0), r.control_readers_min)
        return out

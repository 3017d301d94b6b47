# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The ``ros2 node`` and ``ros2 topic`` verbs of the ``ros2`` stand-in, on rclpy's graph API.

Each verb prints what ros2cli (Jazzy) prints: the same lines, the same YAML of a message
(each one ended by a ``---`` line), the same rate lines; :mod:`lpv_ros.introspect` parses
the command line and runs one of them on a :class:`~lpv_ros.introspect_graph.Graph`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from lpv_ros.introspect_graph import Graph
from lpv_ros.introspect_messages import (
    CliError,
    is_message,
    message_class,
    message_to_yaml,
    message_to_yaml_list,
    plain_value,
)

__all__ = ["node_list", "topic_list", "topic_info", "topic_echo", "topic_hz", "RateMeter"]


def node_list(args: argparse.Namespace, graph: Graph) -> int:
    """``ros2 node list``: full node names, sorted, hidden ones only with ``-a``."""
    names = sorted(ns.rstrip("/") + "/" + name
                   for name, ns in graph.node.get_node_names_and_namespaces()
                   if args.all or (name and not name.startswith("_")))
    if args.count_nodes:
        print(len(names))
        return 0
    if len(set(names)) < len(names):
        print("WARNING: Be aware that there are nodes in the graph that share an exact "
              "name, which can have unintended side effects.", file=sys.stderr)
    for name in names:
        print(name)
    return 0


def topic_list(args: argparse.Namespace, graph: Graph) -> int:
    """``ros2 topic list``: topic names, ``-t`` with their types, ``-v`` with counts."""
    topics = graph.topics(include_hidden=args.include_hidden_topics)
    if args.count_topics:
        print(len(topics))
        return 0
    if args.verbose:
        for kind, count in (("publisher", graph.node.count_publishers),
                            ("subscriber", graph.node.count_subscribers)):
            lines = ["Published topics:" if kind == "publisher" else "Subscribed topics:"]
            for name, types in topics:
                n = count(name)
                if n:
                    lines.append(f" * {name} [{', '.join(types)}] {n} {kind}"
                                 + ("s" if n > 1 else ""))
            print("\n".join(lines) + "\n")
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def topic_info(args: argparse.Namespace, graph: Graph) -> int:
    """``ros2 topic info``: type and endpoint counts, ``-v`` each endpoint in full."""
    topic = graph.expand(args.topic_name)
    types = graph.topic_types(topic)
    if types is None:
        raise CliError(f"Unknown topic '{topic}'")
    end = "\n\n" if args.verbose else "\n"
    # ros2cli prints one type bare and several as a Python list.
    print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
    print(f"Publisher count: {graph.node.count_publishers(topic)}", end=end)
    if args.verbose:
        for info in graph.node.get_publishers_info_by_topic(topic):
            print(info, end=end)
    print(f"Subscription count: {graph.node.count_subscribers(topic)}", end=end)
    if args.verbose:
        for info in graph.node.get_subscriptions_info_by_topic(topic):
            print(info, end=end)
    return 0


def _graph_type(graph: Graph, topic: str, verb: str) -> str:
    """Return the one type of ``topic`` in the graph; a CliError says why there is none."""
    types = graph.topic_types(topic)
    if types is None:
        hint = " (pass its type to wait for it)" if verb == "echo" else ""
        raise CliError(f"Could not determine the type for the passed topic '{topic}': it is "
                       f"not in the graph of ROS_DOMAIN_ID "
                       f"{graph.context.get_domain_id()}{hint}")
    if len(types) > 1:
        raise CliError(f"Cannot {verb} topic '{topic}', as it contains more than one type: "
                       f"[{', '.join(types)}]")
    return types[0]


def _echo_qos(args: argparse.Namespace, graph: Graph, topic: str) -> Any:
    """ros2cli's choice: the options if any, else sensor_data matched to the publishers."""
    from rclpy.qos import (
        QoSDurabilityPolicy,
        QoSHistoryPolicy,
        QoSPresetProfiles,
        QoSReliabilityPolicy,
    )

    qos = QoSPresetProfiles.get_from_short_key(args.qos_profile)
    explicit = (args.qos_reliability, args.qos_durability, args.qos_history, args.qos_depth)
    if any(v is not None for v in explicit):
        if args.qos_reliability is not None:
            qos.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
        if args.qos_durability is not None:
            qos.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
        if args.qos_history is not None:
            qos.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
        if args.qos_depth is not None:
            qos.depth = args.qos_depth
        return qos
    pubs = graph.node.get_publishers_info_by_topic(topic)
    if not pubs:
        return qos
    # Ask for reliable / transient-local only if every publisher offers it (else one
    # publisher would not match).
    reliable = sum(p.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE for p in pubs)
    latched = sum(p.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
    qos.reliability = (QoSReliabilityPolicy.RELIABLE if reliable == len(pubs)
                       else QoSReliabilityPolicy.BEST_EFFORT)
    qos.durability = (QoSDurabilityPolicy.TRANSIENT_LOCAL if latched == len(pubs)
                      else QoSDurabilityPolicy.VOLATILE)
    for n, what in ((reliable, "QoSReliabilityPolicy.RELIABLE"),
                    (latched, "QoSDurabilityPolicy.TRANSIENT_LOCAL")):
        if 0 < n < len(pubs):
            print(f"Some, but not all, publishers are offering {what}: falling back to the "
                  "policy that connects to all publishers", file=sys.stderr)
    return qos


def _select_field(msg: Any, path: list[str]) -> Any:
    for name in path:
        try:
            msg = getattr(msg, name)
        except AttributeError:
            raise CliError(f"Invalid field '{'.'.join(path)}': the message has no "
                           f"field '{name}'") from None
    return msg


def topic_echo(args: argparse.Namespace, graph: Graph) -> int:
    """``ros2 topic echo``: each message as YAML and a ``---`` line, until Ctrl-C."""
    topic = graph.expand(args.topic_name)
    type_name = args.message_type or _graph_type(graph, topic, "echo")
    cls = message_class(type_name)
    field = [f for f in (args.field or "").split(".") if f]
    if args.field is not None and not field:
        raise CliError(f"Invalid field value '{args.field}'")
    limit = None if args.full_length else args.truncate_length
    qos = _echo_qos(args, graph, topic)
    received = 0

    def show(msg: Any) -> None:
        nonlocal received
        if args.once and received:
            return
        value = _select_field(msg, field)
        if is_message(value):
            text = message_to_yaml(value, truncate_length=limit, no_arr=args.no_arr,
                                   no_str=args.no_str, flow_style=args.flow_style)
        else:  # a field that is no message prints as its value (ros2cli's raw path)
            plain = plain_value(value, None, limit, args.no_arr, args.no_str)
            text = (f"{plain}\n" if not isinstance(plain, list) else
                    message_to_yaml_list(plain, args.flow_style))
        sys.stdout.write(text + "---\n")
        sys.stdout.flush()
        received += 1

    graph.node.create_subscription(cls, topic, show, qos)
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    while not graph.stop.stopped and not (args.once and received):
        if deadline is not None and time.monotonic() >= deadline:
            break
        graph.spin_once()
    return 0



class RateMeter:
    """ros2cli's ``topic hz`` statistics over the last ``window`` intervals.

    Parameters
    ----------
    window : int
        Number of inter-arrival intervals kept.
    clock : callable
        Nanosecond clock (monotonic: rates are immune to wall-clock steps).
    """

    def __init__(self, window: int, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.deltas: deque[int] = deque(maxlen=window)
        self.clock = clock
        self.last_arrival = -1
        self.last_printed = 0

    def arrived(self, *_msg: Any) -> None:
        """Record one message's arrival (a subscription callback)."""
        now = self.clock()
        if self.last_arrival >= 0:
            self.deltas.append(now - self.last_arrival)
        self.last_arrival = now

    def report(self) -> str | None:
        """Return the two lines of a report once per second of arrivals, else None.

        As ros2cli: nothing before two messages, nothing at the first chance (it only
        marks the time), then a report when the newest message is a second or more
        newer than the one of the last report.
        """
        if not self.deltas:
            return None
        if self.last_printed == 0:
            self.last_printed = self.last_arrival
            return None
        if self.last_arrival < self.last_printed + 1_000_000_000:
            return None
        self.last_printed = self.last_arrival
        n = len(self.deltas)
        mean = sum(self.deltas) / n
        rate = 1.0 / mean if mean > 0 else 0.0
        std = math.sqrt(sum((d - mean) ** 2 for d in self.deltas) / n)
        return (f"average rate: {rate * 1e9:.3f}\n"
                f"\tmin: {min(self.deltas) * 1e-9:.3f}s max: {max(self.deltas) * 1e-9:.3f}s "
                f"std dev: {std * 1e-9:.5f}s window: {n}")


def topic_hz(args: argparse.Namespace, graph: Graph) -> int:
    """``ros2 topic hz``: the receiving rate, two lines about once a second, until Ctrl-C."""
    from rclpy.qos import qos_profile_sensor_data

    topic = graph.expand(args.topic_name)
    cls = message_class(_graph_type(graph, topic, "hz"))
    meter = RateMeter(args.window_size)
    # raw: only the arrival time matters, no message is deserialized.
    graph.node.create_subscription(cls, topic, meter.arrived, qos_profile_sensor_data,
                                   raw=True)
    while not graph.stop.stopped:
        graph.spin_once()
        lines = meter.report()
        if lines is not None:
            print(lines, flush=True)
    return 0


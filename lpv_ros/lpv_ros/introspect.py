# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``ros2 node`` and ``ros2 topic`` introspection on rclpy's graph API, without ros2cli.

The project's ``ros2`` stand-in (``tools/ros2``, for a venv whose ROS 2 comes from PyPI
wheels) runs this module with the venv's interpreter for these verbs:

- ``ros2 node list [-a] [-c]``
- ``ros2 topic list [-t] [-c] [-v] [--include-hidden-topics]``
- ``ros2 topic info TOPIC [-v]``
- ``ros2 topic echo TOPIC [TYPE] [--once] [--field F] [--qos-reliability R] ...``
- ``ros2 topic hz TOPIC [--window N]``

Their output is ros2cli's (Jazzy): the same lines, the same YAML of a message (each one
ended by a ``---`` line), the same rate lines. Each verb first spins a hidden node
(``_ros2cli_<pid>``) until the graph is stable (:meth:`Graph._discover`), where ros2cli
without its daemon spins a fixed ``--spin-time``; ROS_DOMAIN_ID and
ROS_AUTOMATIC_DISCOVERY_RANGE apply as for any rclpy node. docs/deployment.md describes
the verbs for users.

Exit status: 0 on success; 1 with one line on stderr for bad input (unknown topic, invalid
type, a ROS error); 2 for a usage error; 130 after SIGINT (Ctrl-C) and 143 after SIGTERM
in ``echo`` and ``hz``, with no traceback (ros2cli returns 2 there; 128 + the signal is
the shell's convention and the one ``lpv run`` follows).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any

__all__ = ["CliError", "main", "message_class", "message_to_plain", "message_to_yaml"]

#: ros2cli's default ``--truncate-length`` of ``topic echo``.
DEFAULT_TRUNCATE_LENGTH = 128
#: ros2cli's default ``--window`` of ``topic hz``.
DEFAULT_WINDOW = 10000
#: Discovery without ``--spin-time``: spin at least MIN_SPIN s, then until the graph has not
#: changed for SETTLE s, at most MAX_SPIN s (a loaded host still ends in bounded time).
MIN_SPIN, SETTLE, MAX_SPIN = 1.0, 0.5, 5.0
#: ... and while no other node is seen, at least EMPTY_SPIN s: Fast DDS participants
#: re-announce every 3 s, so one that missed this node's first announcements (measured on
#: a loaded localhost: up to 3.3 s) is seen within that time.
EMPTY_SPIN = 3.5
#: Longest wait of one executor turn [s]: how soon a signal or a deadline is seen.
TURN = 0.1
#: The verbs implemented here, by command.
VERBS = {"node": ("list",), "topic": ("echo", "hz", "info", "list")}
#: The values of the ``--qos-*`` options (rclpy's short keys, as ros2cli offers them).
QOS_PROFILES = ("system_default", "sensor_data", "services_default", "parameters",
                "parameter_events", "action_status_default", "best_available")
QOS_RELIABILITY = ("system_default", "reliable", "best_effort", "best_available")
QOS_DURABILITY = ("system_default", "transient_local", "volatile", "best_available")
QOS_HISTORY = ("system_default", "keep_last", "keep_all")


class CliError(Exception):
    """Bad input or a ROS error: its message goes to stderr as one line, exit status 1."""


class StopFlag:
    """Records SIGINT/SIGTERM instead of raising, so the verbs' loops end cleanly."""

    def __init__(self) -> None:
        self.signum = 0
        self._previous: dict[int, Any] = {}

    def install(self) -> StopFlag:
        """Handle SIGINT and SIGTERM in this process from now on; returns ``self``."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum: int, _frame: Any) -> None:
        self.signum = self.signum or signum

    def __bool__(self) -> bool:
        return self.signum != 0


# --- messages: type lookup and ros2cli's YAML ---------------------------------------------

def message_class(type_name: str) -> type:
    """Return the Python class of an interface type named ``pkg/msg/Name`` or ``pkg/Name``.

    Parameters
    ----------
    type_name : str
        The type as the graph names it (``lpv_msgs/msg/SchedulingParameter``) or in
        ros2cli's short form (``lpv_msgs/SchedulingParameter``).

    Returns
    -------
    type
        The generated message class.

    Raises
    ------
    CliError
        If the name is malformed or no such message is installed.
    """
    invalid = CliError(f"The passed message type is invalid: '{type_name}'")
    try:  # ros2cli's resolver where it is installed
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    if get_message is not None:
        try:
            return get_message(type_name)
        except (AttributeError, ModuleNotFoundError, ValueError):
            raise invalid from None
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(p.isidentifier() for p in parts):
        raise invalid
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise invalid from None
    cls = getattr(module, name, None)
    if not isinstance(cls, type) or not hasattr(cls, "get_fields_and_field_types"):
        raise invalid
    return cls


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES")


def _type_label(value_type: Any) -> str:
    """Return the element type of an array field as ros2cli's ``--no-arr`` names it."""
    from rosidl_parser import definition as d

    if isinstance(value_type, d.BasicType):
        return value_type.typename
    if isinstance(value_type, d.AbstractWString):
        return "wstring"
    if isinstance(value_type, d.AbstractString):
        return "string"
    if isinstance(value_type, d.NamespacedType):
        return "/".join(value_type.namespaced_name())
    if isinstance(value_type, d.NamedType):
        return value_type.name
    return "unknown"


def _array_summary(value: Any, slot_type: Any) -> str:
    """``<array type: T[n]>`` / ``<sequence type: T, length: n>`` (ros2cli's ``--no-arr``)."""
    try:
        from rosidl_parser import definition as d
    except ImportError:  # no field types at hand: the length alone
        return f"<sequence length: {len(value)}>"
    label = _type_label(slot_type.value_type)
    if isinstance(slot_type, d.Array):
        return f"<array type: {label}[{slot_type.size}]>"
    if isinstance(slot_type, d.BoundedSequence):
        return f"<sequence type: {label}[{slot_type.maximum_size}], length: {len(value)}>"
    return f"<sequence type: {label}, length: {len(value)}>"


def _plain(value: Any, slot_type: Any, limit: int | None, no_arr: bool, no_str: bool) -> Any:
    """One field value as plain Python data (dict, list, str, int, float, bool)."""
    import array

    import numpy

    if _is_message(value):
        return message_to_plain(value, truncate_length=limit, no_arr=no_arr, no_str=no_str)
    if isinstance(value, bytes):  # byte fields print as characters, like ros2cli
        cut = limit is not None and len(value) > limit
        text = "".join(chr(c) for c in (value[:limit] if cut else value))
        return text + "..." if cut else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:limit] + "..." if limit is not None and len(value) > limit else value
    if isinstance(value, list | tuple | array.array | numpy.ndarray):
        if no_arr and slot_type is not None:
            return _array_summary(value, slot_type)
        cut = limit is not None and len(value) > limit
        items = [_plain(v, None, limit, no_arr, no_str) for v in (value[:limit] if cut else value)]
        return items + ["..."] if cut else items
    if isinstance(value, numpy.generic):  # an element of a numpy array
        return value.item()
    return value


def message_to_plain(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                     no_str: bool = False) -> dict:
    """Return a message as a dict of plain values, its fields in the ``.msg`` file's order.

    Parameters
    ----------
    msg : message
        A generated ROS message.
    truncate_length : int, optional
        Strings, bytes and arrays longer than this are cut there and end in ``'...'``.
    no_arr, no_str : bool
        Replace array and string fields by a summary (ros2cli's ``--no-arr``/``--no-str``).

    Returns
    -------
    dict
        Field name to value; nested messages are dicts, arrays lists.
    """
    return {name: _plain(getattr(msg, name), slot, truncate_length, no_arr, no_str)
            for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES)}


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """Return a message as ``ros2 topic echo`` prints it (without the ``---`` line).

    rosidl_runtime_py's ``message_to_yaml`` (what ros2cli calls) where it is installed,
    else the same YAML from :func:`message_to_plain`: block style, fields in order, nested
    messages indented, arrays one ``- item`` a line, no line wrapping.

    Parameters
    ----------
    msg : message
        A generated ROS message.
    truncate_length : int, optional
        As in :func:`message_to_plain`.
    no_arr, no_str : bool
        As in :func:`message_to_plain`.
    flow_style : bool
        YAML flow style for collections (ros2cli's ``--flow-style``).

    Returns
    -------
    str
        The YAML text, ending in a newline.
    """
    try:
        from rosidl_runtime_py.convert import message_to_yaml as ros_yaml
    except ImportError:
        ros_yaml = None
    if ros_yaml is not None:
        return ros_yaml(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str,
                        flow_style=flow_style)
    import yaml

    data = message_to_plain(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.dump(data, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)


# --- the graph --------------------------------------------------------------------------

def _hidden(name: str) -> bool:
    """Tell a hidden name: one of its tokens starts with ``_`` (ros2cli's rule)."""
    return any(token.startswith("_") for token in name.split("/"))


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


class Graph:
    """A hidden rclpy node on its own context that has spun until discovery settled.

    Parameters
    ----------
    stop : StopFlag
        Ends the discovery early (a signal arrived).
    spin_time : float, optional
        Spin exactly this long (ros2cli's ``--spin-time``); None: until the graph is
        stable (see :data:`MIN_SPIN`).
    """

    def __init__(self, stop: StopFlag, spin_time: float | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.stop = stop
        self.context = rclpy.Context()
        try:
            # No rclpy signal handlers: StopFlag owns SIGINT/SIGTERM.
            rclpy.init(args=[], context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(f"_ros2cli_{os.getpid()}", context=self.context,
                                          start_parameter_services=False)
        except Exception as err:  # an invalid ROS_DOMAIN_ID, an RMW that fails to load
            self.context.try_shutdown()
            raise CliError(f"cannot start a ROS 2 node: {_first_line(err)}") from None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._discover(spin_time)

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Destroy the node and shut the context down (idempotent)."""
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()

    def spin_once(self) -> None:
        """Run one callback, waiting at most :data:`TURN` seconds for one."""
        self.executor.spin_once(timeout_sec=TURN)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` (or until a signal)."""
        end = time.monotonic() + seconds
        while not self.stop and time.monotonic() < end:
            self.spin_once()

    def _signature(self) -> tuple:
        """Return what discovery can still change: nodes, topics, types, endpoint counts."""
        topics = self.node.get_topic_names_and_types()
        counts = [(n, self.node.count_publishers(n), self.node.count_subscribers(n))
                  for n, _ in topics]
        return (sorted(self.node.get_node_names_and_namespaces()),
                sorted((n, tuple(t)) for n, t in topics), counts)

    def _discover(self, spin_time: float | None) -> None:
        if spin_time is not None:
            self.spin_for(spin_time)
            return
        start = time.monotonic()
        last, changed = self._signature(), start
        while not self.stop:
            self.spin_once()
            now, sig = time.monotonic(), self._signature()
            if sig != last:
                last, changed = sig, now
            alone = len(sig[0]) <= 1  # only this node: nothing discovered yet
            least = EMPTY_SPIN if alone else MIN_SPIN
            if now - start >= MAX_SPIN or (now - start >= least and now - changed >= SETTLE):
                return

    def expand(self, topic: str) -> str:
        """Return the fully qualified name of ``topic`` (relative names start at ``/``)."""
        from rclpy.exceptions import InvalidTopicNameException
        from rclpy.expand_topic_name import expand_topic_name
        from rclpy.validate_full_topic_name import validate_full_topic_name

        try:
            name = expand_topic_name(topic, self.node.get_name(), self.node.get_namespace())
            validate_full_topic_name(name)
        except (ValueError, InvalidTopicNameException) as err:
            raise CliError(f"invalid topic name '{topic}': {_first_line(err)}") from None
        return name

    def topics(self, include_hidden: bool = True) -> list[tuple[str, list[str]]]:
        """Return the topic names and their types, sorted by name."""
        return sorted((n, list(t)) for n, t in self.node.get_topic_names_and_types()
                      if include_hidden or not _hidden(n))

    def topic_types(self, topic: str) -> list[str] | None:
        """Return the types of ``topic`` in the graph (None: no such topic)."""
        return dict(self.topics()).get(topic)


# --- the verbs ------------------------------------------------------------------------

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
        if _is_message(value):
            text = message_to_yaml(value, truncate_length=limit, no_arr=args.no_arr,
                                   no_str=args.no_str, flow_style=args.flow_style)
        else:  # a field that is no message prints as its value (ros2cli's raw path)
            plain = _plain(value, None, limit, args.no_arr, args.no_str)
            text = (f"{plain}\n" if not isinstance(plain, list) else
                    message_to_yaml_list(plain, args.flow_style))
        sys.stdout.write(text + "---\n")
        sys.stdout.flush()
        received += 1

    graph.node.create_subscription(cls, topic, show, qos)
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    while not graph.stop and not (args.once and received):
        if deadline is not None and time.monotonic() >= deadline:
            break
        graph.spin_once()
    return 0


def message_to_yaml_list(items: list, flow_style: bool = False) -> str:
    """Return a list of plain values as YAML (an array field selected with ``--field``)."""
    import yaml

    return yaml.dump(items, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)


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
    while not graph.stop:
        graph.spin_once()
        lines = meter.report()
        if lines is not None:
            print(lines, flush=True)
    return 0


# --- command line ---------------------------------------------------------------------

def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError("value must be a positive integer")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError("value must be a non-negative integer")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise argparse.ArgumentTypeError("value must be a positive number")
    return value


def _discovery_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spin-time", type=_positive_float, default=None,
                        help="spin this many seconds for discovery (default: until the "
                             f"graph is stable, {MIN_SPIN:g}-{MAX_SPIN:g} s, at least "
                             f"{EMPTY_SPIN:g} s while no other node is seen)")
    parser.add_argument("--no-daemon", action="store_true",
                        help="accepted for ros2cli compatibility (there is no daemon here)")


def build_parser() -> argparse.ArgumentParser:
    """Return the parser of the ``node`` and ``topic`` verbs (``prog`` is ``ros2``)."""
    top = argparse.ArgumentParser(prog="ros2", description="ros2 node/topic introspection "
                                  "of the project's ros2 stand-in (rclpy graph API)")
    commands = top.add_subparsers(dest="command", required=True, metavar="{node,topic}")

    node = commands.add_parser("node", help="various node related sub-commands")
    node_verbs = node.add_subparsers(dest="verb", required=True, metavar="{list}")
    p = node_verbs.add_parser("list", help="output a list of available nodes")
    p.add_argument("-a", "--all", action="store_true", help="display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true",
                   help="only display the number of nodes discovered")
    _discovery_options(p)
    p.set_defaults(run=node_list)

    topic = commands.add_parser("topic", help="various topic related sub-commands")
    topic.add_argument("--include-hidden-topics", action="store_true",
                       help="consider hidden topics as well")
    verbs = topic.add_subparsers(dest="verb", required=True, metavar="{echo,hz,info,list}")

    p = verbs.add_parser("list", help="output a list of available topics")
    p.add_argument("-t", "--show-types", action="store_true",
                   help="additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true",
                   help="only display the number of topics discovered")
    p.add_argument("--include-hidden-topics", action="store_true", default=argparse.SUPPRESS,
                   help="consider hidden topics as well")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="list full details about each topic")
    _discovery_options(p)
    p.set_defaults(run=topic_list)

    p = verbs.add_parser("info", help="print information about a topic")
    p.add_argument("topic_name", help="name of the ROS topic to get info (e.g. '/rho')")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="print detailed information like the node name, node namespace, "
                        "topic type, GUID and QoS profile of every endpoint")
    _discovery_options(p)
    p.set_defaults(run=topic_info)

    p = verbs.add_parser("echo", help="output messages from a topic")
    p.add_argument("topic_name", help="name of the ROS topic to listen to (e.g. '/rho')")
    p.add_argument("message_type", nargs="?",
                   help="type of the messages (e.g. 'lpv_msgs/msg/SchedulingParameter'); "
                        "default: the topic's type in the graph")
    p.add_argument("--once", action="store_true",
                   help="print the first message received and then exit")
    p.add_argument("--timeout", type=_positive_float, default=None, metavar="N",
                   help="exit (status 0) after N seconds")
    p.add_argument("--field", default=None,
                   help="echo one field of the message, '.' between sub-fields "
                        "(e.g. 'stamp.sec')")
    p.add_argument("--full-length", "-f", action="store_true",
                   help="print arrays, bytes and strings in full")
    p.add_argument("--truncate-length", "-l", type=_non_negative_int,
                   default=DEFAULT_TRUNCATE_LENGTH,
                   help="cut longer arrays, bytes and strings here, with '...' "
                        f"(default: {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--no-arr", action="store_true", help="don't print array fields")
    p.add_argument("--no-str", action="store_true", help="don't print string fields")
    p.add_argument("--flow-style", action="store_true", help="YAML flow style for collections")
    p.add_argument("--qos-profile", choices=QOS_PROFILES, default="sensor_data",
                   help="QoS preset to start from (default: sensor_data)")
    p.add_argument("--qos-reliability", choices=QOS_RELIABILITY, default=None,
                   help="reliability (default: reliable if every publisher offers it)")
    p.add_argument("--qos-durability", choices=QOS_DURABILITY, default=None,
                   help="durability (default: transient_local if every publisher offers it)")
    p.add_argument("--qos-history", choices=QOS_HISTORY, default=None, help="history policy")
    p.add_argument("--qos-depth", type=_non_negative_int, default=None, help="queue depth")
    _discovery_options(p)
    p.set_defaults(run=topic_echo)

    p = verbs.add_parser("hz", help="print the average receiving rate to screen")
    p.add_argument("topic_name", help="name of the ROS topic to listen to (e.g. '/rho')")
    p.add_argument("--window", "-w", dest="window_size", type=_positive_int,
                   default=DEFAULT_WINDOW, metavar="WINDOW",
                   help="window size, in # of messages, for calculating rate "
                        f"(default: {DEFAULT_WINDOW})")
    _discovery_options(p)
    p.set_defaults(run=topic_hz)
    return top


def _unavailable(argv: list[str]) -> str | None:
    """Return the error for a ``ros2 <command> <verb>`` not implemented here, else None."""
    words = [a for a in argv if not a.startswith("-")]
    if len(words) >= 2 and words[0] in VERBS and words[1] not in VERBS[words[0]]:
        return (f"ros2 {words[0]}: the verb '{words[1]}' is not available here (this "
                f"stand-in implements {', '.join(VERBS[words[0]])}; the others need a full "
                "ROS 2 installation)")
    return None


def main(argv: list[str] | None = None) -> int:
    """Run one ``ros2 node`` or ``ros2 topic`` verb; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The words after ``ros2`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 done; 1 bad input or a ROS error (one line on stderr); 2 usage error;
        130/143 ended by SIGINT/SIGTERM.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    stop = StopFlag().install()
    try:
        unavailable = _unavailable(argv)
        if unavailable:
            print(unavailable, file=sys.stderr)
            return 2
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as done:  # --help (0) or a usage error (2)
            return int(done.code or 0)
        sys.stdout.reconfigure(line_buffering=True)  # a pipe sees each line at once
        status = 0
        with Graph(stop, args.spin_time) as graph:
            if not stop:  # not interrupted during discovery
                status = args.run(args, graph)
        return 128 + stop.signum if stop else status
    except CliError as err:
        print(err, file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # a SIGINT before the handler was in place
        return 128 + signal.SIGINT
    except BrokenPipeError:  # the reader went away (`| head`): a normal end
        # Point stdout at /dev/null so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    finally:
        stop.restore()


if __name__ == "__main__":
    sys.exit(main())

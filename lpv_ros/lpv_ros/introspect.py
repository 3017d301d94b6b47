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
(``_ros2cli_<pid>``) until the graph is stable, where ros2cli without its daemon spins a
fixed ``--spin-time``; ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE apply as for any
rclpy node. docs/deployment.md describes the verbs for users.

This module is the command line; the verbs are :mod:`lpv_ros.introspect_verbs`, the
graph :mod:`lpv_ros.introspect_graph`, the messages' YAML
:mod:`lpv_ros.introspect_messages`.

Exit status: 0 on success; 1 with one line on stderr for bad input (unknown topic, invalid
type, a ROS error); 2 for a usage error; 130 after SIGINT (Ctrl-C) and 143 after SIGTERM
in ``echo`` and ``hz``, with no traceback (ros2cli returns 2 there; 128 + the signal is
the shell's convention and the one ``lpv run`` follows).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from lpv_ros.introspect_graph import EMPTY_SPIN, MAX_SPIN, MIN_SPIN, Graph
from lpv_ros.introspect_messages import (
    CliError,
    message_class,
    message_to_plain,
    message_to_yaml,
)
from lpv_ros.introspect_verbs import node_list, topic_echo, topic_hz, topic_info, topic_list
from lpv_ros.spin import Stopper

__all__ = ["CliError", "main", "build_parser", "message_class", "message_to_plain",
           "message_to_yaml"]

#: ros2cli's default ``--truncate-length`` of ``topic echo``.
DEFAULT_TRUNCATE_LENGTH = 128
#: ros2cli's default ``--window`` of ``topic hz``.
DEFAULT_WINDOW = 10000
#: The verbs implemented here, by command.
VERBS = {"node": ("list",), "topic": ("echo", "hz", "info", "list")}
#: The values of the ``--qos-*`` options (rclpy's short keys, as ros2cli offers them).
QOS_PROFILES = ("system_default", "sensor_data", "services_default", "parameters",
                "parameter_events", "action_status_default", "best_available")
QOS_RELIABILITY = ("system_default", "reliable", "best_effort", "best_available")
QOS_DURABILITY = ("system_default", "transient_local", "volatile", "best_available")
QOS_HISTORY = ("system_default", "keep_last", "keep_all")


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
    stop = Stopper().install()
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
            if not stop.stopped:  # not interrupted during discovery
                status = args.run(args, graph)
        return 128 + stop.signal if stop.stopped else status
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

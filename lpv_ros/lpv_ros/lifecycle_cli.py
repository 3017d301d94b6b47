# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``ros2 lifecycle nodes | get | set | list`` of the project's ``ros2`` stand-in.

ros2cli (and its ``ros2lifecycle`` verbs) is not on PyPI; a node started with
``-p autostart:=false`` is then brought up by hand with these, as ros2cli's::

    ros2 lifecycle nodes                  # every node with a change_state service
    ros2 lifecycle get /plant_sim         # unconfigured [1]
    ros2 lifecycle set /plant_sim configure
    ros2 lifecycle list /plant_sim        # the transitions available now

Each verb talks to the node's own services (``lifecycle_msgs``: ``get_state``,
``change_state``, ``get_available_transitions``) and prints what ros2cli prints; a node
that is not there, or a transition the node refuses, is one line on stderr and exit 1.
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["TRANSITIONS", "build_parser", "main", "lifecycle_nodes", "call", "change"]

#: Transition labels as ``ros2 lifecycle set`` takes them -> lifecycle_msgs Transition id.
TRANSITIONS = {"configure": 1, "cleanup": 2, "activate": 3, "deactivate": 4,
               "shutdown": 5, "unconfigured_shutdown": 5, "inactive_shutdown": 6,
               "active_shutdown": 7}
#: Seconds to wait for a node's service to appear and answer.
DEFAULT_TIMEOUT = 5.0
#: Seconds to spin for discovery before ``nodes`` answers.
DISCOVERY_SECONDS = 1.5


class CliError(Exception):
    """One line for stderr."""


def build_parser() -> argparse.ArgumentParser:
    """The ``ros2 lifecycle`` verbs."""
    top = argparse.ArgumentParser(prog="ros2 lifecycle", description=(
        "Manage ROS 2 lifecycle nodes (the project's ros2 stand-in)"))
    verbs = top.add_subparsers(dest="verb", required=True, metavar="{nodes,get,set,list}")
    verbs.add_parser("nodes", help="output a list of nodes with lifecycle")
    get = verbs.add_parser("get", help="get lifecycle state for a node")
    get.add_argument("node_name")
    put = verbs.add_parser("set", help="trigger lifecycle state transition")
    put.add_argument("node_name")
    put.add_argument("transition", help="configure, activate, deactivate, cleanup, shutdown")
    lst = verbs.add_parser("list", help="output a list of available transitions")
    lst.add_argument("node_name")
    for p in (get, put, lst):
        p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                       help=f"seconds to wait for the node (default {DEFAULT_TIMEOUT:g})")
    return top


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def lifecycle_nodes(node, executor, seconds: float = DISCOVERY_SECONDS) -> list[str]:
    """Full names of the nodes that offer ``change_state``, sorted."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    found = set()
    for name, _types in node.get_service_names_and_types():
        if name.endswith("/change_state"):
            found.add(name[: -len("/change_state")])
    return sorted(found)


def _wait_ready(client, executor, service: str, deadline: float, timeout: float) -> None:
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            raise CliError(f"no service {service} within {timeout:g} s (is the node running "
                           "and a lifecycle node?)")
        executor.spin_once(timeout_sec=0.05)


def call(node, executor, srv_type, service: str, request, timeout: float):
    """Call ``service`` once it is there; its response (CliError after ``timeout``).

    For requests without effect: sent again while unanswered (a lost answer,
    :mod:`lpv_ros.lifecycle_call`).
    """
    from .lifecycle_call import Resent

    client = node.create_client(srv_type, service)
    deadline = time.monotonic() + timeout
    _wait_ready(client, executor, service, deadline, timeout)
    pending = Resent(client, request)
    while (answer := pending.poll()) is None:
        if time.monotonic() > deadline:
            raise CliError(f"{service}: no answer within {timeout:g} s")
        executor.spin_once(timeout_sec=0.05)
    return answer


def change(node, executor, name: str, transition_id: int, timeout: float) -> bool:
    """``name``'s transition ``transition_id``: its success (CliError after ``timeout``).

    An answer lost on the way counts from the node's state (:mod:`lpv_ros.lifecycle_call`).
    """
    from .lifecycle_call import LifecycleClient

    client = LifecycleClient(node, name)
    deadline = time.monotonic() + timeout
    _wait_ready(client.change, executor, f"{name}/change_state", deadline, timeout)
    pending = client.transition(transition_id)
    while (result := pending.poll()) is None:
        if time.monotonic() > deadline:
            raise CliError(f"{name}/change_state: no answer within {timeout:g} s (the node "
                           f"is {pending.state or 'not answering get_state either'})")
        executor.spin_once(timeout_sec=0.05)
    return result


def _run(args, node, executor) -> int:
    from lifecycle_msgs.srv import GetAvailableTransitions, GetState

    if args.verb == "nodes":
        for name in lifecycle_nodes(node, executor):
            print(name)
        return 0
    name = _absolute(args.node_name)
    if args.verb == "get":
        state = call(node, executor, GetState, f"{name}/get_state", GetState.Request(),
                     args.timeout).current_state
        print(f"{state.label} [{state.id}]")
        return 0
    if args.verb == "list":
        res = call(node, executor, GetAvailableTransitions,
                   f"{name}/get_available_transitions", GetAvailableTransitions.Request(),
                   args.timeout)
        for t in res.available_transitions:
            print(f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}"
                  f"\n\tGoal: {t.goal_state.label}")
        return 0
    if args.transition not in TRANSITIONS:
        raise CliError(f"unknown transition {args.transition!r}: one of "
                       f"{', '.join(TRANSITIONS)}")
    transition_id = TRANSITIONS[args.transition]
    if args.transition == "shutdown":  # from whichever primary state the node is in
        state = call(node, executor, GetState, f"{name}/get_state", GetState.Request(),
                     args.timeout).current_state.label
        transition_id = {"inactive": 6, "active": 7}.get(state, 5)
    if not change(node, executor, name, transition_id, args.timeout):
        raise CliError("Transitioning failed (the node's log says why)")
    print("Transitioning successful")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``ros2 lifecycle ...``: 0 on success, 1 with one line on stderr otherwise."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("_ros2cli_lifecycle", start_parameter_services=False)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        return _run(args, node, executor)
    except CliError as exc:
        sys.stderr.write(f"ros2 lifecycle: {exc}\n")
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()

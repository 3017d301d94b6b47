# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The run's lifecycle manager: configure and activate the managed nodes, stage by stage.

``lpv run`` starts its managed nodes with ``autostart:=false`` and this process beside
them, as nav2's lifecycle manager brings up its servers::

    lifecycle_manager --stage gain_server --stage _agents_1_10,_agents_11_20
                      --stage plant_sim --report logs/lifecycle.json --timeout 120

Every node of every stage is configured first, all at once (a configure needs no other
node: an agent subscribes to the schedule, which may come later), then the stages are
activated in order, the calls of a stage going out together, through each node's
``change_state`` service (``lifecycle_msgs``): a stage is activated once the one before
it is active, so the plant, the last stage, activates last.
Each transition is written to the report as it ends (``{"transitions": [{"node",
"transition", "result", "seconds"}], "status", "reason"}``, atomically; run.json's
``lifecycle``); ``status`` is ``active`` when every node is, ``failed`` otherwise, with
the one-line reason (a refused transition, or a service not there within ``--timeout``).
The process then exits, 0 if every node is active, 1 if not.  The runner itself stays
free of rclpy (:mod:`lpv_bringup.runner`).
"""

from __future__ import annotations

import argparse
import sys
import time

from lpv_core.errors import LPVError
from lpv_ros.node_base import write_report

__all__ = ["build_parser", "manage", "main"]

#: Seconds between two looks for a service or an answer.
POLL_SECONDS = 0.05
#: Seconds the manager waits at most, once done, for answers to what it asked still: an
#: answer to a client that is gone blocks its node 100 ms (lpv_ros.lifecycle_call).
LINGER_SECONDS = 5.0


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``lifecycle_manager``."""
    ap = argparse.ArgumentParser(prog="lifecycle_manager", description=(
        "Configure and activate ROS 2 managed nodes, one stage after the other."))
    ap.add_argument("--stage", action="append", required=True, metavar="NODE[,NODE...]",
                    help="nodes activated together; stages are activated in the order "
                         "given, after every node is configured")
    ap.add_argument("--report", default="", help="JSON file of every transition")
    ap.add_argument("--service-suffix", default="", metavar="SUFFIX",
                    help="call NODE/change_stateSUFFIX: the run's own name for the service "
                         "(lpv run remaps it, so a second network on the domain never "
                         "answers or obeys)")
    ap.add_argument("--timeout", type=float, default=60.0,
                    help="seconds the services and transitions may take in all (default 60)")
    return ap


class _Report:
    """The report file, rewritten after every transition."""

    def __init__(self, path: str) -> None:
        self.path, self.t0 = path, time.monotonic()
        self.data = {"transitions": [], "status": "starting", "reason": None}

    def add(self, node: str, transition: str, result: str) -> None:
        self.data["transitions"].append({"node": node, "transition": transition,
                                         "result": result,
                                         "seconds": round(time.monotonic() - self.t0, 3)})
        self.write()

    def end(self, status: str, reason: str | None = None) -> None:
        self.data["status"], self.data["reason"] = status, reason
        self.write()

    def write(self) -> None:
        if self.path:
            write_report(self.path, self.data)


def _named_twice(node, names: list[str]) -> set[str]:
    """The nodes of ``names`` that more than one node of the graph is named.

    Two networks on one domain (a foreign network) have nodes of the same names: a
    request reaches both, and the first answer may be the other's (a refusal: it is
    active already).  Such an answer is recorded ``ambiguous`` and not taken as a
    refusal: the plant names the foreign network and fails the run (docs/faults.md).
    """
    seen: dict[str, int] = {}
    for name, _ns in node.get_node_names_and_namespaces():
        seen[name] = seen.get(name, 0) + 1
    return {n for n in names if seen.get(n, 0) > 1}


def manage(node, executor, stages: list[list[str]], timeout: float, report: _Report,
           stopped=lambda: False, suffix: str = "") -> None:
    """Configure every node of every stage together, then activate stage by stage.

    Raises
    ------
    LPVError
        One line: the node whose service did not appear or whose transition was refused.
    """
    from lifecycle_msgs.msg import Transition

    from lpv_ros.lifecycle_call import LifecycleClient

    deadline = time.monotonic() + timeout

    def spin() -> None:
        if stopped():
            raise LPVError("interrupted")
        executor.spin_once(timeout_sec=POLL_SECONDS)

    names = [name for stage in stages for name in stage]
    clients = {name: LifecycleClient(node, f"/{name}", suffix) for name in names}
    made: list = []  # every call, for the answers still due at the end

    def transition(group: list[str], label: str, transition_id: int) -> None:
        waiting = list(group)
        while waiting:
            waiting = [n for n in waiting if not clients[n].ready()]
            if waiting and time.monotonic() > deadline:
                raise LPVError(f"no lifecycle service of {', '.join(waiting)} within "
                               f"{timeout:g} s (is the node running, with autostart:=false?)")
            if waiting:
                spin()
        # an answer Fast DDS lost counts from the node's state (lpv_ros.lifecycle_call)
        calls = {name: clients[name].transition(transition_id) for name in group}
        made.extend(calls.values())
        results: dict[str, bool] = {}
        while True:
            for name, call in calls.items():
                if name not in results and (result := call.poll()) is not None:
                    results[name] = result
            if len(results) == len(calls):
                break
            if time.monotonic() > deadline:
                late = [n for n in calls if n not in results]
                for n in late:
                    report.add(n, label, "no answer")
                raise LPVError(f"{', '.join(late)}: no answer to {label} within "
                               f"{timeout:g} s (in state "
                               f"{', '.join(str(calls[n].state) for n in late)})")
            spin()
        refused = []
        twice = _named_twice(node, group)
        for name, ok in results.items():
            if not ok and name in twice:  # the answer may be the other node's
                report.add(name, label, "ambiguous")
                continue
            report.add(name, label, "ok" if ok else "failed")
            if not ok:
                refused.append(name)
        if refused:
            raise LPVError(f"{', '.join(refused)} refused to {label} (its log says why)")

    # configure needs no other node (an agent's schedule may come later): all at once
    transition(names, "configure", Transition.TRANSITION_CONFIGURE)
    for stage in stages:
        transition(stage, "activate", Transition.TRANSITION_ACTIVATE)
    linger = time.monotonic() + LINGER_SECONDS
    while any(call.pending() for call in made) and time.monotonic() < linger:
        spin()
    for client in clients.values():
        client.destroy()


def main(args: list[str] | None = None) -> int:
    """Run the manager; 0 when every node of every stage is active, 1 otherwise."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.utilities import remove_ros_args

    from lpv_ros import spin

    argv = sys.argv if args is None else ["lifecycle_manager", *args]
    opts = build_parser().parse_args(remove_ros_args(argv)[1:])
    stages = [[n for n in s.split(",") if n] for s in opts.stage]
    report = _Report(opts.report)
    stopper = spin.init(argv)
    node = rclpy.create_node("_lifecycle_manager")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        manage(node, executor, stages, opts.timeout, report, lambda: stopper.stopped,
               opts.service_suffix)
        report.end("active")
        node.get_logger().info(f"active: {', '.join(n for s in stages for n in s)}")
        return 0
    except LPVError as exc:
        report.end("failed", str(exc))
        node.get_logger().error(f"not every node is active: {exc}")
        return 130 if stopper.stopped else 1
    finally:
        spin.shutdown(executor, [node])
        stopper.restore()

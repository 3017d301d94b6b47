# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Several followers in one process: ``agent_group --ids 1-10`` hosts agent_1 .. agent_10.

Each follower is a node of its own (its own schedule check and control publisher,
:class:`GroupedFollower`), all spun by one executor, and the process has one managed node,
the hidden ``_agents_<lo>_<hi>`` (:class:`agent_node.manager.FollowerManager`): its
lifecycle transitions drive every follower (``-p autostart:=false`` after ``--ros-args``
to drive them yourself, through ``/_agents_<lo>_<hi>/change_state``).  For a contiguous
range of ids their inputs can come through that node, then an
:class:`agent_node.agent_hub.AgentHub` (``--shared-inputs``): one subscription per topic
for the whole process instead of one per agent (without it, as in one-process-per-follower;
``lpv run`` passes it).  On a machine with few cores this trades process isolation for
fewer deliveries and context switches per step (see bench/RESULTS.md);
``lpv run --agents-per-process K`` uses it.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from agent_node.agent_hub import AgentHub, hub_ready_file
from agent_node.agent_node import AgentNode
from agent_node.follower import PARAMETERS, Follower
from agent_node.manager import FollowerManager
from agent_node.process import run_agents
from lpv_ros import spin
from lpv_ros.params import ParameterError, declare
from lpv_ros.shards import shards_of
from lpv_ros.topics import agent_node_name, hub_node_name

__all__ = ["parse_ids", "build_parser", "GroupedFollower", "build_group", "main",
           "LEAN_NODE", "LEAN_OVERRIDES"]


def parse_ids(text: str) -> list[int]:
    """Follower ids from ``"1-5,8,10-12"``.

    Raises
    ------
    ValueError
        Not a list of distinct ids >= 1.
    """
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    if not ids or min(ids) < 1 or len(set(ids)) != len(ids):
        raise ValueError(f"--ids {text!r}: expected distinct follower ids >= 1, e.g. 1-10")
    return ids


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``agent_group`` (ROS arguments removed first)."""
    ap = argparse.ArgumentParser(
        prog="agent_group", description=__doc__.split("\n")[0],
        epilog="The process's managed node is _agents_<lo>_<hi> (its ids' least and "
               "greatest): its transitions drive every follower; it configures and "
               "activates at start unless given --ros-args -p autostart:=false.")
    ap.add_argument("--ids", required=True, help="follower ids, e.g. 1-10 or 1,3,5")
    ap.add_argument("--mode", default="interpolated", help="gain schedule mode")
    ap.add_argument("--expected-hash", default="", help="scenario hash to accept only")
    ap.add_argument("--expected-digest", default="", help="schedule digest to accept only")
    ap.add_argument("--key-file", default="", help="shared key: signed schedules only")
    ap.add_argument("--allow-unproven-gains", dest="allow_unproven", action="store_true",
                    help="act on a schedule that carries no proof of its gains (gives up the "
                         "check that they are Theorem 1's)")
    ap.add_argument("--report-dir", default="",
                    help="write agent_<i>.json reports (counts, integrity events) here, and "
                         "with --shared-inputs the hub's _agents_<lo>_<hi>.ready (what it "
                         "matched, AgentHub.matches)")
    ap.add_argument("--executor", choices=spin.EXECUTORS, default=spin.DEFAULT_EXECUTOR,
                    help="executor of the process (default waitset: per-step inputs in one "
                         "rcl wait set, the rest on a SingleThreadedExecutor beside it)")
    ap.add_argument("--shared-inputs", dest="shared", action="store_true",
                    help="one subscription per topic for the whole process, through the "
                         "hidden hub node _agents_<lo>_<hi> (fewer deliveries; lpv run "
                         "passes it unless --own-inputs)")
    return ap


#: What a grouped follower's node leaves out (every one is DDS endpoints per node, and the
#: ROS graph message of a participant grows with its endpoints, so creating them costs
#: quadratically in the followers of a process: 200 default nodes took 13 s alone, 25 s
#: in a run): the parameter services (12 endpoints; its parameters are read-only and in
#: its report), the type description service (2), since its parameters never change its
#: /parameter_events writer (:meth:`agent_node.follower.Follower.create_publisher`),
#: and its /rosout writer: its log lines go to the process's log (the run's
#: ``logs/agents_<lo>-<hi>.log``), not to /rosout.  Every writer of a participant is
#: looked through for each acknowledgement it receives (Fast DDS 2.14's
#: MessageReceiver::proc_Submsg_Acknack, measured at N = 1000 with perf): a thousand
#: idle rosout writers made every acknowledgement of a control cost a thousand looks.
#: For the same reason a grouped follower is not an rclpy lifecycle node: rcl_lifecycle
#: gives each one a ``transition_event`` writer, with or without its services.
LEAN_NODE = {"start_parameter_services": False, "enable_rosout": False}
LEAN_OVERRIDES = [Parameter("start_type_description_service", value=False)]


class GroupedFollower(Follower, Node):
    """Follower i of an ``agent_group`` process: a plain node its process's manager drives.

    The follower of :class:`agent_node.follower.Follower` (the same parameters, schedule
    check, inputs and control writer as ``agent_node``'s) without lifecycle services or
    state machine of its own: it enlists with ``manager`` (its hub, if it has one), whose
    transitions it goes through, and is brought to the manager's state at once.

    Parameters
    ----------
    node_name : str
        ``agent_<i>``.
    hub : agent_node.agent_hub.AgentHub, optional
        The hub whose inputs and schedule subscription it shares (and its manager).
    manager : agent_node.manager.FollowerManager, optional
        The process's managed node (default: ``hub``; one of the two is needed).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, node_name: str, hub: AgentHub | None = None,
                 manager: FollowerManager | None = None, **kwargs) -> None:
        manager = manager if manager is not None else hub
        if manager is None:
            raise ValueError("a grouped follower needs its process's manager (or hub)")
        # before Node.__init__, which creates the /parameter_events writer (create_publisher)
        self._no_parameter_events = hub is not None and not kwargs.get(
            "start_parameter_services", True)
        super().__init__(node_name, **kwargs)
        self.error: str | None = None
        try:
            self.params: dict | None = declare(self, PARAMETERS)
        except ParameterError as exc:
            self.params, self.error = None, str(exc)
            self.get_logger().error(f"{node_name} not started: {exc}")
        self._init_follower(hub)
        manager.enlist(self)


def _agent(i: int, opts: argparse.Namespace, hub: AgentHub | None,
           manager: FollowerManager | None = None, **node_kw) -> Follower:
    """Follower ``i`` as ``opts`` says: grouped under ``manager`` (or ``hub``), else alone."""
    report = f"{opts.report_dir}/agent_{i}.json" if opts.report_dir else ""
    overrides = [
        Parameter("agent_id", value=i), Parameter("mode", value=opts.mode),
        Parameter("expected_hash", value=opts.expected_hash),
        Parameter("expected_digest", value=opts.expected_digest),
        Parameter("key_file", value=opts.key_file),
        Parameter("executor", value=opts.executor),
        Parameter("allow_unproven_gains", value=bool(opts.allow_unproven)),
        Parameter("report_file", value=report)]
    if hub is None and manager is None:  # on its own: a managed node of its own
        return AgentNode(agent_node_name(i), **node_kw, parameter_overrides=overrides)
    lean = LEAN_NODE if hub is not None else {}
    return GroupedFollower(agent_node_name(i), hub=hub, manager=manager, **lean, **node_kw,
                           parameter_overrides=[
                               *(LEAN_OVERRIDES if hub is not None else []), *overrides,
                               Parameter("autostart", value=False)])  # its manager's


def build_group(ids: list[int], opts: argparse.Namespace,
                **node_kw) -> tuple[FollowerManager, list[Follower]]:
    """The process's manager (the hub with ``--shared-inputs``) and its followers ``ids``.

    Stops at the first follower that cannot start (its :attr:`error` set).
    """
    lo, hi = min(ids), max(ids)
    hub = None
    if opts.shared and ids == list(range(lo, hi + 1)):
        ready = hub_ready_file(opts.report_dir, lo, hi) if opts.report_dir else None
        hub = manager = AgentHub(hub_node_name(lo, hi), waitset=opts.executor == "waitset",
                                 ready_file=ready, **node_kw)
    else:
        manager = FollowerManager(hub_node_name(lo, hi), **node_kw)
    followers: list[Follower] = []
    for pos, i in enumerate(ids):
        kw = node_kw
        if hub is not None:  # beyond SHARD_ENDPOINTS, in further participants (u writers)
            kw = dict(node_kw, context=shards_of(hub).context_for(pos))
        followers.append(_agent(i, opts, hub, manager, **kw))
        if followers[-1].error is not None:
            break
    return manager, followers


def main(args: list[str] | None = None) -> int:
    """Run the followers given by ``--ids`` until SIGINT/SIGTERM."""
    argv = sys.argv if args is None else args
    opts = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    try:
        ids = parse_ids(opts.ids)
    except ValueError as exc:
        print(f"agent_group: error: {exc}", file=sys.stderr)
        return 2
    stopper = spin.init(args)
    manager, followers = build_group(ids, opts)
    nodes = [manager, *followers]
    if manager.error is not None or any(f.error is not None for f in followers):
        spin.shutdown(None, nodes)
        return 1
    run_agents(nodes, stopper, opts.executor)
    return 0


if __name__ == "__main__":
    sys.exit(main())

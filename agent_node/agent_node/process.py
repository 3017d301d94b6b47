# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""An agent process: its followers (and their manager or hub) on one executor until a signal.

:func:`run_agents` is the loop of ``agent_node`` and ``agent_group``: the nodes that have
callbacks go to one executor (:func:`executor_nodes`), the per-step inputs are taken in
one wait set (``waitset``, :class:`lpv_ros.spin.WaitLoop`), the process has one
``/diagnostics`` writer (:func:`process_diagnostics`); at the end the last controls are
acknowledged and every follower writes its report.
"""

from __future__ import annotations

import gc
import time

from agent_node.follower import Follower
from lpv_ros import spin
from lpv_ros.diagnostics import agent_status, hardware_id, restarts_known
from lpv_ros.diagnostics_publisher import DiagnosticsPublisher
from lpv_ros.topics import HEARTBEAT_MAX_SECONDS

__all__ = ["run_agents", "executor_nodes", "process_diagnostics", "ACK_SECONDS",
           "AGENT_COLD_SECONDS"]

#: Seconds at most that a stopping agent waits for its last controls to be acknowledged:
#: a reader acknowledges when heartbeated, and a sample lost on the way is sent again on
#: the next heartbeat, so two of the longest heartbeat periods of a run
#: (lpv_ros.topics.heartbeat_seconds) and a margin (it returns as soon as all are in).
ACK_SECONDS = 0.5 + 2 * HEARTBEAT_MAX_SECONDS
#: ``waitset``: seconds between two services of the executor once every agent of the
#: process holds its schedule and is active (schedule updates, graph checks, parameter
#: and lifecycle services: a transition asked then waits up to this long).
AGENT_COLD_SECONDS = 1.0


def _followers(nodes: list) -> list:
    return [n for n in nodes if isinstance(n, Follower)]


def process_diagnostics(nodes: list) -> DiagnosticsPublisher | None:
    """The process's one ``/diagnostics`` writer: a status per follower of ``nodes``.

    On the followers' hub if they share one, else on the first follower: one DDS endpoint
    and one timer per process, however many followers it hosts.
    """
    agents = _followers(nodes)
    if not agents:
        return None
    hw, restarts = hardware_id(), restarts_known()

    def statuses() -> list:
        now = time.monotonic()
        return [agent_status(a.diagnostics_stats(now, hw, restarts)) for a in agents]

    return DiagnosticsPublisher(agents[0].hub or agents[0], statuses)


def executor_nodes(nodes: list) -> list:
    """The nodes of ``nodes`` that have callbacks for an executor: all but hubbed followers.

    A follower served by a hub has no subscription, timer or service of its own (its
    schedule and inputs are the hub's, its parameter services are off): only writers.
    rclpy's executor gathers every entity of every node it holds at each wait, so a
    thousand such nodes in it cost a thousand nodes' look-ups a wait for nothing.
    """
    return [n for n in nodes if getattr(n, "hub", None) is None]


def run_agents(nodes: list, stopper: spin.Stopper, kind: str) -> None:
    """Spin the agents (and a manager) with one executor until a signal; write their reports."""
    executor = spin.make_executor(kind)
    agents = _followers(nodes)
    process_diagnostics(nodes)  # its timer lives as long as its node
    try:
        for node in executor_nodes(nodes):
            executor.add_node(node)
        if kind == "waitset":
            _wait_loop(executor, stopper, nodes, agents)
        else:
            spin.spin_until(executor, stopper)
    finally:
        until = time.monotonic() + ACK_SECONDS
        for node in agents:  # the last controls reach their readers (plant, recorder)
            node.flush(until)
        for node in agents:
            node.write_report()
        spin.shutdown(executor, nodes)


def _wait_loop(executor, stopper: spin.Stopper, nodes: list, agents: list) -> None:
    """Turn the agents' wait loop; service the executor less once all are running."""
    sources: list = []
    seen = -1

    def done() -> bool:
        # a follower attaches its inputs when its schedule comes (and releases them at
        # cleanup): collect the wake sources again whenever one changed
        nonlocal seen
        if Follower.changes != seen:
            seen = Follower.changes
            sources[:] = [src for node in nodes for src in node.wake_sources()]
            if all(a.configured and a.active for a in agents):
                loop.defer_service(AGENT_COLD_SECONDS)
                # the schedule and what it configured (a thousand followers' tables and
                # endpoints) leave the collector's generations too, as set-up did
                # (spin.spin_loop): a full collection no longer scans them
                gc.collect()
                gc.freeze()
            else:
                loop.defer_service(spin.COLD_SECONDS)
        return False

    loop = spin.WaitLoop(executor, lambda: sources)
    spin.spin_loop(loop, stopper, done)

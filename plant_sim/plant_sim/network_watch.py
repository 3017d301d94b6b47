# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's look at its network: what it lacks before step 0, foreign writers throughout.

Before step 0 a timer polls what the network still lacks (:class:`NetworkGate`, and the
``start_file`` if set) and starts the run when nothing is missing, or ends it 'timeout'
after ``start_timeout``; another looks at the graph for writers of another network
(:class:`ForeignWatch`) every :data:`GRAPH_CHECK_SECONDS`, before and during the run,
and once more at its end.  Both run while the node is active only.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

from rosgraph_msgs.msg import Clock

from lpv_core.scenario import Scenario

from .endpoints import PlantEndpoints
from .readiness import ForeignWatch, NetworkGate

__all__ = ["NetworkWatch", "WAIT_POLL_SECONDS", "WAIT_LOG_SECONDS", "GRAPH_CHECK_SECONDS"]

#: Seconds between two looks at what the network lacks before step 0.
WAIT_POLL_SECONDS = 0.05
#: Seconds between two progress lines while waiting for the network.
WAIT_LOG_SECONDS = 2.0
#: Seconds between two looks at the ROS graph for foreign writers on the run's topics
#: (also looked at just before step 0 and at the end).
GRAPH_CHECK_SECONDS = 1.0


class NetworkWatch:
    """Wait for the network before step 0; watch for another network's writers.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (its graph, its timers, its domain id).
    io : PlantEndpoints
        The run's endpoints, the control readers created.
    sc : Scenario
    params : dict
        The node's parameters (``expected_readers``, ``start_file``, ``discovery_wait``,
        ``start_when_matched``, ``start_timeout``).
    ready : callable
        ``ready()``: nothing is missing, step 0 may go out.
    end : callable
        ``end(status, reason)``: the run ends (a timeout, a foreign network).
    event : callable
        ``event(kind, topic, detail)``: an integrity event of the run.
    """

    def __init__(self, node, io: PlantEndpoints, sc: Scenario, params: dict,
                 ready: Callable[[], None], end: Callable[[str, str], None],
                 event: Callable[[str, str, str], None]) -> None:
        self.node = node
        self.start_file = params["start_file"]
        self.start_when_matched = params["start_when_matched"]
        self.start_timeout = params["start_timeout"]
        extra = {r for r in params["expected_readers"] if r}
        # lpv run (its start file) knows every process it started: no discovery window
        wait = 0.0 if self.start_file else params["discovery_wait"]
        self.gate = NetworkGate(node, io.state_pubs, io.rho_pub, io.control_subs, sc, extra,
                                discovery_wait=wait)
        self.foreign = ForeignWatch(node, [io.rho_pub, io.clock_pub, *io.state_pubs],
                                    io.control_subs, Clock, own_nodes=io.nodes)
        self._ready, self._end, self._event = ready, end, event
        self._wait_timer = node.create_timer(WAIT_POLL_SECONDS, self._wait_callback,
                                             autostart=False)
        self._graph_timer = node.create_timer(GRAPH_CHECK_SECONDS, self._graph_callback,
                                              autostart=False)
        #: monotonic time of the first activation (``start_timeout`` counts from it)
        self.wait_since: float | None = None
        self.waiting = True  # step 0 not yet out
        self._last_wait_log = -math.inf

    # ------------------------------------------------------------------ lifecycle
    def activate(self) -> None:
        """Poll (before step 0) and look at the graph from now on."""
        if self.wait_since is None:
            self.wait_since = time.monotonic()
        if self.waiting:
            self._wait_timer.reset()
        self._graph_timer.reset()

    def deactivate(self) -> None:
        """Stop polling and looking until :meth:`activate`."""
        self._wait_timer.cancel()
        self._graph_timer.cancel()

    def budget_left(self) -> float | None:
        """Seconds of ``start_timeout`` left now (None: no limit)."""
        if not self.start_timeout:
            return None
        return self.start_timeout - (time.monotonic() - self.wait_since)

    # ------------------------------------------------------------------ before step 0
    def network_gaps(self) -> list[str]:
        """List what the network still lacks before step 0 (empty when ready).

        Besides the gate's (the plant's side of every topic), the ``start_file`` if set
        and not there yet: the plant sees only its own ends of the topics matched.
        """
        gaps = self.gate.gaps()
        if self.start_file and not os.path.exists(self.start_file):
            gaps.append(f"no start file {self.start_file} yet")
        return gaps

    def _wait_callback(self) -> None:
        if not self.waiting:
            return
        gaps = self.network_gaps() if self.start_when_matched else []
        if not gaps:
            self.waiting = False
            self._wait_timer.cancel()
            self._ready()
            return
        now = time.monotonic()
        shown = "; ".join(gaps[:6]) + (f"; ... ({len(gaps) - 6} more)" if len(gaps) > 6
                                        else "")
        if self.start_timeout and now - self.wait_since > self.start_timeout:
            self._end("timeout", f"network not ready after {self.start_timeout:g} s: "
                                 f"{shown}")
        elif now - self._last_wait_log >= WAIT_LOG_SECONDS:
            self._last_wait_log = now
            self.node.get_logger().info(f"waiting for the network: {shown}")

    # ------------------------------------------------------------------ foreign writers
    def _graph_callback(self) -> None:
        """End the run 'failed' on a foreign writer of the run's topics (ForeignWatch)."""
        if self.found():
            self._end("failed", self.foreign_reason())

    def found(self) -> bool:
        """Look at the graph for foreign writers; record each new one as an event."""
        domain = self.node.context.get_domain_id()
        for f in self.foreign.check():
            self._event("foreign_publisher", f.topic,
                        f"{f.words()}: another network on ROS_DOMAIN_ID={domain}")
        return bool(self.foreign.found)

    def shared_words(self) -> str:
        """The control topics of more than one participant, in words (ForeignWatch.shared)."""
        shared, domain = self.foreign.shared(), self.node.context.get_domain_id()
        return (f"{len(shared)} control topics ({', '.join(shared[:3])}"
                f"{', ...' if len(shared) > 3 else ''}) were written by more than one "
                f"participant under the agents' names: perhaps a foreign network on "
                f"ROS_DOMAIN_ID={domain} (or a restarted agent's old writer)")

    def foreign_reason(self) -> str:
        """The reason of a run that met a foreign network (docs/faults.md)."""
        found, domain = self.foreign.found, self.node.context.get_domain_id()
        more = f" and {len(found) - 1} more writers" if len(found) > 1 else ""
        return (f"a foreign network on ROS_DOMAIN_ID={domain}: {found[0].words()}{more}; "
                "its messages would mix with the run's: give each network its own domain "
                "(lpv run without --domain-id and ROS_DOMAIN_ID picks a free one)")

    def verdict(self, status: str, reason: str | None) -> tuple[str, str | None]:
        """The run's end as the graph has it: 'failed' if a foreign network was met.

        A foreign network met since the last look may have stepped on the inputs: the
        plant's own end is kept in the reason.  A timeout or divergence with a control
        topic of two participants says so.  The watch stops looking.
        """
        self.deactivate()
        self.waiting = False
        if status not in ("failed", "interrupted") and self.found():
            return "failed", self.foreign_reason() + (
                f"; the plant's own end: {status}: {reason}" if reason else "")
        if status in ("timeout", "diverged") and self.foreign.shared():
            return status, f"{reason}; {self.shared_words()}"
        return status, reason

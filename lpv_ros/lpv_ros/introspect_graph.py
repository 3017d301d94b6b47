# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The graph of the ``ros2`` stand-in's verbs: a hidden node spun until discovery settled.

:class:`Graph` (a hidden rclpy node ``_ros2cli_<pid>`` on its own context) spins until
the graph is stable, where ros2cli without its daemon spins a fixed ``--spin-time``;
ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE apply as for any rclpy node.  The stop
flag is the project's one stop path, :class:`lpv_ros.spin.Stopper`.
"""

from __future__ import annotations

import os
import time

from lpv_ros.introspect_messages import CliError
from lpv_ros.spin import Stopper

__all__ = ["Graph", "MIN_SPIN", "SETTLE", "MAX_SPIN", "EMPTY_SPIN", "TURN", "first_line",
           "hidden"]

#: Discovery without ``--spin-time``: spin at least MIN_SPIN s, then until the graph has not
#: changed for SETTLE s, at most MAX_SPIN s (a loaded host still ends in bounded time).
MIN_SPIN, SETTLE, MAX_SPIN = 1.0, 0.5, 5.0
#: ... and while no other node is seen, at least EMPTY_SPIN s: Fast DDS participants
#: re-announce every 3 s, so one that missed this node's first announcements (measured on
#: a loaded localhost: up to 3.3 s) is seen within that time.
EMPTY_SPIN = 3.5
#: Longest wait of one executor turn [s]: how soon a signal or a deadline is seen.
TURN = 0.1


def hidden(name: str) -> bool:
    """Tell a hidden name: one of its tokens starts with ``_`` (ros2cli's rule)."""
    return any(token.startswith("_") for token in name.split("/"))


def first_line(err: BaseException) -> str:
    """The first line of an error's text (its type's name if it has none)."""
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


class Graph:
    """A hidden rclpy node on its own context that has spun until discovery settled.

    Parameters
    ----------
    stop : lpv_ros.spin.Stopper
        Ends the discovery early (a signal arrived).
    spin_time : float, optional
        Spin exactly this long (ros2cli's ``--spin-time``); None: until the graph is
        stable (see :data:`MIN_SPIN`).
    """

    def __init__(self, stop: Stopper, spin_time: float | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.stop = stop
        self.context = rclpy.Context()
        try:
            # No rclpy signal handlers: the Stopper owns SIGINT/SIGTERM.
            rclpy.init(args=[], context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(f"_ros2cli_{os.getpid()}", context=self.context,
                                          start_parameter_services=False)
        except Exception as err:  # an invalid ROS_DOMAIN_ID, an RMW that fails to load
            self.context.try_shutdown()
            raise CliError(f"cannot start a ROS 2 node: {first_line(err)}") from None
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
        while not self.stop.stopped and time.monotonic() < end:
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
        while not self.stop.stopped:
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
            raise CliError(f"invalid topic name '{topic}': {first_line(err)}") from None
        return name

    def topics(self, include_hidden: bool = True) -> list[tuple[str, list[str]]]:
        """Return the topic names and their types, sorted by name."""
        return sorted((n, list(t)) for n, t in self.node.get_topic_names_and_types()
                      if include_hidden or not hidden(n))

    def topic_types(self, topic: str) -> list[str] | None:
        """Return the types of ``topic`` in the graph (None: no such topic)."""
        return dict(self.topics()).get(topic)


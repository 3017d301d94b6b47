# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The network's topic names as plain strings: what the nodes publish and a bag holds.

Spelled once here, below every package that names a topic: :mod:`lpv_ros.topics` (the
nodes, the recorder, the runner) re-exports them beside the QoS and node names, and the
ROS-free bag reader (:mod:`lpv_bag.bag_reader`) finds a run's topics with
:func:`parse_topic`.  Names are relative: a node may run in a namespace.
"""

from __future__ import annotations

import re

__all__ = ["GAIN_SCHEDULE", "RHO", "CLOCK", "state_topic", "control_topic", "parse_topic"]

GAIN_SCHEDULE = "gain_schedule"
RHO = "rho"
CLOCK = "clock"

_AGENT_TOPIC = re.compile(r"(?P<ns>.*?)/?agent_(?P<id>\d+)/(?P<kind>state|control)")
_PLAIN_TOPIC = re.compile(r"(?P<ns>.*?)/?(?P<kind>rho|gain_schedule|clock)")


def state_topic(i: int) -> str:
    """``agent_<i>/state``: x_i of every step, plant -> agent i and its out-neighbours."""
    return f"agent_{int(i)}/state"


def control_topic(i: int) -> str:
    """``agent_<i>/control``: u_i of every step, agent i -> plant."""
    return f"agent_{int(i)}/control"


def parse_topic(name: str) -> tuple[str, int | None, str] | None:
    """Split a (possibly namespaced, absolute) topic name of the network.

    Returns
    -------
    tuple or None
        ``(namespace, agent_id, kind)`` with kind one of 'state', 'control', 'rho',
        'gain_schedule', 'clock' (``agent_id`` None for the last three); None for a topic
        that is not one of the network's.
    """
    m = _AGENT_TOPIC.fullmatch(name)
    if m:
        return m["ns"], int(m["id"]), m["kind"]
    m = _PLAIN_TOPIC.fullmatch(name)
    if m:
        return m["ns"], None, m["kind"]
    return None

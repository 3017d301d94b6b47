# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The QoS specs of :mod:`lpv_ros.topics` as rclpy profiles."""

from __future__ import annotations

from functools import cache

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lpv_ros.topics import QosSpec

__all__ = ["profile"]


@cache
def profile(spec: QosSpec) -> QoSProfile:
    """Return the :class:`rclpy.qos.QoSProfile` of a :class:`~lpv_ros.topics.QosSpec`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliable
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                    else DurabilityPolicy.VOLATILE),
    )

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Shared ROS-side code of the lpv nodes, the recorder and the runner.

- :mod:`lpv_ros.topics` (no rclpy): topic and node names, QoS as plain data.
- :mod:`lpv_ros.qos` (rclpy): those QoS specs as :class:`rclpy.qos.QoSProfile`.
"""

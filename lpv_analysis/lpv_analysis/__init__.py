# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_analysis: recorded runs analysed offline, on lpv_core and lpv_bag (no ROS).

- :mod:`lpv_analysis.replay`: a run recomputed from its bag with lpv_core's plant step.
- :mod:`lpv_analysis.analyze`: ``lpv analyze``: J, distances, the paper's figures.

Nothing here imports rclpy, lpv_ros or lpv_bringup (``tests/test_layers.py``).
"""

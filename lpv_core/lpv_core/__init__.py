# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_core: the numerical core of gain-scheduled leader-follower tracking (no rclpy)."""

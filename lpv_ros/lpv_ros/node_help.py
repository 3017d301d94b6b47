# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``ros2 run PKG NODE --help``: whether the command line asks for the node's help.

The text itself comes from the node's parameter table (:func:`lpv_ros.params.help_text`).
No rclpy here.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["help_requested"]


def help_requested(argv: Sequence[str]) -> bool:
    """Whether ``argv`` asks for ``--help`` (or ``-h``) outside a ``--ros-args`` section."""
    for arg in argv:
        if arg == "--ros-args":
            return False
        if arg in ("--help", "-h"):
            return True
    return False

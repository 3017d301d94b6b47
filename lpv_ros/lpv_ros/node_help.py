# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""``ros2 run PKG NODE --help``: print the node's ROS parameters instead of starting it.

Every node keeps its parameters in one table of ``(name, default, description)`` (what it
declares, typed by the default); :func:`help_requested` and :func:`parameters_help` turn
that table into the ``--help`` text.  No rclpy here.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["help_requested", "parameters_help"]


def help_requested(argv: Sequence[str]) -> bool:
    """Whether ``argv`` asks for ``--help`` (or ``-h``) outside a ``--ros-args`` section."""
    for arg in argv:
        if arg == "--ros-args":
            return False
        if arg in ("--help", "-h"):
            return True
    return False


def _type(default) -> str:
    if isinstance(default, (bool, int, float, str)):
        return type(default).__name__
    return "string array"


def parameters_help(command: str, params: Sequence[tuple], text: str = "") -> str:
    """Return the ``--help`` text: usage, what the node does, one line per parameter."""
    lines = [f"usage: {command} [--ros-args -p NAME:=VALUE ... | --params-file FILE]"]
    if text:
        lines += ["", text]
    lines += ["", "parameters:"]
    for name, default, description in params:
        shown = "unset" if _type(default) == "string array" else f"default {default!r}"
        lines.append(f"  {name} ({_type(default)}, {shown}): {description}")
    return "\n".join(lines)

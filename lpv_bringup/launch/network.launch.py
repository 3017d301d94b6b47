# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Launch the live network on a full ROS 2 install: `ros2 launch lpv_bringup network.launch.py`.

Arguments: scenario (default paper_example), schedule_file (a schedule.json from
`lpv synth`; empty = the gain server synthesizes at start), timing (lockstep | realtime),
mode (interpolated | switching).  N follows the schedule file or the scenario
(:func:`lpv_bringup.network_plan.network_nodes`, tested without launch).  With pip-only
ROS (no `launch` on PyPI) use `lpv run`.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from lpv_bringup.network_plan import network_nodes


def _nodes(context):
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    plan = network_nodes(arg("scenario"), arg("schedule_file"), arg("timing"), arg("mode"))
    return [Node(package=n.package, executable=n.executable, name=n.name,
                 parameters=[n.parameters]) for n in plan]


def generate_launch_description():
    """Gain server, plant and one agent per follower of the scenario."""
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="paper_example"),
        DeclareLaunchArgument("schedule_file", default_value=""),
        DeclareLaunchArgument("timing", default_value="lockstep"),
        DeclareLaunchArgument("mode", default_value="interpolated"),
        OpaqueFunction(function=_nodes),
    ])

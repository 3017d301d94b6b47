# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Launch the live network on a full ROS 2 install: `ros2 launch lpv_bringup network.launch.py`.

Arguments: scenario (default paper_example), schedule_file (a schedule.json from
`lpv synth`; empty = the gain server synthesizes at start), followers (N, default 20),
timing (lockstep | realtime). With pip-only ROS (no `launch` on PyPI) use `lpv run`.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    scenario = LaunchConfiguration("scenario").perform(context)
    schedule = LaunchConfiguration("schedule_file").perform(context)
    n = int(LaunchConfiguration("followers").perform(context))
    timing = LaunchConfiguration("timing").perform(context)
    nodes = [
        Node(package="gain_server", executable="gain_server", name="gain_server",
             parameters=[{"scenario": scenario, "schedule_file": schedule}]),
        Node(package="plant_sim", executable="plant_sim", name="plant_sim",
             parameters=[{"scenario": scenario, "timing": timing}]),
    ]
    nodes += [Node(package="agent_node", executable="agent_node", name=f"agent_{i}",
                   parameters=[{"agent_id": i}]) for i in range(1, n + 1)]
    return nodes


def generate_launch_description():
    """Gain server, plant and N agents."""
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="paper_example"),
        DeclareLaunchArgument("schedule_file", default_value=""),
        DeclareLaunchArgument("followers", default_value="20"),
        DeclareLaunchArgument("timing", default_value="lockstep"),
        OpaqueFunction(function=_nodes),
    ])

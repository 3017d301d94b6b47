# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Names: the hidden hub node, the readers it stands for, an agent's name from its argv."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from lpv_ros.topics import EXECUTORS, hub_node_name, readers_by_agent

ROOT = Path(__file__).resolve().parents[1]


def test_the_hub_is_hidden_and_stands_for_its_agents():
    assert hub_node_name(1, 3) == "_agents_1_3"
    assert readers_by_agent("_agents_1_3") == ["agent_1", "agent_2", "agent_3"]
    assert readers_by_agent("agent_5") == ["agent_5"]
    assert readers_by_agent("recorder") == ["recorder"]
    assert readers_by_agent("agents_1_3") == ["agents_1_3"]  # not a hub's name


def test_one_executor_path_and_its_baseline():
    assert EXECUTORS == ("waitset", "single")


@pytest.mark.parametrize(("argv", "name"), [
    (["agent_node", "--ros-args", "-p", "agent_id:=3"], "agent_3"),
    (["agent_node", "--ros-args", "--param", "agent_id:=12", "-r", "__ns:=/x"], "agent_12"),
    (["agent_node", "--ros-args", "-r", "__node:=a", "-p", "mode:=switching"], "agent_node"),
    (["agent_node", "--ros-args", "-p", "agent_id:=3", "-p", "agent_id:=4"], "agent_4"),
    (["agent_node", "--ros-args", "-p", "agent_id:=x"], "agent_node"),
    (["agent_node", "-p", "agent_id:=3"], "agent_node"),  # not a ROS argument
    (["agent_node", "--ros-args", "-p", "agent_id:=3", "--", "-p", "agent_id:=5"], "agent_3"),
])
def test_an_agent_started_by_hand_is_named_by_its_id(argv, name):
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")
    if str(ROOT / "agent_node") not in sys.path:
        sys.path.insert(0, str(ROOT / "agent_node"))
    from agent_node.agent_node import default_node_name

    assert default_node_name(argv) == name


def test_a_restarted_node_is_one_publisher_not_two():
    """multiple_publishers counts nodes: a restarted node's lingering old writer (same
    namespace and name) is the same node; another node, or the same name elsewhere, is not."""
    from types import SimpleNamespace

    from lpv_ros.topics import publisher_nodes

    def info(ns, name):
        return SimpleNamespace(node_namespace=ns, node_name=name)

    assert publisher_nodes([info("/", "plant_sim"), info("/", "plant_sim")]) == ["/plant_sim"]
    assert publisher_nodes([info("/", "plant_sim"), info("/", "rogue")]) == ["/plant_sim",
                                                                             "/rogue"]
    assert publisher_nodes([info("/h1", "agent_3"), info("/h2/", "agent_3")]) == [
        "/h1/agent_3", "/h2/agent_3"]

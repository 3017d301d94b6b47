# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_recorder: the bag recorder node, on lpv_ros and lpv_bag.

- :mod:`lpv_recorder.recorder`: node ``recorder`` (``ros2 run lpv_recorder record``):
  the network's topics taken raw from DDS into a rosbag2 bag written by
  :mod:`lpv_bag.bag_writer`.
- :mod:`lpv_recorder.verbs`: ``lpv record`` (an entry point of ``lpv.verbs``).

It imports nothing of lpv_bringup (the launcher starts it as a process), lpv_analysis or
the other nodes (``tests/test_layers.py``).
"""

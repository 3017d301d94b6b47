# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_bag: the run bags without ROS: MCAP file and rosbag2 writer, reader, repair, types.

- :mod:`lpv_bag.bag_writer`: the MCAP records and the rosbag2 directory (the recorder's).
- :mod:`lpv_bag.bag_reader`: a run bag's topics as arrays (rosbags).
- :mod:`lpv_bag.bag_repair`: a bag cut by a killed recorder rebuilt (``lpv repair``).
- :mod:`lpv_bag.bag_types`: message types from the bag or the installed ``.msg`` files.

Nothing here imports rclpy, lpv_ros or lpv_bringup (``tests/test_layers.py``).
"""

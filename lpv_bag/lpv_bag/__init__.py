# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_bag: the run bags without ROS: MCAP file and rosbag2 writer, reader, repair, types.

- :mod:`lpv_bag.bag_writer`: the rosbag2 directory of MCAP files (the recorder's), on
  :mod:`lpv_bag.mcap_file` (one MCAP file: the ``mcap`` library's records, the chunks
  built by numpy) and :mod:`lpv_bag.bag_metadata` (``metadata.yaml``, QoS profiles).
- :mod:`lpv_bag.bag_reader`: a run bag's topics as arrays (rosbags), decoded by
  :mod:`lpv_bag.bag_decode`.
- :mod:`lpv_bag.bag_repair`: a bag cut by a killed recorder rebuilt (``lpv repair``).
- :mod:`lpv_bag.bag_types`: message types from the bag or the installed ``.msg`` files.

Nothing here imports rclpy, lpv_ros or lpv_bringup (``tests/test_layers.py``).
"""

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The rosbag2 side of a bag: ``metadata.yaml`` (version 9, Jazzy), topics and QoS profiles.

:func:`bag_metadata` is the ``rosbag2_bagfile_information`` of a finished bag (per topic
message counts, the offered QoS profiles of :func:`qos_dict`, the RIHS01 type hashes, per
file counts and times), as ``ros2 bag record`` writes it with its MCAP storage;
:func:`metadata_yaml` writes such mappings as rosbag2 does (no anchors, keys in order).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import yaml

__all__ = ["ROSBAG2_VERSION", "ROS_DISTRO", "BagTopic", "qos_dict", "bag_metadata",
           "metadata_yaml"]

#: rosbag2 metadata version of Jazzy.
ROSBAG2_VERSION = 9
#: ``ros_distro`` stored in the metadata.
ROS_DISTRO = "jazzy"
#: A QoS duration of "infinite" as rmw reports it (``RMW_DURATION_INFINITE``).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


class _Dumper(yaml.SafeDumper):
    """YAML without anchors and aliases (each mapping written out, as rosbag2 does)."""

    def ignore_aliases(self, data) -> bool:
        return True


def metadata_yaml(data) -> str:
    """``data`` as rosbag2 writes its YAML: keys in order, every mapping written out."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False)


def qos_dict(history: str = "keep_last", depth: int = 0, reliability: str = "reliable",
             durability: str = "volatile", deadline: dict | None = None,
             lifespan: dict | None = None, liveliness: str = "automatic",
             liveliness_lease_duration: dict | None = None,
             avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile in rosbag2's version 9 form (policy names in lower case).

    Parameters
    ----------
    history, reliability, durability, liveliness : str
        Policy names as rmw spells them, lower case (``keep_last``, ``reliable``,
        ``transient_local``, ``automatic``, ...).
    depth : int
        History depth.
    deadline, lifespan, liveliness_lease_duration : dict, optional
        ``{"sec": s, "nsec": ns}``; default infinite.
    avoid_ros_namespace_conventions : bool
        As the profile says.

    Returns
    -------
    dict
        The profile as ``metadata.yaml`` stores it.
    """
    return {"history": history, "depth": int(depth), "reliability": reliability,
            "durability": durability, "deadline": dict(deadline or _INFINITE),
            "lifespan": dict(lifespan or _INFINITE), "liveliness": liveliness,
            "liveliness_lease_duration": dict(liveliness_lease_duration or _INFINITE),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


@dataclass
class BagTopic:
    """One topic of a bag being written.

    Attributes
    ----------
    name : str
        Absolute topic name.
    msgtype : str
        ROS type, ``pkg/msg/Name``.
    type_hash : str
        RIHS01 hash of the type.
    qos : list of dict
        Offered QoS profiles (:func:`qos_dict`).
    channel : int
        MCAP channel id.
    serialization_format : str
        ``cdr``.
    count : int
        Messages written to the bag's files so far (counted a chunk at a time: all of
        them after :meth:`lpv_bag.bag_writer.BagWriter.flush`).
    """

    name: str
    msgtype: str
    type_hash: str
    qos: list = field(default_factory=list)
    channel: int = 0
    serialization_format: str = "cdr"
    count: int = 0


def bag_metadata(files: list[str], topics: list[BagTopic], start_ns: int, end_ns: int,
                 custom_data: dict | None = None, per_file: list[dict] | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a finished bag.

    Parameters
    ----------
    files : list of str
        Storage file names, relative to the bag directory.
    topics : list of BagTopic
        Every topic with its message count.
    start_ns, end_ns : int
        Receive time of the first and the last message [ns] (0, 0 for an empty bag).
    custom_data : dict, optional
        String pairs stored as ``custom_data``.
    per_file : list of dict, optional
        Per file ``start``, ``end`` [ns] and ``count`` (default: the whole bag's for each).

    Returns
    -------
    dict
        Version 9 metadata (``ros_distro: jazzy``, storage ``mcap``, no compression).
    """
    count = sum(t.count for t in topics)
    duration = {"nanoseconds": max(0, end_ns - start_ns)}
    start = {"nanoseconds_since_epoch": start_ns}
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": duration,
        "starting_time": start,
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.qos,
                                "type_description_hash": t.type_hash},
             "message_count": t.count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": list(files),
        "files": [{"path": f, "starting_time": start, "duration": duration,
                   "message_count": count} for f in files] if per_file is None else [
            {"path": f["path"],
             "starting_time": {"nanoseconds_since_epoch": f["start"] or 0},
             "duration": {"nanoseconds": max(0, f["end"] - (f["start"] or f["end"]))},
             "message_count": f["count"]} for f in per_file],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }

# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Writing rosbag2 bags: one MCAP file (the ``mcap`` library) and a ``metadata.yaml``.

:class:`BagWriter` writes CDR bytes as they come (nothing is deserialized) into small,
uncompressed MCAP chunks through the public API of :class:`mcap.writer.Writer`
(``chunk_size``, :meth:`~mcap.writer.Writer.flush`), so a writer killed with SIGKILL
loses at most its open chunk; :mod:`lpv_bringup.bag_repair` rebuilds the rest.  On
:meth:`BagWriter.close` the MCAP summary and the rosbag2 metadata (version 9, Jazzy: per
topic message counts, the offered QoS profiles, the RIHS01 type hashes) are written, as
``ros2 bag record`` does with its MCAP storage: rosbags and ``ros2 bag`` read the result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from lpv_core.errors import LPVError

__all__ = ["ROSBAG2_VERSION", "ROS_DISTRO", "CHUNK_SIZE", "BagWriter", "BagTopic",
           "qos_dict", "bag_metadata"]

#: rosbag2 metadata version of Jazzy.
ROSBAG2_VERSION = 9
#: ``ros_distro`` stored in the metadata.
ROS_DISTRO = "jazzy"
#: Default MCAP chunk size [bytes]: what a SIGKILL can lose at most (with the flush period).
CHUNK_SIZE = 64 * 1024
#: A QoS duration of "infinite" as rmw reports it (``RMW_DURATION_INFINITE``).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


class _Dumper(yaml.SafeDumper):
    """YAML without anchors and aliases (each mapping written out, as rosbag2 does)."""

    def ignore_aliases(self, data) -> bool:
        return True


def _yaml(data) -> str:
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
        Messages written so far.
    """

    name: str
    msgtype: str
    type_hash: str
    qos: list = field(default_factory=list)
    channel: int = 0
    serialization_format: str = "cdr"
    count: int = 0


def bag_metadata(files: list[str], topics: list[BagTopic], start_ns: int, end_ns: int,
                 custom_data: dict | None = None) -> dict:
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
                   "message_count": count} for f in files],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


class BagWriter:
    """A rosbag2 directory with one MCAP file, written message by message.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (it must not exist); the MCAP file is
        ``<path>/<name>.mcap`` as rosbag2 names it.
    chunk_size : int, optional
        Bytes after which the open chunk is written out (default 64 KiB).
    custom_data : dict, optional
        ``custom_data`` of the metadata (string pairs).

    Raises
    ------
    LPVError
        If ``path`` exists.

    Notes
    -----
    Call :meth:`flush` periodically to bound what a kill loses in time as well.
    """

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE,
                 custom_data: dict | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise LPVError(f"output {self.path} exists already: choose a new bag directory")
        self.path.mkdir(parents=True)
        self.file = self.path / f"{self.path.name}.mcap"
        self.topics: dict[str, BagTopic] = {}
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._schemas: dict[str, int] = {}
        self._start: int | None = None
        self._end = 0
        self._fh = open(self.file, "xb")  # noqa: SIM115 - closed in close()
        self._mcap = Writer(self._fh, chunk_size=int(chunk_size),
                            compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library="lpv_bringup")

    @property
    def closed(self) -> bool:
        """True once :meth:`close` finished the bag."""
        return self._mcap is None

    def add_topic(self, name: str, msgtype: str, msgdef: str, type_hash: str,
                  qos: list | None = None, encoding: str = "ros2msg",
                  serialization_format: str = "cdr") -> BagTopic:
        """Add a topic (one MCAP channel; the schema once per type).

        Parameters
        ----------
        name : str
            Absolute topic name.
        msgtype : str
            ROS type ``pkg/msg/Name``.
        msgdef : str
            Its full definition (with dependencies) in ``encoding``.
        type_hash : str
            Its RIHS01 hash.
        qos : list of dict, optional
            Offered QoS profiles (:func:`qos_dict`).
        encoding : str, optional
            Schema encoding: ``ros2msg`` (default) or ``ros2idl``.
        serialization_format : str, optional
            Message encoding, ``cdr``.

        Returns
        -------
        BagTopic
            The topic, to pass to :meth:`write`.

        Raises
        ------
        LPVError
            If the topic was added already.
        """
        if name in self.topics:
            raise LPVError(f"{self.path}: topic {name} added twice")
        sid = self._schemas.get(msgtype)
        if sid is None:
            sid = self._schemas[msgtype] = self._mcap.register_schema(
                msgtype, encoding, msgdef.encode("utf-8"))
        profiles = list(qos or [])
        meta = {"offered_qos_profiles": _yaml(profiles).strip()
                if profiles else "", "topic_type_hash": type_hash}
        channel = self._mcap.register_channel(name, serialization_format, sid, meta)
        topic = self.topics[name] = BagTopic(name, msgtype, type_hash, profiles, channel,
                                             serialization_format)
        return topic

    def write(self, topic: BagTopic, log_time: int, data: bytes | memoryview) -> None:
        """Write one serialized message.

        Parameters
        ----------
        topic : BagTopic
            From :meth:`add_topic`.
        log_time : int
            Receive time [ns since the epoch].
        data : bytes
            The CDR bytes, untouched.
        """
        self._mcap.add_message(topic.channel, log_time, bytes(data), log_time)
        topic.count += 1
        self._start = log_time if self._start is None else min(self._start, log_time)
        self._end = max(self._end, log_time)

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the file."""
        if self._mcap is not None:
            self._mcap.flush()

    def close(self) -> dict:
        """Finish the MCAP file (summary) and write ``metadata.yaml``.

        Returns
        -------
        dict
            Messages written per topic (absolute names).
        """
        if self._mcap is not None:
            start = self._start or 0
            info = bag_metadata([self.file.name], list(self.topics.values()), start,
                                self._end if self._start is not None else 0,
                                self.custom_data)
            # as rosbag2's MCAP storage: the metadata also inside the file
            self._mcap.add_metadata("rosbag2", {
                "serialized_metadata": _yaml(info),
                "ros_distro": ROS_DISTRO})
            self._mcap.finish()
            self._fh.close()
            self._mcap = None
            tmp = self.path / "metadata.yaml.tmp"
            tmp.write_text(_yaml({"rosbag2_bagfile_information": info}), encoding="utf-8")
            tmp.replace(self.path / "metadata.yaml")
        return {t.name: t.count for t in self.topics.values()}

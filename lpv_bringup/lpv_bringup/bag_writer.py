# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Writing rosbag2 bags: MCAP files (the ``mcap`` library) and a ``metadata.yaml``.

:class:`BagWriter` writes CDR bytes as they come (nothing is deserialized) into small,
uncompressed MCAP chunks through the public API of :class:`mcap.writer.Writer`
(``chunk_size``, :meth:`~mcap.writer.Writer.flush`), so a writer killed with SIGKILL
loses at most its open chunk; :mod:`lpv_bringup.bag_repair` rebuilds the rest.  On
:meth:`BagWriter.close` the MCAP summary and the rosbag2 metadata (version 9, Jazzy: per
topic message counts, the offered QoS profiles, the RIHS01 type hashes) are written, as
``ros2 bag record`` does with its MCAP storage: rosbags and ``ros2 bag`` read the result.
A long recording is split into files of ``split_seconds`` each (rosbag2's
``max_bagfile_duration``): each file's chunk index is released when it is finished.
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
#: Default MCAP chunk size [bytes]: what a SIGKILL can lose at most (with the flush period,
#: which in the recorder writes a chunk every 0.2 s: at 200 Hz, ~220 kB of messages).
CHUNK_SIZE = 256 * 1024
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


class BagWriter:
    """A rosbag2 directory of MCAP files, written message by message.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (it must not exist); the MCAP files are
        ``<path>/<name>_0.mcap``, ``<name>_1.mcap``, ... as rosbag2 names them.
    chunk_size : int, optional
        Bytes after which the open chunk is written out (default :data:`CHUNK_SIZE`).
    custom_data : dict, optional
        ``custom_data`` of the metadata (string pairs).
    split_seconds : float, optional
        Start a new file once the open one holds this many seconds of messages (at the
        next :meth:`flush`; rosbag2's ``max_bagfile_duration``); 0 (default): one file.

    Raises
    ------
    LPVError
        If ``path`` exists.

    Notes
    -----
    Call :meth:`flush` periodically to bound what a kill loses in time as well.  An MCAP
    writer keeps the index of every chunk of its file in memory until the file is
    finished (the summary needs it: ~2.4 kB a chunk with 62 topics, ~40 kB/s at 200 Hz),
    so a long recording splits its files to keep its memory bounded.
    """

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE,
                 custom_data: dict | None = None, split_seconds: float = 0.0) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise LPVError(f"output {self.path} exists already: choose a new bag directory")
        self.path.mkdir(parents=True)
        self.topics: dict[str, BagTopic] = {}
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.chunk_size = int(chunk_size)
        self.split_ns = int(max(0.0, float(split_seconds)) * 1e9)
        #: the files written so far: name, first and last receive time, messages
        self.files: list[dict] = []
        self._msgdefs: dict[str, tuple[str, bytes]] = {}  # schema of each type
        self._start: int | None = None
        self._end = 0
        self._mcap: Writer | None = None
        self._open()

    def _open(self) -> None:
        """Start the next MCAP file, with every schema and channel known so far."""
        self.file = self.path / f"{self.path.name}_{len(self.files)}.mcap"
        self.files.append({"path": self.file.name, "start": None, "end": 0, "count": 0})
        self._fh = open(self.file, "xb")  # noqa: SIM115 - closed in _finish_file()
        self._mcap = Writer(self._fh, chunk_size=self.chunk_size,
                            compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library="lpv_bringup")
        self._schemas: dict[str, int] = {}
        for topic in self.topics.values():
            topic.channel = self._register(topic)

    def _register(self, topic: BagTopic) -> int:
        """Register ``topic``'s schema (once per type and file) and channel; its id."""
        sid = self._schemas.get(topic.msgtype)
        if sid is None:
            encoding, msgdef = self._msgdefs[topic.msgtype]
            sid = self._schemas[topic.msgtype] = self._mcap.register_schema(
                topic.msgtype, encoding, msgdef)
        meta = {"offered_qos_profiles": _yaml(topic.qos).strip()
                if topic.qos else "", "topic_type_hash": topic.type_hash}
        return self._mcap.register_channel(topic.name, topic.serialization_format, sid, meta)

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
        self._msgdefs.setdefault(msgtype, (encoding, msgdef.encode("utf-8")))
        topic = BagTopic(name, msgtype, type_hash, list(qos or []), 0, serialization_format)
        topic.channel = self._register(topic)
        self.topics[name] = topic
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
        f = self.files[-1]
        f["start"] = log_time if f["start"] is None else min(f["start"], log_time)
        f["end"] = max(f["end"], log_time)
        f["count"] += 1

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the file.

        With ``split_seconds``, a file that holds that much is finished here and the
        next one started.
        """
        if self._mcap is None:
            return
        self._mcap.flush()
        f = self.files[-1]
        if self.split_ns and f["count"] and f["end"] - f["start"] >= self.split_ns:
            self._finish_file()
            self._open()

    def _finish_file(self, info: dict | None = None) -> None:
        if info is not None:  # as rosbag2's MCAP storage: the metadata inside the file
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _yaml(info),
                                                "ros_distro": ROS_DISTRO})
        self._mcap.finish()
        self._fh.close()
        self._mcap = None

    def close(self) -> dict:
        """Finish the open MCAP file (summary) and write ``metadata.yaml``.

        Returns
        -------
        dict
            Messages written per topic (absolute names).
        """
        if self._mcap is not None:
            start = self._start or 0
            info = bag_metadata([f["path"] for f in self.files], list(self.topics.values()),
                                start, self._end if self._start is not None else 0,
                                self.custom_data, per_file=self.files)
            self._finish_file(info)
            tmp = self.path / "metadata.yaml.tmp"
            tmp.write_text(_yaml({"rosbag2_bagfile_information": info}), encoding="utf-8")
            tmp.replace(self.path / "metadata.yaml")
        return {t.name: t.count for t in self.topics.values()}

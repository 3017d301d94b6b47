# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Writing rosbag2 bags: MCAP files and a ``metadata.yaml``.

:class:`BagWriter` writes CDR bytes as they come (nothing is deserialized) into small,
uncompressed MCAP chunks, so a writer killed with SIGKILL loses at most its open chunk;
:mod:`lpv_bag.bag_repair` rebuilds the rest.  On :meth:`BagWriter.close` the MCAP
summary and the rosbag2 metadata (version 9, Jazzy: per topic message counts, the
offered QoS profiles, the RIHS01 type hashes) are written, as ``ros2 bag record`` does
with its MCAP storage: rosbags, the ``mcap`` library and ``ros2 bag`` read the result.
A long recording is split into files of ``split_seconds`` each (rosbag2's
``max_bagfile_duration``): each file's chunk index is released when it is finished.

The MCAP records are built here (:class:`McapFile`, after the MCAP specification)
rather than by :class:`mcap.writer.Writer`, because a recorder of every topic pays
per message: the library builds each message record and its index entry with about
fifteen Python calls as it comes.  Here a message is three list appends when it is
written (:meth:`BagWriter.write`, or the recorder's own appends to
:meth:`BagWriter.message_buffers`); its record, the chunk, the chunk's message indexes
and the counts are built once per chunk, by numpy, in a fixed number of calls for all
of its messages.  The file is what the library writes: header, schemas and channels
before the chunks that use them, chunks each followed by one message index per channel,
and a summary of schemas, channels, statistics, chunk and metadata indexes with its
offsets and checksum.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from lpv_core.errors import LPVError
from lpv_core.jsondata import write_text_atomic

__all__ = ["ROSBAG2_VERSION", "ROS_DISTRO", "CHUNK_SIZE", "BagWriter", "BagTopic",
           "McapFile", "qos_dict", "bag_metadata"]

#: rosbag2 metadata version of Jazzy.
ROSBAG2_VERSION = 9
#: ``ros_distro`` stored in the metadata.
ROS_DISTRO = "jazzy"
#: Default MCAP chunk size [bytes]: what a SIGKILL can lose at most (with the flush period,
#: which in the recorder writes a chunk every 0.2 s: at 200 Hz, ~220 kB of messages).
CHUNK_SIZE = 256 * 1024
#: A QoS duration of "infinite" as rmw reports it (``RMW_DURATION_INFINITE``).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


#: MCAP magic, at the start and the end of a file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: MCAP record opcodes (the specification's numbering).
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _CHUNK_INDEX = range(1, 9)
_STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = range(0x0B, 0x10)
#: The fixed part of a message record: opcode, record length, channel, sequence, log time
#: and publish time, packed little-endian (31 bytes; the CDR bytes follow).
_MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                          ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
_HEAD = _MESSAGE_HEAD.itemsize


def _string(text: str) -> bytes:
    """An MCAP string: uint32 byte length, UTF-8."""
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


def _sized(data: bytes) -> bytes:
    """MCAP bytes with a uint32 length prefix."""
    return struct.pack("<I", len(data)) + data


def _string_map(items: dict) -> bytes:
    """An MCAP ``Map<string, string>``: uint32 byte length, then key and value strings."""
    return _sized(b"".join(_string(str(k)) + _string(str(v)) for k, v in items.items()))


def _record(opcode: int, body: bytes) -> bytes:
    """One MCAP record: opcode, uint64 body length, body."""
    return struct.pack("<BQ", opcode, len(body)) + body


class McapFile:
    """One MCAP file, written chunk by chunk (profile ``ros2``, uncompressed chunks).

    Schema and channel records go into the next chunk, before its messages (as the
    ``mcap`` library writes them: every complete chunk reads with the ones before it);
    :meth:`add_chunk` writes a chunk of messages and its message indexes;
    :meth:`finish` writes the summary (schemas, channels, statistics, chunk and metadata
    indexes, summary offsets), the footer with the summary's CRC and the closing magic.
    Every chunk carries the CRC of its records.

    Parameters
    ----------
    path : Path
        File to create (it must not exist).
    library : str, optional
        The header's ``library``.
    """

    def __init__(self, path: Path, library: str = "lpv_bringup") -> None:
        self._fh = open(path, "xb")  # noqa: SIM115 - closed by finish()
        self._offset = 0
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._prefix: list[bytes] = []  # schema and channel records for the next chunk
        #: messages per channel id, in this file
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start = 0
        self.end = 0
        self._put(MCAP_MAGIC + _record(_HEADER, _string("ros2") + _string(library)))

    def _put(self, data: bytes) -> None:
        self._fh.write(data)
        self._offset += len(data)

    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        """Add a schema record (``ros2msg`` or ``ros2idl`` text of the type)."""
        rec = _record(_SCHEMA, struct.pack("<H", schema_id) + _string(name)
                      + _string(encoding) + _sized(data))
        self._prefix.append(rec)
        self._schemas.append(rec)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                    metadata: dict) -> None:
        """Add a channel record (``metadata``: string pairs)."""
        rec = _record(_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic)
                      + _string(encoding) + _string_map(metadata))
        self._prefix.append(rec)
        self._channels.append(rec)

    def add_metadata(self, name: str, metadata: dict) -> None:
        """Write a metadata record (string pairs) and remember its index."""
        rec = _record(_METADATA, _string(name) + _string_map(metadata))
        self._metadata_indexes.append(_record(_METADATA_INDEX, struct.pack(
            "<QQ", self._offset, len(rec)) + _string(name)))
        self._put(rec)

    def add_chunk(self, channels: np.ndarray, log_times: np.ndarray, data: list) -> None:
        """Write one chunk of messages (publish time = log time) and its message indexes.

        Parameters
        ----------
        channels : numpy.ndarray of uint16
            Channel id of each message.
        log_times : numpy.ndarray of uint64
            Log time of each message [ns].
        data : list of bytes
            The messages' bytes.
        """
        n = len(data)
        lengths = np.fromiter(map(len, data), np.int64, n)
        head = np.empty(n, _MESSAGE_HEAD)
        head["opcode"] = _MESSAGE
        head["length"] = lengths + (_HEAD - 9)
        head["channel"] = channels
        head["sequence"] = 0
        head["log_time"] = log_times
        head["publish_time"] = log_times
        prefix = b"".join(self._prefix)
        self._prefix.clear()
        parts: list = [prefix] * (2 * n + 1)
        parts[1::2] = head.view(f"V{_HEAD}").tolist()  # each message's 31 bytes
        parts[2::2] = data
        records = b"".join(parts)
        offsets = np.full(n, len(prefix), np.int64)  # of each record in the chunk's records
        offsets[1:] += np.cumsum(lengths[:-1] + _HEAD)
        start, end = int(log_times.min()), int(log_times.max())
        chunk_start = self._offset
        body = (struct.pack("<QQQI", start, end, len(records), zlib.crc32(records))
                + _string("") + struct.pack("<Q", len(records)))
        self._put(struct.pack("<BQ", _CHUNK, len(body) + len(records)) + body)
        self._put(records)
        chunk_length = self._offset - chunk_start
        # one message index per channel, in channel order: (log time, offset) pairs
        order = np.argsort(channels, kind="stable")
        pairs = np.empty((n, 2), "<u8")
        pairs[:, 0] = log_times[order]
        pairs[:, 1] = offsets[order]
        ids, first, counts = np.unique(channels[order], return_index=True, return_counts=True)
        indexes, where = [], []
        at = self._offset
        for cid, i, k in zip(ids.tolist(), first.tolist(), counts.tolist()):
            rec = struct.pack("<BQHI", _MESSAGE_INDEX, 6 + 16 * k, cid, 16 * k) + pairs[
                i:i + k].tobytes()
            where.append(struct.pack("<HQ", cid, at))
            indexes.append(rec)
            at += len(rec)
            self.channel_counts[cid] = self.channel_counts.get(cid, 0) + k
        index = b"".join(indexes)
        self._put(index)
        self._chunk_indexes.append(_record(_CHUNK_INDEX, struct.pack(
            "<QQQQ", start, end, chunk_start, chunk_length) + _sized(b"".join(where))
            + struct.pack("<Q", len(index)) + _string("")
            + struct.pack("<QQ", len(records), len(records))))
        self.start = start if not self.message_count else min(self.start, start)
        self.end = max(self.end, end)
        self.message_count += n

    def flush(self) -> None:
        """Hand what was written to the operating system."""
        self._fh.flush()

    def finish(self) -> None:
        """Write the summary, the footer and the closing magic; close the file."""
        self._put(b"".join(self._prefix))  # channels added after the last message
        self._put(_record(_DATA_END, struct.pack("<I", 0)))
        stats = _record(_STATISTICS, struct.pack(
            "<QHIIIIQQ", self.message_count, len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), len(self._chunk_indexes), self.start, self.end)
            + _sized(b"".join(struct.pack("<HQ", c, k)
                              for c, k in sorted(self.channel_counts.items()))))
        summary_start = self._offset
        summary, offsets = [], []
        size = 0
        for opcode, group in ((_SCHEMA, self._schemas), (_CHANNEL, self._channels),
                              (_STATISTICS, [stats]), (_CHUNK_INDEX, self._chunk_indexes),
                              (_METADATA_INDEX, self._metadata_indexes)):
            if group:
                blob = b"".join(group)
                offsets.append(_record(_SUMMARY_OFFSET, struct.pack(
                    "<BQQ", opcode, summary_start + size, len(blob))))
                summary.append(blob)
                size += len(blob)
        offsets_start = summary_start + size
        data = b"".join(summary + offsets)
        footer = struct.pack("<BQQQ", _FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(footer, zlib.crc32(data))
        self._put(data + footer + struct.pack("<I", crc) + MCAP_MAGIC)
        self._fh.close()
        self._chunk_indexes.clear()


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
        Messages written to the bag's files so far (counted a chunk at a time: all of
        them after :meth:`BagWriter.flush`).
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
    Call :meth:`flush` periodically to bound what a kill loses in time as well.  The
    chunk index of every chunk of the open file is held until the file is finished (the
    summary needs it: ~0.7 kB a chunk with 62 topics), so a long recording splits its
    files to keep its memory bounded.  Channel ids are the same in every file of a bag.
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
        self._msgdefs: dict[str, tuple[int, str, bytes]] = {}  # type: schema id, encoding, text
        self._by_channel: dict[int, BagTopic] = {}
        self._channel_meta: dict[str, dict] = {}  # each topic's channel metadata
        self._next_channel = 1
        # the open chunk: channel ids, log times and bytes of its messages
        self._channels: list[int] = []
        self._times: list[int] = []
        self._data: list[bytes] = []
        self._counted = 0  # messages of the open chunk whose bytes are in _bytes
        self._bytes = 0
        self._start: int | None = None
        self._end = 0
        self._mcap: McapFile | None = None
        self._open()

    def _open(self) -> None:
        """Start the next MCAP file, with every schema and channel known so far."""
        self.file = self.path / f"{self.path.name}_{len(self.files)}.mcap"
        self.files.append({"path": self.file.name, "start": None, "end": 0, "count": 0})
        self._mcap = McapFile(self.file)
        for msgtype, (sid, encoding, msgdef) in self._msgdefs.items():
            self._mcap.add_schema(sid, msgtype, encoding, msgdef)
        for topic in self.topics.values():
            self._add_channel(topic)

    def _add_channel(self, topic: BagTopic) -> None:
        meta = self._channel_meta.get(topic.name)
        if meta is None:  # once per topic: every file of the bag repeats it
            meta = self._channel_meta[topic.name] = {
                "offered_qos_profiles": _yaml(topic.qos).strip() if topic.qos else "",
                "topic_type_hash": topic.type_hash}
        self._mcap.add_channel(topic.channel, self._msgdefs[topic.msgtype][0], topic.name,
                               topic.serialization_format, meta)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` finished the bag."""
        return self._mcap is None

    def new_channel_id(self) -> int:
        """Reserve a channel id for a topic added later (:meth:`add_topic` ``channel``).

        Returns
        -------
        int
            An id no topic of the bag has or will be given otherwise.
        """
        cid = self._next_channel
        if cid > 0xFFFF:
            raise LPVError(f"{self.path}: more than 65535 channels")
        self._next_channel += 1
        return cid

    def add_topic(self, name: str, msgtype: str, msgdef: str, type_hash: str,
                  qos: list | None = None, encoding: str = "ros2msg",
                  serialization_format: str = "cdr", channel: int | None = None) -> BagTopic:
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
        channel : int, optional
            Its channel id, from :meth:`new_channel_id` (default: a new one).

        Returns
        -------
        BagTopic
            The topic, to pass to :meth:`write`.

        Raises
        ------
        LPVError
            If the topic was added already, or the channel id is taken or was not
            reserved.
        """
        if name in self.topics:
            raise LPVError(f"{self.path}: topic {name} added twice")
        if channel is None:
            channel = self.new_channel_id()
        elif channel in self._by_channel or not 0 < channel < self._next_channel:
            raise LPVError(f"{self.path}: channel id {channel} of {name} is taken or "
                           "was not reserved")
        if msgtype not in self._msgdefs:
            sid, text = len(self._msgdefs) + 1, msgdef.encode("utf-8")
            self._msgdefs[msgtype] = (sid, encoding, text)
            self._mcap.add_schema(sid, msgtype, encoding, text)
        topic = BagTopic(name, msgtype, type_hash, list(qos or []), channel,
                         serialization_format)
        self._add_channel(topic)
        self.topics[name] = topic
        self._by_channel[channel] = topic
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
            The CDR bytes, untouched (a buffer other than bytes is copied).
        """
        if type(data) is not bytes:
            data = bytes(data)
        self._channels.append(topic.channel)
        self._times.append(log_time)
        self._data.append(data)
        self.commit()

    def message_buffers(self) -> tuple[list, list, list]:
        """The open chunk's lists, for a caller that appends messages itself.

        Append to all three lists alike: the channel id (:attr:`BagTopic.channel`, of a
        topic added before the next :meth:`commit`), the log time [ns] and the message's
        ``bytes``; then call :meth:`commit`.  The lists stay the same objects for the
        writer's life (their ``append`` may be bound once).

        Returns
        -------
        channels, log_times, data : list
        """
        return self._channels, self._times, self._data

    def commit(self) -> None:
        """Account for messages appended to :meth:`message_buffers`; write a full chunk."""
        new = len(self._data) - self._counted
        if new:
            self._bytes += sum(map(len, self._data[self._counted:])) + _HEAD * new
            self._counted = len(self._data)
        if self._bytes > self.chunk_size:
            self._write_chunk()

    def _write_chunk(self) -> None:
        """Write the open chunk (if it holds a message)."""
        chunk = self._take_chunk()
        if chunk is not None:
            self._mcap.add_chunk(*chunk)

    def _take_chunk(self) -> tuple[np.ndarray, np.ndarray, list] | None:
        """Count the open chunk's messages and hand it over (None: it holds none)."""
        n = len(self._data)
        if not n or self._mcap is None:
            return None
        if not len(self._channels) == len(self._times) == n:
            raise LPVError(f"{self.path}: message buffers of unequal length")
        channels = np.fromiter(self._channels, np.uint16, n)
        times = np.fromiter(self._times, np.uint64, n)
        unknown = set(np.unique(channels).tolist()).difference(self._by_channel)
        if unknown:
            raise LPVError(f"{self.path}: messages of channels {sorted(unknown)} that no "
                           "topic was added for")
        counts = np.bincount(channels)
        for cid in np.flatnonzero(counts).tolist():
            self._by_channel[cid].count += int(counts[cid])
        start, end = int(times.min()), int(times.max())
        self._start = start if self._start is None else min(self._start, start)
        self._end = max(self._end, end)
        f = self.files[-1]
        f["start"] = start if f["start"] is None else min(f["start"], start)
        f["end"] = max(f["end"], end)
        f["count"] += n
        data = list(self._data)
        self._channels.clear()  # in place: a caller may hold their append
        self._times.clear()
        self._data.clear()
        self._counted = self._bytes = 0
        return channels, times, data

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the file.

        With ``split_seconds``, a file that holds that much is finished here and the
        next one started.
        """
        if self._mcap is None:
            return
        self.commit()
        self._write_chunk()
        self._mcap.flush()
        f = self.files[-1]
        if self.split_ns and f["count"] and f["end"] - f["start"] >= self.split_ns:
            self._finish_file()
            self._open()

    def _finish_file(self, info: dict | None = None, last: tuple | None = None) -> None:
        """Finish the open file: the bag's metadata (if given), its ``last`` chunk."""
        if info is not None:  # as rosbag2's MCAP storage: the metadata inside the file
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _yaml(info),
                                                "ros_distro": ROS_DISTRO})
        if last is not None:  # after the metadata, as the mcap library and rosbag2 order them
            self._mcap.add_chunk(*last)
        self._mcap.finish()
        self._mcap = None

    def close(self) -> dict:
        """Finish the open MCAP file (summary) and write ``metadata.yaml``.

        Returns
        -------
        dict
            Messages written per topic (absolute names).
        """
        if self._mcap is not None:
            self.commit()
            last = self._take_chunk()  # counted into the metadata, written after it
            start = self._start or 0
            info = bag_metadata([f["path"] for f in self.files], list(self.topics.values()),
                                start, self._end if self._start is not None else 0,
                                self.custom_data, per_file=self.files)
            self._finish_file(info, last)
            write_text_atomic(self.path / "metadata.yaml",
                              _yaml({"rosbag2_bagfile_information": info}))
        return {t.name: t.count for t in self.topics.values()}

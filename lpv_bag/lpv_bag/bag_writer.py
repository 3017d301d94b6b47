# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Writing rosbag2 bags: a directory of MCAP files and its ``metadata.yaml``.

:class:`BagWriter` writes CDR bytes as they come (nothing is deserialized) into small,
uncompressed MCAP chunks, so a writer killed with SIGKILL loses at most its open chunk;
:mod:`lpv_bag.bag_repair` rebuilds the rest.  On :meth:`BagWriter.close` the MCAP
summary and the rosbag2 metadata (:mod:`lpv_bag.bag_metadata`: version 9, Jazzy, per
topic message counts, the offered QoS profiles, the RIHS01 type hashes) are written, as
``ros2 bag record`` does with its MCAP storage: rosbags, the ``mcap`` library and ``ros2
bag`` read the result.  A long recording is split into files of ``split_seconds`` each
(rosbag2's ``max_bagfile_duration``), which bounds its memory: the chunk index of every
chunk of the open file is held until the file is finished (the summary needs it: ~0.7 kB
a chunk with 62 topics).  Channel ids are the same in every file of a bag.  Call
:meth:`BagWriter.flush` periodically to bound what a kill loses in time as well.

This module is the rosbag2 layer (files, topics, channels, counts); the MCAP format is
:mod:`lpv_bag.mcap_file`.  A message is three list appends when it is written
(:meth:`BagWriter.write`, or the recorder's own appends to
:meth:`BagWriter.message_buffers`); its record, the chunk, the chunk's message indexes
and the counts are built once per chunk (:meth:`lpv_bag.mcap_file.McapFile.add_chunk`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lpv_core.errors import LPVError
from lpv_core.jsondata import write_text_atomic

from .bag_metadata import (
    ROS_DISTRO,
    ROSBAG2_VERSION,
    BagTopic,
    bag_metadata,
    metadata_yaml,
    qos_dict,
)
from .mcap_file import MCAP_MAGIC, MESSAGE_HEAD_BYTES, McapFile

__all__ = ["ROSBAG2_VERSION", "ROS_DISTRO", "CHUNK_SIZE", "BagWriter", "BagTopic", "OpenChunk",
           "McapFile", "MCAP_MAGIC", "qos_dict", "bag_metadata"]

#: Default MCAP chunk size [bytes]: what a SIGKILL can lose at most (with the flush period,
#: which in the recorder writes a chunk every 0.2 s: at 200 Hz, ~220 kB of messages).
CHUNK_SIZE = 256 * 1024


class OpenChunk:
    """The messages of the chunk being filled: channel ids, log times and bytes.

    Three lists appended to alike; they stay the same objects for the writer's life (a
    caller may bind their ``append`` once).  :meth:`size` counts the bytes appended since
    it last looked, :meth:`arrays` and :meth:`clear` hand the chunk over.
    """

    def __init__(self, label: str) -> None:
        self.label = label  # what an error names (the bag)
        self.channels: list[int] = []
        self.times: list[int] = []
        self.data: list[bytes] = []
        self._counted = 0  # messages whose bytes are in _bytes
        self._bytes = 0

    def size(self) -> int:
        """Bytes of the chunk's message records so far."""
        new = len(self.data) - self._counted
        if new:
            self._bytes += sum(map(len, self.data[self._counted:])) + MESSAGE_HEAD_BYTES * new
            self._counted = len(self.data)
        return self._bytes

    def arrays(self, known) -> tuple[np.ndarray, np.ndarray]:
        """The channel ids (uint16) and log times (uint64) of the chunk's messages.

        Raises
        ------
        LPVError
            The lists differ in length, or a channel id is not in ``known``.
        """
        n = len(self.data)
        if not len(self.channels) == len(self.times) == n:
            raise LPVError(f"{self.label}: message buffers of unequal length")
        channels = np.fromiter(self.channels, np.uint16, n)
        unknown = set(np.unique(channels).tolist()).difference(known)
        if unknown:
            raise LPVError(f"{self.label}: messages of channels {sorted(unknown)} that no "
                           "topic was added for")
        return channels, np.fromiter(self.times, np.uint64, n)

    def clear(self) -> None:
        """Empty the chunk (in place: a caller may hold the lists' append)."""
        self.channels.clear()
        self.times.clear()
        self.data.clear()
        self._counted = self._bytes = 0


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
        self._chunk = OpenChunk(str(self.path))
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
                "offered_qos_profiles": metadata_yaml(topic.qos).strip() if topic.qos else "",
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
        chunk = self._chunk
        chunk.channels.append(topic.channel)
        chunk.times.append(log_time)
        chunk.data.append(data)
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
        return self._chunk.channels, self._chunk.times, self._chunk.data

    def commit(self) -> None:
        """Account for messages appended to :meth:`message_buffers`; write a full chunk."""
        if self._chunk.size() > self.chunk_size:
            self._write_chunk()

    def _write_chunk(self) -> None:
        """Write the open chunk (if it holds a message)."""
        chunk = self._take_chunk()
        if chunk is not None:
            self._mcap.add_chunk(*chunk)

    def _take_chunk(self) -> tuple[np.ndarray, np.ndarray, list] | None:
        """Count the open chunk's messages and hand it over (None: it holds none)."""
        chunk = self._chunk
        n = len(chunk.data)
        if not n or self._mcap is None:
            return None
        channels, times = chunk.arrays(self._by_channel)
        counts = np.bincount(channels)
        for cid in np.flatnonzero(counts).tolist():
            self._by_channel[cid].count += int(counts[cid])
        start, end = int(times.min()), int(times.max())
        f = self.files[-1]
        f["start"] = start if f["start"] is None else min(f["start"], start)
        f["end"] = max(f["end"], end)
        f["count"] += n
        data = list(chunk.data)
        chunk.clear()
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
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata_yaml(info),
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
            starts = [f["start"] for f in self.files if f["start"] is not None]
            end = max(f["end"] for f in self.files) if starts else 0
            info = bag_metadata([f["path"] for f in self.files], list(self.topics.values()),
                                min(starts, default=0), end, self.custom_data,
                                per_file=self.files)
            self._finish_file(info, last)
            write_text_atomic(self.path / "metadata.yaml",
                              metadata_yaml({"rosbag2_bagfile_information": info}))
        return {t.name: t.count for t in self.topics.values()}

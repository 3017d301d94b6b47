# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""One MCAP file, written a chunk at a time: the file format under the recorder's bags.

The records that come once per file, type or topic (header, schema, channel, metadata
and its index, data end, statistics, summary offsets, footer) are the ``mcap`` library's
own record types (:mod:`mcap.records`), serialized by its
:class:`~mcap.data_stream.RecordBuilder`.  What comes once per message or chunk is built
here: a recorder of every topic pays per message, and the library builds each message
record and its index entry with about fifteen Python calls as it comes
(``bench/bench_recorder.py`` prints the recorder's whole write path a message beside
``Writer.add_message`` alone).  :meth:`McapFile.add_chunk` builds a chunk's message
records, the chunk record around them, its message indexes (numpy, a fixed number of
calls for all of its messages) and its chunk index (one ``struct`` call a channel: the
library's ``ChunkIndex`` took 13 us a chunk of 45 channels against 4 us, 2-3 % of the
write path at a chunk every 0.2 s).  ``tests/test_bag_mcap.py`` reads every record
of a written file with the library and checks that the library writes the same bytes.

The layout is the library's: header, schemas and channels before the chunks that use
them, chunks each followed by one message index per channel, and a summary of schemas,
channels, statistics, chunk and metadata indexes with its offsets and checksum.
"""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from lpv_core._kernels import chunk_records

__all__ = ["McapFile", "MCAP_MAGIC", "MESSAGE_HEAD_BYTES", "records_bytes"]

#: MCAP magic, at the start and the end of a file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: The fixed part of a message record: opcode, record length, channel, sequence, log time
#: and publish time, packed little-endian (31 bytes; the CDR bytes follow).
_MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                          ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
MESSAGE_HEAD_BYTES = _MESSAGE_HEAD.itemsize
#: The compiled chunk writes its numbers in this host's order: little endian only.
COMPILED = sys.byteorder == "little"


def _records(prefix: bytes, channels: np.ndarray, log_times: np.ndarray,
             data: list) -> tuple[bytes, np.ndarray]:
    """A chunk's records (``prefix``, then a Message record per message) and their offsets.

    numpy, a fixed number of calls for all the messages: the compiled form's oracle
    (``lpv_core._kernels.chunk_records``, the same bytes: tests/test_bag_mcap.py).
    """
    n = len(data)
    lengths = np.fromiter(map(len, data), np.int64, n)
    head = np.empty(n, _MESSAGE_HEAD)
    head["opcode"] = Opcode.MESSAGE
    head["length"] = lengths + (MESSAGE_HEAD_BYTES - 9)
    head["channel"] = channels
    head["sequence"] = 0
    head["log_time"] = log_times
    head["publish_time"] = log_times
    parts: list = [prefix] * (2 * n + 1)
    parts[1::2] = head.view(f"V{MESSAGE_HEAD_BYTES}").tolist()  # each message's 31 bytes
    parts[2::2] = data
    offsets = np.full(n, len(prefix), np.int64)  # of each record in the chunk's records
    offsets[1:] += np.cumsum(lengths[:-1] + MESSAGE_HEAD_BYTES)
    return b"".join(parts), offsets


def _records_compiled(prefix: bytes, channels: np.ndarray, log_times: np.ndarray,
                      data: list) -> tuple[bytes, np.ndarray]:
    """:func:`_records` in one compiled pass (``lpv_core._kernels.chunk_records``)."""
    offsets = np.empty(len(data), np.int64)
    return chunk_records(prefix, channels, log_times, data, offsets), offsets


def records_bytes(*records: McapRecord) -> bytes:
    """The records as the ``mcap`` library serializes them, one after the other."""
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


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
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[bytes] = []  # ChunkIndex records
        self._metadata_indexes: list[MetadataIndex] = []
        self._prefix: list[bytes] = []  # schema and channel records for the next chunk
        self.compiled = COMPILED  # the chunk's message records by the compiled kernel
        #: messages per channel id, in this file
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start = 0
        self.end = 0
        self._put(MCAP_MAGIC + records_bytes(Header(profile="ros2", library=library)))

    def _put(self, data: bytes) -> None:
        self._fh.write(data)
        self._offset += len(data)

    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        """Add a schema record (``ros2msg`` or ``ros2idl`` text of the type)."""
        rec = Schema(id=schema_id, data=bytes(data), encoding=encoding, name=name)
        self._prefix.append(records_bytes(rec))
        self._schemas.append(rec)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                    metadata: dict) -> None:
        """Add a channel record (``metadata``: string pairs)."""
        rec = Channel(id=channel_id, topic=topic, message_encoding=encoding,
                      metadata={str(k): str(v) for k, v in metadata.items()},
                      schema_id=schema_id)
        self._prefix.append(records_bytes(rec))
        self._channels.append(rec)

    def add_metadata(self, name: str, metadata: dict) -> None:
        """Write a metadata record (string pairs) and remember its index."""
        rec = records_bytes(Metadata(name=name, metadata={str(k): str(v)
                                                         for k, v in metadata.items()}))
        self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(rec),
                                                    name=name))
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
        prefix = b"".join(self._prefix)
        self._prefix.clear()
        records, offsets = (_records_compiled if self.compiled else _records)(
            prefix, np.ascontiguousarray(channels, np.uint16),
            np.ascontiguousarray(log_times, np.uint64), data)
        n = len(data)
        start, end = int(log_times.min()), int(log_times.max())
        chunk_start = self._offset
        # the chunk record (mcap.records.Chunk's layout, compression ''), its records after
        self._put(struct.pack("<BQQQQII", Opcode.CHUNK, 40 + len(records), start, end,
                              len(records), zlib.crc32(records), 0)
                  + struct.pack("<Q", len(records)))
        self._put(records)
        chunk_length = self._offset - chunk_start
        # one message index per channel, in channel order: (log time, offset) pairs
        # (mcap.records.MessageIndex's layout)
        order = np.argsort(channels, kind="stable")
        pairs = np.empty((n, 2), "<u8")
        pairs[:, 0] = log_times[order]
        pairs[:, 1] = offsets[order]
        ids, first, counts = np.unique(channels[order], return_index=True, return_counts=True)
        indexes, where = [], []
        at = self._offset
        for cid, i, k in zip(ids.tolist(), first.tolist(), counts.tolist()):
            rec = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + 16 * k, cid, 16 * k) + pairs[
                i:i + k].tobytes()
            where.append(struct.pack("<HQ", cid, at))
            indexes.append(rec)
            at += len(rec)
            self.channel_counts[cid] = self.channel_counts.get(cid, 0) + k
        index = b"".join(indexes)
        self._put(index)
        offsets_map = b"".join(where)  # mcap.records.ChunkIndex's layout, compression ''
        self._chunk_indexes.append(struct.pack(
            "<BQQQQQI", Opcode.CHUNK_INDEX, 64 + len(offsets_map), start, end, chunk_start,
            chunk_length, len(offsets_map)) + offsets_map + struct.pack(
            "<QIQQ", len(index), 0, len(records), len(records)))
        self.start = start if not self.message_count else min(self.start, start)
        self.end = max(self.end, end)
        self.message_count += n

    def flush(self) -> None:
        """Hand what was written to the operating system."""
        self._fh.flush()

    def finish(self) -> None:
        """Write the summary, the footer and the closing magic; close the file."""
        self._put(b"".join(self._prefix))  # channels added after the last message
        self._put(records_bytes(DataEnd(data_section_crc=0)))
        stats = Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=dict(sorted(self.channel_counts.items())),
            chunk_count=len(self._chunk_indexes), message_count=self.message_count,
            message_end_time=self.end, message_start_time=self.start,
            metadata_count=len(self._metadata_indexes), schema_count=len(self._schemas))
        summary_start = self._offset
        summary, offsets = [], []
        size = 0
        for opcode, group in ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                              (Opcode.STATISTICS, [stats]),
                              (Opcode.CHUNK_INDEX, self._chunk_indexes),
                              (Opcode.METADATA_INDEX, self._metadata_indexes)):
            if group:
                blob = b"".join(group) if opcode is Opcode.CHUNK_INDEX else records_bytes(*group)
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + size,
                                             group_length=len(blob)))
                summary.append(blob)
                size += len(blob)
        data = b"".join(summary) + records_bytes(*offsets)
        unsigned = records_bytes(Footer(summary_start=summary_start,
                                        summary_offset_start=summary_start + size,
                                        summary_crc=0))
        crc = zlib.crc32(unsigned[:-4], zlib.crc32(data))  # the footer's own CRC left out
        self._put(data + records_bytes(Footer(summary_start=summary_start,
                                              summary_offset_start=summary_start + size,
                                              summary_crc=crc)) + MCAP_MAGIC)
        self._fh.close()
        self._chunk_indexes.clear()

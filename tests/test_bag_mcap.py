# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The MCAP files of lpv_bag are, record for record, what the ``mcap`` library writes.

Issue 32: the records that come once per file, type, topic or chunk are the library's own
record types (:mod:`lpv_bag.mcap_file`); the per-message part (message records, the chunk
record around them, the message indexes) is built by numpy for speed.  Every record of a
written bag, and every record inside its chunks, is read with the library's record type
and serialized again by the library: the bytes must be the file's, and the footer's CRC
the one the library's writer computes.  The files' other checks (chunk CRCs, indexes,
counts, readers) are tests/test_bag.py's.
"""

from __future__ import annotations

import io
import random
import struct
import zlib
from pathlib import Path

import pytest

mcap = pytest.importorskip("mcap", reason="mcap is not installed (requirements/ros-jazzy.txt)")

from mcap import records as R  # noqa: E402
from mcap.data_stream import ReadDataStream, RecordBuilder  # noqa: E402
from mcap.opcode import Opcode  # noqa: E402

from lpv_bag.bag_writer import BagWriter, qos_dict  # noqa: E402
from lpv_bag.mcap_file import MCAP_MAGIC  # noqa: E402

#: The library's record type of each opcode.
TYPES = {Opcode.HEADER: R.Header, Opcode.FOOTER: R.Footer, Opcode.SCHEMA: R.Schema,
         Opcode.CHANNEL: R.Channel, Opcode.MESSAGE: R.Message, Opcode.CHUNK: R.Chunk,
         Opcode.MESSAGE_INDEX: R.MessageIndex, Opcode.CHUNK_INDEX: R.ChunkIndex,
         Opcode.STATISTICS: R.Statistics, Opcode.METADATA: R.Metadata,
         Opcode.METADATA_INDEX: R.MetadataIndex, Opcode.SUMMARY_OFFSET: R.SummaryOffset,
         Opcode.DATA_END: R.DataEnd}


def _records(data: bytes):
    """(opcode, raw record bytes, parsed record) of every record in ``data``."""
    at = 0
    while at < len(data):
        opcode, length = struct.unpack_from("<BQ", data, at)
        raw = data[at:at + 9 + length]
        stream = ReadDataStream(io.BytesIO(raw[9:]))
        kind = TYPES[Opcode(opcode)]
        record = kind.read(stream, length) if kind is R.Message else kind.read(stream)
        yield Opcode(opcode), raw, record
        at += 9 + length


def _library_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _bag(path: Path) -> dict:
    """A bag of three files, five topics (two types), a topic added after the last message."""
    rng = random.Random(7)
    w = BagWriter(path, chunk_size=2048, split_seconds=0.4, custom_data={"scenario": "x"})
    qos = [qos_dict(depth=10, durability="transient_local")]
    topics = [w.add_topic(f"/agent_{i}/state", "lpv_msgs/msg/AgentState" if i % 2 else
                          "std_msgs/msg/String", "string data\n", "RIHS01_" + f"{i:064d}", qos)
              for i in range(5)]
    channels, times, data = w.message_buffers()
    for k in range(1500):
        topic = topics[rng.randrange(len(topics))]
        cdr = bytes(rng.randrange(256) for _ in range(rng.randrange(4, 80)))
        if k % 2:
            w.write(topic, 10**9 + k * 10**6, cdr)
        else:  # the recorder's path
            channels.append(topic.channel)
            times.append(10**9 + k * 10**6)
            data.append(cdr)
            w.commit()
        if k % 150 == 149:
            w.flush()
    w.add_topic("/late", "std_msgs/msg/String", "string data\n", "RIHS01_" + "1" * 64)
    return w.close()


@pytest.mark.parametrize("compiled", [True, False])
def test_every_record_is_what_the_mcap_library_writes(tmp_path, monkeypatch, compiled):
    """Either form of a chunk's message records (compiled or numpy): the library's bytes."""
    from lpv_bag import mcap_file

    monkeypatch.setattr(mcap_file, "COMPILED", compiled)
    counts = _bag(tmp_path / "b")
    files = sorted((tmp_path / "b").glob("*.mcap"))
    assert len(files) >= 3 and sum(counts.values()) == 1500
    seen: set = set()
    messages = 0
    for f in files:
        data = f.read_bytes()
        assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC)
        body = data[len(MCAP_MAGIC):-len(MCAP_MAGIC)]
        footer = None
        for opcode, raw, record in _records(body):
            seen.add(opcode)
            assert _library_bytes(record) == raw, (f.name, opcode)
            if opcode is Opcode.CHUNK:
                assert record.uncompressed_crc == zlib.crc32(record.data)
                for inner, inner_raw, inner_record in _records(record.data):
                    seen.add(inner)
                    assert _library_bytes(inner_record) == inner_raw, (f.name, inner)
                    messages += inner is Opcode.MESSAGE
            elif opcode is Opcode.FOOTER:
                footer = record
        # the summary's CRC as the library's writer computes it: summary, then the footer
        # record up to its CRC field
        summary = data[footer.summary_start:len(data) - len(MCAP_MAGIC) - 29]
        prefix = struct.pack("<BQQQ", Opcode.FOOTER, 20, footer.summary_start,
                             footer.summary_offset_start)
        assert footer.summary_crc == zlib.crc32(prefix, zlib.crc32(summary))
    assert messages == 1500
    assert seen == set(TYPES), set(TYPES) - seen


@pytest.mark.parametrize("trial", range(6))
def test_the_compiled_chunk_records_are_the_numpy_ones(trial):
    """lpv_core._kernels.chunk_records writes _records' bytes and offsets, empty cases too."""
    import numpy as np

    from lpv_bag import mcap_file

    rng = random.Random(trial)
    n = (0, 1, 7, 300, 2, 50)[trial]
    prefix = bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 90])))
    channels = np.array([rng.randrange(2**16) for _ in range(n)], np.uint16)
    times = np.array([rng.randrange(2**64) for _ in range(n)], np.uint64)
    data = [bytes(rng.randrange(256) for _ in range(rng.randrange(0, 60))) for _ in range(n)]
    want, at = mcap_file._records(prefix, channels, times, data)
    got, got_at = mcap_file._records_compiled(prefix, channels, times, data)
    assert got == want
    assert got_at.tolist() == at.tolist()
    if n:
        with pytest.raises(TypeError, match="bytes"):
            mcap_file._records_compiled(prefix, channels, times, [*data[:-1], bytearray(3)])
        with pytest.raises(ValueError, match="sizes do not match"):
            mcap_file._records_compiled(prefix, channels[:-1], times, data)

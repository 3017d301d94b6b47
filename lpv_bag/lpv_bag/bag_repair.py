# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Repairing a bag cut short (recorder killed): every complete MCAP chunk into a new bag.

:func:`scan_mcap` reads a file record by record with :class:`mcap.stream_reader.StreamReader`,
which raises at the cut; :func:`repair_bag` writes what came before into a finalized bag
with :class:`~lpv_bag.bag_writer.BagWriter` and a fresh ``metadata.yaml``.
"""

from __future__ import annotations

import shutil
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags import typesys
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from lpv_core.errors import LPVError

from .bag_reader import open_reader
from .bag_types import oneline, types_from_definition
from .bag_writer import BagWriter

__all__ = ["McapScan", "scan_mcap", "repair_bag"]


@dataclass
class McapScan:
    """What :func:`scan_mcap` recovered from one MCAP file.

    Attributes
    ----------
    schemas : dict
        Schema id -> :class:`mcap.records.Schema`.
    channels : dict
        Channel id -> :class:`mcap.records.Channel`.
    messages : list
        :class:`mcap.records.Message` of every complete chunk (or outside chunks), in
        file order.
    chunks : int
        Complete chunks read.
    finalized : bool
        The file ends with a footer (it was closed properly).
    dropped_bytes : int
        Bytes after the last complete record (a chunk cut by the kill).
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    chunks: int = 0
    finalized: bool = False
    dropped_bytes: int = 0

    def take(self, record) -> None:
        """Keep a schema, channel or message record (others are ignored)."""
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            self.messages.append(record)


def scan_mcap(path: str | Path) -> McapScan:
    """Read every complete record of an MCAP file, also of one cut short by a kill.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.

    Returns
    -------
    McapScan
        Schemas, channels and the messages of every complete chunk; a chunk whose bytes
        are cut or whose checksum fails ends the scan.

    Raises
    ------
    LPVError
        If the file does not start with the MCAP magic.
    """
    path = Path(path)
    scan = McapScan()
    size = path.stat().st_size
    good = 0
    with path.open("rb") as fh:
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)
                    for r in inner:
                        scan.take(r)
                    scan.chunks += 1
                else:
                    scan.take(record)
                good = fh.tell()
                if isinstance(record, Footer):
                    scan.finalized = True
        except InvalidMagic:
            if good == 0:
                raise LPVError(f"{path}: not an MCAP file") from None
        except (McapError, ValueError, struct.error):
            pass  # the cut (EndOfFile, or a record's fields cut short) or a failed CRC
    scan.dropped_bytes = 0 if scan.finalized else max(0, size - good)
    return scan


def _rihs01(name: str, encoding: str, text: str) -> str:
    """The RIHS01 hash of a type from its stored definition."""
    store = typesys.get_typestore(typesys.Stores.EMPTY)
    fmt = "idl" if encoding in ("ros2idl", "omgidl") else "msg"
    store.register(types_from_definition(name, fmt, text))
    return store.hash_rihs01(name)


def _qos(text: str) -> list:
    """Offered QoS profiles of a channel's metadata (v8 or v9 form) in the v9 form."""
    if not text:
        return []
    try:
        return dump_qos_v9(parse_qos(yaml.safe_load(text) or []))
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return []


def repair_bag(path: str | Path, backup: bool = True) -> dict:
    """Rebuild a bag that was not finalized (no ``metadata.yaml``, MCAP without summary).

    Every message of every complete chunk of the bag's MCAP file(s) is written to a new,
    finalized MCAP file (with the offered QoS profiles and type hashes of the channels)
    and a fresh ``metadata.yaml``; the cut file is kept as ``<name>.truncated`` (or
    deleted with ``backup=False``).  A bag that already reads is left alone.

    Parameters
    ----------
    path : str or Path
        The bag directory.
    backup : bool, optional
        Keep the original storage file(s) beside the repaired one (default True).

    Returns
    -------
    dict
        ``repaired`` (False when nothing had to be done), ``messages`` recovered,
        ``per_topic`` counts, ``chunks`` read, ``dropped_bytes`` (the cut tail) and
        ``backup`` (the kept files).

    Raises
    ------
    LPVError
        If ``path`` is not a directory with MCAP storage, or a stored type definition
        does not parse.
    """
    path = Path(path)
    files = _mcap_files(path)
    if _reads_already(path):
        return {"repaired": False, "bag": str(path), "messages": None}
    scans = [scan_mcap(f) for f in files]
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.repair-", dir=path.parent))
    new = tmp / path.name
    try:
        writer = BagWriter(new, custom_data={"repaired_by": "lpv analyze --repair"})
        topics = _add_topics(writer, scans, path)
        count = _write_messages(writer, topics, scans)
        per_topic = writer.close()
        kept = _retire(files, backup)
        writer.file.replace(path / writer.file.name)
        (new / "metadata.yaml").replace(path / "metadata.yaml")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"repaired": True, "bag": str(path), "messages": count, "per_topic": per_topic,
            "chunks": sum(s.chunks for s in scans),
            "dropped_bytes": sum(s.dropped_bytes for s in scans), "backup": kept}


def _mcap_files(path: Path) -> list[Path]:
    """The bag directory's MCAP files, sorted; an error if there is nothing to repair."""
    if not path.is_dir():
        raise LPVError(f"{path}: not a bag directory")
    files = sorted(path.glob("*.mcap"))
    if not files:
        if any(path.glob("*.db3")):
            raise LPVError(f"{path}: only MCAP bags can be repaired here (sqlite3 bag: use "
                           "`ros2 bag reindex` of a ROS 2 install)")
        raise LPVError(f"{path}: no .mcap file to repair")
    return files


def _reads_already(path: Path) -> bool:
    """Whether the bag has a metadata.yaml and opens as it is (nothing to repair)."""
    if (path / "metadata.yaml").is_file():
        try:
            open_reader(path).close()
            return True
        except LPVError:
            pass
    return False


def _add_topics(writer: BagWriter, scans: list[McapScan], path: Path) -> dict:
    """Add every scanned channel's topic to the writer; (file, channel id) -> its topic."""
    topics = {}
    for j, s in enumerate(scans):
        for cid, ch in sorted(s.channels.items()):
            schema = s.schemas.get(ch.schema_id)
            if ch.topic in writer.topics:  # the same topic in a later file of the bag
                topics[(j, cid)] = writer.topics[ch.topic]
                continue
            if schema is None:
                continue
            text = schema.data.decode("utf-8")
            digest = ch.metadata.get("topic_type_hash") or ""
            if not digest:
                try:
                    digest = _rihs01(schema.name, schema.encoding, text)
                except (typesys.TypesysError, IndexError, ValueError) as exc:
                    raise LPVError(f"{path}: topic {ch.topic}: stored definition of "
                                   f"{schema.name} does not parse ({oneline(exc)})") from None
            topics[(j, cid)] = writer.add_topic(
                ch.topic, schema.name, text, digest,
                _qos(ch.metadata.get("offered_qos_profiles", "")),
                encoding=schema.encoding or "ros2msg",
                serialization_format=ch.message_encoding or "cdr")
    return topics


def _write_messages(writer: BagWriter, topics: dict, scans: list[McapScan]) -> int:
    """Write every recovered message of a known topic in log-time order; the count."""
    msgs = []  # (log time, (file, channel id), data): ids are per file
    for j, s in enumerate(scans):
        msgs.extend((m.log_time, (j, m.channel_id), m.data) for m in s.messages)
    msgs.sort(key=lambda m: m[0])
    count = 0
    for t, key, data in msgs:
        if key in topics:
            writer.write(topics[key], t, data)
            count += 1
    return count


def _retire(files: list[Path], backup: bool) -> list[str]:
    """Keep the cut files as ``<name>.truncated`` (or delete them); the kept names."""
    kept = []
    for f in files:
        if backup:
            dst = f.with_name(f.name + ".truncated")
            f.replace(dst)
            kept.append(str(dst))
        else:
            f.unlink()
    return kept

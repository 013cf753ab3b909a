"""Integrity of an MCAP storage file: chunk CRCs, the data section CRC, the summary CRC.

Every chunk carries the CRC-32 of its uncompressed records (``uncompressed_crc``); a
complete file also carries the CRC of its data section (``DataEnd.data_section_crc``, which
this package's writer computes) and of its summary and footer (``Footer.summary_crc``). A
CRC of 0 means "not computed" and is not checked. A chunk header is outside its CRC: its
framing is checked against the chunk index instead.

* :func:`check_complete` checks a file with footer through its summary: the summary CRC,
  the data section CRC, and every chunk of the chunk index (framing and header against the
  index, decompression, CRC).
* :func:`parse_chunk`, :func:`chunk_payload` and :func:`chunk_records` read one chunk
  record, verified; :func:`find_next_chunk` finds the next intact chunk after damage (the
  sequential scan of :mod:`.storage_mcap` resynchronises with it).

What is damaged is a :class:`Damage`, which names the part's byte offset and, where the
file still says them, its topics, its time range and the messages lost with it.
"""

from __future__ import annotations

import dataclasses
import io
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, McapRecord, Metadata
from mcap.stream_reader import breakup_chunk

__all__ = [
    "ChunkError",
    "Damage",
    "FileCheck",
    "check_complete",
    "chunk_payload",
    "chunk_records",
    "describe_damage",
    "find_next_chunk",
    "message_index_counts",
    "parse_chunk",
    "read_chunk_at",
    "read_metadata_at",
]

_MAGIC_SIZE = 8
_HEAD = struct.Struct("<BQ")  # record opcode, length [bytes]
_HEAD_SIZE = _HEAD.size  # 9
_CHUNK_HEAD = struct.Struct("<QQQII")  # message start, end [ns], uncompressed size [bytes], CRC, name length
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, summary CRC
_FOOTER_LENGTH = 20  # [bytes] of the footer record's body
_DATA_END = struct.Struct("<BQI")  # opcode, length, data section CRC
_INDEX_HEAD = struct.Struct("<BQHI")  # message index: opcode, length, channel id, records length
_INDEX_ENTRY = 16  # [bytes] (log time, offset) per message in a message index
_CHUNK_COMPRESSIONS = ("", "lz4", "zstd")
_MAX_NAME = 16  # [bytes] longest compression name accepted in a chunk header


class ChunkError(Exception):
    """A chunk (or the record where one was expected) fails a check; the message says which."""


@dataclass(frozen=True)
class Damage:
    """A damaged part of a storage file.

    ``message_count`` is the number of messages lost with it (0: none are, e.g. a damaged
    summary whose messages are all in intact chunks; None: unknown).
    """

    file: str  # storage file name
    offset: int  # [bytes] where the damaged record or region starts
    length: int  # [bytes]
    what: str  # "chunk", "summary", "data section", "metadata record", "region"
    reason: str
    topics: tuple[str, ...] = ()
    start_ns: int | None = None  # log time of its first message [ns]
    end_ns: int | None = None  # log time of its last message [ns]
    message_count: int | None = None

    def describe(self, base_ns: int | None = None) -> str:
        """One line: what, where, topics, time range (s after ``base_ns``, else UTC), messages lost, why."""
        parts = []
        if self.topics:
            parts.append(", ".join(self.topics))
        elif self.message_count != 0:
            parts.append("topics unknown")
        if self.start_ns is not None and self.end_ns is not None:
            if base_ns:
                parts.append(f"log time {(self.start_ns - base_ns) * 1e-9:.3f} to "
                             f"{(self.end_ns - base_ns) * 1e-9:.3f} s after the bag start")
            else:
                parts.append(f"log time {_utc(self.start_ns)} to {_utc(self.end_ns)}")
        if self.message_count is not None:
            parts.append(f"{self.message_count} messages lost" if self.message_count else "no message lost")
        where = f"{self.what} at byte {self.offset} of {self.file} ({self.length} bytes"
        return f"{where}{'; ' if parts else ''}{'; '.join(parts)}): {self.reason}"


def _utc(ns: int) -> str:
    return datetime.fromtimestamp(ns * 1e-9, UTC).isoformat(timespec="milliseconds")


def describe_damage(damage: tuple[Damage, ...] | list[Damage], base_ns: int | None = None) -> str:
    """Describe the damaged parts in one line, the first three in full."""
    shown = "; ".join(d.describe(base_ns) for d in damage[:3])
    more = f"; and {len(damage) - 3} more" if len(damage) > 3 else ""  # noqa: PLR2004 (three in full)
    lost = [d.message_count for d in damage]
    total = "" if None in lost else f", {sum(lost)} messages lost"  # type: ignore[arg-type]
    return f"{len(damage)} damaged part(s){total}: {shown}{more}"


# ---------------------------------------------------------------------------- one chunk


def parse_chunk(buf: bytes, pos: int) -> tuple[Chunk, int]:
    """Parse the chunk record at byte ``pos`` of ``buf``; return it and the offset after it.

    Raises
    ------
    ChunkError
        No chunk record there, or its framing is broken (length, compression name, data length).
    """
    size = len(buf)
    if pos + _HEAD_SIZE > size:
        raise ChunkError("record header past the end of the file")
    opcode, length = _HEAD.unpack_from(buf, pos)
    if opcode != Opcode.CHUNK:
        raise ChunkError(f"opcode {opcode:#04x} where a chunk record should start")
    end = pos + _HEAD_SIZE + length
    if end > size:
        raise ChunkError(f"record length {length} runs past the end of the file")
    p = pos + _HEAD_SIZE
    if length < _CHUNK_HEAD.size + 8:
        raise ChunkError(f"record length {length} is too short for a chunk")
    start_ns, end_ns, usize, crc, name_length = _CHUNK_HEAD.unpack_from(buf, p)
    p += _CHUNK_HEAD.size
    if name_length > _MAX_NAME or p + name_length + 8 > end:
        raise ChunkError(f"compression name length {name_length} is garbled")
    compression = bytes(buf[p : p + name_length]).decode("utf-8", "replace")
    if compression not in _CHUNK_COMPRESSIONS:
        raise ChunkError(f"unknown compression {compression!r} in the chunk header")
    p += name_length
    (data_length,) = struct.unpack_from("<Q", buf, p)
    p += 8
    if p + data_length != end:
        raise ChunkError(f"data length {data_length} does not fill the record of length {length}")
    chunk = Chunk(
        compression=compression,
        data=bytes(buf[p:end]),
        message_start_time=start_ns,
        message_end_time=end_ns,
        uncompressed_crc=crc,
        uncompressed_size=usize,
    )
    return chunk, end


def chunk_payload(chunk: Chunk) -> bytes:
    """Decompress the records of a chunk and check them against its CRC.

    Raises
    ------
    ChunkError
        The data does not decompress, or its CRC (or, without CRC, its size) does not match.
    """
    try:
        if chunk.compression == "zstd":
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        else:
            data = chunk.data
    except Exception as exc:  # noqa: BLE001  (zstandard.ZstdError, RuntimeError of lz4, MemoryError...)
        raise ChunkError(f"{chunk.compression} data does not decompress ({type(exc).__name__}: {exc})") from None
    if chunk.uncompressed_crc:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise ChunkError(f"CRC mismatch (stored {chunk.uncompressed_crc:#010x}, computed {crc:#010x})")
    elif len(data) != chunk.uncompressed_size:
        raise ChunkError(f"{len(data)} bytes uncompressed, the header says {chunk.uncompressed_size} (no CRC)")
    return data


def chunk_records(chunk: Chunk, payload: bytes) -> list[McapRecord]:
    """Parse the schema, channel and message records of a chunk from its verified ``payload``.

    Raises
    ------
    ChunkError
        The records do not parse (possible only for a chunk without CRC).
    """
    try:
        return breakup_chunk(dataclasses.replace(chunk, compression="", data=payload))
    except Exception as exc:  # noqa: BLE001  (any parse error of records that passed no CRC)
        raise ChunkError(f"records inside do not parse ({type(exc).__name__}: {exc})") from None


def find_next_chunk(buf: bytes, start: int) -> int | None:
    """Offset of the first chunk at or after ``start`` whose framing holds and whose CRC matches, or None.

    Only chunks with a CRC count: without one, a chance byte pattern could pass for a chunk.
    """
    i = buf.find(bytes([Opcode.CHUNK]), start)
    while i != -1:
        try:
            chunk, _ = parse_chunk(buf, i)
            if chunk.uncompressed_crc:
                chunk_payload(chunk)
                return i
        except ChunkError:
            pass
        i = buf.find(bytes([Opcode.CHUNK]), i + 1)
    return None


def message_index_counts(buf: bytes, pos: int, offsets: Mapping[int, int] | None = None) -> dict[int, int] | None:
    """Messages per channel id from the message index records of a chunk (None: they are damaged).

    ``offsets`` are the records' offsets in ``buf`` (from a chunk index's ``message_index_offsets``);
    without them the records are read in sequence from ``pos`` (they follow their chunk).
    """
    counts: dict[int, int] = {}
    if offsets is not None:
        for q in offsets.values():
            entry = _index_entry(buf, q)
            if entry is None:
                return None
            counts[entry[0]] = counts.get(entry[0], 0) + entry[1]
        return counts
    while (entry := _index_entry(buf, pos)) is not None:
        channel, n, pos = entry
        counts[channel] = counts.get(channel, 0) + n
    return counts


def _index_entry(buf: bytes, q: int) -> tuple[int, int, int] | None:
    """(channel id, message count, offset after it) of the message index record at ``q``, or None."""
    if q < 0 or q + _INDEX_HEAD.size > len(buf):
        return None
    opcode, length, channel, records = _INDEX_HEAD.unpack_from(buf, q)
    end = q + _HEAD_SIZE + length
    if opcode != Opcode.MESSAGE_INDEX or records % _INDEX_ENTRY or records + 6 != length or end > len(buf):
        return None
    return channel, records // _INDEX_ENTRY, end


def read_chunk_at(f: BinaryIO, index: ChunkIndex) -> Chunk:
    """Read the chunk a chunk index points at, with its framing and header checked against the index.

    Raises
    ------
    ChunkError
        As :func:`parse_chunk`, or the header differs from the index.
    """
    f.seek(index.chunk_start_offset)
    buf = f.read(index.chunk_length)
    if len(buf) < index.chunk_length:
        raise ChunkError("the file ends inside the chunk")
    chunk, end = parse_chunk(buf, 0)
    if end != index.chunk_length:
        raise ChunkError(f"record length {end} differs from the chunk index's {index.chunk_length}")
    if chunk.compression != index.compression:
        raise ChunkError(f"compression {chunk.compression!r} differs from the chunk index's {index.compression!r}")
    return chunk


def read_metadata_at(f: BinaryIO, offset: int, length: int) -> Metadata:
    """Read the metadata record of ``length`` bytes at ``offset`` (from the metadata index).

    Raises
    ------
    ValueError, mcap.exceptions.EndOfFile
        No metadata record there, or it does not parse.
    """
    f.seek(offset)
    buf = f.read(length)
    if len(buf) < length or length < _HEAD_SIZE or buf[0] != Opcode.METADATA:
        msg = f"no metadata record at byte {offset}"
        raise ValueError(msg)
    return Metadata.read(ReadDataStream(io.BytesIO(buf[_HEAD_SIZE:])))


# ---------------------------------------------------------------------------- a complete file


@dataclass
class FileCheck:
    """The result of :func:`check_complete`."""

    summary: Any = None  # mcap Summary; None: no usable summary (damaged, or the footer has none)
    good_chunks: list[ChunkIndex] = field(default_factory=list)  # chunk indexes of the intact chunks
    damage: list[Damage] = field(default_factory=list)
    has_summary: bool = True  # False: the footer points at no summary (valid MCAP; scan instead)


def check_complete(path: Path, size: int) -> FileCheck:
    """Check a file of ``size`` bytes that ends with the footer and magic (see the module docstring)."""
    result = FileCheck()
    name = path.name
    with path.open("rb") as f:
        f.seek(size - _MAGIC_SIZE - _FOOTER.size)
        opcode, length, summary_start, _offsets_start, summary_crc = _FOOTER.unpack(f.read(_FOOTER.size))
        footer_at = size - _MAGIC_SIZE - _FOOTER.size
        if opcode != Opcode.FOOTER or length != _FOOTER_LENGTH or not _MAGIC_SIZE <= summary_start <= footer_at:
            if opcode == Opcode.FOOTER and length == _FOOTER_LENGTH and summary_start == 0:
                result.has_summary = False
                return result
            result.damage.append(Damage(name, footer_at, _FOOTER.size, "footer", "garbled footer record",
                                        message_count=0))
            return result
        f.seek(summary_start)
        crc = zlib.crc32(f.read(size - _MAGIC_SIZE - 4 - summary_start))
        if summary_crc and crc != summary_crc:
            result.damage.append(Damage(name, summary_start, footer_at - summary_start, "summary",
                                        f"summary CRC mismatch (stored {summary_crc:#010x}, computed {crc:#010x})",
                                        message_count=0))
            return result
        try:
            f.seek(0)
            result.summary = SeekingReader(f, validate_crcs=False).get_summary()
        except Exception as exc:  # noqa: BLE001  (a summary without CRC that does not parse)
            result.damage.append(Damage(name, summary_start, footer_at - summary_start, "summary",
                                        f"summary does not parse ({type(exc).__name__}: {exc})", message_count=0))
            return result
        data_crc_damage = _check_data_section(f, name, summary_start)
        channels = result.summary.channels if result.summary is not None else {}
        for index in sorted(result.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            problem = _check_chunk(f, index)
            if problem is None:
                result.good_chunks.append(index)
            else:
                result.damage.append(_chunk_damage(f, name, index, channels, problem))
        if data_crc_damage is not None and not result.damage:
            result.damage.append(data_crc_damage)
    return result


def _check_data_section(f: BinaryIO, name: str, summary_start: int) -> Damage | None:
    """Damage of the data section if its CRC (in the data end record before the summary) does not match."""
    end_at = summary_start - _DATA_END.size
    if end_at < _MAGIC_SIZE:
        return None
    f.seek(end_at)
    opcode, length, stored = _DATA_END.unpack(f.read(_DATA_END.size))
    if opcode != Opcode.DATA_END or length != 4 or not stored:  # noqa: PLR2004 (the CRC's 4 bytes)
        return None
    f.seek(0)
    crc, left = 0, end_at
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    if crc == stored:
        return None
    return Damage(name, _MAGIC_SIZE, end_at - _MAGIC_SIZE, "data section",
                  f"data section CRC mismatch (stored {stored:#010x}, computed {crc:#010x}) although every chunk "
                  "is intact: the damage is in a record between the chunks (a message index or metadata record)",
                  message_count=0)


def _check_chunk(f: BinaryIO, index: ChunkIndex) -> str | None:
    """Why the chunk of a chunk index is damaged, or None if it is intact."""
    try:
        chunk = read_chunk_at(f, index)
        chunk_payload(chunk)
    except ChunkError as exc:
        return str(exc)
    return None


def _chunk_damage(f: BinaryIO, name: str, index: ChunkIndex, channels: Mapping[int, Channel], reason: str) -> Damage:
    """Describe a damaged chunk: topics, time range and message count from its index and message indexes."""
    counts = None
    if index.message_index_offsets:
        f.seek(index.chunk_start_offset + index.chunk_length)
        buf = f.read(index.message_index_length)
        base = index.chunk_start_offset + index.chunk_length
        counts = message_index_counts(buf, 0, {c: o - base for c, o in index.message_index_offsets.items()})
    topics = tuple(sorted(channels[c].topic if c in channels else f"channel {c}" for c in index.message_index_offsets))
    return Damage(
        name,
        index.chunk_start_offset,
        index.chunk_length,
        "chunk",
        reason,
        topics,
        index.message_start_time,
        index.message_end_time,
        None if counts is None else sum(counts.values()),
    )

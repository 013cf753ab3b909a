"""The MCAP storage file of a bag: compressions, checks of a file, its summary, and a sequential scan.

A complete file ends with a summary and a footer, read with the ``mcap`` seeking reader.
A file whose writer was killed has no footer; :func:`scan_records` reads its records in order
up to the first damaged one, for the reader (``allow_truncated``) and the recovery.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Literal

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.writer import CompressionType

from .errors import BagEmptyError, BagNotFoundError, BagTruncatedError, NotAnMcapError
from .integrity import (
    ChunkError,
    Damage,
    chunk_payload,
    chunk_records,
    find_next_chunk,
    message_index_counts,
    parse_chunk,
)

__all__ = [
    "COMPRESSIONS",
    "COMPRESSION_TYPES",
    "DEFAULT_CHUNK_SIZE",
    "Compression",
    "McapScan",
    "check_magic",
    "has_footer",
    "scan_records",
]

Compression = Literal["none", "lz4", "zstd"]
COMPRESSIONS: tuple[Compression, ...] = ("none", "lz4", "zstd")
#: The ``mcap`` writer's compression of each name.
COMPRESSION_TYPES = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
#: Uncompressed chunk size [bytes] at which a chunk is closed even without a flush.
DEFAULT_CHUNK_SIZE = 256 * 1024
_MAGIC = b"\x89MCAP0\r\n"
_HEAD = struct.Struct("<BQ")  # record opcode, length [bytes]
_CHUNK_TIMES = struct.Struct("<QQ")  # a chunk header's message start and end time [ns]
_OPCODES = frozenset(int(o) for o in Opcode)
_PARSERS = {  # records outside chunks that the scan keeps: opcode -> read(stream, length)
    Opcode.SCHEMA: lambda s, _n: Schema.read(s),
    Opcode.CHANNEL: lambda s, _n: Channel.read(s),
    Opcode.MESSAGE: Message.read,
    Opcode.METADATA: lambda s, _n: Metadata.read(s),
}
#: Smallest complete file [bytes]: header magic, footer record (29 bytes) and trailing magic.
_MIN_COMPLETE_SIZE = 2 * len(_MAGIC) + 29


@dataclass
class McapScan:
    """Records of an MCAP file read sequentially (for files without a summary)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    chunks: list[Chunk] = field(default_factory=list)
    good_end: int = 0  # offset [bytes] after the last intact record
    error: str = ""  # why the scan stopped before the data end ("" if it reached it)
    damage: list[Damage] = field(default_factory=list)  # damaged chunks and regions skipped


def check_magic(path: Path) -> int:
    """Size [bytes] of an MCAP file after checking its start.

    Raises
    ------
    BagNotFoundError
        The file is missing.
    BagEmptyError
        The file has no bytes.
    BagTruncatedError
        The file ends within the magic.
    NotAnMcapError
        The file does not start with the MCAP magic.
    """
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        msg = f"{path}: storage file is missing"
        raise BagNotFoundError(msg) from None
    if size == 0:
        msg = f"{path}: storage file is empty (0 bytes)"
        raise BagEmptyError(msg)
    with path.open("rb") as f:
        head = f.read(len(_MAGIC))
    if head != _MAGIC[: len(head)] or len(head) < len(_MAGIC):
        if head == _MAGIC[: len(head)]:
            msg = f"{path}: truncated within the MCAP magic ({size} bytes)"
            raise BagTruncatedError(msg)
        msg = f"{path}: not an MCAP file (its first bytes are {head!r})"
        raise NotAnMcapError(msg)
    return size


def has_footer(path: Path, size: int) -> bool:
    """Whether a file of ``size`` bytes ends with the MCAP magic (its writer finished it)."""
    if size < _MIN_COMPLETE_SIZE:
        return False
    with path.open("rb") as f:
        f.seek(-len(_MAGIC), os.SEEK_END)
        return f.read() == _MAGIC


def scan_records(path: Path) -> McapScan:
    """Read every intact record of an MCAP file in order, up to its data end (or the end of the file).

    A chunk whose content fails its check (decompression, CRC) is skipped and listed in
    ``damage`` with its time range and, from the message indexes after it, its topics and
    message count. After a record whose framing is broken, the scan goes on at the next intact
    chunk (:func:`~.integrity.find_next_chunk`); the bytes in between are listed as a damaged
    region. A broken record with no intact chunk after it is the end of the readable part:
    the partial last record of a killed writer.
    """
    result = McapScan()
    buf = path.read_bytes()
    pos = len(_MAGIC)
    while True:
        record = _framed_record(buf, pos)
        if record is None:
            nxt = find_next_chunk(buf, pos + 1)
            if nxt is None:
                result.error = _end_reason(buf, pos)
                break
            result.damage.append(_region_damage(path.name, result, buf, pos, nxt))
            pos = nxt
            continue
        opcode, _body, end = record
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            result.good_end = end
            break
        try:
            _take_record(result, buf, pos, record)
        except ChunkError as exc:
            result.damage.append(_chunk_damage(path.name, result, buf, (pos, end), str(exc)))
        except Exception:  # noqa: BLE001 (a record outside the chunks that does not parse: its framing is off)
            nxt = find_next_chunk(buf, pos + 1)
            if nxt is None:
                result.error = f"record at byte {pos} does not parse"
                break
            result.damage.append(_region_damage(path.name, result, buf, pos, nxt))
            pos = nxt
            continue
        result.good_end = pos = end
    return result


def _framed_record(buf: bytes, pos: int) -> tuple[int, int, int] | None:
    """(opcode, body start, end) of the record at ``pos`` if its opcode is known and it fits, else None."""
    if pos + _HEAD.size > len(buf):
        return None
    opcode, length = _HEAD.unpack_from(buf, pos)
    end = pos + _HEAD.size + length
    if opcode not in _OPCODES or end > len(buf):
        return None
    return opcode, pos + _HEAD.size, end


def _end_reason(buf: bytes, pos: int) -> str:
    """Why the readable part ends at ``pos`` (no intact chunk follows)."""
    if pos >= len(buf):
        return "end of file before the footer"
    if pos + _HEAD.size > len(buf):
        return f"incomplete record header at byte {pos}"
    opcode, length = _HEAD.unpack_from(buf, pos)
    if opcode in _OPCODES:
        return f"incomplete record at byte {pos} (opcode {opcode:#04x}, length {length}, {len(buf) - pos} bytes left)"
    return f"no record at byte {pos} (opcode {opcode:#04x})"


def _take_record(result: McapScan, buf: bytes, pos: int, record: tuple[int, int, int]) -> None:
    """Add the record at ``pos`` (opcode, body start, end) to ``result``; raises ChunkError for a damaged chunk."""
    opcode, body, end = record
    if opcode == Opcode.CHUNK:
        chunk, _ = parse_chunk(buf, pos)
        records = chunk_records(chunk, chunk_payload(chunk))
        result.chunks.append(chunk)
    elif opcode in _PARSERS:
        stream = ReadDataStream(BytesIO(buf[body:end]))
        records = [_PARSERS[opcode](stream, end - body)]
    else:
        return  # header, message indexes, attachments: not needed
    for rec in records:
        if isinstance(rec, Schema):
            result.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            result.channels[rec.id] = rec
        elif isinstance(rec, Message):
            result.messages.append(rec)
        elif isinstance(rec, Metadata):
            result.metadata.append(rec)


def _chunk_damage(name: str, result: McapScan, buf: bytes, span: tuple[int, int], reason: str) -> Damage:
    """Describe a damaged chunk at ``span`` (start, end) whose framing holds (topics from its message indexes)."""
    pos, end = span
    start_ns, end_ns = _CHUNK_TIMES.unpack_from(buf, pos + _HEAD.size)
    counts = message_index_counts(buf, end)
    topics = tuple(sorted(result.channels[c].topic if c in result.channels else f"channel {c}" for c in counts or {}))
    return Damage(name, pos, end - pos, "chunk", reason, topics, start_ns, end_ns,
                  sum(counts.values()) if counts else None)


def _region_damage(name: str, result: McapScan, buf: bytes, pos: int, nxt: int) -> Damage:
    """Bytes ``pos`` to ``nxt`` whose records cannot be framed (e.g. a chunk with a damaged header).

    Its time range is the gap between the last message read before it and the first chunk after it.
    """
    last = max((m.log_time for m in result.messages), default=None)
    (next_start,) = struct.unpack_from("<Q", buf, nxt + _HEAD.size)
    return Damage(name, pos, nxt - pos, "region",
                  "record framing broken (a damaged chunk header or record length); read on at the next intact chunk",
                  start_ns=last, end_ns=next_start if last is not None else None)

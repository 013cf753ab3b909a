"""The MCAP storage file of a bag: compressions, checks of a file, its summary, and a sequential scan.

A complete file ends with a summary and a footer, read with the ``mcap`` seeking reader.
A file whose writer was killed has no footer; :func:`scan_records` reads its records in order
up to the first damaged one, for the reader (``allow_truncated``) and the recovery.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType

from .errors import BagEmptyError, BagNotFoundError, BagTruncatedError, NotAnMcapError

__all__ = [
    "COMPRESSIONS",
    "COMPRESSION_TYPES",
    "DEFAULT_CHUNK_SIZE",
    "Compression",
    "McapScan",
    "check_magic",
    "has_footer",
    "read_summary",
    "scan_records",
]

Compression = Literal["none", "lz4", "zstd"]
COMPRESSIONS: tuple[Compression, ...] = ("none", "lz4", "zstd")
#: The ``mcap`` writer's compression of each name.
COMPRESSION_TYPES = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
#: Uncompressed chunk size [bytes] at which a chunk is closed even without a flush.
DEFAULT_CHUNK_SIZE = 256 * 1024
_MAGIC = b"\x89MCAP0\r\n"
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
    good_end: int = 0  # offset [bytes] after the last complete record
    error: str = ""  # why the scan stopped before a footer ("" if it found one)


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
    """Read every complete record of an MCAP file in order, stopping at the first damaged one."""
    result = McapScan()
    with path.open("rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        records = reader.records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 (any damage ends the readable part)
                result.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            if isinstance(record, Chunk):
                result.chunks.append(record)
            for rec in inner:
                if isinstance(rec, Schema):
                    result.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    result.channels[rec.id] = rec
                elif isinstance(rec, Message):
                    result.messages.append(rec)
                elif isinstance(rec, Metadata):
                    result.metadata.append(rec)
            result.good_end = f.tell()
        if not result.error and reader._footer is None:  # the stream reader has no public footer
            result.error = "end of file before the footer"
    return result


def read_summary(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], Any, list[Metadata]]:
    """Schemas, channels, statistics (``None`` without a summary) and metadata records of a complete file.

    Raises
    ------
    BagTruncatedError
        The summary is damaged.
    """
    try:
        with path.open("rb") as f:
            reader = SeekingReader(f, validate_crcs=False)
            summary = reader.get_summary()
            metas = list(reader.iter_metadata())
    except (McapError, ValueError, OSError, EOFError) as exc:
        msg = f"{path}: damaged MCAP summary: {exc}"
        raise BagTruncatedError(msg) from exc
    if summary is None:
        # A footer without summary: valid MCAP, indexes are built by scanning.
        result = scan_records(path)
        return result.schemas, result.channels, None, result.metadata
    return summary.schemas, summary.channels, summary.statistics, metas

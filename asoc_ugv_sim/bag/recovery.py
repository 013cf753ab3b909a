"""Rewrite a bag whose writer was killed as a complete bag: :func:`recover_bag`.

A killed recorder leaves an MCAP file without summary and footer, and a metadata.yaml
that says ``recording``. Every complete record of the file is copied, in order, into a
new file; the truncated original is kept beside it.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.writer import Writer
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagError, BagExistsError
from .metadata import (
    METADATA_NAME,
    STATE_KEY,
    TopicInfo,
    metadata_dict,
    software_version,
    with_count,
    write_metadata_yaml,
)
from .reader import BagReader
from .storage_mcap import COMPRESSION_TYPES, DEFAULT_CHUNK_SIZE, Compression, McapScan, scan_records

__all__ = ["RecoveryReport", "recover_bag"]


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_bag` did."""

    bag: Path
    recovered: bool  # False if the bag was complete already
    message_count: int  # messages in the recovered bag
    topics: dict[str, int]  # messages per topic
    dropped_bytes: int  # bytes after the last complete record (the partial chunk)
    backup: Path | None  # the original, truncated file (kept)
    reason: str  # why the original was incomplete


def recover_bag(path: str | os.PathLike[str]) -> RecoveryReport:
    """Rewrite a bag whose writer was killed as a complete bag (summary, footer, metadata.yaml).

    Every complete record of the truncated file is copied, in order, into a new MCAP file
    with the same chunk compression; the bytes of the partial last chunk are reported and
    dropped. The truncated original is kept beside it as ``<name>.mcap.truncated``.

    Raises
    ------
    BagNotFoundError, BagEmptyError, NotAnMcapError
        As the reader.
    BagExistsError
        A ``.truncated`` backup exists already (recovered before?).
    BagError
        The bag has more than one storage file.
    """
    bag = Path(path)
    with BagReader(bag, allow_truncated=True) as reader:
        if reader.complete:
            return RecoveryReport(bag, False, reader.message_count, _counts(reader), 0, None, "")
        files = list(reader.files)
        custom = dict(reader.custom_data) or dict(reader.metadata.get(METADATA_NAME, {}))
        reason = reader.truncation
    if len(files) != 1:
        msg = f"{bag}: recovery handles bags with one storage file, this one has {len(files)}"
        raise BagError(msg)
    src = files[0]
    backup = src.with_name(src.name + ".truncated")
    if backup.exists():
        msg = f"{backup} exists already; not overwriting it"
        raise BagExistsError(msg)
    scan = scan_records(src)
    compression: Compression = "none"
    if scan.chunks and scan.chunks[0].compression in ("lz4", "zstd"):
        compression = scan.chunks[0].compression  # type: ignore[assignment]
    tmp = src.with_name(src.name + ".recovering")
    with tmp.open("xb") as stream:
        writer = Writer(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=COMPRESSION_TYPES[compression])
        writer.start(profile="ros2", library=f"asoc_ugv-{software_version()} (recovered)")
        topics, start_ns, end_ns = _copy_records(writer, scan)
        counts = {t.name: t.message_count for t in topics}
        total = sum(counts.values())
        meta_dict = metadata_dict(
            mcap_name=src.name,
            topics=topics,
            start_ns=start_ns,
            end_ns=end_ns,
            message_count=total,
            custom_data={
                **custom,
                STATE_KEY: "recovered",
                "asoc_ugv.recovered_at_ns": str(time.time_ns()),
                "asoc_ugv.recovery_dropped_bytes": str(src.stat().st_size - scan.good_end),
            },
        )
        inner = yaml.safe_dump(meta_dict["rosbag2_bagfile_information"], default_flow_style=False, sort_keys=False)
        writer.add_metadata("rosbag2", {"serialized_metadata": inner})
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    dropped = src.stat().st_size - scan.good_end
    src.replace(backup)
    tmp.replace(src)
    write_metadata_yaml(src.parent if src.parent != src else bag, meta_dict)
    return RecoveryReport(bag, True, total, counts, dropped, backup, reason)


def _copy_records(writer: Writer, scan: McapScan) -> tuple[list[TopicInfo], int, int]:
    """Copy the scanned metadata records (but the old ``rosbag2`` one), schemas, channels and messages.

    Returns
    -------
    tuple
        The topics with their message counts, and the first and last receive time [ns]
        (``2**63 - 1`` and 0 without messages).
    """
    for meta in scan.metadata:
        if meta.name != "rosbag2":
            writer.add_metadata(meta.name, dict(meta.metadata))
    schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in scan.schemas.items()}
    channel_ids: dict[int, int] = {}
    topics: dict[str, TopicInfo] = {}
    counts: dict[str, int] = {}
    for cid, ch in scan.channels.items():
        if ch.schema_id not in schema_ids:
            continue
        channel_ids[cid] = writer.register_channel(
            ch.topic, ch.message_encoding, schema_ids[ch.schema_id], dict(ch.metadata)
        )
        schema = scan.schemas[ch.schema_id]
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        topics[ch.topic] = TopicInfo(
            ch.topic,
            schema.name,
            0,
            tuple(parse_qos(qos_text)) if qos_text else (),
            schema.data.decode(errors="replace"),
            ch.metadata.get("topic_type_hash", ""),
        )
        counts[ch.topic] = 0
    start_ns, end_ns = 2**63 - 1, 0
    for m in scan.messages:
        if m.channel_id not in channel_ids:
            continue
        writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        counts[scan.channels[m.channel_id].topic] += 1
        start_ns, end_ns = min(start_ns, m.log_time), max(end_ns, m.log_time)
    return [with_count(t, counts[n]) for n, t in topics.items()], start_ns, end_ns


def _counts(reader: BagReader) -> dict[str, int]:
    """Messages per topic of a bag."""
    return {n: t.message_count for n, t in reader.topics.items()}

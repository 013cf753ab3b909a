"""Rewrite a bag whose writer was killed, or whose file is damaged, as a complete bag: :func:`recover_bag`.

A killed recorder leaves an MCAP file without summary and footer, and a metadata.yaml
that says ``recording``; a damaged file fails a CRC (see :mod:`.integrity`). Every intact
record of the file is copied, in order, into a new file, and what was dropped is reported
(each damaged chunk with its topics, time range and message count where known); the
original is kept beside it.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Message
from mcap.writer import Writer
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagError, BagExistsError
from .integrity import (
    Damage,
    check_complete,
    chunk_payload,
    chunk_records,
    describe_damage,
    read_chunk_at,
    read_metadata_at,
)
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
from .storage_mcap import (
    COMPRESSION_TYPES,
    DEFAULT_CHUNK_SIZE,
    Compression,
    McapScan,
    check_magic,
    has_footer,
    scan_records,
)

__all__ = ["RecoveryReport", "recover_bag"]


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_bag` did."""

    bag: Path
    recovered: bool  # False if the bag was complete and intact already
    message_count: int  # messages in the recovered bag
    topics: dict[str, int]  # messages per topic
    dropped_bytes: int  # bytes after the last complete record (the partial chunk of a killed writer)
    backup: Path | None  # the original file (kept)
    reason: str  # why the original was incomplete or damaged
    damage: tuple[Damage, ...] = ()  # damaged chunks and regions left out
    start_ns: int = 0  # first receive time of the recovered bag [ns] (the base of Damage.describe)
    truncation: str = ""  # why a file without footer ends where it does ("" if it had its footer)

    @property
    def dropped_messages(self) -> int | None:
        """Messages lost with the damaged chunks (None if a damaged part does not say)."""
        counts = [d.message_count for d in self.damage]
        return None if None in counts else sum(counts)  # type: ignore[arg-type]


def recover_bag(path: str | os.PathLike[str]) -> RecoveryReport:
    """Rewrite a truncated or damaged bag as a complete bag (summary, footer, metadata.yaml).

    Every intact record is copied, in order, into a new MCAP file with the same chunk
    compression: a damaged chunk is left out (its topics, time range and message count are
    reported in ``damage``), and the bytes of a killed writer's partial last chunk are reported
    and dropped. The original is kept beside it as ``<name>.mcap.truncated`` (no footer) or
    ``<name>.mcap.damaged``.

    Raises
    ------
    BagNotFoundError, BagEmptyError, NotAnMcapError
        As the reader.
    BagExistsError
        A ``.truncated`` (``.damaged``) backup exists already (recovered before?).
    BagError
        The bag has more than one storage file.
    """
    bag = Path(path)
    with BagReader(bag, allow_truncated=True, skip_damaged=True) as reader:
        if reader.complete and not reader.damage:
            return RecoveryReport(bag, False, reader.message_count, _counts(reader), 0, None, "")
        files = list(reader.files)
        custom = dict(reader.custom_data) or dict(reader.metadata.get(METADATA_NAME, {}))
        damage = tuple(reader.damage)
        reason = "; ".join(x for x in (reader.truncation, damage and describe_damage(damage, reader.start_ns)) if x)
        truncated = not reader.complete
        truncation = reader.truncation
    if len(files) != 1:
        msg = f"{bag}: recovery handles bags with one storage file, this one has {len(files)}"
        raise BagError(msg)
    src = files[0]
    backup = src.with_name(src.name + (".truncated" if truncated else ".damaged"))
    if backup.exists():
        msg = f"{backup} exists already; not overwriting it"
        raise BagExistsError(msg)
    scan = _intact_records(src)
    compression: Compression = "none"
    if scan.chunks and scan.chunks[0].compression in ("lz4", "zstd"):
        compression = scan.chunks[0].compression  # type: ignore[assignment]
    tmp = src.with_name(src.name + ".recovering")
    with tmp.open("xb") as stream:
        writer = Writer(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=COMPRESSION_TYPES[compression],
                        enable_data_crcs=True)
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
                **({"asoc_ugv.recovery_dropped_chunks": str(len(damage))} if damage else {}),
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
    return RecoveryReport(bag, True, total, counts, dropped, backup, reason, damage, start_ns if total else 0,
                          truncation)


def _intact_records(src: Path) -> McapScan:
    """Read the intact records of a storage file: through its summary if that is intact, else by a scan."""
    size = check_magic(src)
    check = check_complete(src, size) if has_footer(src, size) else None
    if check is None or check.summary is None:
        return scan_records(src)
    summary = check.summary
    out = McapScan(schemas=dict(summary.schemas), channels=dict(summary.channels))
    with src.open("rb") as f:
        for index in summary.metadata_indexes:
            with contextlib.suppress(Exception):  # a damaged metadata record is left out
                out.metadata.append(read_metadata_at(f, index.offset, index.length))
        for index in sorted(check.good_chunks, key=lambda c: c.chunk_start_offset):
            chunk = read_chunk_at(f, index)
            out.chunks.append(chunk)
            out.messages += [r for r in chunk_records(chunk, chunk_payload(chunk)) if isinstance(r, Message)]
    out.good_end = size
    return out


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

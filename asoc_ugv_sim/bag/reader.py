"""Read a rosbag2 bag with MCAP storage: :class:`BagReader` and its :class:`BagMessage`.

A bag is a directory with metadata.yaml (as ``ros2 bag`` writes it) or a single ``.mcap``
file. Complete files are read through their summary; a file without footer (a killed
writer) is refused with :class:`~asoc_ugv_sim.bag.errors.BagTruncatedError`, or, with
``allow_truncated``, scanned up to its last complete record. Messages come in log-time
order, still serialized; :meth:`BagReader.decode` deserializes one with the rosbags typestore.

Integrity: opening a bag checks its CRCs (summary, data section, every chunk; see
:mod:`.integrity`). A damaged part raises :class:`~asoc_ugv_sim.bag.errors.BagCorruptError`
naming it, unless ``skip_damaged``: then the damaged chunks are left out (``damage`` lists
them) and the counts, times and messages are those of the intact chunks.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Message, Metadata, Schema
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagCorruptError, BagError, BagNotFoundError, BagTopicError, BagTruncatedError, NotAnMcapError
from .integrity import (
    ChunkError,
    Damage,
    FileCheck,
    check_complete,
    chunk_payload,
    chunk_records,
    describe_damage,
    read_metadata_at,
)
from .integrity import read_chunk_at as _read_chunk_at
from .metadata import METADATA_NAME, TopicInfo, read_metadata_yaml, register_msgdef, typestore, with_count
from .storage_mcap import McapScan, check_magic, has_footer, scan_records

#: Where a file's messages come from: its scan, the chunk indexes of its intact chunks, or
#: (None) the seeking reader (a file whose messages are not in chunks).
_Source = McapScan | list[ChunkIndex] | None

__all__ = ["BagMessage", "BagReader"]


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag, still serialized."""

    topic: str
    msgtype: str
    log_time_ns: int  # receive time [ns]
    publish_time_ns: int  # send time [ns]
    data: bytes  # CDR



class BagReader:
    """Read a rosbag2 MCAP bag (a bag directory or a single ``.mcap`` file); a context manager.

    Parameters
    ----------
    path
        Bag directory (with metadata.yaml) or an ``.mcap`` file.
    allow_truncated
        Read a file without footer (a killed recorder) up to its last complete chunk
        instead of raising :class:`BagTruncatedError`.
    skip_damaged
        Leave out damaged chunks (listed in ``damage``) instead of raising
        :class:`BagCorruptError`.

    Raises
    ------
    BagNotFoundError, BagEmptyError, NotAnMcapError, BagTruncatedError, BagCorruptError
        On entering (or :meth:`open`), as the bag is found to be.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, allow_truncated: bool = False, skip_damaged: bool = False
    ) -> None:
        self.path = Path(path)
        self.allow_truncated = allow_truncated
        self.skip_damaged = skip_damaged
        self.damage: list[Damage] = []  # damaged parts of the storage files (left out with skip_damaged)
        self.files: list[Path] = []
        self.topics: dict[str, TopicInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}  # MCAP metadata records by name
        self.custom_data: dict[str, str] = {}
        self.complete = True
        self.truncation: str = ""  # why a file was read only in part ("" if complete)
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0
        self._store = typestore()
        self._channel_topics: list[dict[int, str]] = []
        self._sources: list[_Source] = []
        self._open = False

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Forget the scanned messages; :meth:`messages` needs :meth:`open` again."""
        self._sources.clear()
        self._open = False

    def open(self) -> None:
        """Locate the storage files, check them, and read their summaries (or scan them)."""
        self.files = self._locate_files()
        counts: dict[str, int] = {}
        spans: list[tuple[int, int]] = []  # (first, last) receive time [ns] of each file with messages
        for path in self.files:
            source, schemas, channels = self._read_file(path, counts, spans)
            self._channel_topics.append(self._add_topics(path, schemas, channels))
            self._sources.append(source)
        self.topics = {n: with_count(t, counts.get(n, 0)) for n, t in self.topics.items()}
        self.message_count = sum(counts.values())
        self.start_ns = min(first for first, _ in spans) if spans else 0
        self.end_ns = max(last for _, last in spans) if spans else 0
        if not self.custom_data and METADATA_NAME in self.metadata:
            self.custom_data = dict(self.metadata[METADATA_NAME])
        if self.damage and not self.skip_damaged:
            msg = (
                f"{self.path}: damaged bag, {describe_damage(self.damage, self.start_ns)}. Read the rest with "
                f"skip_damaged (--skip-damaged), or rewrite the bag without the damage: recorder --recover {self.path}"
            )
            raise BagCorruptError(msg, tuple(self.damage))
        self._open = True

    def _locate_files(self) -> list[Path]:
        """Find the storage files: from metadata.yaml (whose custom_data is kept), else the ``.mcap`` files."""
        if not self.path.exists():
            msg = f"{self.path}: no such bag"
            raise BagNotFoundError(msg)
        if not self.path.is_dir():
            return [self.path]
        if (self.path / "metadata.yaml").exists():
            info = read_metadata_yaml(self.path)
            files = [self.path / str(n) for n in info.get("relative_file_paths") or []]
            self.custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        else:
            files = sorted(self.path.glob("*.mcap"))
        if not files:
            msg = f"{self.path}: no metadata.yaml and no .mcap file: not a bag"
            raise BagNotFoundError(msg)
        return files

    def _read_file(
        self,
        path: Path,
        counts: dict[str, int],
        spans: list[tuple[int, int]],
    ) -> tuple[_Source, dict[int, Schema], dict[int, Channel]]:
        """Check one storage file and read its summary (or scan it); add its counts, time span and metadata.

        Returns
        -------
        tuple
            Where its messages come from, its schemas and its channels by id.
        """
        size = check_magic(path)
        if not has_footer(path, size):
            return self._from_scan(self._scan_truncated(path, size), counts, spans)
        check = check_complete(path, size)
        self.damage += check.damage
        if check.summary is None:  # a footer without summary (valid), or a damaged summary
            scan = scan_records(path)
            self.damage += [d for d in scan.damage if d not in self.damage]
            return self._from_scan(scan, counts, spans)
        summary = check.summary
        for meta in _metadata_records(path, check, self.damage):
            self.metadata.setdefault(meta.name, {}).update(meta.metadata)
        if not summary.chunk_indexes and summary.statistics is not None and summary.statistics.message_count:
            source: _Source = None  # messages outside chunks
        else:
            source = check.good_chunks
        lost = any(d.message_count != 0 for d in check.damage)
        if lost or summary.statistics is None:  # count what is readable
            for m in self._file_messages(path, source, {c.id: c.topic for c in summary.channels.values()}):
                counts[m.topic] = counts.get(m.topic, 0) + 1
            if check.good_chunks:
                spans.append((min(c.message_start_time for c in check.good_chunks),
                              max(c.message_end_time for c in check.good_chunks)))
        else:
            stats = summary.statistics
            for cid, n in stats.channel_message_counts.items():
                if cid in summary.channels:
                    counts[summary.channels[cid].topic] = counts.get(summary.channels[cid].topic, 0) + n
            if stats.message_count:
                spans.append((stats.message_start_time, stats.message_end_time))
        return source, summary.schemas, summary.channels

    def _from_scan(
        self, scan: McapScan, counts: dict[str, int], spans: list[tuple[int, int]]
    ) -> tuple[_Source, dict[int, Schema], dict[int, Channel]]:
        """Add the counts, span and metadata records of a scanned file."""
        for m in scan.messages:
            if m.channel_id in scan.channels:
                t = scan.channels[m.channel_id].topic
                counts[t] = counts.get(t, 0) + 1
        if scan.messages:
            spans.append((min(m.log_time for m in scan.messages), max(m.log_time for m in scan.messages)))
        for meta in scan.metadata:
            self.metadata.setdefault(meta.name, {}).update(meta.metadata)
        return scan, scan.schemas, scan.channels

    def _scan_truncated(self, path: Path, size: int) -> McapScan:
        """Scan a file without footer if truncated files are allowed, else raise :class:`BagTruncatedError`."""
        scan = scan_records(path)
        if not self.allow_truncated:
            damaged = f" ({describe_damage(scan.damage)})" if scan.damage else ""
            msg = (
                f"{path}: truncated MCAP file, no footer ({scan.error}); the recorder was probably "
                f"killed. {len(scan.messages)} messages are readable{damaged}: run `recorder --recover "
                f"{self.path}` to rewrite it as a complete bag"
            )
            raise BagTruncatedError(msg)
        self.complete = False
        self.truncation = f"{path.name}: {scan.error}; read up to byte {scan.good_end} of {size}"
        self.damage += scan.damage
        return scan

    def _add_topics(self, path: Path, schemas: dict[int, Schema], channels: dict[int, Channel]) -> dict[int, str]:
        """Add the topics of a file's channels not seen yet; returns the file's topic of each channel id."""
        channel_topics: dict[int, str] = {}
        for cid, ch in channels.items():
            channel_topics[cid] = ch.topic
            if ch.topic in self.topics:
                continue
            if ch.message_encoding != "cdr":
                msg = f"{path}: topic {ch.topic!r} has encoding {ch.message_encoding!r}, not cdr"
                raise NotAnMcapError(msg)
            schema = schemas.get(ch.schema_id)
            if schema is None:
                msg = f"{path}: topic {ch.topic!r} has no schema"
                raise NotAnMcapError(msg)
            qos_text = ch.metadata.get("offered_qos_profiles", "")
            try:
                qos = tuple(parse_qos(qos_text)) if qos_text else ()
            except Exception:  # noqa: BLE001 (QoS is informative; keep the topic readable)
                qos = ()
            self.topics[ch.topic] = TopicInfo(
                ch.topic,
                schema.name,
                0,
                qos,
                schema.data.decode(errors="replace"),
                ch.metadata.get("topic_type_hash", ""),
            )
        return channel_topics

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message [s] (receive times)."""
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str, msgtype: str | None = None) -> TopicInfo:
        """Info of a topic; raises :class:`BagTopicError` naming it if absent or of another type."""
        try:
            info = self.topics[name]
        except KeyError:
            have = ", ".join(sorted(self.topics)) or "none"
            msg = f"{self.path}: topic {name!r} is not in the bag (topics: {have})"
            raise BagTopicError(msg) from None
        if msgtype is not None and info.msgtype != msgtype:
            msg = f"{self.path}: topic {name!r} has type {info.msgtype}, expected {msgtype}"
            raise BagTopicError(msg)
        return info

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally of some topics only, in ``[start_ns, stop_ns)``."""
        if not self._open:
            msg = f"{self.path}: reader is not open"
            raise BagError(msg)
        wanted = None if topics is None else set(topics)
        sources = [
            self._file_messages(path, source, ctopics, wanted=wanted, start_ns=start_ns, stop_ns=stop_ns)
            for path, source, ctopics in zip(self.files, self._sources, self._channel_topics, strict=True)
        ]
        if len(sources) == 1:
            yield from sources[0]
        else:
            yield from heapq.merge(*sources, key=lambda m: m.log_time_ns)

    def _file_messages(
        self,
        path: Path,
        source: _Source,
        ctopics: dict[int, str],
        *,
        wanted: set[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        def keep(m: Message) -> bool:
            return (
                m.channel_id in ctopics
                and (wanted is None or ctopics[m.channel_id] in wanted)
                and (start_ns is None or m.log_time >= start_ns)
                and (stop_ns is None or m.log_time < stop_ns)
            )

        def wrap(m: Message) -> BagMessage:
            t = ctopics[m.channel_id]
            info = self.topics.get(t)
            return BagMessage(t, info.msgtype if info else "", m.log_time, m.publish_time, bytes(m.data))

        if isinstance(source, McapScan):
            selected = [m for m in source.messages if keep(m)]
            selected.sort(key=lambda m: m.log_time)  # stable: file order among equal times
            yield from map(wrap, selected)
            return
        if source is None:  # messages outside chunks (not written by this package)
            topic_list = None if wanted is None else [t for t in wanted if t in self.topics]
            yield from _seeking_messages(path, topic_list, (start_ns, stop_ns), keep, wrap)
            return
        ids = {c for c, t in ctopics.items() if wanted is None or t in wanted}
        chunks = [
            c for c in source
            if (not c.message_index_offsets or ids.intersection(c.message_index_offsets))
            and (start_ns is None or c.message_end_time >= start_ns)
            and (stop_ns is None or c.message_start_time < stop_ns)
        ]
        yield from map(wrap, _chunk_messages(path, chunks, keep))

    def decode(self, message: BagMessage) -> Any:
        """Deserialize a message with the rosbags typestore (types unknown to it come from the bag)."""
        if message.msgtype not in self._store.fielddefs:
            register_msgdef(self._store, message.msgtype, self.topics[message.topic].msgdef)
        return self._store.deserialize_cdr(message.data, message.msgtype)


def _chunk_messages(path: Path, chunks: list[ChunkIndex], keep: Any) -> Iterator[Message]:
    """Messages of the given (intact) chunks that ``keep`` accepts, in log-time order (file order among ties).

    Chunks are read lazily: one is decompressed only when its first message time is due, so
    that memory holds the chunks that overlap in time, not the file.

    Raises
    ------
    BagCorruptError
        A chunk fails its check now (the file changed since it was opened).
    """
    order = sorted(chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    heap: list[tuple[int, int, Message]] = []
    seq = 0
    k = 0
    with path.open("rb") as f:
        while k < len(order) or heap:
            while k < len(order) and (not heap or order[k].message_start_time <= heap[0][0]):
                index = order[k]
                try:
                    chunk = _read_chunk_at(f, index)
                    records = chunk_records(chunk, chunk_payload(chunk))
                except ChunkError as exc:
                    msg = f"{path}: chunk at byte {index.chunk_start_offset} is damaged: {exc}"
                    raise BagCorruptError(msg) from None
                for rec in records:
                    if isinstance(rec, Message) and keep(rec):
                        heapq.heappush(heap, (rec.log_time, seq, rec))
                        seq += 1
                k += 1
            if heap:
                yield heapq.heappop(heap)[2]


def _metadata_records(path: Path, check: FileCheck, damage: list[Damage]) -> list[Metadata]:
    """Read the metadata records of a complete file through its index; a damaged one goes to ``damage``."""
    out = []
    with path.open("rb") as f:
        for index in check.summary.metadata_indexes:
            try:
                out.append(read_metadata_at(f, index.offset, index.length))
            except Exception as exc:  # noqa: BLE001  (any parse error of a damaged record)
                damage.append(Damage(path.name, index.offset, index.length, "metadata record",
                                     f"metadata record {index.name!r} does not parse ({exc})", message_count=0))
    return out


def _seeking_messages(path: Path, topics: list[str] | None, window: tuple[int | None, int | None],
                      keep: Any, wrap: Any) -> Iterator[BagMessage]:
    """Messages of a file whose messages are not in chunks, through the ``mcap`` seeking reader."""
    if topics == []:
        return
    with path.open("rb") as f:
        for _schema, _channel, m in SeekingReader(f).iter_messages(
            topics=topics, start_time=window[0], end_time=window[1], log_time_order=True
        ):
            if keep(m):
                yield wrap(m)

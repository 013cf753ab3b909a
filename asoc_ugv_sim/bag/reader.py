"""Read a rosbag2 bag with MCAP storage: :class:`BagReader` and its :class:`BagMessage`.

A bag is a directory with metadata.yaml (as ``ros2 bag`` writes it) or a single ``.mcap``
file. Complete files are read through their summary; a file without footer (a killed
writer) is refused with :class:`~asoc_ugv_sim.bag.errors.BagTruncatedError`, or, with
``allow_truncated``, scanned up to its last complete record. Messages come in log-time
order, still serialized; :meth:`BagReader.decode` deserializes one with the rosbags typestore.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagError, BagNotFoundError, BagTopicError, BagTruncatedError, NotAnMcapError
from .metadata import METADATA_NAME, TopicInfo, read_metadata_yaml, register_msgdef, typestore, with_count
from .storage_mcap import McapScan, check_magic, has_footer, read_summary, scan_records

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

    Raises
    ------
    BagNotFoundError, BagEmptyError, NotAnMcapError, BagTruncatedError
        On entering (or :meth:`open`), as the bag is found to be.
    """

    def __init__(self, path: str | os.PathLike[str], *, allow_truncated: bool = False) -> None:
        self.path = Path(path)
        self.allow_truncated = allow_truncated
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
        self._scans: list[McapScan | None] = []
        self._open = False

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Forget the scanned messages; :meth:`messages` needs :meth:`open` again."""
        self._scans.clear()
        self._open = False

    def open(self) -> None:
        """Locate the storage files, check them, and read their summaries (or scan them)."""
        self.files = self._locate_files()
        counts: dict[str, int] = {}
        spans: list[tuple[int, int]] = []  # (first, last) receive time [ns] of each file with messages
        for path in self.files:
            scan, schemas, channels = self._read_file(path, counts, spans)
            self._channel_topics.append(self._add_topics(path, schemas, channels))
            self._scans.append(scan)
        self.topics = {n: with_count(t, counts.get(n, 0)) for n, t in self.topics.items()}
        self.message_count = sum(counts.values())
        self.start_ns = min(first for first, _ in spans) if spans else 0
        self.end_ns = max(last for _, last in spans) if spans else 0
        if not self.custom_data and METADATA_NAME in self.metadata:
            self.custom_data = dict(self.metadata[METADATA_NAME])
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
    ) -> tuple[McapScan | None, dict[int, Schema], dict[int, Channel]]:
        """Read one storage file's summary (or scan it); add its counts, time span and metadata records.

        Returns
        -------
        tuple
            The scan (``None`` for a complete file, read through its summary later), the
            schemas and the channels by id.
        """
        size = check_magic(path)
        if has_footer(path, size):
            scan = None
            schemas, channels, stats, metas = read_summary(path)
            if stats is not None:
                for cid, n in stats.channel_message_counts.items():
                    if cid in channels:
                        counts[channels[cid].topic] = counts.get(channels[cid].topic, 0) + n
                if stats.message_count:
                    spans.append((stats.message_start_time, stats.message_end_time))
        else:
            scan = self._scan_truncated(path, size)
            schemas, channels, metas = scan.schemas, scan.channels, scan.metadata
            for m in scan.messages:
                if m.channel_id in channels:
                    t = channels[m.channel_id].topic
                    counts[t] = counts.get(t, 0) + 1
            if scan.messages:
                spans.append((min(m.log_time for m in scan.messages), max(m.log_time for m in scan.messages)))
        for meta in metas:
            self.metadata.setdefault(meta.name, {}).update(meta.metadata)
        return scan, schemas, channels

    def _scan_truncated(self, path: Path, size: int) -> McapScan:
        """Scan a file without footer if truncated files are allowed, else raise :class:`BagTruncatedError`."""
        scan = scan_records(path)
        if not self.allow_truncated:
            msg = (
                f"{path}: truncated MCAP file, no footer ({scan.error}); the recorder was probably "
                f"killed. {len(scan.messages)} messages are readable: run `recorder --recover "
                f"{self.path}` to rewrite it as a complete bag"
            )
            raise BagTruncatedError(msg)
        self.complete = False
        self.truncation = f"{path.name}: {scan.error}; read up to byte {scan.good_end} of {size}"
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
            self._file_messages(path, scan, ctopics, wanted=wanted, start_ns=start_ns, stop_ns=stop_ns)
            for path, scan, ctopics in zip(self.files, self._scans, self._channel_topics, strict=True)
        ]
        if len(sources) == 1:
            yield from sources[0]
        else:
            yield from heapq.merge(*sources, key=lambda m: m.log_time_ns)

    def _file_messages(
        self,
        path: Path,
        scan: McapScan | None,
        ctopics: dict[int, str],
        *,
        wanted: set[str] | None,
        start_ns: int | None,
        stop_ns: int | None,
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
            return BagMessage(t, self.topics[t].msgtype, m.log_time, m.publish_time, bytes(m.data))

        if scan is not None:
            selected = [m for m in scan.messages if keep(m)]
            selected.sort(key=lambda m: m.log_time)  # stable: file order among equal times
            yield from map(wrap, selected)
            return
        with path.open("rb") as f:
            reader = SeekingReader(f)
            topic_list = None if wanted is None else [t for t in wanted if t in self.topics]
            if topic_list == []:
                return
            for _schema, _channel, m in reader.iter_messages(
                topics=topic_list,
                start_time=start_ns,
                end_time=stop_ns,
                log_time_order=True,
            ):
                if keep(m):
                    yield wrap(m)

    def decode(self, message: BagMessage) -> Any:
        """Deserialize a message with the rosbags typestore (types unknown to it come from the bag)."""
        if message.msgtype not in self._store.fielddefs:
            register_msgdef(self._store, message.msgtype, self.topics[message.topic].msgdef)
        return self._store.deserialize_cdr(message.data, message.msgtype)

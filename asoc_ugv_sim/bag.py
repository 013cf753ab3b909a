"""rosbag2 bags with MCAP storage: writer, reader, recovery, and numpy views of topics.

The format layer of the recorder, the replay and the analysis; it imports no rclpy.
A bag is a directory as ``ros2 bag`` writes it (metadata.yaml version 9 and one
``<name>_0.mcap`` file, ``storage_identifier: mcap``), readable by ``ros2 bag``,
Foxglove, rosbags and the ``mcap`` readers:

* MCAP profile ``ros2``; one schema per message type, encoding ``ros2msg``, the full
  ``.msg`` text with its dependencies (rosbags' typestore generates it, the same text
  rosbag2 stores); channels with encoding ``cdr`` and the metadata rosbag2 writes
  (``offered_qos_profiles`` as YAML, ``topic_type_hash`` as ``RIHS01_...``).
* Messages carry the receive time as log time and the publisher's send time as
  publish time, both integer nanoseconds since the Unix epoch (``*_ns`` names).
* An MCAP metadata record ``asoc_ugv`` (written first, so it survives a crash) holds
  the run's parameters and the software version; the same keys go into
  ``custom_data`` of metadata.yaml. At close a ``rosbag2`` metadata record with the
  serialized metadata.yaml follows, as rosbag2 writes it.
* Chunks are compressed with ``none``, ``lz4`` or ``zstd``. :meth:`BagWriter.flush`
  closes the chunk in progress and hands it to the operating system: after a crash
  of the writing process everything up to the last flush is on disk, and
  :func:`recover_bag` rewrites the file with its summary and footer.

Times in this module are integer nanoseconds (``*_ns``) unless a name says ``_s``.
"""

from __future__ import annotations

import errno

import heapq
import math
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
    "BagEmptyError",
    "BagError",
    "BagExistsError",
    "BagMessage",
    "BagNotFoundError",
    "BagReader",
    "BagTopicError",
    "BagTruncatedError",
    "BagWriteError",
    "BagWriter",
    "Compression",
    "JointStateArrays",
    "NotAnMcapError",
    "OdometryArrays",
    "RecoveryReport",
    "StampedVectorArrays",
    "TopicInfo",
    "UnknownMessageTypeError",
    "float64_array_cdr",
    "joint_state_cdr",
    "make_qos",
    "message_definition",
    "odometry_cdr",
    "read_float64_arrays",
    "read_joint_states",
    "read_odometry",
    "read_strings",
    "read_times",
    "read_vector3_stamped",
    "recover_bag",
    "string_cdr",
    "typestore",
    "vector3_stamped_cdr",
    "yaw_from_quaternion",
]

Compression = Literal["none", "lz4", "zstd"]
COMPRESSIONS: tuple[Compression, ...] = ("none", "lz4", "zstd")
#: Uncompressed chunk size [bytes] at which a chunk is closed even without a flush.
DEFAULT_CHUNK_SIZE = 256 * 1024
#: Name of the MCAP metadata record with the run's parameters.
METADATA_NAME = "asoc_ugv"
#: Value of ``custom_data['asoc_ugv.state']`` in a metadata.yaml written while recording.
_STATE_KEY = "asoc_ugv.state"
_MAGIC = b"\x89MCAP0\r\n"
_ROSBAG2_VERSION = 9
_ROS_DISTRO = "jazzy"
_COMPRESSION_TYPES = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
_SEPARATOR = "=" * 80


class BagError(Exception):
    """Base class of the errors of this module; the message names the bag and what is wrong."""


class BagExistsError(BagError, FileExistsError):
    """The target of a writer exists already; bags are never overwritten."""


class BagNotFoundError(BagError, FileNotFoundError):
    """No bag (directory with metadata.yaml or .mcap file) at the path."""


class BagEmptyError(BagError):
    """The bag's storage file has no bytes, or the bag holds no messages where some are needed."""


class NotAnMcapError(BagError):
    """The storage file is not MCAP (wrong magic), or the bag is not a rosbag2 MCAP bag."""


class BagTruncatedError(BagError):
    """The MCAP file has no footer (its writer was killed): recover it with ``recorder --recover``."""


class BagTopicError(BagError, KeyError):
    """A topic that is needed is not in the bag, or has an unexpected type or shape."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class BagWriteError(BagError, OSError):
    """The bag cannot be created or written (read-only or missing directory, disk full, file too large).

    What was written before the failure stays readable (recover it with ``recorder --recover``).
    """


class UnknownMessageTypeError(BagError):
    """No message definition is known for a type (neither in the typestore nor in the bag)."""


def _write_error(path: Path, exc: OSError) -> BagWriteError:
    what = {errno.ENOSPC: "disk full", errno.EFBIG: "file too large", errno.EDQUOT: "disk quota exceeded"}.get(
        exc.errno or 0, exc.strerror or str(exc)
    )
    return BagWriteError(
        f"{path}: cannot write the bag ({what}); what was written before stays readable "
        f"(recorder --recover {path})"
    )


@cache
def typestore() -> Typestore:
    """The rosbags typestore of ROS 2 Jazzy (shared; types found in bags are added to it)."""
    return get_typestore(Stores.ROS2_JAZZY)


# ---------------------------------------------------------------------------- QoS


def make_qos(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    depth: int = 10,
    history: str = "keep_last",
) -> Qos:
    """A rosbags ``Qos`` with the given policies (names as in metadata.yaml) and default timing."""
    zero = QosTime(0, 0)
    return Qos(
        QosHistory[history.upper()],
        depth,
        QosReliability[reliability.upper()],
        QosDurability[durability.upper()],
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


def _qos_yaml(qos: Sequence[Qos]) -> str:
    """QoS profiles as the YAML string rosbag2 stores in a channel's metadata."""
    if not qos:
        return ""
    return yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False, sort_keys=False).strip()


# ---------------------------------------------------------------------------- schemas


def _short_type(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg/Name`` (the form used inside .msg text)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 else msgtype  # noqa: PLR2004


def _long_type(name: str) -> str:
    """``pkg/Name`` -> ``pkg/msg/Name``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name  # noqa: PLR2004


def message_definition(msgtype: str, store: Typestore | None = None) -> tuple[str, str]:
    """Full ``ros2msg`` definition (with dependencies) and RIHS01 hash of a type.

    Raises:
        UnknownMessageTypeError: The type is not in the typestore.
    """
    store = store or typestore()
    if msgtype not in store.fielddefs:
        msg = f"message type {msgtype!r} is not known to the rosbags typestore (ROS 2 Jazzy)"
        raise UnknownMessageTypeError(msg)
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    return msgdef, store.hash_rihs01(msgtype)


def _register_msgdef(store: Typestore, msgtype: str, msgdef: str) -> None:
    """Add a type (and its dependencies) from a bag's ``ros2msg`` schema to a typestore."""
    if msgtype in store.fielddefs:
        return
    sections = msgdef.split(_SEPARATOR + "\n")
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(sections[0], msgtype))
    for section in sections[1:]:
        head, _, body = section.partition("\n")
        if not head.startswith("MSG: "):
            continue
        name = _long_type(head[5:].strip())
        if name not in store.fielddefs:
            types.update(get_types_from_msg(body, name))
    try:
        store.register(types)
    except Exception as exc:
        msg = f"cannot use the schema of {msgtype!r} stored in the bag: {exc}"
        raise UnknownMessageTypeError(msg) from exc


# ---------------------------------------------------------------------------- metadata.yaml


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str  # e.g. nav_msgs/msg/Odometry
    message_count: int
    qos: tuple[Qos, ...]  # offered QoS profiles of the publishers seen when recording
    msgdef: str  # ros2msg text with dependencies
    type_hash: str  # RIHS01_...


def _metadata_dict(
    *,
    mcap_name: str,
    topics: Sequence[TopicInfo],
    start_ns: int,
    end_ns: int,
    message_count: int,
    custom_data: Mapping[str, str],
) -> dict[str, Any]:
    duration = max(0, end_ns - start_ns) if message_count else 0
    start = start_ns if message_count else 0
    return {
        "rosbag2_bagfile_information": {
            "version": _ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(list(t.qos)),
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in topics
            ],
            # rosbag2-level compression (whole file or per message) is not used: MCAP
            # compresses its chunks itself, which is a storage detail.
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [mcap_name],
            "files": [
                {
                    "path": mcap_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": message_count,
                },
            ],
            "custom_data": dict(custom_data),
            "ros_distro": _ROS_DISTRO,
        },
    }


def _write_metadata_yaml(bag_dir: Path, data: Mapping[str, Any]) -> None:
    """Write metadata.yaml atomically (a reader sees the old or the new file, never half)."""
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump(data, default_flow_style=False, sort_keys=False), encoding="utf-8")
    tmp.replace(bag_dir / "metadata.yaml")


def _read_metadata_yaml(bag_dir: Path) -> dict[str, Any]:
    path = bag_dir / "metadata.yaml"
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        msg = f"{path}: cannot read metadata.yaml: {exc}"
        raise NotAnMcapError(msg) from exc
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        msg = f"{path}: not a rosbag2 metadata file (no rosbag2_bagfile_information)"
        raise NotAnMcapError(msg)
    storage = info.get("storage_identifier")
    if storage != "mcap":
        msg = f"{path}: storage is {storage!r}, only 'mcap' bags are supported"
        raise NotAnMcapError(msg)
    return info


# ---------------------------------------------------------------------------- writer


def _software_version() -> str:
    try:
        from importlib.metadata import version  # noqa: PLC0415

        return version("asoc_ugv")
    except Exception:  # noqa: BLE001  (not installed: running from a source tree)
        return "unknown"


class BagWriter:
    """Write a new rosbag2 bag with MCAP storage; a context manager that refuses to overwrite.

    Args:
        path: Bag directory to create; it must not exist (its parent may not exist yet).
        compression: Chunk compression, one of :data:`COMPRESSIONS`.
        chunk_size: Uncompressed size [bytes] at which a chunk is written out.
        custom_data: String key/values stored in metadata.yaml ``custom_data`` and in the
            MCAP metadata record :data:`METADATA_NAME`; ``asoc_ugv.version`` is added.
        store: Typestore for message definitions (default: ROS 2 Jazzy).

    Raises:
        BagExistsError: ``path`` exists (on entering).
        ValueError: Unknown compression, chunk_size < 1, or a non-string custom_data value.

    Example::

        with BagWriter(tmp / "bag", compression="zstd") as bag:
            bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos=[make_qos()])
            bag.write("/odom", log_time_ns, cdr_bytes)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: Compression = "none",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        custom_data: Mapping[str, str] | None = None,
        store: Typestore | None = None,
    ) -> None:
        if compression not in _COMPRESSION_TYPES:
            msg = f"compression must be one of {COMPRESSIONS}, not {compression!r}"
            raise ValueError(msg)
        if chunk_size < 1:
            msg = f"chunk_size must be >= 1 byte, not {chunk_size}"
            raise ValueError(msg)
        data = {"asoc_ugv.version": _software_version(), **(custom_data or {})}
        for key, value in data.items():
            if not isinstance(key, str) or not isinstance(value, str):
                msg = f"custom_data must map str to str, got {key!r}: {value!r}"
                raise ValueError(msg)
        self.path = Path(path)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.compression: Compression = compression
        self.chunk_size = chunk_size
        self.custom_data: dict[str, str] = data
        self._store = store or typestore()
        self._stream: BinaryIO | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, TopicInfo] = {}
        self._counts: dict[str, int] = {}
        self.start_ns = 2**63 - 1
        self.end_ns = 0
        self.message_count = 0
        self.bytes_written = 0  # payload bytes (serialized messages)

    # -- life cycle

    def open(self) -> None:
        """Create the bag directory and the MCAP file, write the header and the run's metadata."""
        if self._writer is not None:
            msg = f"{self.path}: writer is open already"
            raise BagError(msg)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.mkdir()
        except FileExistsError:
            msg = f"{self.path} exists already; not overwriting a bag"
            raise BagExistsError(msg) from None
        except OSError as exc:
            msg = f"{self.path}: cannot create the bag directory ({exc.strerror or exc})"
            raise BagWriteError(msg) from None
        try:
            self._stream = self.mcap_path.open("xb")
            self._writer = Writer(
                self._stream,
                chunk_size=self.chunk_size,
                compression=_COMPRESSION_TYPES[self.compression],
            )
            self._writer.start(profile="ros2", library=f"asoc_ugv-{self.custom_data['asoc_ugv.version']}")
            self._writer.add_metadata(METADATA_NAME, dict(self.custom_data))
            # A metadata.yaml from the start makes the directory a bag even after a crash;
            # its state key says that the counts in it are not final.
            self._write_yaml(state="recording")
            self.flush()
        except OSError as exc:
            raise _write_error(self.path, exc) from None

    def close(self) -> None:
        """Write the chunk in progress, the summary and footer, then the final metadata.yaml."""
        writer, stream = self._writer, self._stream
        if writer is None or stream is None:
            return
        meta = self._metadata(state="complete")
        inner = yaml.safe_dump(meta["rosbag2_bagfile_information"], default_flow_style=False, sort_keys=False)
        try:
            writer.add_metadata("rosbag2", {"serialized_metadata": inner})
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
        except OSError as exc:
            # No room for the summary: the file stays as a truncated bag that --recover repairs.
            self._writer = self._stream = None
            try:
                stream.close()
            except OSError:
                pass
            raise _write_error(self.path, exc) from None
        stream.close()
        self._writer = self._stream = None
        _write_metadata_yaml(self.path, meta)

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        # Close on errors too: what was written is a valid bag (the error propagates).
        self.close()

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    # -- topics and messages

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics added so far, with their message counts."""
        return {name: _with_count(info, self._counts[name]) for name, info in self._topics.items()}

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        qos: Iterable[Qos] = (),
        msgdef: str | None = None,
        type_hash: str | None = None,
    ) -> None:
        """Register a topic (MCAP channel; the schema of its type once per bag).

        Args:
            topic: Topic name.
            msgtype: Type, ``pkg/msg/Name``.
            qos: Offered QoS profiles of the topic's publishers.
            msgdef: ``ros2msg`` definition with dependencies (default: from the typestore).
            type_hash: RIHS01 hash (default: from the typestore; given by the ROS graph).

        Raises:
            BagError: Writer not open, or topic added already.
            UnknownMessageTypeError: No msgdef given and the type is not in the typestore.
        """
        writer = self._require_open()
        if topic in self._channels:
            msg = f"{self.path}: topic {topic!r} was added already"
            raise BagError(msg)
        if msgdef is None:
            msgdef, store_hash = message_definition(msgtype, self._store)
            type_hash = type_hash or store_hash
        type_hash = type_hash or ""
        qos = tuple(qos)
        if msgtype not in self._schemas:
            self._schemas[msgtype] = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        self._channels[topic] = writer.register_channel(
            topic,
            "cdr",
            self._schemas[msgtype],
            {"offered_qos_profiles": _qos_yaml(qos), "topic_type_hash": type_hash},
        )
        self._topics[topic] = TopicInfo(topic, msgtype, 0, qos, msgdef, type_hash)
        self._counts[topic] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` is the receive time [ns]."""
        writer = self._require_open()
        try:
            channel = self._channels[topic]
        except KeyError:
            msg = f"{self.path}: topic {topic!r} was not added"
            raise BagTopicError(msg) from None
        try:
            writer.add_message(
                channel,
                log_time=log_time_ns,
                data=data,
                publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                sequence=sequence & 0xFFFFFFFF,
            )
        except OSError as exc:  # a full chunk is written out here: disk full, file too large
            raise _write_error(self.path, exc) from None
        self._counts[topic] += 1
        self.message_count += 1
        self.bytes_written += len(data)
        self.start_ns = min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)

    def flush(self) -> None:
        """Write out the chunk in progress and hand the file's buffers to the OS.

        After this returns, every message written so far survives a crash of this process
        (not of the machine: there is no fsync here, which would stall the recorder).
        """
        writer = self._require_open()
        try:
            writer.flush()
        except OSError as exc:
            raise _write_error(self.path, exc) from None

    # -- internals

    def _require_open(self) -> Writer:
        if self._writer is None:
            msg = f"{self.path}: writer is not open"
            raise BagError(msg)
        return self._writer

    def _metadata(self, state: str) -> dict[str, Any]:
        return _metadata_dict(
            mcap_name=self.mcap_path.name,
            topics=list(self.topics.values()),
            start_ns=self.start_ns,
            end_ns=self.end_ns,
            message_count=self.message_count,
            custom_data={**self.custom_data, _STATE_KEY: state},
        )

    def _write_yaml(self, state: str) -> None:
        _write_metadata_yaml(self.path, self._metadata(state))


def _with_count(info: TopicInfo, count: int) -> TopicInfo:
    return TopicInfo(info.name, info.msgtype, count, info.qos, info.msgdef, info.type_hash)


# ---------------------------------------------------------------------------- reader


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag, still serialized."""

    topic: str
    msgtype: str
    log_time_ns: int  # receive time [ns]
    publish_time_ns: int  # send time [ns]
    data: bytes  # CDR


@dataclass
class _Scan:
    """Records of an MCAP file read sequentially (for files without a summary)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    chunks: list[Chunk] = field(default_factory=list)
    good_end: int = 0  # offset [bytes] after the last complete record
    error: str = ""  # why the scan stopped before a footer ("" if it found one)


def _check_magic(path: Path) -> int:
    """Size of an MCAP file after checking its start; raises the named errors."""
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


def _has_footer(path: Path, size: int) -> bool:
    if size < 2 * len(_MAGIC) + 29:  # noqa: PLR2004  header magic + footer record + magic
        return False
    with path.open("rb") as f:
        f.seek(-len(_MAGIC), os.SEEK_END)
        return f.read() == _MAGIC


def _scan(path: Path) -> _Scan:
    """Read every complete record of an MCAP file in order, stopping at the first damaged one."""
    scan = _Scan()
    with path.open("rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        records = reader.records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001  any damage ends the readable part
                scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            if isinstance(record, Chunk):
                scan.chunks.append(record)
            for rec in inner:
                if isinstance(rec, Schema):
                    scan.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    scan.channels[rec.id] = rec
                elif isinstance(rec, Message):
                    scan.messages.append(rec)
                elif isinstance(rec, Metadata):
                    scan.metadata.append(rec)
            scan.good_end = f.tell()
        if not scan.error and reader._footer is None:  # noqa: SLF001
            scan.error = "end of file before the footer"
    return scan


class BagReader:
    """Read a rosbag2 MCAP bag (a bag directory or a single ``.mcap`` file); a context manager.

    Args:
        path: Bag directory (with metadata.yaml) or an ``.mcap`` file.
        allow_truncated: Read a file without footer (a killed recorder) up to its last
            complete chunk instead of raising :class:`BagTruncatedError`.

    Raises (on entering):
        BagNotFoundError, BagEmptyError, NotAnMcapError, BagTruncatedError.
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
        self._scans: list[_Scan | None] = []
        self._open = False

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._scans.clear()
        self._open = False

    def open(self) -> None:
        """Locate the storage files, check them, and read their summaries (or scan them)."""
        if not self.path.exists():
            msg = f"{self.path}: no such bag"
            raise BagNotFoundError(msg)
        info: dict[str, Any] | None = None
        if self.path.is_dir():
            if (self.path / "metadata.yaml").exists():
                info = _read_metadata_yaml(self.path)
                names = info.get("relative_file_paths") or []
                self.files = [self.path / str(n) for n in names]
                self.custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
            else:
                self.files = sorted(self.path.glob("*.mcap"))
            if not self.files:
                msg = f"{self.path}: no metadata.yaml and no .mcap file: not a bag"
                raise BagNotFoundError(msg)
        else:
            self.files = [self.path]
        counts: dict[str, int] = {}
        starts: list[int] = []
        ends: list[int] = []
        for path in self.files:
            size = _check_magic(path)
            channel_topics: dict[int, str] = {}
            if _has_footer(path, size):
                scan = None
                schemas, channels, stats, metas = self._summary(path)
                if stats is not None:
                    for cid, n in stats.channel_message_counts.items():
                        if cid in channels:
                            counts[channels[cid].topic] = counts.get(channels[cid].topic, 0) + n
                    if stats.message_count:
                        starts.append(stats.message_start_time)
                        ends.append(stats.message_end_time)
            else:
                scan = _scan(path)
                if not self.allow_truncated:
                    msg = (
                        f"{path}: truncated MCAP file, no footer ({scan.error}); the recorder was probably "
                        f"killed. {len(scan.messages)} messages are readable: run `recorder --recover "
                        f"{self.path}` to rewrite it as a complete bag"
                    )
                    raise BagTruncatedError(msg)
                self.complete = False
                self.truncation = f"{path.name}: {scan.error}; read up to byte {scan.good_end} of {size}"
                schemas, channels, metas = scan.schemas, scan.channels, scan.metadata
                for m in scan.messages:
                    if m.channel_id in channels:
                        t = channels[m.channel_id].topic
                        counts[t] = counts.get(t, 0) + 1
                if scan.messages:
                    starts.append(min(m.log_time for m in scan.messages))
                    ends.append(max(m.log_time for m in scan.messages))
            for meta in metas:
                self.metadata.setdefault(meta.name, {}).update(meta.metadata)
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
                except Exception:  # noqa: BLE001  QoS is informative; keep the topic readable
                    qos = ()
                self.topics[ch.topic] = TopicInfo(
                    ch.topic,
                    schema.name,
                    0,
                    qos,
                    schema.data.decode(errors="replace"),
                    ch.metadata.get("topic_type_hash", ""),
                )
            self._channel_topics.append(channel_topics)
            self._scans.append(scan)
        self.topics = {n: _with_count(t, counts.get(n, 0)) for n, t in self.topics.items()}
        self.message_count = sum(counts.values())
        self.start_ns = min(starts) if starts else 0
        self.end_ns = max(ends) if ends else 0
        if not self.custom_data and METADATA_NAME in self.metadata:
            self.custom_data = dict(self.metadata[METADATA_NAME])
        if info is None and not self.custom_data:
            self.custom_data = {}
        self._open = True

    @staticmethod
    def _summary(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], Any, list[Metadata]]:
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
            scan = _scan(path)
            return scan.schemas, scan.channels, None, scan.metadata
        return summary.schemas, summary.channels, summary.statistics, metas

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
            self._file_messages(path, scan, ctopics, wanted, start_ns, stop_ns)
            for path, scan, ctopics in zip(self.files, self._scans, self._channel_topics, strict=True)
        ]
        if len(sources) == 1:
            yield from sources[0]
        else:
            yield from heapq.merge(*sources, key=lambda m: m.log_time_ns)

    def _file_messages(
        self,
        path: Path,
        scan: _Scan | None,
        ctopics: dict[int, str],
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
            _register_msgdef(self._store, message.msgtype, self.topics[message.topic].msgdef)
        return self._store.deserialize_cdr(message.data, message.msgtype)


# ---------------------------------------------------------------------------- recovery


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

    Raises:
        BagNotFoundError, BagEmptyError, NotAnMcapError: As the reader.
        BagExistsError: A ``.truncated`` backup exists already (recovered before?).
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
    scan = _scan(src)
    compression: Compression = "none"
    if scan.chunks and scan.chunks[0].compression in ("lz4", "zstd"):
        compression = scan.chunks[0].compression  # type: ignore[assignment]
    tmp = src.with_name(src.name + ".recovering")
    topics: dict[str, TopicInfo] = {}
    counts: dict[str, int] = {}
    start_ns, end_ns = 2**63 - 1, 0
    with tmp.open("xb") as stream:
        writer = Writer(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=_COMPRESSION_TYPES[compression])
        writer.start(profile="ros2", library=f"asoc_ugv-{_software_version()} (recovered)")
        for meta in scan.metadata:
            if meta.name != "rosbag2":
                writer.add_metadata(meta.name, dict(meta.metadata))
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in scan.schemas.items()}
        channel_ids: dict[int, int] = {}
        for cid, ch in scan.channels.items():
            if ch.schema_id not in schema_ids:
                continue
            channel_ids[cid] = writer.register_channel(ch.topic, ch.message_encoding, schema_ids[ch.schema_id], dict(ch.metadata))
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
        for m in scan.messages:
            if m.channel_id not in channel_ids:
                continue
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
            counts[scan.channels[m.channel_id].topic] += 1
            start_ns, end_ns = min(start_ns, m.log_time), max(end_ns, m.log_time)
        total = sum(counts.values())
        meta_dict = _metadata_dict(
            mcap_name=src.name,
            topics=[_with_count(t, counts[n]) for n, t in topics.items()],
            start_ns=start_ns,
            end_ns=end_ns,
            message_count=total,
            custom_data={
                **custom,
                _STATE_KEY: "recovered",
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
    _write_metadata_yaml(src.parent if src.parent != src else bag, meta_dict)
    return RecoveryReport(bag, True, total, counts, dropped, backup, reason)


def _counts(reader: BagReader) -> dict[str, int]:
    return {n: t.message_count for n, t in reader.topics.items()}


# ---------------------------------------------------------------------------- numpy views


def yaw_from_quaternion(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Yaw [rad] in (-pi, pi] of quaternions (rotation about z of the ZYX convention)."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _need(reader: BagReader, topic: str, msgtype: str) -> list[BagMessage]:
    reader.topic(topic, msgtype)
    return list(reader.messages([topic]))


@dataclass(frozen=True)
class OdometryArrays:
    """A nav_msgs/Odometry topic as arrays (T samples, in log-time order)."""

    log_time_ns: np.ndarray  # (T,) int64, receive time [ns]
    stamp_ns: np.ndarray  # (T,) int64, header stamp [ns]
    pose: np.ndarray  # (T, 3) x [m], y [m], yaw [rad] (unwrapped along the series)
    twist: np.ndarray  # (T, 3) vx [m/s], vy [m/s], wz [rad/s] in child_frame_id (REP 105: body)
    frame_id: str
    child_frame_id: str

    def velocity_inertial(self) -> np.ndarray:
        """(T, 3) velocity in frame_id: body twist rotated by yaw [m/s, m/s, rad/s]."""
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        vx, vy = self.twist[:, 0], self.twist[:, 1]
        return np.column_stack([c * vx - s * vy, s * vx + c * vy, self.twist[:, 2]])


def read_odometry(reader: BagReader, topic: str = "/odom") -> OdometryArrays:
    """Read a nav_msgs/Odometry topic; raises :class:`BagTopicError` if absent or empty."""
    msgs = _need(reader, topic, "nav_msgs/msg/Odometry")
    n = len(msgs)
    log = np.empty(n, np.int64)
    stamp = np.empty(n, np.int64)
    raw = np.empty((n, 10))
    frame = child = ""
    for i, m in enumerate(msgs):
        o = reader.decode(m)
        p, q, v, w = o.pose.pose.position, o.pose.pose.orientation, o.twist.twist.linear, o.twist.twist.angular
        log[i], stamp[i] = m.log_time_ns, _stamp_ns(o.header)
        raw[i] = (p.x, p.y, q.x, q.y, q.z, q.w, v.x, v.y, w.z, 0.0)
        frame, child = o.header.frame_id, o.child_frame_id
    yaw = np.unwrap(yaw_from_quaternion(raw[:, 2], raw[:, 3], raw[:, 4], raw[:, 5])) if n else np.empty(0)
    pose = np.column_stack([raw[:, 0], raw[:, 1], yaw]) if n else np.empty((0, 3))
    return OdometryArrays(log, stamp, pose, raw[:, 6:9].copy(), frame, child)


@dataclass(frozen=True)
class JointStateArrays:
    """A sensor_msgs/JointState topic as arrays; columns follow ``names`` (matched by name)."""

    log_time_ns: np.ndarray  # (T,) int64 [ns]
    stamp_ns: np.ndarray  # (T,) int64 [ns]
    names: tuple[str, ...]  # joint names of the first message, in its order
    position: np.ndarray  # (T, J) [rad]; NaN where a message lacks the joint or the field
    velocity: np.ndarray  # (T, J) [rad/s]
    effort: np.ndarray  # (T, J) [N m]

    def column(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            msg = f"joint {name!r} is not in the joint states (joints: {', '.join(self.names)})"
            raise BagTopicError(msg) from None


def read_joint_states(reader: BagReader, topic: str = "/joint_states") -> JointStateArrays:
    """Read a sensor_msgs/JointState topic (joints matched by name, as consumers must)."""
    msgs = _need(reader, topic, "sensor_msgs/msg/JointState")
    decoded = [reader.decode(m) for m in msgs]
    names: tuple[str, ...] = tuple(decoded[0].name) if decoded else ()
    index = {nm: j for j, nm in enumerate(names)}
    n, nj = len(msgs), len(names)
    out = {k: np.full((n, nj), np.nan) for k in ("position", "velocity", "effort")}
    for i, js in enumerate(decoded):
        cols = [index.get(nm, -1) for nm in js.name]
        for key in out:
            values = np.asarray(getattr(js, key), dtype=float)
            if len(values) != len(cols):
                continue  # ROS allows empty fields; a mismatch leaves NaN
            for c, v in zip(cols, values, strict=True):
                if c >= 0:
                    out[key][i, c] = v
    log = np.array([m.log_time_ns for m in msgs], np.int64)
    stamp = np.array([_stamp_ns(js.header) for js in decoded], np.int64)
    return JointStateArrays(log, stamp, names, out["position"], out["velocity"], out["effort"])


def read_float64_arrays(reader: BagReader, topic: str = "/wheel_torque_controller/commands") -> tuple[np.ndarray, np.ndarray]:
    """Read a std_msgs/Float64MultiArray topic: log times (T,) [ns] and data (T, K).

    Raises:
        BagTopicError: Topic absent, or messages of different lengths.
    """
    msgs = _need(reader, topic, "std_msgs/msg/Float64MultiArray")
    rows = [np.asarray(reader.decode(m).data, dtype=float) for m in msgs]
    sizes = {len(r) for r in rows}
    if len(sizes) > 1:
        msg = f"{reader.path}: {topic} has messages of different lengths {sorted(sizes)}"
        raise BagTopicError(msg)
    k = sizes.pop() if sizes else 0
    data = np.vstack(rows) if rows else np.empty((0, k))
    return np.array([m.log_time_ns for m in msgs], np.int64), data


@dataclass(frozen=True)
class StampedVectorArrays:
    """A geometry_msgs/Vector3Stamped topic as arrays."""

    log_time_ns: np.ndarray  # (T,) int64 [ns]
    stamp_ns: np.ndarray  # (T,) int64 [ns]
    vector: np.ndarray  # (T, 3) x, y, z (units as the topic defines)


def read_vector3_stamped(reader: BagReader, topic: str = "/controller/tracking_error") -> StampedVectorArrays:
    """Read a geometry_msgs/Vector3Stamped topic."""
    msgs = _need(reader, topic, "geometry_msgs/msg/Vector3Stamped")
    decoded = [reader.decode(m) for m in msgs]
    vec = np.array([(d.vector.x, d.vector.y, d.vector.z) for d in decoded], float).reshape(-1, 3)
    return StampedVectorArrays(
        np.array([m.log_time_ns for m in msgs], np.int64),
        np.array([_stamp_ns(d.header) for d in decoded], np.int64),
        vec,
    )


def read_times(reader: BagReader, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Log (receive) and publish (send) times (T,) [ns] of a topic's messages, in log-time order."""
    reader.topic(topic)
    msgs = list(reader.messages([topic]))
    return np.array([m.log_time_ns for m in msgs], np.int64), np.array([m.publish_time_ns for m in msgs], np.int64)


def read_strings(reader: BagReader, topic: str = "/controller/status") -> tuple[np.ndarray, list[str]]:
    """Read a std_msgs/String topic: log times (T,) [ns] and the strings."""
    msgs = _need(reader, topic, "std_msgs/msg/String")
    return np.array([m.log_time_ns for m in msgs], np.int64), [reader.decode(m).data for m in msgs]


# ---------------------------------------------------------------------------- serializers


def _header(stamp_ns: int, frame_id: str) -> Any:
    t = typestore().types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id)


def odometry_cdr(
    stamp_ns: int,
    pose: Sequence[float],
    twist: Sequence[float],
    *,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> bytes:
    """CDR of a nav_msgs/Odometry: pose (x [m], y [m], yaw [rad]), body twist (vx, vy [m/s], wz [rad/s])."""
    t = typestore().types
    x, y, yaw = (float(v) for v in pose)
    vx, vy, wz = (float(v) for v in twist)
    vec3, zero36 = t["geometry_msgs/msg/Vector3"], np.zeros(36)
    msg = t["nav_msgs/msg/Odometry"](
        header=_header(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
            ),
            covariance=zero36,
        ),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=vec3(x=vx, y=vy, z=0.0), angular=vec3(x=0.0, y=0.0, z=wz)),
            covariance=zero36.copy(),
        ),
    )
    return bytes(typestore().serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def joint_state_cdr(
    stamp_ns: int,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> bytes:
    """CDR of a sensor_msgs/JointState ([rad], [rad/s], [N m]; empty fields allowed)."""
    t = typestore().types
    msg = t["sensor_msgs/msg/JointState"](
        header=_header(stamp_ns, ""),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )
    return bytes(typestore().serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def float64_array_cdr(data: Sequence[float]) -> bytes:
    """CDR of a std_msgs/Float64MultiArray with an empty layout."""
    t = typestore().types
    layout = t["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    msg = t["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.asarray(data, dtype=np.float64))
    return bytes(typestore().serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


def vector3_stamped_cdr(stamp_ns: int, vector: Sequence[float], *, frame_id: str = "odom") -> bytes:
    """CDR of a geometry_msgs/Vector3Stamped."""
    t = typestore().types
    x, y, z = (float(v) for v in vector)
    msg = t["geometry_msgs/msg/Vector3Stamped"](
        header=_header(stamp_ns, frame_id),
        vector=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
    )
    return bytes(typestore().serialize_cdr(msg, "geometry_msgs/msg/Vector3Stamped"))


def string_cdr(text: str) -> bytes:
    """CDR of a std_msgs/String."""
    return bytes(typestore().serialize_cdr(typestore().types["std_msgs/msg/String"](data=text), "std_msgs/msg/String"))

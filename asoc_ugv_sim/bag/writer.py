"""Write a new rosbag2 bag with MCAP storage: :class:`BagWriter`.

The bag directory gets one ``<name>_0.mcap`` file (MCAP profile ``ros2``, one ``ros2msg``
schema per type, ``cdr`` channels with the metadata rosbag2 writes) and a metadata.yaml
from the start, so that the directory is a bag even after a crash. :meth:`BagWriter.flush`
hands the chunk in progress to the operating system and rewrites metadata.yaml with the
counts so far; at close the summary, the footer, a ``rosbag2`` metadata record and the final
metadata.yaml follow.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

import yaml
from mcap.writer import Writer
from rosbags.interfaces import Qos
from rosbags.typesys.store import Typestore

from .errors import BagError, BagExistsError, BagTopicError, BagWriteError
from .metadata import (
    METADATA_NAME,
    STATE_KEY,
    TopicInfo,
    message_definition,
    metadata_dict,
    qos_yaml,
    software_version,
    typestore,
    with_count,
    write_metadata_yaml,
)
from .storage_mcap import COMPRESSION_TYPES, COMPRESSIONS, DEFAULT_CHUNK_SIZE, Compression

__all__ = ["BagWriter"]


def _write_error(path: Path, exc: OSError) -> BagWriteError:
    """Make the error naming the bag and the cause (disk full, ...) of a failed write."""
    what = {errno.ENOSPC: "disk full", errno.EFBIG: "file too large", errno.EDQUOT: "disk quota exceeded"}.get(
        exc.errno or 0, exc.strerror or str(exc)
    )
    return BagWriteError(
        f"{path}: cannot write the bag ({what}); what was written before stays readable "
        f"(recorder --recover {path})"
    )


class BagWriter:
    """Write a new rosbag2 bag with MCAP storage; a context manager that refuses to overwrite.

    Parameters
    ----------
    path
        Bag directory to create; it must not exist (its parent may not exist yet).
    compression
        Chunk compression, one of :data:`~asoc_ugv_sim.bag.storage_mcap.COMPRESSIONS`.
    chunk_size
        Uncompressed size [bytes] at which a chunk is written out.
    custom_data
        String key/values stored in metadata.yaml ``custom_data`` and in the MCAP metadata
        record :data:`~asoc_ugv_sim.bag.metadata.METADATA_NAME`; ``asoc_ugv.version`` is added.
    store
        Typestore for message definitions (default: ROS 2 Jazzy).

    Raises
    ------
    BagExistsError
        ``path`` exists (on entering).
    ValueError
        Unknown compression, chunk_size < 1, or a non-string custom_data value.

    Examples
    --------
    ::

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
        if compression not in COMPRESSION_TYPES:
            msg = f"compression must be one of {COMPRESSIONS}, not {compression!r}"
            raise ValueError(msg)
        if chunk_size < 1:
            msg = f"chunk_size must be >= 1 byte, not {chunk_size}"
            raise ValueError(msg)
        data = {"asoc_ugv.version": software_version(), **(custom_data or {})}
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
                compression=COMPRESSION_TYPES[self.compression],
                enable_data_crcs=True,  # the data section's CRC, checked by the readers
            )
            self._writer.start(profile="ros2", library=f"asoc_ugv-{self.custom_data['asoc_ugv.version']}")
            self._writer.add_metadata(METADATA_NAME, dict(self.custom_data))
            # A metadata.yaml from the start (rewritten at every flush) makes the directory a bag
            # even after a crash; its state key says that the counts in it are not final.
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
            with contextlib.suppress(OSError):
                stream.close()
            raise _write_error(self.path, exc) from None
        stream.close()
        self._writer = self._stream = None
        write_metadata_yaml(self.path, meta)

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        # Close on errors too: what was written is a valid bag (the error propagates).
        self.close()

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing."""
        return self._writer is not None

    # -- topics and messages

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics added so far, with their message counts."""
        return {name: with_count(info, self._counts[name]) for name, info in self._topics.items()}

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

        Parameters
        ----------
        topic
            Topic name.
        msgtype
            Type, ``pkg/msg/Name``.
        qos
            Offered QoS profiles of the topic's publishers.
        msgdef
            ``ros2msg`` definition with dependencies (default: from the typestore).
        type_hash
            RIHS01 hash (default: from the typestore; given by the ROS graph).

        Raises
        ------
        BagError
            Writer not open, or topic added already.
        UnknownMessageTypeError
            No msgdef given and the type is not in the typestore.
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
            {"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": type_hash},
        )
        self._topics[topic] = TopicInfo(topic, msgtype, 0, qos, msgdef, type_hash)
        self._counts[topic] = 0

    def write(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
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
        (not of the machine: there is no fsync here, which would stall the recorder), and
        metadata.yaml (state ``recording``) holds the counts and duration of what is on disk,
        so that a killed writer's bag says what it holds before it is recovered.
        """
        writer = self._require_open()
        try:
            writer.flush()
            self._write_yaml(state="recording")
        except OSError as exc:
            raise _write_error(self.path, exc) from None

    # -- internals

    def _require_open(self) -> Writer:
        if self._writer is None:
            msg = f"{self.path}: writer is not open"
            raise BagError(msg)
        return self._writer

    def _metadata(self, state: str) -> dict[str, Any]:
        return metadata_dict(
            mcap_name=self.mcap_path.name,
            topics=list(self.topics.values()),
            start_ns=self.start_ns,
            end_ns=self.end_ns,
            message_count=self.message_count,
            custom_data={**self.custom_data, STATE_KEY: state},
        )

    def _write_yaml(self, state: str) -> None:
        write_metadata_yaml(self.path, self._metadata(state))


"""What a bag says about itself: message types, QoS, topics and metadata.yaml.

* The rosbags typestore of ROS 2 Jazzy gives every type's ``ros2msg`` definition (with
  its dependencies) and RIHS01 hash, the schema text rosbag2 stores; types a bag brings
  along are added to it from the bag's schemas.
* QoS profiles are rosbags ``Qos`` objects, stored as the YAML rosbag2 writes.
* metadata.yaml is rosbag2's version 9 layout with ``storage_identifier: mcap``; it is
  written atomically, and its ``custom_data`` carries the run's parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import NotAnMcapError, UnknownMessageTypeError

__all__ = [
    "METADATA_NAME",
    "STATE_KEY",
    "TopicInfo",
    "make_qos",
    "message_definition",
    "metadata_dict",
    "qos_yaml",
    "read_metadata_yaml",
    "register_msgdef",
    "software_version",
    "typestore",
    "with_count",
    "write_metadata_yaml",
]

#: Name of the MCAP metadata record with the run's parameters.
METADATA_NAME = "asoc_ugv"
#: Key of ``custom_data`` whose value is ``recording``, ``complete`` or ``recovered``.
STATE_KEY = "asoc_ugv.state"
_ROSBAG2_VERSION = 9
_ROS_DISTRO = "jazzy"
#: Line between the sections of a ``ros2msg`` definition with dependencies.
_SEPARATOR = "=" * 80


@cache
def typestore() -> Typestore:
    """Return the rosbags typestore of ROS 2 Jazzy (shared; types found in bags are added to it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def software_version() -> str:
    """Version of the installed ``asoc_ugv`` package, ``unknown`` when run from a source tree."""
    try:
        from importlib.metadata import version  # noqa: PLC0415 (only the writers need it)

        return version("asoc_ugv")
    except Exception:  # noqa: BLE001  (not installed: running from a source tree)
        return "unknown"


# ---------------------------------------------------------------------------- QoS


def make_qos(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    depth: int = 10,
    history: str = "keep_last",
) -> Qos:
    """Make a rosbags ``Qos`` with the given policies (names as in metadata.yaml) and default timing."""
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


def qos_yaml(qos: Sequence[Qos]) -> str:
    """QoS profiles as the YAML string rosbag2 stores in a channel's metadata."""
    if not qos:
        return ""
    return yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False, sort_keys=False).strip()


# ---------------------------------------------------------------------------- message types


def _long_type(name: str) -> str:
    """``pkg/Name`` -> ``pkg/msg/Name``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name  # noqa: PLR2004 (pkg and name)


def message_definition(msgtype: str, store: Typestore | None = None) -> tuple[str, str]:
    """Full ``ros2msg`` definition (with dependencies) and RIHS01 hash of a type.

    Parameters
    ----------
    msgtype
        Type, ``pkg/msg/Name``.
    store
        Typestore to look in (default: :func:`typestore`).

    Returns
    -------
    tuple[str, str]
        The definition text and the ``RIHS01_...`` hash.

    Raises
    ------
    UnknownMessageTypeError
        The type is not in the typestore.
    """
    store = store or typestore()
    if msgtype not in store.fielddefs:
        msg = f"message type {msgtype!r} is not known to the rosbags typestore (ROS 2 Jazzy)"
        raise UnknownMessageTypeError(msg)
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    return msgdef, store.hash_rihs01(msgtype)


def register_msgdef(store: Typestore, msgtype: str, msgdef: str) -> None:
    """Add a type (and its dependencies) from a bag's ``ros2msg`` schema to a typestore.

    Raises
    ------
    UnknownMessageTypeError
        The schema cannot be parsed or registered.
    """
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


# ---------------------------------------------------------------------------- topics and metadata.yaml


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str  # e.g. nav_msgs/msg/Odometry
    message_count: int
    qos: tuple[Qos, ...]  # offered QoS profiles of the publishers seen when recording
    msgdef: str  # ros2msg text with dependencies
    type_hash: str  # RIHS01_...


def with_count(info: TopicInfo, count: int) -> TopicInfo:
    """Return the topic with another message count."""
    return TopicInfo(info.name, info.msgtype, count, info.qos, info.msgdef, info.type_hash)


def metadata_dict(
    *,
    mcap_name: str,
    topics: Sequence[TopicInfo],
    start_ns: int,
    end_ns: int,
    message_count: int,
    custom_data: Mapping[str, str],
) -> dict[str, Any]:
    """Build the content of metadata.yaml (rosbag2 version 9) of a bag with one MCAP file.

    Parameters
    ----------
    mcap_name
        Name of the storage file, relative to the bag directory.
    topics
        The topics, with their message counts.
    start_ns, end_ns
        Receive times of the first and the last message [ns]; ignored without messages.
    message_count
        Number of messages in the bag.
    custom_data
        String key/values of ``custom_data``.
    """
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


def write_metadata_yaml(bag_dir: Path, data: Mapping[str, Any]) -> None:
    """Write metadata.yaml atomically (a reader sees the old or the new file, never half)."""
    tmp = bag_dir / "metadata.yaml.tmp"
    # libyaml's dumper where present: the writer rewrites this file at every flush (~1 ms, not ~10 ms).
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    tmp.write_text(yaml.dump(data, Dumper=dumper, default_flow_style=False, sort_keys=False), encoding="utf-8")
    tmp.replace(bag_dir / "metadata.yaml")


def read_metadata_yaml(bag_dir: Path) -> dict[str, Any]:
    """Read the ``rosbag2_bagfile_information`` of a bag directory's metadata.yaml.

    Raises
    ------
    NotAnMcapError
        The file cannot be read, is not rosbag2 metadata, or the storage is not MCAP.
    """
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

"""A hand-written decoder of serialized (CDR) ``nav_msgs/Path`` messages, straight into arrays.

The controller takes ``/path`` raw: rclpy's conversion of every pose into Python
objects stalls a node for seconds on a path of 10^5 poses, while this decoder reads
the poses with one numpy structured view when they sit at a fixed stride.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .conversions import PathConversionError, path_to_poses, poses_from_arrays

__all__ = ["DecodedPath", "PathConversionError", "decode_path"]

_ENCAPSULATION = 4  # [bytes] CDR header before the payload; its second byte is 1 for little endian
_MIN_POSE_BYTES = 64  # [bytes] a lower bound of a serialized PoseStamped (stamp 8, frame id >= 5, 7 doubles 56)


@dataclass(frozen=True)
class DecodedPath:
    """A ``nav_msgs/Path`` as arrays: frame ids, poses (N, 3) and relative stamps (N,) [s]."""

    frame_id: str
    pose_frame_ids: tuple[str, ...]  # one per pose, or a single entry shared by every pose
    poses: np.ndarray
    stamps: np.ndarray

    def first_pose_frame_not_in(self, allowed: Sequence[str]) -> tuple[int, str] | None:
        """(index, frame id) of the first pose whose frame is not allowed, or None."""
        for i, frame in enumerate(self.pose_frame_ids):
            if frame not in allowed:
                return i, frame
        return None


def _cdr_string(buf: bytes, pos: int) -> tuple[str, int]:
    """Read the CDR string at ``pos`` (relative to the payload, aligned to 4): (text, end position)."""
    pos += -pos % 4
    (length,) = struct.unpack_from("<I", buf, 4 + pos)
    raw = buf[4 + pos + 4 : 4 + pos + 4 + length]
    return raw[:-1].decode("utf-8", errors="replace"), pos + 4 + length


def decode_path(data: bytes, path_cls: Any = None) -> DecodedPath:
    """Decode a serialized (CDR) ``nav_msgs/Path`` straight into arrays.

    A subscriber that takes ``/path`` raw avoids rclpy's conversion of every pose
    into Python objects, which stalls a node for seconds on a path of 10^5 poses.
    When every pose's frame id has the same length (the usual case), the poses
    sit at a fixed stride and are read with one numpy structured view; otherwise
    (or for big-endian data) it falls back to ``rclpy.serialization`` and
    :func:`path_to_poses`.

    Raises
    ------
    PathConversionError
        As :func:`path_to_poses`, or for a message that does not parse (also what the
        middleware's deserializer refuses, and a pose count that the bytes cannot hold).
    """
    try:
        if len(data) >= _ENCAPSULATION and data[1] == 1:  # CDR little endian
            decoded = _decode_path_strided(data)
            if decoded is not None:
                return decoded
        from rclpy.serialization import deserialize_message  # noqa: PLC0415 (lazy: the strided decoder needs no rclpy)

        if path_cls is None:
            from nav_msgs.msg import Path as path_cls  # noqa: PLC0415, N813 (lazy, and the name of the parameter it stands in for)
        msg = deserialize_message(data, path_cls)
    except PathConversionError:
        raise
    # RuntimeError: rclpy's RMWError of a message the middleware cannot deserialize; MemoryError:
    # a pose count beyond the buffer that the fallback still tries to allocate
    except (struct.error, ValueError, IndexError, RuntimeError, MemoryError) as exc:
        raise PathConversionError(f"path message does not decode: {type(exc).__name__}: {exc}") from None
    poses, stamps = path_to_poses(msg)
    return DecodedPath(msg.header.frame_id, tuple(ps.header.frame_id for ps in msg.poses), poses, stamps)


def _decode_path_strided(buf: bytes) -> DecodedPath | None:
    pos = 8  # header.stamp (sec, nanosec)
    frame_id, pos = _cdr_string(buf, pos)
    pos += -pos % 4
    (n,) = struct.unpack_from("<I", buf, 4 + pos)
    pos += 4
    if n * _MIN_POSE_BYTES > len(buf) - 4 - pos:  # before allocating n poses: a corrupt count
        raise PathConversionError(f"path message does not decode: {n} poses do not fit in {len(buf)} bytes")
    xy = np.empty((n, 2))
    quat = np.empty((n, 4))
    stamps_ns = np.empty(n, dtype=np.int64)
    if n == 0:
        return DecodedPath(frame_id, (), *poses_from_arrays(xy, quat, stamps_ns))

    def one(i: int, at: int) -> tuple[str, int]:
        at += -at % 4
        sec, nsec = struct.unpack_from("<iI", buf, 4 + at)
        frame, at = _cdr_string(buf, at + 8)
        at += -at % 8
        values = struct.unpack_from("<7d", buf, 4 + at)
        xy[i] = values[0:2]
        quat[i] = values[3:7]
        stamps_ns[i] = sec * 1_000_000_000 + nsec
        return frame, at + 56

    first_frame, pos = one(0, pos)
    if n > 1:
        # Records 1.. start 8-aligned; with equal frame-id lengths they have a fixed size.
        (length,) = struct.unpack_from("<I", buf, 4 + pos + 8)
        head = 12 + length
        pad = -head % 8
        size = head + pad + 56
        if 4 + pos + (n - 1) * size > len(buf):
            return None
        dtype = np.dtype(
            {
                "names": ["sec", "nsec", "len", "frame", "pose"],
                "formats": ["<i4", "<u4", "<u4", f"S{length}", ("<f8", (7,))],
                "offsets": [0, 4, 8, 12, head + pad],
                "itemsize": size,
            }
        )
        rec = np.frombuffer(buf, dtype=dtype, count=n - 1, offset=4 + pos)
        if not (rec["len"] == length).all():
            return None
        frames = np.unique(rec["frame"])
        if frames.size != 1:
            return None
        xy[1:] = rec["pose"][:, 0:2]
        quat[1:] = rec["pose"][:, 3:7]
        stamps_ns[1:] = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nsec"]
        other = frames[0].decode("utf-8", errors="replace")
        frame_ids = (first_frame,) + (other,) * (n - 1) if other != first_frame else (first_frame,)
    else:
        frame_ids = (first_frame,)
    return DecodedPath(frame_id, frame_ids, *poses_from_arrays(xy, quat, stamps_ns))

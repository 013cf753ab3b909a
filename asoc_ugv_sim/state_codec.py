"""Hand-written decoders of serialized (CDR) ``nav_msgs/Odometry``, ``sensor_msgs/JointState``, ``Float64MultiArray``.

The controller takes ``/odom`` and ``/joint_states`` raw, the simulator its torque
commands: rclpy's conversion of one Odometry into Python objects (two 36-element
covariances among them) costs about 50 us, a JointState of 12 joints about 17 us, on
every control period; these decoders read the fields needed in 3-6 us
(docs/benchmarks.md, "Lock-step with margin"). Little-endian CDR (what every ROS 2 middleware on x86 and ARM
writes) is read directly; anything else (big endian, another encapsulation) goes
through ``rclpy.serialization`` and gives the same samples.
"""

from __future__ import annotations

import itertools
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["JointSample", "JointStateDecoder", "OdometrySample", "StateDecodeError", "decode_float64_array",
           "decode_joint_state", "decode_odometry"]

_ENCAPSULATION = 4  # [bytes] CDR header before the payload; its second byte is 1 for little endian
_STAMP = struct.Struct("<iI")
_U4 = struct.Struct("<I")
_POSE_TWIST = struct.Struct("<7d288x6d")  # pose (position, orientation), its covariance skipped, twist
_COVARIANCE = 36 * 8  # [bytes] one 6x6 covariance


class StateDecodeError(ValueError):
    """A serialized state message that does not decode (truncated, or not of its type)."""


@dataclass(frozen=True, slots=True)
class OdometrySample:
    """The fields of one ``nav_msgs/Odometry`` the controller reads (covariances left out)."""

    stamp_ns: int  # [ns] header.stamp
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]  # [m] pose.pose.position
    orientation: tuple[float, float, float, float]  # pose.pose.orientation x, y, z, w
    linear: tuple[float, float, float]  # [m/s] twist.twist.linear (in child_frame_id)
    angular: tuple[float, float, float]  # [rad/s] twist.twist.angular


@dataclass(frozen=True, slots=True)
class JointSample:
    """One ``sensor_msgs/JointState``: stamp, the names (as their serialized bytes) and the arrays."""

    stamp_ns: int  # [ns] header.stamp
    frame_id: str
    names_key: bytes  # the serialized name list: equal keys, equal names (a cheap test of "unchanged")
    position: np.ndarray  # (len(position),) [rad] (read-only)
    velocity: np.ndarray  # (len(velocity),) [rad/s] (read-only)
    effort: np.ndarray  # (len(effort),) [N m] (read-only)

    def names(self) -> tuple[str, ...]:
        """The joint names, decoded from :attr:`names_key`."""
        return _names_from_key(self.names_key)


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    """The CDR string at payload offset ``pos`` (aligned to 4 here): (text, end offset)."""
    pos += -pos % 4
    (length,) = _U4.unpack_from(buf, _ENCAPSULATION + pos)
    start = _ENCAPSULATION + pos + 4
    if length == 0 or start + length > len(buf):
        raise StateDecodeError(f"string of {length} bytes at offset {pos} does not fit a message of {len(buf)} bytes")
    return buf[start : start + length - 1].decode("utf-8", errors="replace"), pos + 4 + length


def _header(buf: bytes) -> tuple[int, str, int]:
    """std_msgs/Header at the start of the payload: (stamp [ns], frame id, end offset)."""
    sec, nanosec = _STAMP.unpack_from(buf, _ENCAPSULATION)
    frame, pos = _string(buf, 8)
    return sec * 1_000_000_000 + nanosec, frame, pos


def _little_endian(data: bytes) -> bool:
    return len(data) >= _ENCAPSULATION and data[0] == 0 and data[1] == 1


def decode_odometry(data: bytes, odometry_cls: Any = None) -> OdometrySample:
    """Decode a serialized ``nav_msgs/Odometry`` (CDR) into an :class:`OdometrySample`.

    ``odometry_cls``: the message class for the fallback (default ``nav_msgs.msg.Odometry``).

    Raises
    ------
    StateDecodeError
        For bytes that do not hold an Odometry (truncated, wrong type).
    """
    try:
        if not _little_endian(data):
            return _odometry_from_message(_deserialize(data, odometry_cls, "nav_msgs.msg", "Odometry"))
        stamp_ns, frame, pos = _header(data)
        child, pos = _string(data, pos)
        pos += -pos % 8
        v = _POSE_TWIST.unpack_from(data, _ENCAPSULATION + pos)
        if _ENCAPSULATION + pos + _POSE_TWIST.size + _COVARIANCE > len(data):
            raise StateDecodeError(f"odometry of {len(data)} bytes ends inside its twist covariance")
    except struct.error as exc:
        raise StateDecodeError(f"odometry does not decode: {exc}") from None
    return OdometrySample(stamp_ns, frame, child, v[0:3], v[3:7], v[7:10], v[10:13])


def _array(data: bytes, pos: int) -> tuple[np.ndarray, int]:
    """The CDR float64 sequence at payload offset ``pos``: (read-only array, end offset)."""
    pos += -pos % 4
    (count,) = _U4.unpack_from(data, _ENCAPSULATION + pos)
    pos += 4
    if count:
        pos += -pos % 8
    end = pos + 8 * count
    if _ENCAPSULATION + end > len(data):
        raise StateDecodeError(f"a sequence of {count} doubles at offset {pos} does not fit a message of "
                               f"{len(data)} bytes")
    return np.frombuffer(data, dtype="<f8", count=count, offset=_ENCAPSULATION + pos), end


def decode_joint_state(data: bytes, joint_state_cls: Any = None, known_names: bytes = b"") -> JointSample:
    """Decode a serialized ``sensor_msgs/JointState`` (CDR) into a :class:`JointSample`.

    ``joint_state_cls``: the message class for the fallback (default ``sensor_msgs.msg.JointState``).
    ``known_names``: the :attr:`JointSample.names_key` of an earlier message; when the name
    list is the same bytes, it is not parsed again (a name list parses the same way whatever
    follows it, so equal bytes are the same names).

    Raises
    ------
    StateDecodeError
        For bytes that do not hold a JointState (truncated, wrong type).
    """
    try:
        if not _little_endian(data):
            return _joints_from_message(_deserialize(data, joint_state_cls, "sensor_msgs.msg", "JointState"))
        stamp_ns, frame, pos = _header(data)
        pos += -pos % 4
        start = pos
        if known_names and data.startswith(known_names, _ENCAPSULATION + start):
            return _joint_arrays(data, stamp_ns, frame, known_names, start + len(known_names))
        (count,) = _U4.unpack_from(data, _ENCAPSULATION + pos)
        if 5 * count > len(data):  # every name takes 5 bytes at least (length and NUL)
            raise StateDecodeError(f"{count} joint names do not fit a message of {len(data)} bytes")
        pos += 4
        for _ in range(count):
            pos += -pos % 4
            (length,) = _U4.unpack_from(data, _ENCAPSULATION + pos)
            pos += 4 + length
        if _ENCAPSULATION + pos > len(data):
            raise StateDecodeError(f"joint names run past the end of a message of {len(data)} bytes")
        return _joint_arrays(data, stamp_ns, frame, data[_ENCAPSULATION + start : _ENCAPSULATION + pos], pos)
    except struct.error as exc:
        raise StateDecodeError(f"joint states do not decode: {exc}") from None


def _joint_arrays(data: bytes, stamp_ns: int, frame: str, key: bytes, pos: int) -> JointSample:
    """The rest of a JointState after its names (payload offset ``pos``)."""
    position, pos = _array(data, pos)
    velocity, pos = _array(data, pos)
    effort, _ = _array(data, pos)
    return JointSample(stamp_ns, frame, key, position, velocity, effort)


class JointStateDecoder:
    """:func:`decode_joint_state` that remembers the layout of the last message (the controller's every period).

    A simulator sends the same frame, names and array sizes in every message; a message of
    the same length whose frame and names are the same bytes and whose three array counts
    are the same numbers has the same layout, and its arrays are read at the offsets found
    before (3-4 us less than :func:`decode_joint_state` each time). Anything else is decoded
    by :func:`decode_joint_state` and its layout remembered. The samples are the same either way.

    Parameters
    ----------
    joint_state_cls : type, optional
        The message class for the fallback of other encodings (as :func:`decode_joint_state`).
    """

    def __init__(self, joint_state_cls: Any = None) -> None:
        self._cls = joint_state_cls
        self._length = -1  # [bytes] of the message whose layout is remembered (-1: none)
        self._fixed = b""  # its bytes after the stamp up to the first array count: frame and names
        self._sample = JointSample(0, "", b"", *(np.zeros(0),) * 3)  # its sample (frame, names)
        self._counts_at = 0  # offset of the position count
        self._counts: struct.Struct | None = None  # the three counts, from _counts_at
        self._expected: tuple[int, int, int] = (0, 0, 0)
        self._start = 0  # offset of the first position value
        self._slices = (slice(0), slice(0), slice(0))  # of the three arrays in one view from _start

    def __call__(self, data: bytes) -> JointSample:
        """Decode one serialized JointState (CDR); raises :class:`StateDecodeError` as :func:`decode_joint_state`."""
        if (len(data) == self._length and data.startswith(self._fixed, _ENCAPSULATION + 8)
                and self._counts.unpack_from(data, self._counts_at) == self._expected):  # type: ignore[union-attr]
            sec, nanosec = _STAMP.unpack_from(data, _ENCAPSULATION)
            view = np.frombuffer(data, dtype="<f8", offset=self._start)
            s, p, v, e = self._sample, *self._slices
            return JointSample(sec * 1_000_000_000 + nanosec, s.frame_id, s.names_key, view[p], view[v], view[e])
        sample = decode_joint_state(data, self._cls, known_names=self._sample.names_key)
        self._learn(data, sample)
        return sample

    def _learn(self, data: bytes, sample: JointSample) -> None:
        """Remember the layout of ``data``, a message just decoded into ``sample`` (little-endian CDR only)."""
        self._length = -1
        if not _little_endian(data):
            return
        # payload offsets, as decode_joint_state walks them: frame, names, then three float64 sequences
        (frame_length,) = _U4.unpack_from(data, _ENCAPSULATION + 8)
        pos = 12 + frame_length
        pos += -pos % 4 + len(sample.names_key)
        counts, values = [], []
        for count in (sample.position.size, sample.velocity.size, sample.effort.size):
            pos += -pos % 4
            counts.append(pos)
            pos += 4
            if count:
                pos += -pos % 8
            values.append(pos)
            pos += 8 * count
        first = values[0]
        if not sample.position.size:  # (no fixed grid for the arrays: left to decode_joint_state)
            return
        self._counts_at = _ENCAPSULATION + counts[0]
        self._counts = struct.Struct("<I" + "".join(f"{b - a - 4}xI" for a, b in itertools.pairwise(counts)))
        self._expected = (sample.position.size, sample.velocity.size, sample.effort.size)
        self._fixed = data[_ENCAPSULATION + 8 : _ENCAPSULATION + counts[0]]
        self._start = _ENCAPSULATION + first
        self._slices = tuple(slice((v - first) // 8, (v - first) // 8 + n) if n else slice(0, 0)
                             for v, n in zip(values, self._expected, strict=True))  # type: ignore[assignment]
        self._sample = sample
        self._length = len(data)


def decode_float64_array(data: bytes, array_cls: Any = None) -> np.ndarray:
    """The ``data`` of a serialized ``std_msgs/Float64MultiArray`` (CDR), read-only; the layout is skipped.

    ``array_cls``: the message class for the fallback (default ``std_msgs.msg.Float64MultiArray``).

    Raises
    ------
    StateDecodeError
        For bytes that do not hold a Float64MultiArray.
    """
    try:
        if not _little_endian(data):
            msg = _deserialize(data, array_cls, "std_msgs.msg", "Float64MultiArray")
            out = np.array(msg.data, dtype=np.float64)
            out.flags.writeable = False
            return out
        (dims,) = _U4.unpack_from(data, _ENCAPSULATION)
        if 12 * dims > len(data):  # every dimension takes 12 bytes at least (label, size, stride)
            raise StateDecodeError(f"{dims} layout dimensions do not fit a message of {len(data)} bytes")
        pos = 4
        for _ in range(dims):
            _, pos = _string(data, pos)
            pos += -pos % 4 + 8  # size, stride
        pos += -pos % 4 + 4  # data_offset
        values, _ = _array(data, pos)
    except struct.error as exc:
        raise StateDecodeError(f"Float64MultiArray does not decode: {exc}") from None
    return values


def _names_from_key(key: bytes) -> tuple[str, ...]:
    """The names of a serialized name list (a :attr:`JointSample.names_key`, aligned at its start)."""
    (count,) = _U4.unpack_from(key, 0)
    names, pos = [], 4
    for _ in range(count):
        pos += -pos % 4
        (length,) = _U4.unpack_from(key, pos)
        names.append(key[pos + 4 : pos + 3 + length].decode("utf-8", errors="replace"))
        pos += 4 + length
    return tuple(names)


def _names_key(names: tuple[str, ...]) -> bytes:
    """The little-endian CDR bytes of a name list (as :func:`decode_joint_state` keys it)."""
    out = bytearray(_U4.pack(len(names)))
    for name in names:
        out += b"\x00" * (-len(out) % 4)
        raw = name.encode("utf-8") + b"\x00"
        out += _U4.pack(len(raw)) + raw
    return bytes(out)


def _deserialize(data: bytes, cls: Any, module: str, name: str) -> Any:
    """Deserialize with rclpy (the fallback for other encodings), its errors as StateDecodeError."""
    from rclpy.serialization import deserialize_message  # noqa: PLC0415 (lazy: the direct decoders need no rclpy)

    if cls is None:
        import importlib  # noqa: PLC0415 (lazy: the fallback only)

        cls = getattr(importlib.import_module(module), name)
    try:
        return deserialize_message(data, cls)
    # RuntimeError: rclpy's RMWError of bytes the middleware cannot deserialize
    except (RuntimeError, ValueError, MemoryError) as exc:
        raise StateDecodeError(f"{name} does not decode: {type(exc).__name__}: {exc}") from None


def _odometry_from_message(msg: Any) -> OdometrySample:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    stamp = msg.header.stamp
    return OdometrySample(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.header.frame_id, msg.child_frame_id,
                          (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z))


def _joints_from_message(msg: Any) -> JointSample:
    stamp = msg.header.stamp

    def arr(values: Any) -> np.ndarray:
        a = np.array(values, dtype=np.float64)
        a.flags.writeable = False
        return a

    return JointSample(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.header.frame_id,
                       _names_key(tuple(msg.name)), arr(msg.position), arr(msg.velocity), arr(msg.effort))

"""ROS-side helpers shared by the nodes: parameters, message conversions, the ``main`` boilerplate.

Parameters
    A node's parameters are the fields of a frozen dataclass; each field is made
    with :func:`param` (default, description, unit, range or choices).
    :func:`declare_config` declares every field on the node with a
    ``ParameterDescriptor`` (description with unit, ``FloatingPointRange`` /
    ``IntegerRange``, read-only: the nodes read their parameters once, at start-up),
    reads the values (from ``--ros-args -p`` / ``--params-file``), validates them
    and returns the dataclass. Any bad value raises :class:`ParameterError` whose
    message starts with the parameter's name. :func:`declare_vehicle_params` does
    the same for the ``vehicle.*`` block (no defaults: physical constants come from
    the params file) and returns a :class:`VehicleParams`. An integer where a
    floating-point number is expected (``rate: 200`` in YAML) is accepted.

Conversions
    yaw <-> quaternion, ``builtin_interfaces/Time`` <-> seconds, ``nav_msgs/Path``
    <-> pose arrays (N, 3) with their stamps.

Running
    :func:`run_node` is the body of every node's ``main``: ``--help`` without
    starting ROS, ``rclpy.init``, signals (SIGINT/SIGTERM end the spin while the
    context is still valid, so a node can publish a last message, e.g. zero
    torque), a start-up error printed with exit code 2.

This module imports rclpy and message packages; the model and the controllers do not.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import struct
import sys
import textwrap
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.parameter import Parameter

from .params import _ARRAYS, _SCALARS, ParameterError, VehicleParams, load_params_section

__all__ = [
    "ParamSpec",
    "ParameterError",
    "DecodedPath",
    "PathConversionError",
    "decode_path",
    "poses_from_arrays",
    "config_help",
    "declare_config",
    "declare_vehicle_params",
    "executor_kind",
    "freeze_startup_objects",
    "ns_to_stamp",
    "param",
    "path_to_poses",
    "poses_to_path",
    "quaternion_to_yaw",
    "run_node",
    "sec_to_stamp",
    "stamp_to_ns",
    "stamp_to_sec",
    "vehicle_help",
    "wants_help",
    "yaw_to_quaternion",
]

T = TypeVar("T")
_SPEC_KEY = "asoc_ugv_param"


class PathConversionError(ValueError):
    """A ``nav_msgs/Path`` that cannot be turned into poses; the message names the pose index."""


# -- parameter declarations ----------------------------------------------------------------------


@dataclass(frozen=True)
class ParamSpec:
    """How one parameter is declared and checked.

    ``lo``/``hi`` are inclusive bounds (declared as a ROS range); ``gt`` is a
    strict lower bound checked on top (ROS ranges are inclusive).
    """

    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    gt: float | None = None
    choices: tuple[str, ...] = ()

    def text(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}"

    def constraint(self) -> str:
        parts = []
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.lo is not None:
            parts.append(f">= {self.lo:g}")
        if self.hi is not None:
            parts.append(f"<= {self.hi:g}")
        return ", ".join(parts)


def param(
    default: Any,
    description: str,
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    gt: float | None = None,
    choices: Sequence[str] = (),
) -> Any:
    """A dataclass field that is also a ROS parameter (see :func:`declare_config`)."""
    spec = ParamSpec(description, unit, lo, hi, gt, tuple(choices))
    if isinstance(default, list):
        default = tuple(default)
    return field(default=default, metadata={_SPEC_KEY: spec})


def _field_kind(cls: type, name: str, default: Any) -> str:
    """'double', 'integer', 'bool', 'string' or 'double_array' from the field's annotation."""
    hints = typing.get_type_hints(cls)
    hint = hints[name]
    if hint is bool:
        return "bool"
    if hint is int:
        return "integer"
    if hint is float:
        return "double"
    if hint is str:
        return "string"
    origin = typing.get_origin(hint)
    if origin is tuple:
        return "double_array"
    msg = f"{cls.__name__}.{name}: unsupported parameter type {hint!r} (default {default!r})"
    raise TypeError(msg)


_ROS_TYPE = {
    "double": Parameter.Type.DOUBLE,
    "integer": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "string": Parameter.Type.STRING,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
}


def _descriptor(spec: ParamSpec, kind: str) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=spec.text(), read_only=True)
    desc.additional_constraints = spec.constraint()
    lo = spec.lo if spec.lo is not None else spec.gt  # a strict bound is declared inclusive, checked strictly
    if lo is not None and spec.hi is not None:
        if kind == "double":
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(spec.hi), step=0.0)]
        elif kind == "integer":
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(spec.hi), step=1)]
    return desc


def _declare_one(node: Any, name: str, kind: str, default: Any, spec: ParamSpec) -> Any:
    """Declare ``name`` and return its value (None if declared without default and not set)."""
    desc = _descriptor(spec, kind)
    initial = _ROS_TYPE[kind] if default is None else (list(default) if kind == "double_array" else default)
    try:
        node.declare_parameter(name, initial, desc)
    except (InvalidParameterTypeException, InvalidParameterValueException):
        # The given value has another type (an integer for a floating-point parameter is
        # fine) or is out of the declared range: declare it untyped and unbounded to read
        # it, and let _check_value accept it or say what is wrong with it.
        loose = _descriptor(spec, kind)
        loose.dynamic_typing = True
        loose.floating_point_range = []
        loose.integer_range = []
        node.declare_parameter(name, None, loose)
    try:
        return node.get_parameter(name).value
    except ParameterUninitializedException:
        return None


_KIND_TEXT = {
    "double": "a floating-point number",
    "integer": "an integer",
    "bool": "true or false",
    "string": "a string",
    "double_array": "a list of numbers",
}


def _check_value(name: str, kind: str, value: Any, spec: ParamSpec) -> Any:
    """Type and range check of one value; returns it converted (int -> float, list -> tuple)."""
    what = spec.text()
    if kind == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{name}: must be a floating-point number, got {value!r} ({what})")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{name}: must be finite, got {value!r} ({what})")
        _check_range(name, value, spec)
        return value
    if kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{name}: must be an integer, got {value!r} ({what})")
        _check_range(name, value, spec)
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{name}: must be true or false, got {value!r} ({what})")
        return value
    if kind == "string":
        if not isinstance(value, str):
            raise ParameterError(f"{name}: must be a string, got {value!r} ({what})")
        if spec.choices and value not in spec.choices:
            raise ParameterError(f"{name}: must be one of {', '.join(spec.choices)}, got {value!r} ({what})")
        return value
    # double_array
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
        raise ParameterError(f"{name}: must be a list of numbers, got {value!r} ({what})")
    items = []
    for j, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise ParameterError(f"{name}[{j}]: must be a finite number, got {item!r} ({what})")
        _check_range(f"{name}[{j}]", float(item), spec)
        items.append(float(item))
    return tuple(items)


def _check_range(name: str, value: float, spec: ParamSpec) -> None:
    if spec.gt is not None and not value > spec.gt:
        raise ParameterError(f"{name}: must be > {spec.gt:g}, got {value!r} ({spec.text()})")
    if spec.lo is not None and value < spec.lo:
        raise ParameterError(f"{name}: must be >= {spec.lo:g}, got {value!r} ({spec.text()})")
    if spec.hi is not None and value > spec.hi:
        raise ParameterError(f"{name}: must be <= {spec.hi:g}, got {value!r} ({spec.text()})")


def declare_config(node: Any, cls: type[T], prefix: str = "") -> T:
    """Declare the fields of the frozen dataclass ``cls`` as parameters of ``node`` and read them.

    Every field must come from :func:`param`. The dataclass's ``__post_init__``
    may check relations between fields and raise :class:`ParameterError`.

    Raises
    ------
    ParameterError
        A value of the wrong type, out of range, not among the choices, or
        rejected by ``__post_init__``; the message starts with the parameter name.
    """
    values: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        spec = f.metadata.get(_SPEC_KEY)
        if spec is None:
            msg = f"{cls.__name__}.{f.name}: not declared with param()"
            raise TypeError(msg)
        name = prefix + f.name
        kind = _field_kind(cls, f.name, f.default)
        value = _declare_one(node, name, kind, f.default, spec)
        values[f.name] = _check_value(name, kind, value, spec)
    return cls(**values)


def config_help(cls: type, prefix: str = "") -> str:
    """One line per parameter of ``cls``: name, default, description, constraint (for ``--help``)."""
    lines = []
    for f in fields(cls):
        spec: ParamSpec = f.metadata[_SPEC_KEY]
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        rule = spec.constraint()
        tail = f"; {rule}" if rule else ""
        lines.append(f"  {prefix}{f.name} (default {default!r}): {spec.text()}{tail}")
    return "\n".join(lines)


_VEHICLE_TEXT = {
    "chassis_mass": "mass of the body without casters",
    "chassis_inertia": "body inertia about the vertical axis through its c.o.m.",
    "caster_mass": "mass of one ASOC with its wheels",
    "caster_inertia": "inertia of one ASOC about the vertical axis through its c.o.m.",
    "caster_com_offset": "caster c.o.m. ahead of the wheel axle, towards the swivel axis",
    "wheel_split": "distance between the two wheels of a caster",
    "caster_offset": "swivel axis to wheel axle",
    "wheel_radius": "wheel radius",
    "wheel_inertia": "inertia of one wheel about its axle",
    "gear_ratio": "wheel torque per motor torque",
    "caster_mount_radius": "distance of each swivel axis from the body origin, one per caster",
    "caster_mount_angle": "body-frame angle of each swivel axis, one per caster",
}


def _vehicle_spec(name: str) -> tuple[str, ParamSpec, Any]:
    text = _VEHICLE_TEXT.get(name, name.replace("_", " "))
    if name in _SCALARS:
        sym, unit, rule = _SCALARS[name]
        gt = 0.0 if rule == "gt0" else None
        lo = 0.0 if rule == "ge0" else None
        return "double", ParamSpec(f"{text} ({sym})", unit, lo=lo, gt=gt), None
    sym, unit = _ARRAYS[name]
    default = next(f.default for f in fields(VehicleParams) if f.name == name)
    return "double_array", ParamSpec(f"{text} ({sym})", unit), default


def declare_vehicle_params(node: Any, prefix: str = "vehicle.") -> VehicleParams:
    """Declare ``vehicle.*`` on ``node`` and build the :class:`VehicleParams` they describe.

    The scalar constants have no default: a node started without the params file
    stops with a message saying so.
    """
    values: dict[str, Any] = {}
    for f in fields(VehicleParams):
        kind, spec, default = _vehicle_spec(f.name)
        name = prefix + f.name
        value = _declare_one(node, name, kind, default, spec)
        if value is None:
            raise ParameterError(
                f"{name}: not set ({spec.text()}); physical constants have no default: "
                "pass --ros-args --params-file config/asoc_ugv.yaml"
            )
        values[f.name] = _check_value(name, kind, value, spec)
    try:
        params = VehicleParams(**values)
        _check_undeclared(node, _PARAMS_FILE_SECTIONS)
        return params
    except ParameterError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - VehicleParams raises ParameterError
        raise ParameterError(str(exc)) from None


def vehicle_help(prefix: str = "vehicle.") -> str:
    """The ``vehicle.*`` parameters, one line each (for ``--help``)."""
    lines = []
    for f in fields(VehicleParams):
        _, spec, default = _vehicle_spec(f.name)
        shown = "required" if default is None else f"default {list(default)!r}"
        lines.append(f"  {prefix}{f.name} ({shown}): {spec.text()}")
    return "\n".join(lines)


# -- conversions ---------------------------------------------------------------------------------


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    half = 0.5 * yaw
    return 0.0, 0.0, math.sin(half), math.cos(half)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] in (-pi, pi] of a quaternion, normalised first (REP 103: z up, CCW positive).

    Raises
    ------
    ValueError
        A non-finite component or a zero-norm quaternion.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm):
        msg = f"quaternion ({x}, {y}, {z}, {w}) is not finite"
        raise ValueError(msg)
    if norm < 1e-9:
        msg = f"quaternion ({x}, {y}, {z}, {w}) has zero norm"
        raise ValueError(msg)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def stamp_to_sec(stamp: Any) -> float:
    """``builtin_interfaces/Time`` -> seconds [s]."""
    return stamp.sec + 1e-9 * stamp.nanosec


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def sec_to_stamp(t: float, stamp: Any) -> Any:
    """Write time ``t`` [s] (>= 0) into the ``builtin_interfaces/Time`` ``stamp``; returns it."""
    ns = round(t * 1e9)
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
    return stamp


def ns_to_stamp(ns: int, stamp: Any) -> Any:
    """Write integer nanoseconds into ``stamp``; returns it."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def path_to_poses(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """``nav_msgs/Path`` -> poses (N, 3) [m, m, rad] and stamps (N,) [s] relative to the first pose.

    Yaw comes from each orientation, normalised; it is unwrapped along the path
    (consecutive yaws differ by less than pi), so a path that turns on the spot
    several times keeps its turns.

    Raises
    ------
    PathConversionError
        A non-finite position, or an orientation that is not finite or has zero norm;
        the message names the pose index.
    """
    n = len(msg.poses)
    xy = np.empty((n, 2))
    quat = np.empty((n, 4))
    stamps_ns = np.empty(n, dtype=np.int64)
    for i, ps in enumerate(msg.poses):
        p = ps.pose.position
        q = ps.pose.orientation
        xy[i] = (p.x, p.y)
        quat[i] = (q.x, q.y, q.z, q.w)
        stamps_ns[i] = stamp_to_ns(ps.header.stamp)
    return poses_from_arrays(xy, quat, stamps_ns)


def poses_from_arrays(xy: np.ndarray, quat: np.ndarray, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2) [m], quaternions (N, 4) x, y, z, w and stamps (N,) [ns] -> (poses, stamps).

    Vectorised: a path of 10^5 poses converts in milliseconds. Errors as :func:`path_to_poses`.
    """
    n = xy.shape[0]
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise PathConversionError(f"pose {i}: position ({xy[i, 0]}, {xy[i, 1]}) is not finite")
    norm = np.sqrt(np.einsum("ij,ij->i", quat, quat)) if n else np.empty(0)
    bad_q = ~np.isfinite(norm) | (norm < 1e-9)
    if bad_q.any():
        i = int(np.argmax(bad_q))
        x, y, z, w = quat[i]
        why = "is not finite" if not np.isfinite(norm[i]) else "has zero norm"
        raise PathConversionError(f"pose {i}: quaternion ({x}, {y}, {z}, {w}) {why}")
    poses = np.empty((n, 3))
    poses[:, :2] = xy
    if n:
        q = quat / norm[:, None]
        x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        poses[:, 2] = np.unwrap(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
        stamps = (stamps_ns - stamps_ns[0]).astype(float) * 1e-9
    else:
        stamps = np.empty(0)
    return poses, stamps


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
    """A CDR string at ``pos`` (relative to the payload, aligned to 4) -> (text, end position)."""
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
        As :func:`path_to_poses`, or for a message that does not parse.
    """
    try:
        if len(data) >= 4 and data[1] == 1:  # CDR little endian
            decoded = _decode_path_strided(data)
            if decoded is not None:
                return decoded
        from rclpy.serialization import deserialize_message  # noqa: PLC0415

        if path_cls is None:
            from nav_msgs.msg import Path as path_cls  # noqa: PLC0415,N813
        msg = deserialize_message(data, path_cls)
    except (struct.error, ValueError, IndexError) as exc:
        if isinstance(exc, PathConversionError):
            raise
        raise PathConversionError(f"path message does not decode: {exc}") from None
    poses, stamps = path_to_poses(msg)
    return DecodedPath(msg.header.frame_id, tuple(ps.header.frame_id for ps in msg.poses), poses, stamps)


def _decode_path_strided(buf: bytes) -> DecodedPath | None:
    pos = 8  # header.stamp (sec, nanosec)
    frame_id, pos = _cdr_string(buf, pos)
    pos += -pos % 4
    (n,) = struct.unpack_from("<I", buf, 4 + pos)
    pos += 4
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


def poses_to_path(
    poses: np.ndarray, stamps: np.ndarray | None, frame_id: str, path_stamp_ns: int, path_cls: Any, pose_cls: Any
) -> Any:
    """Poses (N, 3) and optional stamps (N,) [s, relative] -> a ``nav_msgs/Path`` in ``frame_id``.

    Pose ``i`` is stamped ``path_stamp + stamps[i]``; without stamps every pose
    carries the path's stamp (equal stamps: untimed, the controller's nominal speed applies).
    """
    msg = path_cls()
    msg.header.frame_id = frame_id
    ns_to_stamp(path_stamp_ns, msg.header.stamp)
    out = []
    for i, (x, y, yaw) in enumerate(np.asarray(poses, dtype=float)):
        ps = pose_cls()
        ps.header.frame_id = frame_id
        offset = 0 if stamps is None else round(float(stamps[i]) * 1e9)
        ns_to_stamp(path_stamp_ns + offset, ps.header.stamp)
        ps.pose.position.x = float(x)
        ps.pose.position.y = float(y)
        qx, qy, qz, qw = yaw_to_quaternion(float(yaw))
        ps.pose.orientation.x = qx
        ps.pose.orientation.y = qy
        ps.pose.orientation.z = qz
        ps.pose.orientation.w = qw
        out.append(ps)
    msg.poses = out
    return msg


# -- main boilerplate ----------------------------------------------------------------------------


def wants_help(argv: Sequence[str]) -> bool:
    """True if ``-h``/``--help`` is among the non-ROS arguments."""
    for arg in argv[1:]:
        if arg == "--ros-args":
            return False
        if arg in ("-h", "--help"):
            return True
    return False


def run_node(
    prog: str,
    usage: str,
    factory: Callable[[], Any],
    args: Sequence[str] | None = None,
) -> int:
    """Run one node: the body of a node's ``main``; returns the exit code.

    * ``-h``/``--help``: print ``usage`` and return 0 without starting ROS.
    * Any other argument outside ``--ros-args``: usage error, exit code 2.
    * ``factory()`` builds the node; a :class:`ParameterError` (bad parameter)
      is printed to stderr with the program name and returns 2.
    * SIGINT and SIGTERM end the spin with the context still valid, then
      ``node.on_exit()`` runs if the node has it (a last message: the controller's
      zero torque), then the node is destroyed and rclpy shut down; exit code 0.

    Why not rclpy's own signal handlers: they shut the context down before the
    spin returns, so nothing can be published any more. And why not a handler
    that raises KeyboardInterrupt: it may fire inside rclpy's conversion of a
    message (pybind11 then turns it into a RuntimeError and the node dies with a
    traceback). Here the handler completes a future and triggers a guard
    condition, which wakes the executor at once; the spin is
    ``rclpy.spin_until_future_complete`` on that future.
    """
    import rclpy  # noqa: PLC0415
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415
    from rclpy.task import Future  # noqa: PLC0415
    from rclpy.utilities import remove_ros_args  # noqa: PLC0415

    argv = list(sys.argv if args is None else args)
    if wants_help(argv):
        print(textwrap.dedent(usage).strip())
        return 0
    try:
        sections = _params_file_sections(argv, prog)
    except ParameterError as exc:
        print(f"{prog}: bad parameter: {exc}", file=sys.stderr, flush=True)
        return 2
    _PARAMS_FILE_SECTIONS[:] = sections
    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as exc:  # noqa: BLE001  (rcl's argument errors: RCLInvalidROSArgsError)
        print(f"{prog}: bad --ros-args: {exc}", file=sys.stderr, flush=True)
        return 2
    if extra:
        print(f"{prog}: unexpected argument(s) {' '.join(extra)}; parameters go after --ros-args "
              f"(-p name:=value, --params-file FILE); see {prog} --help", file=sys.stderr)
        return 2
    try:
        events = executor_kind() == "events"
    except ParameterError as exc:
        print(f"{prog}: {exc}", file=sys.stderr, flush=True)
        return 2
    stop = Future()
    wake: list[Any] = []  # the guard condition, once the node exists

    def on_signal(signum: int, frame: types.FrameType | None) -> None:
        if not wake:
            raise KeyboardInterrupt  # still starting up: nothing to wind down
        stop.set_result(signum)
        wake[0].trigger()

    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001  (rcl's argument/params-file errors are RuntimeErrors)
        print(f"{prog}: cannot start: {exc}", file=sys.stderr, flush=True)
        return 2
    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = factory()
        except ParameterError as exc:
            print(f"{prog}: bad parameter: {exc}", file=sys.stderr, flush=True)
            return 2
        if events:
            # The EventsExecutor refuses guard conditions: this one is not the node's (triggering
            # it is harmless); the spin loop sees the stop future within its 0.1 s timeout.
            from rclpy.guard_condition import GuardCondition  # noqa: PLC0415

            wake.append(GuardCondition(None, None, context=node.context))
        else:
            wake.append(node.create_guard_condition(lambda: None))
        freeze_startup_objects()
        try:
            _spin_events(node, stop, events=events)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        on_exit = getattr(node, "on_exit", None)
        if on_exit is not None and rclpy.ok():
            on_exit()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return 0


#: Environment variable choosing run_node's executor: ``events`` (the default) or ``single``.
EXECUTOR_ENV = "ASOC_UGV_EXECUTOR"
_EXECUTORS = ("events", "single")


def executor_kind() -> str:
    """The executor :func:`run_node` spins with: ``events`` or ``single`` (from :data:`EXECUTOR_ENV`).

    ``events`` is rclpy's ``EventsExecutor`` (C++; about 6 us per callback against
    0.1-0.3 ms of Python for the ``SingleThreadedExecutor``, see docs/benchmarks.md);
    ``single`` is ``rclpy.spin_until_future_complete``'s default executor, the fallback.
    """
    kind = os.environ.get(EXECUTOR_ENV, "events").strip().lower() or "events"
    if kind not in _EXECUTORS:
        msg = f"{EXECUTOR_ENV}={kind!r}: must be one of {_EXECUTORS}"
        raise ParameterError(msg)
    return kind


def _spin_events(node: Any, stop: Any, *, events: bool = True) -> None:
    """Spin ``node`` until ``stop`` is done or the context ends.

    With rclpy's ``EventsExecutor`` (``events``) or a ``SingleThreadedExecutor``, driven by
    ``spin_once`` with a 0.1 s timeout either way: in the Jazzy wheels the events executor's
    own ``spin()``/``spin_until_future_complete()`` busy-wait and do not see signals, and
    ``spin_until_future_complete`` of the single-threaded one adds a done-callback to the
    future at every spin (ros2/rclpy#1371: memory grows by ~700 B per control step).
    """
    import rclpy  # noqa: PLC0415
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from rclpy.experimental import EventsExecutor  # noqa: PLC0415

    executor = (EventsExecutor if events else SingleThreadedExecutor)(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not stop.done():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def freeze_startup_objects() -> int:
    """Exempt every object alive now from garbage collection; returns how many.

    Call once the node is built, before it spins. The imports (numba, numpy, rclpy) and
    the node leave some 70 000 long-lived objects; without this, every full collection
    traverses them all (about 22 ms on the 2-core test machine, a stall in the middle
    of a control period). Objects created later are collected as usual.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def read_only_descriptor(text: str, **kw: Any) -> ParameterDescriptor:
    """A read-only ``ParameterDescriptor`` (parameters are read once at start-up)."""
    return ParameterDescriptor(description=text, read_only=True, **kw)


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    """``floating_point_range`` of a descriptor: [lo, hi]."""
    return [FloatingPointRange(from_value=lo, to_value=hi)]


def int_range(lo: int, hi: int) -> list[IntegerRange]:
    """``integer_range`` of a descriptor: [lo, hi]."""
    return [IntegerRange(from_value=lo, to_value=hi)]


#: The params files of the node being started by :func:`run_node` (file, section, values),
#: checked for unknown keys by :func:`declare_vehicle_params` once the node has declared
#: everything (both nodes declare their vehicle last), before it logs that it started.
_PARAMS_FILE_SECTIONS: list[tuple[str, str, dict[str, Any]]] = []

#: Parameters every rclpy node accepts without declaring them itself.
_BUILTIN_PARAMETERS = ("use_sim_time", "start_type_description_service")


def _params_file_sections(argv: Sequence[str], node_name: str) -> list[tuple[str, str, dict[str, Any]]]:
    """Read every ``--params-file`` of ``argv`` before rcl does: (file, section, parameters).

    A missing, unreadable or non-YAML file is a :class:`ParameterError` naming the
    file (rcl would fail with a traceback). Sections are ``/**`` and the node's own.
    """
    out: list[tuple[str, str, dict[str, Any]]] = []
    args = list(argv)
    for i, arg in enumerate(args):
        if arg == "--params-file" and i + 1 < len(args):
            path = args[i + 1]
            load_params_section(path)  # raises for a missing or non-YAML file
            out.append((path, "/**", load_params_section(path)))
            own = load_params_section(path, node_name)
            out.append((path, node_name, own))
    return out


def _flatten(values: dict[str, Any], prefix: str = "") -> list[str]:
    names: list[str] = []
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            names += _flatten(value, name + ".")
        else:
            names.append(name)
    return names


def _check_undeclared(node: Any, sections: list[tuple[str, str, dict[str, Any]]]) -> None:
    """An unknown key in the params file is an error, not silently ignored.

    The node's own section must hold only parameters it declares. The ``/**``
    section is shared by every node, so there only the ``vehicle.*`` block (which
    every asoc_ugv node declares) is checked.
    """
    for path, section, values in sections:
        for name in _flatten(values):
            if section == "/**" and not name.startswith("vehicle."):
                continue
            if name in _BUILTIN_PARAMETERS or name.startswith("qos_overrides."):
                continue
            if not node.has_parameter(name):
                known = ", ".join(sorted(p for p in node._parameters if p not in _BUILTIN_PARAMETERS))  # noqa: SLF001
                msg = f"{name}: unknown parameter in params file {path} (section {section!r}); known: {known}"
                raise ParameterError(msg)

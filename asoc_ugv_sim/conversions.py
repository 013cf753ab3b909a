"""Message conversions of the nodes: stamps, yaw <-> quaternion, ``nav_msgs/Path`` <-> pose arrays.

Messages are taken and filled duck-typed (``msg.header.stamp.sec`` ...), and the
message classes are passed in where one is built (:func:`poses_to_path`), so this
module imports neither rclpy nor a message package; numpy in, numpy out.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "MIN_QUATERNION_NORM",
    "PathConversionError",
    "ns_to_stamp",
    "path_to_poses",
    "poses_from_arrays",
    "poses_to_path",
    "quaternion_to_yaw",
    "sec_to_stamp",
    "stamp_to_ns",
    "stamp_to_sec",
    "yaw_to_quaternion",
]


MIN_QUATERNION_NORM = 1e-9  # [-] a quaternion shorter than this has no direction


class PathConversionError(ValueError):
    """A ``nav_msgs/Path`` that cannot be turned into poses; the message names the pose index."""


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
    if norm < MIN_QUATERNION_NORM:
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
    bad_q = ~np.isfinite(norm) | (norm < MIN_QUATERNION_NORM)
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


def poses_to_path(  # noqa: PLR0917 (the message classes are arguments: this module stays free of ROS imports)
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

"""Numpy views of a bag's topics: odometry, joint states, torque commands, stamped vectors, strings, times.

Each ``read_*`` function takes an open :class:`~asoc_ugv_sim.bag.reader.BagReader`, checks
the topic's type and returns its messages, in log-time order, as arrays (times as int64
nanoseconds). The default topic names are those of a vehicle at the root
(:mod:`asoc_ugv_sim.interface`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import interface
from .errors import BagTopicError
from .reader import BagMessage, BagReader

__all__ = [
    "JointStateArrays",
    "OdometryArrays",
    "StampedVectorArrays",
    "read_float64_arrays",
    "read_joint_states",
    "read_odometry",
    "read_paths",
    "read_strings",
    "read_times",
    "read_vector3_stamped",
    "yaw_from_quaternion",
]


def yaw_from_quaternion(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Yaw [rad] in (-pi, pi] of quaternions (rotation about z of the ZYX convention)."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp_ns(header: Any) -> int:
    """Header stamp [ns]."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _need(reader: BagReader, topic: str, msgtype: str) -> list[BagMessage]:
    """Messages of a topic that must be in the bag with this type (else :class:`BagTopicError`)."""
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


def read_odometry(reader: BagReader, topic: str = interface.ODOM_TOPIC) -> OdometryArrays:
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
        """Column of a joint; raises :class:`BagTopicError` naming the joints if it is not there."""
        try:
            return self.names.index(name)
        except ValueError:
            msg = f"joint {name!r} is not in the joint states (joints: {', '.join(self.names)})"
            raise BagTopicError(msg) from None


def read_joint_states(reader: BagReader, topic: str = interface.JOINT_STATES_TOPIC) -> JointStateArrays:
    """Read a sensor_msgs/JointState topic (joints matched by name, as consumers must)."""
    msgs = _need(reader, topic, "sensor_msgs/msg/JointState")
    decoded = [reader.decode(m) for m in msgs]
    names: tuple[str, ...] = tuple(decoded[0].name) if decoded else ()
    index = {nm: j for j, nm in enumerate(names)}
    n, nj = len(msgs), len(names)
    out = {k: np.full((n, nj), np.nan) for k in ("position", "velocity", "effort")}
    for i, js in enumerate(decoded):
        cols = [index.get(nm, -1) for nm in js.name]
        for key, table in out.items():
            values = np.asarray(getattr(js, key), dtype=float)
            if len(values) != len(cols):
                continue  # ROS allows empty fields; a mismatch leaves NaN
            for c, v in zip(cols, values, strict=True):
                if c >= 0:
                    table[i, c] = v
    log = np.array([m.log_time_ns for m in msgs], np.int64)
    stamp = np.array([_stamp_ns(js.header) for js in decoded], np.int64)
    return JointStateArrays(log, stamp, names, out["position"], out["velocity"], out["effort"])


def read_float64_arrays(reader: BagReader, topic: str = interface.COMMAND_TOPIC) -> tuple[np.ndarray, np.ndarray]:
    """Read a std_msgs/Float64MultiArray topic: log times (T,) [ns] and data (T, K).

    Raises
    ------
    BagTopicError
        Topic absent, or messages of different lengths.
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


def read_vector3_stamped(reader: BagReader, topic: str = interface.TRACKING_ERROR_TOPIC) -> StampedVectorArrays:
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


def read_strings(reader: BagReader, topic: str = interface.STATUS_TOPIC) -> tuple[np.ndarray, list[str]]:
    """Read a std_msgs/String topic: log times (T,) [ns] and the strings."""
    msgs = _need(reader, topic, "std_msgs/msg/String")
    return np.array([m.log_time_ns for m in msgs], np.int64), [reader.decode(m).data for m in msgs]



def read_paths(reader: BagReader, topic: str = interface.PLAN_TOPIC) -> tuple[np.ndarray, list[np.ndarray]]:
    """Receive times (P,) [ns] and the poses (N_i, 3) x [m], y [m], yaw [rad] of each nav_msgs/Path message."""
    log_ns, poses = [], []
    for m in _need(reader, topic, "nav_msgs/msg/Path"):
        msg = reader.decode(m)
        log_ns.append(m.log_time_ns)
        p = msg.poses
        q = np.array([[s.pose.orientation.x, s.pose.orientation.y, s.pose.orientation.z, s.pose.orientation.w]
                      for s in p], dtype=float).reshape(-1, 4)
        xy = np.array([[s.pose.position.x, s.pose.position.y] for s in p], dtype=float).reshape(-1, 2)
        poses.append(np.column_stack([xy, yaw_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3])]))
    return np.asarray(log_ns, dtype=np.int64), poses

"""CDR serializers of the system's messages, for tests that write bags without ROS.

Each function returns the bytes a ROS publisher would send (rosbags' typestore of ROS 2
Jazzy serializes them), ready for :meth:`asoc_ugv_sim.bag.BagWriter.write`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from asoc_ugv_sim import interface
from asoc_ugv_sim.bag.metadata import typestore

__all__ = ["float64_array_cdr", "joint_state_cdr", "odometry_cdr", "string_cdr", "vector3_stamped_cdr"]


def _header(stamp_ns: int, frame_id: str) -> Any:
    t = typestore().types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id)


def odometry_cdr(
    stamp_ns: int,
    pose: Sequence[float],
    twist: Sequence[float],
    *,
    frame_id: str = interface.ODOM_FRAME,
    child_frame_id: str = interface.BASE_FRAME,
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


def vector3_stamped_cdr(stamp_ns: int, vector: Sequence[float], *, frame_id: str = interface.ODOM_FRAME) -> bytes:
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

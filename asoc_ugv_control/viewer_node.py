"""``viewer``: the vehicle live in 3D, in the Foxglove app, from the running system's topics.

Subscribes to ``/odom``, ``/joint_states``, ``/path`` (raw, decoded by
:func:`~asoc_ugv_sim.path_codec.decode_path`) and ``/controller/reference``, and publishes, at
``rate`` [Hz of wall time], the scene, the ``odom`` -> ``base_link`` transform and the tracking
numbers on a Foxglove WebSocket server (:class:`~asoc_ugv_control.viewer_scene.LiveView`), on
127.0.0.1:8765 unless ``--host`` / ``--port`` say otherwise: a view of the vehicle is not for
the whole network unless asked. Open it in the Foxglove app: Open connection -> Foxglove
WebSocket -> ``ws://localhost:8765``; a 3D panel shows ``/scene`` (display frame ``odom``), a
Plot panel ``/tracking.position_error_m`` and ``/tracking.speed_mps``.

The vehicle comes from the params file like every node's (``--ros-args --params-file
config/asoc_ugv.yaml``). The viewer only reads: it publishes nothing on ROS.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import quaternion_to_yaw, stamp_to_ns
from asoc_ugv_sim.model import wrap_angle
from asoc_ugv_sim.node_params import (
    ParameterError,
    config_help,
    declare_config,
    declare_vehicle_params,
    node_parser,
    param,
    parameter_overrides,
    vehicle_help,
)
from asoc_ugv_sim.node_runtime import run_node, split_ros_args
from asoc_ugv_sim.path_codec import PathConversionError, decode_path

from .viewer_scene import LiveView, LiveViewError, scene_update

__all__ = ["ViewerConfig", "ViewerNode", "main"]


@dataclass(frozen=True)
class ViewerConfig:
    """The viewer's ROS parameters (``--host`` and ``--port`` set the first two)."""

    host: str = param("127.0.0.1", "address the Foxglove WebSocket server listens on (0.0.0.0: every interface)")
    port: int = param(8765, "port of the Foxglove WebSocket server (0: any free port)", lo=0, hi=65535)
    rate: float = param(20.0, "scene updates per second (wall time)", unit="Hz", lo=1.0, hi=100.0)
    trail_length: int = param(5000, "points of the trail kept", unit="points", lo=2, hi=1_000_000)
    trail_spacing: float = param(0.02, "distance between two trail points", unit="m", lo=0.0, hi=10.0)

    def __post_init__(self) -> None:
        if not self.host:
            raise ParameterError("host: must not be empty (127.0.0.1: this machine only)")


def _pose_of(msg: Any) -> np.ndarray:
    """(X [m], Y [m], phi [rad]) of a nav_msgs/Odometry."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return np.array([p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])


def _speed_of(msg: Any) -> float:
    """|(vx, vy)| [m/s] of a nav_msgs/Odometry (the same in the body and the odom frame)."""
    v = msg.twist.twist.linear
    return math.hypot(v.x, v.y)


class ViewerNode(Node):
    """Subscribes to the vehicle's topics and serves them as a live Foxglove scene (module docstring)."""

    def __init__(self, overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__("viewer", parameter_overrides=overrides or [], **kwargs)
        self.config = cfg = declare_config(self, ViewerConfig)
        self.vehicle = declare_vehicle_params(self)
        n = self.vehicle.n_casters
        self._swivels = interface.swivel_joint_names(n)
        self._wheels = interface.wheel_joint_names(n)
        self.pose: np.ndarray | None = None
        self.stamp_ns = 0
        self.speed = 0.0
        self.alpha_rel = np.zeros(n)  # swivel angles alpha_i - phi [rad]
        self.wheel_angles = np.zeros(2 * n)
        self.reference: np.ndarray | None = None
        self.reference_speed = 0.0
        self.path_xy: np.ndarray | None = None
        self.trail: deque[tuple[float, float]] = deque(maxlen=cfg.trail_length)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.create_subscription(Odometry, interface.ODOM, self._on_odom, qos)
        self.create_subscription(JointState, interface.JOINT_STATES, self._on_joints, qos)
        self.create_subscription(Odometry, interface.REFERENCE_TOPIC, self._on_reference, qos)
        self.create_subscription(Path, interface.PATH, self._on_path, latched, raw=True)
        self.view = LiveView(cfg.host, cfg.port)
        self.updates = 0
        self.create_timer(1.0 / cfg.rate, self._publish)
        self.get_logger().info(f"Foxglove WebSocket on ws://{cfg.host}:{self.view.port} (open it in the Foxglove app)")

    def _on_odom(self, msg: Any) -> None:
        try:
            self.pose = _pose_of(msg)
        except ValueError:  # a zero or non-finite quaternion: keep the last pose
            return
        self.stamp_ns = stamp_to_ns(msg.header.stamp)
        self.speed = _speed_of(msg)
        if not self.trail or math.dist(self.trail[-1], self.pose[:2]) >= self.config.trail_spacing:
            self.trail.append((float(self.pose[0]), float(self.pose[1])))

    def _on_joints(self, msg: Any) -> None:
        index = {name: j for j, name in enumerate(msg.name)}
        for names, out in ((self._swivels, self.alpha_rel), (self._wheels, self.wheel_angles)):
            for k, name in enumerate(names):
                j = index.get(name)
                if j is not None and j < len(msg.position) and math.isfinite(msg.position[j]):
                    out[k] = msg.position[j]

    def _on_reference(self, msg: Any) -> None:
        try:
            self.reference = _pose_of(msg)
        except ValueError:
            return
        self.reference_speed = _speed_of(msg)

    def _on_path(self, data: bytes) -> None:
        try:
            decoded = decode_path(data, Path)
        except PathConversionError as exc:
            self.get_logger().warning(f"path not shown: {exc}")
            return
        self.path_xy = np.asarray(decoded.poses)[:, :2] if len(decoded.poses) else None

    def _publish(self) -> None:
        if self.pose is None:
            return  # nothing to show before the first odometry
        alpha = self.alpha_rel + self.pose[2]  # absolute headings alpha_i = swivel_i + phi
        update = scene_update(
            self.vehicle, self.pose, alpha, self.wheel_angles,
            stamp_ns=self.stamp_ns, reference=self.reference, trail_xy=np.array(self.trail), path_xy=self.path_xy,
        )  # fmt: skip
        tracking = {"speed_mps": self.speed}
        if self.reference is not None:
            tracking["position_error_m"] = math.dist(self.pose[:2], self.reference[:2])
            tracking["heading_error_rad"] = float(wrap_angle(self.pose[2] - self.reference[2]))
            tracking["desired_speed_mps"] = self.reference_speed
        self.view.publish(update, pose=self.pose, stamp_ns=self.stamp_ns, tracking=tracking)
        self.updates += 1

    def on_shutdown(self) -> None:
        """Stop the WebSocket server."""
        self.view.close()


def _parser() -> argparse.ArgumentParser:
    p = node_parser("viewer", "Live 3D view of the vehicle for the Foxglove app (a Foxglove WebSocket server).",
                    f"parameters:\n{config_help(ViewerConfig)}\n{vehicle_help()}",
                    ros_args="--ros-args --params-file config/asoc_ugv.yaml ...")
    p.add_argument("--host", help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0: all)")
    p.add_argument("--port", type=int, help="WebSocket port (default 8765; 0: any free port)")
    return p


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv[1:]``: the options, then any ``--ros-args ...``).

    Exit codes: 0 stopped by SIGINT or SIGTERM; 1 the server cannot listen (port in use, bad
    address); 2 a bad option or parameter.
    """
    argv, ros_args = split_ros_args(sys.argv[1:] if args is None else args)
    parser = _parser()
    opts = parser.parse_args(argv)
    factory = functools.partial(ViewerNode, parameter_overrides({"host": opts.host, "port": opts.port}))
    return run_node("viewer", parser.format_help(), factory, ["viewer", *ros_args], errors={LiveViewError: 1})


if __name__ == "__main__":
    sys.exit(main())

"""The live 3D view's server side, ROS-free: Foxglove scene messages from the vehicle's state.

:class:`LiveView` runs a Foxglove WebSocket server (the ``foxglove-sdk``) and publishes on
three channels:

``/scene`` (foxglove.SceneUpdate, protobuf)
    entity ``vehicle``: the chassis and caster links as boxes, the wheels as cylinders with a
    spoke that turns with the wheel angle (poses from :func:`asoc_ugv_control.scene.vehicle_parts`,
    the animation's geometry); ``reference``: the desired pose as an arrow; ``trail``: where the
    vehicle has been; ``path``: the path (at most :data:`MAX_PATH_POINTS` points), every entity
    in the ``odom`` frame.
``/tf`` (foxglove.FrameTransforms)
    ``odom`` -> ``base_link``, so that the 3D panel can follow the vehicle.
``/tracking`` (JSON)
    ``position_error_m``, ``heading_error_rad``, ``speed_mps``, ``desired_speed_mps``, for a
    Plot panel.

:func:`scene_update` builds the SceneUpdate alone (a test decodes it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from asoc_ugv_sim import interface
from asoc_ugv_sim.params import VehicleParams

from .scene import Part, part_quaternion, vehicle_parts

__all__ = [
    "MAX_PATH_POINTS",
    "SCENE_CHANNEL",
    "TF_CHANNEL",
    "TRACKING_CHANNEL",
    "TRACKING_SCHEMA",
    "LiveView",
    "LiveViewError",
    "scene_update",
]

SCENE_CHANNEL = "/scene"
TF_CHANNEL = "/tf"
TRACKING_CHANNEL = "/tracking"
MAX_PATH_POINTS = 2000  # the path is decimated to this many points for display

TRACKING_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "position_error_m": {"type": "number", "description": "|(X, Y) - (X_d, Y_d)| [m]"},
        "heading_error_rad": {"type": "number", "description": "phi - phi_d wrapped to (-pi, pi] [rad]"},
        "speed_mps": {"type": "number", "description": "|(Xdot, Ydot)| [m/s]"},
        "desired_speed_mps": {"type": "number", "description": "speed of the reference [m/s]"},
    },
}

_COLOURS = {  # RGBA
    "chassis": (0.90, 0.00, 0.49, 0.85),
    "caster": (0.35, 0.35, 0.35, 1.0),
    "wheel": (0.08, 0.08, 0.08, 1.0),
    "spoke": (0.85, 0.85, 0.85, 1.0),
    "reference": (0.17, 0.63, 0.17, 0.9),
    "trail": (0.12, 0.47, 0.71, 1.0),
    "path": (0.6, 0.6, 0.6, 1.0),
}
_HALF_TURN_X = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))  # -90 deg about x: a cylinder's z axis onto y


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions given as (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _fg() -> Any:
    import foxglove.messages as fg  # noqa: PLC0415 (lazy: only the viewer needs the SDK)

    return fg


def _pose(fg: Any, xyz: Sequence[float], q: Sequence[float]) -> Any:
    return fg.Pose(
        position=fg.Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        orientation=fg.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def _colour(fg: Any, name: str) -> Any:
    r, g, b, a = _COLOURS[name]
    return fg.Color(r=r, g=g, b=b, a=a)


def _vehicle_entity(fg: Any, parts: list[Part], stamp: Any) -> Any:
    cubes, cylinders = [], []
    for part in parts:
        q = part_quaternion(part)
        if part.kind == "wheel":
            diameter, width = part.size[0], part.size[1]
            cylinders.append(fg.CylinderPrimitive(
                pose=_pose(fg, part.position, _quat_mul(q, _HALF_TURN_X)),
                size=fg.Vector3(x=diameter, y=diameter, z=width), bottom_scale=1.0, top_scale=1.0,
                color=_colour(fg, "wheel"),
            ))  # fmt: skip
            spoke = fg.Vector3(x=0.9 * diameter, y=1.1 * width, z=0.15 * diameter)  # shows the wheel turning
            cubes.append(fg.CubePrimitive(pose=_pose(fg, part.position, q), size=spoke, color=_colour(fg, "spoke")))
        else:
            size = fg.Vector3(x=part.size[0], y=part.size[1], z=part.size[2])
            cubes.append(fg.CubePrimitive(pose=_pose(fg, part.position, q), size=size, color=_colour(fg, part.kind)))
    return fg.SceneEntity(timestamp=stamp, frame_id=interface.ODOM_FRAME, id="vehicle", cubes=cubes,
                          cylinders=cylinders)  # fmt: skip


def _line_entity(fg: Any, name: str, xy: np.ndarray, *, z: float, thickness: float, stamp: Any) -> Any:
    points = [fg.Point3(x=float(x), y=float(y), z=z) for x, y in np.asarray(xy, dtype=float).reshape(-1, 2)]
    line = fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, thickness=thickness, scale_invariant=True,
                            points=points, color=_colour(fg, name))  # fmt: skip
    return fg.SceneEntity(timestamp=stamp, frame_id=interface.ODOM_FRAME, id=name, lines=[line])


def scene_update(
    params: VehicleParams,
    pose: np.ndarray,
    alpha: np.ndarray,
    wheel_angles: np.ndarray | None = None,
    *,
    stamp_ns: int = 0,
    reference: np.ndarray | None = None,
    trail_xy: np.ndarray | None = None,
    path_xy: np.ndarray | None = None,
) -> Any:
    """Build the ``/scene`` SceneUpdate (module docstring) of the vehicle at ``pose`` with headings ``alpha``.

    ``reference`` (X_d, Y_d, phi_d), ``trail_xy`` (K, 2) and ``path_xy`` (P, 2) [m] add their
    entities when given.
    """
    fg = _fg()
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = fg.Timestamp(sec, nsec)
    parts = vehicle_parts(params, pose, alpha, wheel_angles)
    entities = [_vehicle_entity(fg, parts, stamp)]
    size = max(parts[0].size[:2])  # [m], chassis
    if reference is not None:
        yaw = float(reference[2])
        arrow = fg.ArrowPrimitive(
            pose=_pose(fg, (reference[0], reference[1], 2.6 * params.wheel_radius),
                       (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))),
            shaft_length=0.45 * size, shaft_diameter=0.04 * size, head_length=0.2 * size, head_diameter=0.1 * size,
            color=_colour(fg, "reference"),
        )  # fmt: skip
        entities.append(fg.SceneEntity(timestamp=stamp, frame_id=interface.ODOM_FRAME, id="reference", arrows=[arrow]))
    if trail_xy is not None and len(trail_xy) >= 2:  # noqa: PLR2004 (a line needs two points)
        entities.append(_line_entity(fg, "trail", trail_xy, z=0.01, thickness=2.0, stamp=stamp))
    if path_xy is not None and len(path_xy) >= 2:  # noqa: PLR2004
        step = max(1, math.ceil(len(path_xy) / MAX_PATH_POINTS))
        xy = np.asarray(path_xy)[::step]
        if step > 1:
            xy = np.vstack([xy, np.asarray(path_xy)[-1:]])
        entities.append(_line_entity(fg, "path", xy, z=0.005, thickness=1.5, stamp=stamp))
    return fg.SceneUpdate(entities=entities)


class LiveViewError(RuntimeError):
    """The Foxglove WebSocket server cannot start (port in use, unknown address)."""


class LiveView:
    """A Foxglove WebSocket server with the view's channels (module docstring); ``close()`` stops it.

    Parameters
    ----------
    host, port
        Address to listen on (port 0: any free port; :attr:`port` tells which).

    Raises
    ------
    LiveViewError
        The server cannot listen there.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765) -> None:
        import foxglove  # noqa: PLC0415 (lazy: only the viewer needs the SDK)
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel  # noqa: PLC0415

        self._fg = _fg()
        self.context = foxglove.Context()  # its own, so that two views in a process do not share channels
        try:
            self.server = foxglove.start_server(name="asoc_ugv viewer", host=host, port=port, context=self.context)
        except RuntimeError as exc:  # the SDK's FoxgloveError
            msg = f"cannot serve on {host}:{port}: {exc}"
            raise LiveViewError(msg) from None
        self.scene = SceneUpdateChannel(SCENE_CHANNEL, context=self.context)
        self.tf = FrameTransformsChannel(TF_CHANNEL, context=self.context)
        self.tracking = foxglove.Channel(TRACKING_CHANNEL, schema=TRACKING_SCHEMA, context=self.context)

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self.server.port)

    def publish(
        self, update: Any, *, pose: np.ndarray, stamp_ns: int, tracking: dict[str, float] | None = None
    ) -> None:
        """Send a SceneUpdate, the ``odom`` -> ``base_link`` transform at ``pose`` and the tracking numbers."""
        fg = self._fg
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = fg.Timestamp(sec, nsec)
        self.scene.log(update, log_time=int(stamp_ns))
        yaw = float(pose[2])
        tf = fg.FrameTransform(
            timestamp=stamp, parent_frame_id=interface.ODOM_FRAME, child_frame_id=interface.BASE_FRAME,
            translation=fg.Vector3(x=float(pose[0]), y=float(pose[1]), z=0.0),
            rotation=fg.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        )  # fmt: skip
        self.tf.log(fg.FrameTransforms(transforms=[tf]), log_time=int(stamp_ns))
        if tracking is not None:
            msg = {"timestamp": {"sec": sec, "nsec": nsec}, **{k: float(v) for k, v in tracking.items()}}
            self.tracking.log(msg, log_time=int(stamp_ns))

    def close(self) -> None:
        """Stop the server."""
        self.server.stop()

"""Where each part of the vehicle is: chassis, casters and wheels, from the state and the parameters.

ROS-free and drawing-free: the animation (:mod:`asoc_ugv_control.animate`, top view) and the
live 3D view (:mod:`asoc_ugv_control.viewer_scene`) both place their shapes with
:func:`vehicle_parts`, so the two never disagree about the geometry.

Geometry (docs/model.md, "Geometry"): caster i swivels about ``C_i = (X, Y) + R(phi) p_i``
(``p_i`` = ``VehicleParams.mount_points[i]``); with ``c1 = (cos alpha_i, sin alpha_i)`` and
``c2 = (-sin alpha_i, cos alpha_i)`` its axle centre is at ``C_i - L_O c1``, the right wheel at
``-c2 L_S / 2`` and the left wheel at ``+c2 L_S / 2`` from it. The parameters give no chassis
size: the chassis is drawn as the box of the mounting points in ``base_link``, at least
``L_S`` wide in each direction (a two-caster vehicle in a line still has a width), centred on
that box. Heights: the wheels stand on the ground (axle at ``r``), the chassis plate sits on top
of them, the caster link between the swivel and the axle at mid height.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from asoc_ugv_sim import interface
from asoc_ugv_sim.params import VehicleParams

__all__ = ["Part", "PartKind", "chassis_box", "footprint", "part_quaternion", "vehicle_parts"]

PartKind = Literal["chassis", "caster", "wheel"]

_CHASSIS_THICKNESS = 0.4  # chassis plate thickness, in wheel radii
_WHEEL_WIDTH = 0.5  # wheel tread width, in wheel radii
_LINK_WIDTH = 0.5  # caster link width, in wheel radii


@dataclass(frozen=True)
class Part:
    """One rigid part, as a box in its own frame: centre, yaw about z, extents along its x, y, z.

    A wheel's box is its bounding box: x along the rolling direction (diameter), y along the axle
    (tread width), z vertical (diameter); ``spin`` is its wheel angle about the axle (y).
    """

    name: str  # link name: "base_link", "caster0", "caster0_right_wheel", ...
    kind: PartKind
    position: tuple[float, float, float]  # centre in the odom frame [m]
    yaw: float  # heading of the part's x axis [rad]
    size: tuple[float, float, float]  # extents along the part's x, y, z [m]
    spin: float = 0.0  # wheel angle about the part's y axis [rad] (wheels only)


def chassis_box(params: VehicleParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """Centre (x, y) and extents (length, width) [m] of the chassis in ``base_link`` (module docstring)."""
    pts = params.mount_points
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    extent = np.maximum(hi - lo, params.wheel_split)
    return (float(centre[0]), float(centre[1])), (float(extent[0]), float(extent[1]))


def vehicle_parts(
    params: VehicleParams,
    pose: np.ndarray,
    alpha: np.ndarray,
    wheel_angles: np.ndarray | None = None,
) -> list[Part]:
    """Every part of the vehicle at one instant: chassis, then each caster link and its two wheels.

    Parameters
    ----------
    params
        The vehicle.
    pose
        Body pose (X [m], Y [m], phi [rad]) in the odom frame.
    alpha
        Absolute caster headings (n,) [rad] (``alpha_i = swivel_i + phi``).
    wheel_angles
        Wheel angles (2n,) [rad] in the torque order (right, left of caster 0, ...); default 0.

    Returns
    -------
    list[Part]
        ``1 + 3n`` parts: ``base_link``, then for each caster ``caster{i}``,
        ``caster{i}_right_wheel``, ``caster{i}_left_wheel``.
    """
    n = params.n_casters
    x, y, phi = (float(v) for v in pose)
    alpha = np.asarray(alpha, dtype=float).reshape(n)
    theta = np.zeros(2 * n) if wheel_angles is None else np.asarray(wheel_angles, dtype=float).reshape(2 * n)
    r, l_o, half_split = params.wheel_radius, params.caster_offset, 0.5 * params.wheel_split
    c, s = np.cos(phi), np.sin(phi)
    (cx, cy), (length, width) = chassis_box(params)
    plate = _CHASSIS_THICKNESS * r
    parts = [
        Part(
            interface.BASE_FRAME,
            "chassis",
            (x + c * cx - s * cy, y + s * cx + c * cy, 2.0 * r + 0.5 * plate),
            phi,
            (length, width, plate),
        )
    ]
    wheel_links = [name.removesuffix("_joint") for name in interface.wheel_joint_names(n)]
    for i, (px, py) in enumerate(params.mount_points):
        swivel = np.array([x + c * px - s * py, y + s * px + c * py])  # C_i
        c1 = np.array([np.cos(alpha[i]), np.sin(alpha[i])])
        c2 = np.array([-c1[1], c1[0]])
        axle = swivel - l_o * c1
        link_centre = 0.5 * (swivel + axle)
        link = interface.swivel_joint_names(n)[i].removesuffix("_swivel_joint")
        parts.append(Part(link, "caster", (*link_centre, r), float(alpha[i]), (l_o, _LINK_WIDTH * r, _LINK_WIDTH * r)))
        for k, lateral in enumerate((-half_split, half_split)):  # right, left (interface.WHEEL_SIDES)
            centre = axle + lateral * c2
            parts.append(
                Part(
                    wheel_links[2 * i + k],
                    "wheel",
                    (float(centre[0]), float(centre[1]), r),
                    float(alpha[i]),
                    (2.0 * r, _WHEEL_WIDTH * r, 2.0 * r),
                    float(theta[2 * i + k]),
                )
            )
    return parts


def footprint(part: Part) -> np.ndarray:
    """Corners (4, 2) [m] of the part's box seen from above, in the odom frame, counter-clockwise."""
    hx, hy = 0.5 * part.size[0], 0.5 * part.size[1]
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(part.yaw), np.sin(part.yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(part.position[:2])


def part_quaternion(part: Part) -> tuple[float, float, float, float]:
    """Orientation (x, y, z, w) of the part's frame: yaw about z, then the wheel's spin about its y axis."""
    cy, sy = np.cos(0.5 * part.yaw), np.sin(0.5 * part.yaw)
    cs, ss = np.cos(0.5 * part.spin), np.sin(0.5 * part.spin)
    # q_z(yaw) * q_y(spin)
    return (float(-sy * ss), float(cy * ss), float(sy * cs), float(cy * cs))

"""The vehicle's frames and their transforms (what /tf and /tf_static carry): numpy in, tuples out, no ROS.

The frame tree is the URDF's (:mod:`asoc_ugv_sim.urdf`, which takes its joint origins
from here)::

    odom -> base_link -> chassis -> caster{i}_link -> caster{i}_{right,left}_wheel_link
         (pose)      (fixed)    (swivel, about z)   (wheel, about the axle y)

* ``base_link`` is the body frame of the model on the floor (z = 0, REP 105): its pose
  in ``odom`` is ``(X, Y, phi)`` of the state (or of the wheel odometry).
* ``chassis`` is the body at the wheel axle height r above ``base_link``: the only fixed
  transform (``/tf_static``).
* ``caster{i}_link`` sits at the mounting point ``p_i`` and turns about z by the swivel
  angle ``alpha_i - phi`` (JointState's angle); its x axis is the caster heading c1.
* The wheels hang at ``-L_O c1 -+ (L_S / 2) c2`` (right, left) and turn about the caster's
  y axis c2 by the wheel angle: a positive angle rolls the caster forward along c1.

Quaternions are ``(x, y, z, w)``; rotations by an angle wrapped to (-pi, pi] first, so that
``w >= 0`` and consecutive samples of a spinning wheel never flip sign.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from . import interface
from .model import AsocModel, wrap_angle
from .params import VehicleParams

__all__ = [
    "Transform",
    "chassis_offset",
    "joint_transforms",
    "odom_transform",
    "static_transforms",
    "swivel_mount",
    "transform_values",
    "vehicle_transforms",
    "wheel_mount",
]

Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]
_IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)


class Transform(NamedTuple):
    """One transform of the tree: ``child``'s pose in ``parent``."""

    parent: str
    child: str
    translation: Vector3  # [m]
    rotation: Quaternion  # unit quaternion (x, y, z, w)


def chassis_offset(params: VehicleParams) -> Vector3:
    """Position [m] of ``chassis`` in ``base_link``: the wheel axle height above the floor."""
    return (0.0, 0.0, params.wheel_radius)


def swivel_mount(params: VehicleParams, i: int) -> Vector3:
    """Position [m] of caster ``i``'s swivel axis (its link's origin) in ``chassis``: ``p_i``."""
    px, py = params.mount_points[i]
    return (float(px), float(py), 0.0)


def wheel_mount(params: VehicleParams, side: int) -> Vector3:
    """Position [m] of a wheel's centre in its caster link; ``side`` 0 is the right wheel, 1 the left one."""
    half_split = 0.5 * params.wheel_split
    return (-params.caster_offset, half_split if side else -half_split, 0.0)


def _about_z(angle: float) -> Quaternion:
    half = 0.5 * float(wrap_angle(angle))
    return (0.0, 0.0, math.sin(half), math.cos(half))


def static_transforms(params: VehicleParams, prefix: str = "") -> list[Transform]:
    """List the fixed transforms (``/tf_static``): ``base_link`` -> ``chassis``; ``prefix`` goes before every frame."""
    return [Transform(prefix + interface.BASE_FRAME, prefix + interface.CHASSIS_FRAME, chassis_offset(params),
                      _IDENTITY)]


def odom_transform(pose: np.ndarray, prefix: str = "") -> Transform:
    """``odom`` -> ``base_link`` for a pose ``(X [m], Y [m], phi [rad])``."""
    return Transform(prefix + interface.ODOM_FRAME, prefix + interface.BASE_FRAME,
                     (float(pose[0]), float(pose[1]), 0.0), _about_z(float(pose[2])))


def joint_transforms(
    params: VehicleParams, swivel: np.ndarray, wheels: np.ndarray, prefix: str = ""
) -> list[Transform]:
    """List the moving joints' transforms: n swivels (``chassis`` -> caster link), then 2n wheels (caster -> wheel).

    Parameters
    ----------
    params : VehicleParams
        The vehicle (mounting points, L_O, L_S).
    swivel : numpy.ndarray
        Swivel angles ``alpha_i - phi`` (n,) [rad].
    wheels : numpy.ndarray
        Wheel angles (2n,) [rad], right then left wheel of each caster.
    prefix : str
        Put before every frame name (a fleet's ``tf_frame_prefix``).

    Returns
    -------
    list of Transform
        In the order of ``interface.joint_names(n)``.
    """
    half = 0.5 * np.asarray(wrap_angle(np.concatenate((swivel, wheels))))  # one wrap for all 3n joints
    sin, cos = np.sin(half).tolist(), np.cos(half).tolist()
    n = params.n_casters
    rotations = [(0.0, 0.0, sin[i], cos[i]) for i in range(n)]
    rotations += [(0.0, sin[j], 0.0, cos[j]) for j in range(n, 3 * n)]
    return [Transform(parent, child, mount, rotation)
            for (parent, child, mount), rotation in zip(_joint_frames(params, prefix), rotations, strict=True)]


@functools.lru_cache(maxsize=16)
def _joint_frames(params: VehicleParams, prefix: str) -> tuple[tuple[str, str, Vector3], ...]:
    """(parent, child, translation) of every moving joint, in joint order: what does not change with the state."""
    n = params.n_casters
    chassis = prefix + interface.CHASSIS_FRAME
    casters = [prefix + name for name in interface.caster_frame_names(n)]
    out = [(chassis, casters[i], swivel_mount(params, i)) for i in range(n)]
    mounts = (wheel_mount(params, 0), wheel_mount(params, 1))
    out += [(casters[j // 2], prefix + frame, mounts[j % 2]) for j, frame in enumerate(interface.wheel_frame_names(n))]
    return tuple(out)


def vehicle_transforms(
    model: AsocModel, x: np.ndarray, *, base_pose: np.ndarray | None = None, prefix: str = ""
) -> list[Transform]:
    """Every moving transform at state ``x`` (what /tf carries): ``odom`` -> ``base_link``, then the joints.

    Parameters
    ----------
    model : AsocModel
        The vehicle's model (for the state layout and the parameters).
    x : numpy.ndarray
        The state (6 + 3n,).
    base_pose : numpy.ndarray or None
        Pose ``(X, Y, phi)`` of ``base_link`` in ``odom`` (the wheel odometry's); None: the
        state's own (ground truth).
    prefix : str
        Put before every frame name.

    Returns
    -------
    list of Transform
        ``odom`` -> ``base_link`` first, then :func:`joint_transforms` of the state.
    """
    pose, _, _, wheels = model.split(x)
    odom = odom_transform(pose if base_pose is None else base_pose, prefix)
    return [odom, *joint_transforms(model.params, model.swivel_angles(x), wheels, prefix)]


def transform_values(model: AsocModel, x: np.ndarray, out: np.ndarray, *, base_pose: np.ndarray | None = None,
                     ) -> np.ndarray:
    """:func:`vehicle_transforms`' numbers without the tuples: ``out`` (3n + 1, 7) of translation and rotation.

    Row ``k`` is transform ``k`` of :func:`vehicle_transforms` (``odom -> base_link``, then the
    joints): its translation (x, y, z) [m] and rotation (x, y, z, w), the same floats, computed
    with whole-array operations (the simulator's /tf of every state: about a fifth of the cost).
    The numbers do not depend on the frames' prefix.
    """
    pose, _, _, wheels = model.split(x)
    base = pose if base_pose is None else base_pose
    n = model.n
    half = 0.5 * float(wrap_angle(float(base[2])))
    out[0] = (float(base[0]), float(base[1]), 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
    joint_half = 0.5 * np.asarray(wrap_angle(np.concatenate((model.swivel_angles(x), wheels))))
    sin, cos = np.sin(joint_half), np.cos(joint_half)
    out[1:, :3] = _joint_translations(model.params)
    out[1:, 3:6] = 0.0
    out[1 : 1 + n, 5] = sin[:n]  # swivels: about z
    out[1 + n :, 4] = sin[n:]  # wheels: about the axle y
    out[1:, 6] = cos
    return out


@functools.lru_cache(maxsize=16)
def _joint_translations(params: VehicleParams) -> np.ndarray:
    """The joints' translations (3n, 3) [m], in joint order (read-only)."""
    out = np.array([mount for _, _, mount in _joint_frames(params, "")], dtype=float)
    out.flags.writeable = False
    return out

"""The measured state the control law needs, from one ``/odom`` and one ``/joint_states``.

:func:`read_state` turns the latest odometry and joint states (joints matched by
name once per name list, :class:`JointMap`) into a :class:`MeasuredState`
(pose, inertial velocity, absolute caster headings ``alpha_i = swivel_i + phi``,
wheel speeds) or a :class:`NoState` saying why there is none: none yet, joints
missing, too old, an unusable orientation, or a non-finite value (named by its
field or joint). It reads decoded samples (:mod:`asoc_ugv_sim.state_codec`: the
controller takes both topics raw), never rclpy's message objects.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import MIN_QUATERNION_NORM, quaternion_to_yaw
from asoc_ugv_sim.model import all_finite
from asoc_ugv_sim.state_codec import JointSample, OdometrySample

__all__ = ["JointMap", "MeasuredState", "NoState", "odom_pose", "read_state"]


@dataclass(frozen=True)
class MeasuredState:
    """The measured state the law needs, from one /odom and one /joint_states."""

    pose: np.ndarray  # (3,) X, Y, phi [m, m, rad]
    velocity: np.ndarray  # (3,) inertial Xdot, Ydot [m/s], phidot [rad/s]
    alpha: np.ndarray  # (n,) absolute caster headings [rad]
    wheel_speeds: np.ndarray  # (2n,) [rad/s]


@dataclass(frozen=True)
class NoState:
    """No valid state this tick, and why."""

    why: str
    malformed: bool = False  # joint arrays shorter than the names: only warned, not a stale state


class JointMap:
    """Indices of one vehicle's swivel and wheel joints in a ``/joint_states`` name list.

    Parameters
    ----------
    n : int
        Number of casters.
    """

    def __init__(self, n: int) -> None:
        self.swivel_names = interface.swivel_joint_names(n)
        self.wheel_names = interface.wheel_joint_names(n)
        self.names: tuple[str, ...] = ()  # the name list matched last
        self.key = b""  # its serialized bytes (JointSample.names_key)
        self.swivel_idx = np.zeros(n, dtype=np.intp)
        self.wheel_idx = np.zeros(2 * n, dtype=np.intp)
        self.ok = False  # every joint of the vehicle is in ``names``

    def match(self, names: Sequence[str]) -> str | None:
        """Match a name list (again only if it changed); return an error text if joints are missing."""
        names = tuple(names)
        if names == self.names:
            return None
        self.names = names
        index = {name: i for i, name in enumerate(names)}
        missing = [nm for nm in (*self.swivel_names, *self.wheel_names) if nm not in index]
        self.ok = not missing
        if missing:
            return f"joint_states lacks joint(s) {', '.join(missing)}: no control until they come"
        self.swivel_idx[:] = [index[nm] for nm in self.swivel_names]
        self.wheel_idx[:] = [index[nm] for nm in self.wheel_names]
        return None

    def match_sample(self, joints: JointSample) -> str | None:
        """:meth:`match` the names of a decoded message (decoded again only if their bytes changed)."""
        if joints.names_key == self.key:
            return None
        self.key = joints.names_key
        return self.match(joints.names())


def odom_pose(odom: OdometrySample | None) -> np.ndarray | None:
    """Return (X, Y, phi) of an odometry sample, or None if there is none or it is not usable."""
    if odom is None:
        return None
    try:
        yaw = quaternion_to_yaw(*odom.orientation)
    except ValueError:
        return None
    pose = np.array((odom.position[0], odom.position[1], yaw))
    return pose if np.isfinite(pose).all() else None


def _age(odom: OdometrySample, joints: JointSample, now_ns: int) -> float:
    """[s] the age at ``now_ns`` of the older of the two messages."""
    return (now_ns - min(odom.stamp_ns, joints.stamp_ns)) * 1e-9


def _yaw(odom: OdometrySample | None, joints: JointSample | None, joints_map: JointMap, now_ns: int,
         timeout: float | None) -> float | NoState:
    """Check that there are messages, fresh and with every joint; return the odometry's yaw [rad]."""
    if odom is None or joints is None:
        return NoState("no odometry or joint states yet")
    if not joints_map.ok:
        return NoState("joint_states lacks joints of this vehicle")
    if timeout is not None and _age(odom, joints, now_ns) > timeout:
        return NoState(f"odometry or joint states {_age(odom, joints, now_ns):.3f} s old (> odom_timeout "
                       f"{timeout:g} s); with the simulator in sim or lockstep mode, run with use_sim_time:=true")
    try:
        return quaternion_to_yaw(*odom.orientation)
    except ValueError as exc:
        return NoState(f"odometry orientation: {exc}")


@njit(cache=True, nogil=True)
def _measure(odom, positions, velocities, swivel_idx, wheel_idx, pose, velocity, alpha, wheels):  # noqa: ANN001, ANN202, PLR0917 (numba kernel: untyped positional arrays)
    """:func:`read_state`'s arithmetic compiled: fills the four arrays; returns False if anything is unusable.

    ``odom`` (9,): X, Y, the quaternion x, y, z, w, body v_x, v_y, w_z. The yaw is
    ``quaternion_to_yaw``'s, operation for operation (the same float); False for a
    non-finite or zero-norm quaternion or a non-finite value (the Python path then says why).
    """
    qx, qy, qz, qw = odom[2], odom[3], odom[4], odom[5]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (math.isfinite(norm) and norm >= MIN_QUATERNION_NORM):
        return False
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = odom[6], odom[7]
    pose[0], pose[1], pose[2] = odom[0], odom[1], yaw
    velocity[0], velocity[1], velocity[2] = c * vx - s * vy, s * vx + c * vy, odom[8]
    ok = True
    for j in range(3):
        ok = ok and math.isfinite(pose[j]) and math.isfinite(velocity[j])
    for i in range(swivel_idx.shape[0]):
        alpha[i] = positions[swivel_idx[i]] + yaw
        ok = ok and math.isfinite(alpha[i])
    for i in range(wheel_idx.shape[0]):
        wheels[i] = velocities[wheel_idx[i]]
        ok = ok and math.isfinite(wheels[i])
    return ok


def read_state(
    odom: OdometrySample | None, joints: JointSample | None, joints_map: JointMap, now_ns: int,
    timeout: float | None,
) -> MeasuredState | NoState:
    """Read the measured state from the latest messages (compiled; why there is none: :func:`_read_state`).

    Parameters
    ----------
    odom, joints : OdometrySample, JointSample or None
        The latest of each, decoded (None: none yet); ``joints``' names matched by ``joints_map``.
    joints_map : JointMap
        Joint indices of the vehicle in ``joints``.
    now_ns : int
        [ns] the time of the tick, for the age check.
    timeout : float or None
        [s] the oldest stamp accepted (None: no age check, as in lock-step).
    """
    if odom is None or joints is None or not joints_map.ok:
        return _read_state(odom, joints, joints_map, now_ns, timeout)
    if timeout is not None and _age(odom, joints, now_ns) > timeout:
        return _read_state(odom, joints, joints_map, now_ns, timeout)  # (too old: it says how old)
    n = joints_map.swivel_idx.shape[0]
    count = len(joints_map.names)
    if joints.position.shape[0] != count or joints.velocity.shape[0] != count:
        return _read_state(odom, joints, joints_map, now_ns, timeout)
    pose, velocity, alpha, wheels = np.empty(3), np.empty(3), np.empty(n), np.empty(2 * n)
    values = np.array((*odom.position[:2], *odom.orientation, *odom.linear[:2], odom.angular[2]))
    if _measure(values, joints.position, joints.velocity, joints_map.swivel_idx, joints_map.wheel_idx,
                pose, velocity, alpha, wheels):
        return MeasuredState(pose=pose, velocity=velocity, alpha=alpha, wheel_speeds=wheels)
    return _read_state(odom, joints, joints_map, now_ns, timeout)


def _read_state(
    odom: OdometrySample | None, joints: JointSample | None, joints_map: JointMap, now_ns: int,
    timeout: float | None,
) -> MeasuredState | NoState:
    """:func:`read_state` in Python: the same state, and the reason when there is none."""
    yaw = _yaw(odom, joints, joints_map, now_ns, timeout)
    if isinstance(yaw, NoState):
        return yaw
    x, y, _ = odom.position  # type: ignore[union-attr]
    vx, vy, _ = odom.linear  # type: ignore[union-attr]  # base_link (REP 105) -> odom
    c, s = math.cos(yaw), math.sin(yaw)
    pos = joints.position  # type: ignore[union-attr]
    vel = joints.velocity  # type: ignore[union-attr]
    if pos.shape[0] != len(joints_map.names) or vel.shape[0] != len(joints_map.names):
        return NoState("joint_states without positions or velocities for every joint", malformed=True)
    state = MeasuredState(
        pose=np.array((x, y, yaw)),
        velocity=np.array((c * vx - s * vy, s * vx + c * vy, odom.angular[2])),  # type: ignore[union-attr]
        alpha=pos[joints_map.swivel_idx] + yaw,
        wheel_speeds=vel[joints_map.wheel_idx],
    )
    if not all_finite(state.pose, state.velocity, state.alpha, state.wheel_speeds):
        return NoState(_non_finite(odom, pos, vel, joints_map))
    return state


def _non_finite(odom: OdometrySample, pos: np.ndarray, vel: np.ndarray, joints_map: JointMap) -> str:
    """Name the input that is not finite by its message, field or joint (the slow path)."""
    (x, y, _), (vx, vy, _), wz = odom.position, odom.linear, odom.angular[2]
    if not (math.isfinite(x) and math.isfinite(y)):
        return f"/odom pose.position (x {x!r}, y {y!r}) is not finite"
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        return (f"/odom twist (linear.x {vx!r}, linear.y {vy!r}, "
                f"angular.z {wz!r}) is not finite")
    for what, values, idx, names in (("position", pos, joints_map.swivel_idx, joints_map.swivel_names),
                                     ("velocity", vel, joints_map.wheel_idx, joints_map.wheel_names)):
        bad = ~np.isfinite(values[idx])
        if bad.any():
            i = int(np.argmax(bad))
            return f"/joint_states {what} of {names[i]} is not finite ({float(values[idx][i])!r})"
    return "odometry or joint states not finite"

"""Velocity commands (``cmd_vel``), ROS-free: a body velocity turned into a reference to track.

A command is the body velocity ``vx, vy`` [m/s] (``base_link``) and yaw rate
``wz`` [rad/s], clipped to ``max_speed`` (the vector's norm) and ``max_yaw_rate``.
:class:`VelocityCommand` makes a :class:`~asoc_ugv_control.trajectory.Reference`
for the inverse-dynamics law from it, each control tick:

* the reference starts at the measured pose and body velocity (no step at the switch);
* its body velocity ``u = (vx, vy)`` ramps to the command along the straight line
  between them at ``max_accel`` [m/s^2] at most (the vector's norm), its yaw rate at
  ``max_yaw_accel`` [rad/s^2]; the ramp's acceleration at a tick is what reaches the
  command within one ``period`` [s], bounded by those limits;
* its pose integrates the velocity between ticks with the mean body velocity and yaw
  rate of the interval along an arc: exact for a constant command, and for a ramp of
  the speed without turning;
* the inertial velocity is ``R(phi) u`` and the acceleration
  ``R(phi) (du/dt + wz (-u_y, u_x))`` (the centripetal term of a turning body frame);
* a command older than ``timeout`` [s] (ros2_controllers' ``cmd_vel_timeout``) ends
  the mode: :meth:`VelocityCommand.update` returns None and the node starts the
  active stop.

Times are the control clock's [ns]: the age of a command is counted from its
receipt, so that a sender on another clock (a teleop on the wall clock to a
lock-step controller) is timed correctly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asoc_ugv_sim.model import wrap_angle

from .trajectory import Reference

__all__ = ["VelocityCommand", "VelocityCommandError", "VelocityLimits"]


_SMALL_TURN = 1e-9  # [rad] below this turn in one step the arc is a straight line (to second order)


class VelocityCommandError(ValueError):
    """A velocity command that cannot be taken (a non-finite component)."""


@dataclass(frozen=True)
class VelocityLimits:
    """The limits and timing of velocity commands (the controller's parameters of the same names)."""

    max_speed: float = 5.0  # [m/s] norm of (vx, vy)
    max_yaw_rate: float = 10.0  # [rad/s]
    max_accel: float = 1.0  # [m/s^2] of the ramp, norm
    max_yaw_accel: float = 2.0  # [rad/s^2] of the ramp
    timeout: float = 0.5  # [s] a command older than this ends the mode
    period: float = 0.005  # [s] control period: the ramp reaches the command within one


def _rot(phi: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array((c * v[0] - s * v[1], s * v[0] + c * v[1]))


def _ramp(gap: np.ndarray, limit: float, dt: float) -> np.ndarray:
    """The step of a vector ``gap`` toward 0 within ``limit * dt`` (its norm), as a vector."""
    norm = float(np.hypot(*gap)) if gap.shape == (2,) else abs(float(gap[0]))
    if norm <= limit * dt or norm == 0.0:
        return gap.copy()
    return gap * (limit * dt / norm)


def arc_step(phi: float, u: np.ndarray, w: float, dt: float) -> np.ndarray:
    """Inertial displacement ``(dX, dY)`` [m] over ``dt`` [s] with body velocity ``u`` and yaw rate ``w``.

    Starting at heading ``phi`` [rad]; exact for constant ``u`` [m/s] and ``w`` [rad/s].
    """
    a = w * dt
    if abs(a) < _SMALL_TURN:
        s, c = dt, 0.5 * w * dt * dt  # sin(a) / w, (1 - cos(a)) / w to second order
    else:
        s, c = math.sin(a) / w, (1.0 - math.cos(a)) / w
    body = np.array((s * u[0] - c * u[1], c * u[0] + s * u[1]))
    return _rot(phi, body)


class VelocityCommand:
    """The reference of velocity commands; see the module docstring.

    Parameters
    ----------
    limits : VelocityLimits
        Speed and acceleration limits, the timeout and the control period.
    """

    def __init__(self, limits: VelocityLimits) -> None:
        self.limits = limits
        self._cmd = np.zeros(3)  # [m/s, m/s, rad/s] the command, clipped
        self._cmd_ns: int | None = None  # [ns] when it was received; None: no command (mode off)
        self._pose: np.ndarray | None = None  # [m, m, rad] the reference pose; None: not started yet
        self._u = np.zeros(2)  # [m/s] its body velocity
        self._w = 0.0  # [rad/s] its yaw rate
        self._t_ns = 0  # [ns] time of the reference

    @property
    def active(self) -> bool:
        """Whether velocity commands drive the vehicle (a command came and the mode did not end)."""
        return self._cmd_ns is not None

    @property
    def command(self) -> np.ndarray:
        """The command in force ``vx, vy [m/s], wz [rad/s]`` (clipped)."""
        return self._cmd.copy()

    def set_command(self, vx: float, vy: float, wz: float, now_ns: int) -> str | None:
        """Take a command received at ``now_ns`` [ns]; returns a note if it was clipped to the limits.

        Raises
        ------
        VelocityCommandError
            A non-finite component (the command in force stays).
        """
        cmd = np.array((vx, vy, wz), dtype=float)
        if not np.isfinite(cmd).all():
            raise VelocityCommandError(f"velocity command not finite: {cmd.tolist()}")
        lim = self.limits
        notes = []
        speed = math.hypot(cmd[0], cmd[1])
        if speed > lim.max_speed:
            cmd[:2] *= lim.max_speed / speed
            notes.append(f"speed {speed:.3g} m/s clipped to max_speed {lim.max_speed:g} m/s")
        if abs(cmd[2]) > lim.max_yaw_rate:
            notes.append(f"yaw rate {cmd[2]:.3g} rad/s clipped to max_yaw_rate {lim.max_yaw_rate:g} rad/s")
            cmd[2] = math.copysign(lim.max_yaw_rate, cmd[2])
        self._cmd = cmd
        self._cmd_ns = now_ns
        return "; ".join(notes) or None

    def end(self) -> None:
        """Leave the mode (a path took over, the command timed out, an abort)."""
        self._cmd_ns = None
        self._pose = None

    def update(self, now_ns: int, pose: np.ndarray, velocity: np.ndarray) -> Reference | None:
        """One tick: the reference at ``now_ns`` [ns], or None when the command is older than the timeout.

        Parameters
        ----------
        now_ns : int
            [ns] the control time.
        pose : ndarray (3,)
            The measured ``X [m], Y [m], phi [rad]`` (the start of the reference).
        velocity : ndarray (3,)
            The measured inertial ``Xdot, Ydot [m/s], phidot [rad/s]`` (likewise).
        """
        if self._cmd_ns is None:
            return None
        lim = self.limits
        if (now_ns - self._cmd_ns) * 1e-9 > lim.timeout:
            self.end()
            return None
        if self._pose is None:  # start where the vehicle is, at its velocity
            self._pose = np.array(pose, dtype=float).reshape(3)
            self._u = _rot(-float(self._pose[2]), np.asarray(velocity[:2], dtype=float))
            self._w = float(velocity[2])
        else:
            dt = max(0.0, (now_ns - self._t_ns) * 1e-9)
            u1 = self._u + _ramp(self._cmd[:2] - self._u, lim.max_accel, dt)
            w1 = self._w + float(_ramp(np.array([self._cmd[2] - self._w]), lim.max_yaw_accel, dt)[0])
            um, wm = 0.5 * (self._u + u1), 0.5 * (self._w + w1)
            self._pose[:2] += arc_step(float(self._pose[2]), um, wm, dt)
            self._pose[2] = float(wrap_angle(self._pose[2] + wm * dt))
            self._u, self._w = u1, w1
        self._t_ns = now_ns
        return self.reference()

    def reference(self) -> Reference:
        """The reference now: pose, inertial velocity and acceleration (the ramp toward the command)."""
        lim = self.limits
        if self._pose is None:
            raise VelocityCommandError("no reference yet: update() starts it")
        phi = float(self._pose[2])
        du = _ramp(self._cmd[:2] - self._u, lim.max_accel, lim.period) / lim.period  # [m/s^2]
        dw = float(_ramp(np.array([self._cmd[2] - self._w]), lim.max_yaw_accel, lim.period)[0]) / lim.period
        u, w = self._u, self._w
        vel = np.array((*_rot(phi, u), w))
        acc = np.array((*_rot(phi, du + w * np.array((-u[1], u[0]))), dw))
        return Reference(self._pose.copy(), vel, acc)

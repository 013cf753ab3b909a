"""The active stop: a reference that brings the vehicle to rest from where it is, then holds it.

Every abort, cancel and empty path ends in a :class:`StopProfile`: from the
measured pose ``p0`` and velocity ``v0`` it decelerates along the current
velocity at ``max_decel`` [m/s^2] (the yaw rate likewise at ``max_yaw_decel``
[rad/s^2]) to rest and holds the pose it comes to:

    p(t) = p0 + v0 t - a t^2 / 2 * v0 / |v0|     for t < |v0| / a,

the rest pose ``p0 + v0 |v0| / (2 a)`` after (stopping distance ``|v0|^2 /
(2 a)``). Holding the measured pose instead (zero velocity at once) asks the law
for an infinite deceleration: under a torque limit it overshoots and reverses.
ROS-free; the reference is a :class:`~asoc_ugv_control.trajectory.Reference`.
"""

from __future__ import annotations

import math

import numpy as np

from .trajectory import Reference

__all__ = ["StopProfile", "StopProfileError"]


class StopProfileError(ValueError):
    """A stop profile asked for with a non-finite start or a deceleration that is not > 0."""


class StopProfile:
    """Decelerate from ``pose``/``velocity`` to rest along the current velocity, then hold.

    Parameters
    ----------
    pose : ndarray (3,)
        ``X [m], Y [m], phi [rad]`` where the stop begins.
    velocity : ndarray (3,)
        Inertial ``Xdot [m/s], Ydot [m/s], phidot [rad/s]`` at that moment.
    max_decel : float
        [m/s^2] linear deceleration, > 0.
    max_yaw_decel : float
        [rad/s^2] yaw deceleration, > 0.

    Raises
    ------
    StopProfileError
        A non-finite pose or velocity, or a deceleration that is not finite and > 0.
    """

    def __init__(self, pose: np.ndarray, velocity: np.ndarray, max_decel: float, max_yaw_decel: float) -> None:
        p0 = np.array(pose, dtype=float).reshape(3)
        v0 = np.array(velocity, dtype=float).reshape(3)
        if not (np.isfinite(p0).all() and np.isfinite(v0).all()):
            raise StopProfileError(f"stop from a non-finite state: pose {p0.tolist()}, velocity {v0.tolist()}")
        for name, value in (("max_decel", max_decel), ("max_yaw_decel", max_yaw_decel)):
            if not (math.isfinite(value) and value > 0.0):
                raise StopProfileError(f"{name} must be finite and > 0, got {value!r}")
        self.start = p0
        self.speed = float(math.hypot(v0[0], v0[1]))  # [m/s] |v0|
        self.yaw_rate = float(v0[2])  # [rad/s]
        # unit vector of the deceleration (opposite to it): along the current velocity
        self._u = v0[:2] / self.speed if self.speed > 0.0 else np.zeros(2)
        self._a = float(max_decel)
        self._ay = float(max_yaw_decel)
        self.linear_time = self.speed / self._a  # [s] until the translation is at rest
        self.yaw_time = abs(self.yaw_rate) / self._ay  # [s] until the rotation is at rest
        self.duration = max(self.linear_time, self.yaw_time)  # [s]
        self.distance = self.speed * self.speed / (2.0 * self._a)  # [m] v^2 / (2 a)
        self.yaw_distance = self.yaw_rate * abs(self.yaw_rate) / (2.0 * self._ay)  # [rad], signed
        self.rest = self.start + np.array((*(self.distance * self._u), self.yaw_distance))
        self._at_rest = Reference(self.rest, np.zeros(3), np.zeros(3))

    def sample(self, t: float) -> Reference:
        """Return the reference ``t`` [s] after the stop began (``t < 0`` counts as 0)."""
        if t >= self.duration:
            return self._at_rest
        t = max(t, 0.0)
        pos = self.start.copy()
        vel = np.zeros(3)
        acc = np.zeros(3)
        if t < self.linear_time:
            s = self.speed * t - 0.5 * self._a * t * t  # [m] along u
            pos[:2] += s * self._u
            vel[:2] = (self.speed - self._a * t) * self._u
            acc[:2] = -self._a * self._u
        else:
            pos[:2] = self.rest[:2]
        if t < self.yaw_time:
            sign = math.copysign(1.0, self.yaw_rate)
            pos[2] += self.yaw_rate * t - 0.5 * sign * self._ay * t * t
            vel[2] = self.yaw_rate - sign * self._ay * t
            acc[2] = -sign * self._ay
        else:
            pos[2] = self.rest[2]
        return Reference(pos, vel, acc)

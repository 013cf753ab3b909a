"""Smooth pieces of a reference, ROS-free: cubic splines through timed samples, quintic lead-ins.

Sampled curve or polyline
    A timed path is either the samples of a smooth curve (a planner's output,
    poses every few tens of milliseconds) or a sparse polyline whose corners
    are meant (a square, a staircase). :func:`is_sampled_curve` tells them
    apart, pose by pose: interior pose ``k`` is a *corner* if

    * the direction of travel turns there by more than ``MAX_TURN`` (20 deg,
      the angle :meth:`~asoc_ugv_control.trajectory.Trajectory.corner_times`
      also uses), counted where both neighbouring segments move;
    * or the linear velocity changes by more than ``MAX_RATIO`` (50 %) of the
      larger neighbouring speed plus what ``max_accel`` gives over the mean
      duration ``dt`` of the two segments (a dwell, a stop, a speed step);
    * or the yaw rate changes likewise (``max_yaw_accel``).

    A path with no corner (and at least three poses) is a sampled curve. The
    rule depends on the spacing through ``dt`` only: a curve sampled every
    20 ms turns by a fraction of a degree per pose and changes its velocity
    by ``|a| dt``, a square turns by 90 degrees whatever its spacing.

Cubic spline (:class:`SplineBody`)
    A sampled curve is interpolated by a cubic spline (scipy's
    ``CubicSpline``, "not-a-knot" ends) in ``x``, ``y`` and unwrapped yaw
    over the stamps: it passes every pose at its stamp, and its acceleration
    is continuous (piecewise linear in time), so that a controller sampling it
    at 200 Hz sees no pulses between the samples.

Quintic pieces (:class:`Quintic`, :func:`shortest_quintic`)
    Lead-ins and lead-outs join two states ``(position, velocity,
    acceleration)`` with a quintic polynomial in time per coordinate (the
    minimum-jerk form of a Hermite segment: position, velocity and
    acceleration are continuous at both ends). :func:`shortest_quintic`
    finds the shortest duration whose sampled peaks keep the limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.interpolate import CubicSpline

from ._path_kernels import spline_at

__all__ = ["Quintic", "SplineBody", "is_sampled_curve", "shortest_join", "shortest_quintic"]

MAX_TURN = math.radians(20.0)  # [rad] a larger turn of the direction of travel at a pose is a corner
_MOVING = 1e-6  # [m/s] a segment slower than this has no direction of travel
_MIN_CURVE = 3  # poses: fewer are a polyline (a line or nothing)
MAX_RATIO = 0.5  # [-] a larger velocity change (relative to the faster neighbour) is a corner
_TAU = np.linspace(0.0, 1.0, 65)  # normalised time at which the peaks of a quintic are sampled
_GROWTH = 1.04  # [-] ratio between consecutive durations tried by shortest_quintic
_T_MIN = 1e-3  # [s] shortest duration tried
_T_MAX = 1e4  # [s] longest duration tried


def _corners(p: np.ndarray, t: np.ndarray, max_accel: float, max_yaw_accel: float) -> np.ndarray:
    """Boolean (K - 2,): which interior poses are corners by the rule of the module docstring."""
    dt = np.diff(t)
    v = np.diff(p, axis=0) / dt[:, None]
    vin, vout = v[:-1], v[1:]
    dt_mean = 0.5 * (dt[:-1] + dt[1:])
    sin = np.hypot(vin[:, 0], vin[:, 1])
    sout = np.hypot(vout[:, 0], vout[:, 1])
    cross = vin[:, 0] * vout[:, 1] - vin[:, 1] * vout[:, 0]
    dot = vin[:, 0] * vout[:, 0] + vin[:, 1] * vout[:, 1]
    moving = np.minimum(sin, sout) > _MOVING
    turn = moving & (np.abs(np.arctan2(cross, dot)) > MAX_TURN)
    dv = np.hypot(vout[:, 0] - vin[:, 0], vout[:, 1] - vin[:, 1])
    jump = dv > MAX_RATIO * np.maximum(sin, sout) + max_accel * dt_mean
    dw = np.abs(vout[:, 2] - vin[:, 2])
    yaw_jump = dw > MAX_RATIO * np.maximum(np.abs(vin[:, 2]), np.abs(vout[:, 2])) + max_yaw_accel * dt_mean
    return turn | jump | yaw_jump


def is_sampled_curve(poses: np.ndarray, times: np.ndarray, max_accel: float, max_yaw_accel: float) -> bool:
    """Whether timed ``poses`` (K, 3) at strictly increasing ``times`` (K,) [s] sample a smooth curve.

    See the module docstring for the rule; yaw must be unwrapped.
    """
    if poses.shape[0] < _MIN_CURVE:
        return False
    return not bool(_corners(poses, times, max_accel, max_yaw_accel).any())


def _horner(c: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative of cubics ``c`` (4, T, 3) (highest power first) at ``dx`` (T,)."""
    d = dx[:, None]
    pos = ((c[0] * d + c[1]) * d + c[2]) * d + c[3]
    vel = (3.0 * c[0] * d + 2.0 * c[1]) * d + c[2]
    acc = 6.0 * c[0] * d + 2.0 * c[1]
    return pos, vel, acc


class SplineBody:
    """Cubic spline through poses (K, 3) at path times (K,) [s] from 0; evaluated on ``[0, length]``.

    Before path time 0 it is the first pose at rest, after ``length`` the last pose at rest
    (a trajectory leads in and out with :class:`Quintic` pieces where the curve moves there).
    """

    def __init__(self, times: np.ndarray, poses: np.ndarray) -> None:
        spline = CubicSpline(times, poses, axis=0, bc_type="not-a-knot")
        self._x = np.ascontiguousarray(spline.x)  # (K,) [s] breakpoints
        self._c = np.ascontiguousarray(spline.c)  # (4, K - 1, 3) coefficients, highest power first
        self.knot_times = self._x.copy()
        self.knots = np.array(poses, dtype=float)
        self.length = float(self._x[-1])  # [s] path time of the last pose

    def many(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (T, 3), at path times ``s`` (T,) [s]."""
        i = np.clip(np.searchsorted(self._x, s, side="right") - 1, 0, self._x.shape[0] - 2)
        pos, vel, acc = _horner(self._c[:, i, :], s - self._x[i])
        before, after = s < 0.0, s > self.length
        pos[before] = self.knots[0]
        pos[after] = self.knots[-1]
        vel[before | after] = 0.0
        acc[before | after] = 0.0
        return pos, vel, acc

    def scalar(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (3,), at path time ``s`` [s]."""
        if s < 0.0 or s > self.length:
            return self.knots[0 if s < 0.0 else -1].copy(), np.zeros(3), np.zeros(3)
        return spline_at(self._x, self._c, float(s))  # (compiled: the numpy of many, point by point)

    def end_states(self) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """((p, v, a) at path time 0, (p, v, a) at the last pose)."""
        return self.scalar(0.0), self.scalar(self.length)


def _coefficients(start: tuple[np.ndarray, ...], end: tuple[np.ndarray, ...], duration: np.ndarray) -> np.ndarray:
    """Power-basis coefficients (D, 6, 3) of the quintics joining ``start`` to ``end`` in each ``duration`` (D,)."""
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in start)
    p1, v1, a1 = (np.asarray(x, dtype=float) for x in end)
    big_t = np.asarray(duration, dtype=float).reshape(-1, 1)
    d = p1 - p0
    c = np.empty((big_t.shape[0], 6, 3))
    c[:, 0] = p0
    c[:, 1] = v0
    c[:, 2] = 0.5 * a0
    c[:, 3] = (20.0 * d - (8.0 * v1 + 12.0 * v0) * big_t - (3.0 * a0 - a1) * big_t**2) / (2.0 * big_t**3)
    c[:, 4] = (-30.0 * d + (14.0 * v1 + 16.0 * v0) * big_t + (3.0 * a0 - 2.0 * a1) * big_t**2) / (2.0 * big_t**4)
    c[:, 5] = (12.0 * d - 6.0 * (v1 + v0) * big_t + (a1 - a0) * big_t**2) / (2.0 * big_t**5)
    return c


def _eval(c: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration of coefficients ``c`` (..., 6, 3) at local times ``u`` (..., T)."""
    powers = u[..., None] ** np.arange(6)  # (..., T, 6)
    pos = np.einsum("...tk,...kj->...tj", powers, c)
    dpow = np.zeros_like(powers)
    dpow[..., 1:] = powers[..., :-1] * np.arange(1, 6)
    vel = np.einsum("...tk,...kj->...tj", dpow, c)
    ddpow = np.zeros_like(powers)
    ddpow[..., 2:] = powers[..., :-2] * (np.arange(2, 6) * np.arange(1, 5))
    acc = np.einsum("...tk,...kj->...tj", ddpow, c)
    return pos, vel, acc


class Quintic:
    """A quintic piece from ``start`` at ``t0`` [s] to ``end`` at ``t0 + duration``; states are (p, v, a) (3,)."""

    def __init__(self, t0: float, duration: float, start: tuple[np.ndarray, ...], end: tuple[np.ndarray, ...]) -> None:
        self.t0 = float(t0)
        self.duration = float(duration)
        self.t1 = self.t0 + self.duration
        self._c = _coefficients(start, end, np.array([self.duration]))[0]  # (6, 3)

    def many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (T, 3), at times ``t`` (T,) [s] within the piece."""
        return _eval(self._c, np.clip(t - self.t0, 0.0, self.duration))

    def scalar(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (3,), at time ``t`` [s] within the piece."""
        u = min(max(t - self.t0, 0.0), self.duration)
        c = self._c
        pos = ((((c[5] * u + c[4]) * u + c[3]) * u + c[2]) * u + c[1]) * u + c[0]
        vel = (((5.0 * c[5] * u + 4.0 * c[4]) * u + 3.0 * c[3]) * u + 2.0 * c[2]) * u + c[1]
        acc = ((20.0 * c[5] * u + 12.0 * c[4]) * u + 6.0 * c[3]) * u + 2.0 * c[2]
        return pos, vel, acc


def _within(vel: np.ndarray, acc: np.ndarray, limits: tuple[float, float, float, float]) -> np.ndarray:
    """Boolean (D,): which of the sampled quintics (D, T, 3) keep speed, accel, yaw rate, yaw accel limits."""
    v_max, a_max, w_max, dw_max = limits
    tol = 1.0 + 1e-9
    return (
        (np.hypot(vel[..., 0], vel[..., 1]).max(axis=1) <= v_max * tol)
        & (np.hypot(acc[..., 0], acc[..., 1]).max(axis=1) <= a_max * tol)
        & (np.abs(vel[..., 2]).max(axis=1) <= w_max * tol)
        & (np.abs(acc[..., 2]).max(axis=1) <= dw_max * tol)
    )


def _durations(t_min: float) -> np.ndarray:
    n = math.ceil(math.log(_T_MAX / _T_MIN) / math.log(_GROWTH)) + 1
    grid = _T_MIN * _GROWTH ** np.arange(n)
    if t_min <= 0.0:
        return grid
    return np.concatenate(([t_min], grid[grid > t_min]))


def shortest_join(
    start: tuple[np.ndarray, ...],
    target: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    limits: tuple[float, float, float, float],
    t_min: float = 0.0,
) -> tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Find the shortest quintic from ``start`` at time 0 to a moving ``target`` within ``limits``.

    ``target(T)`` gives the states (D, 3) each to be reached at the times ``T``
    (D,) [s]; ``limits`` is ``(max_speed [m/s], max_accel [m/s^2],
    max_yaw_rate [rad/s], max_yaw_accel [rad/s^2])``, checked at 65 instants of
    each candidate. The candidates are ``t_min`` and then durations growing
    geometrically (4 % apart) from 1 ms to 10^4 s. If none keeps the speed
    limits (a boundary velocity above them), the first that keeps the
    acceleration limits is taken; if none does, the longest.

    Returns
    -------
    duration : float
        [s] of the quintic.
    end : (p, v, a)
        The target state it reaches, each (3,).
    """
    durations = _durations(t_min)
    ends = target(durations)
    c = _coefficients(start, ends, durations)
    _, vel, acc = _eval(c, _TAU[None, :] * durations[:, None])
    ok = _within(vel, acc, limits)
    if not ok.any():
        ok = _within(vel, acc, (math.inf, limits[1], math.inf, limits[3]))
    i = int(np.argmax(ok)) if ok.any() else durations.shape[0] - 1
    return float(durations[i]), (ends[0][i], ends[1][i], ends[2][i])


def shortest_quintic(
    start: tuple[np.ndarray, ...],
    end: tuple[np.ndarray, ...],
    limits: tuple[float, float, float, float],
) -> float:
    """Find the shortest duration [s] of a quintic from ``start`` to the fixed state ``end`` within ``limits``.

    See :func:`shortest_join`.
    """
    def fixed(durations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        shape = (durations.shape[0], 3)
        return tuple(np.broadcast_to(np.asarray(x, dtype=float), shape) for x in end)  # type: ignore[return-value]

    return shortest_join(start, fixed, limits)[0]

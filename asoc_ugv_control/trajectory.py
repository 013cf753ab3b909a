"""Reference trajectories from a list of poses (what ``nav_msgs/Path`` carries), ROS-free.

A path is a sequence of poses ``(x [m], y [m], yaw [rad])`` with optional
stamps. :class:`Trajectory` turns it into a reference ``X_d(t)``,
``Xdot_d(t)``, ``Xddot_d(t)`` for the controllers of eqs. (32)-(34).

Timing
    If the stamps are given and strictly increasing, they are the timing:
    pose ``k`` is due ``stamps[k] - stamps[0]`` seconds after the first
    (shifted by the start ramp in ``"blend"`` mode, see below). Otherwise
    (no stamps, all zero as many tools publish them, or any repeated or
    decreasing stamp) the poses are timed at ``nominal_speed`` [m/s]: each
    segment lasts ``max(length / nominal_speed, |yaw change| /
    nominal_yaw_rate)``, so a pure turn on the spot is timed by
    ``nominal_yaw_rate`` [rad/s] and no segment turns faster than that.
    Between poses, ``(x, y, yaw)`` move along straight lines at constant
    rates; yaw comes from each pose, unwrapped (``np.unwrap``), so that a path
    crossing +-pi turns the short way and the reference never jumps.
    Before the start the reference is the first pose at rest; after
    :attr:`Trajectory.duration`, the last pose at rest.

Corners (velocity discontinuities), two modes
    ``"impulse"``: corners as given. The velocity is piecewise constant and
    jumps exactly at the pose's time (:meth:`Trajectory.sample` is
    right-continuous: at a corner's time it returns the outgoing velocity).
    The feed-forward acceleration is zero everywhere: the impulse the jump
    would take is *not* represented, a controller meets it as a velocity
    error. The reference leaves the first pose already at the first
    segment's velocity at ``t = 0`` and stops dead at the last pose. This is
    the paper's step trajectory.

    ``"blend"``: continuous velocity, bounded acceleration.

    * Each interior velocity jump ``dV`` at pose ``k`` is replaced by a
      constant-acceleration ramp of duration ``T_k = max(|dV_xy| /
      max_accel, |dV_yaw| / max_yaw_accel)`` centred on the pose's time (a
      parabolic blend; the path cuts the corner by ``|dV_xy| T_k / 8``). A
      ramp may take at most half of each neighbouring segment, so that ramps
      never overlap; where segments are too short ``T_k`` is shortened and
      the acceleration exceeds ``max_accel``. On a finely sampled smooth curve
      that happens only where the curve's own centripetal acceleration
      ``v^2 / R`` exceeds ``max_accel``.
    * The start and the stop are a time scaling ``sigma(t)`` of that
      trajectory: the progress rate ``dsigma/dt`` ramps linearly from 0 to 1
      over ``T_r = max(v_max / max_accel, w_max / max_yaw_accel)`` (``v_max``,
      ``w_max``: the fastest segment), cruises at 1, and ramps down to 0 over
      ``T_r`` at the end (a path too short to reach full rate is run with a
      triangular rate profile, slower throughout). The reference follows the
      path exactly during the ramps, at rest at ``t = 0``, and reaches each
      timed pose :attr:`Trajectory.time_offset` ``= T_r / 2`` later than its
      stamp (``t = stamps[k] - stamps[0] + T_r / 2``, full-rate case).

    :attr:`Trajectory.peak_acceleration` reports the largest linear
    acceleration of a corner ramp or of the start/stop ramp.

Degenerate input
    No poses, a wrong shape, or a non-finite value anywhere (poses or stamps)
    raise :class:`TrajectoryError` naming the pose index. One pose (or poses
    that all repeat the first) is a trajectory of duration 0 that holds it.
    Untimed, consecutive repeated poses are dropped; with valid stamps a
    repeated pose is a dwell (the reference waits there) and is kept.

Cost
    Building is vectorised (100 000 poses in a few tens of milliseconds);
    :meth:`Trajectory.sample` is O(log N) (``np.searchsorted``), about ten
    microseconds, for a controller sampling at 200 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["CornerMode", "Reference", "Trajectory", "TrajectoryError"]

CornerMode = Literal["blend", "impulse"]
_CORNERS = ("blend", "impulse")
_REPEAT_TOL = 1e-9  # [m] and [rad]: consecutive poses closer than this in x, y and yaw repeat
_POSE_COLUMNS = 3  # x [m], y [m], yaw [rad]
_MIN_CORNER_POSES = 3  # a corner is an interior pose: there is one from three poses on


class TrajectoryError(ValueError):
    """The poses, stamps or timing parameters cannot make a trajectory; the message says why."""


@dataclass(frozen=True)
class Reference:
    """The desired state at one time, inertial frame.

    Attributes
    ----------
    position : ndarray (3,)
        ``X_d [m], Y_d [m], phi_d [rad]`` (phi unwrapped, continuous).
    velocity : ndarray (3,)
        ``Xdot_d [m/s], Ydot_d [m/s], phidot_d [rad/s]``.
    acceleration : ndarray (3,)
        ``Xddot_d [m/s^2], Yddot_d [m/s^2], phiddot_d [rad/s^2]``.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _positive(name: str, value: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TrajectoryError(f"{name} [{unit}] must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise TrajectoryError(f"{name} [{unit}] must be finite and > 0, got {value!r}")
    return value


def _first_bad_row(a: np.ndarray) -> int:
    bad = ~np.isfinite(a)
    if bad.ndim > 1:
        bad = bad.any(axis=1)
    return int(np.argmax(bad))


class _RateProfile:
    """Time scaling ``sigma(t)`` with a linear ramp of ``dsigma/dt`` over ``ramp`` [s] at both ends.

    ``sigma`` runs over ``[0, length]`` [s of path time]; ``dsigma/dt`` goes
    0 -> ``peak`` -> 0 with slope ``1 / ramp``, ``peak = min(1, sqrt(length / ramp))``.
    ``ramp = 0`` is the identity (``sigma = t``).
    """

    def __init__(self, length: float, ramp: float) -> None:
        self.length = length
        self.ramp = ramp
        if ramp > 0.0 and length > 0.0:
            self.peak = min(1.0, math.sqrt(length / ramp))
            self.t_up = ramp * self.peak  # [s] end of the ramp up
            cruise = (length - ramp * self.peak**2) / self.peak
            self.t_down = self.t_up + cruise  # [s] start of the ramp down
            self.total = self.t_down + self.t_up
        else:
            self.peak = 1.0
            self.t_up = self.t_down = 0.0
            self.total = length

    def scalar(self, t: float) -> tuple[float, float, float]:
        """(sigma, dsigma/dt, d2sigma/dt2) at ``t`` [s]."""
        if self.ramp <= 0.0 or self.length <= 0.0:
            return t, 1.0, 0.0
        r = self.ramp
        if t < 0.0:
            return 0.0, 0.0, 0.0
        if t < self.t_up:
            return t * t / (2.0 * r), t / r, 1.0 / r
        if t < self.t_down:
            return 0.5 * r * self.peak**2 + self.peak * (t - self.t_up), self.peak, 0.0
        if t < self.total:
            u = self.total - t
            return self.length - u * u / (2.0 * r), u / r, -1.0 / r
        return self.length, 0.0, 0.0

    def many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`scalar`."""
        if self.ramp <= 0.0 or self.length <= 0.0:
            return t.copy(), np.ones_like(t), np.zeros_like(t)
        r = self.ramp
        up = (t >= 0.0) & (t < self.t_up)
        cruise = (t >= self.t_up) & (t < self.t_down)
        down = (t >= self.t_down) & (t < self.total)
        after = t >= self.total
        u = self.total - t
        sigma = np.where(up, t * t / (2.0 * r), 0.0)
        sigma = np.where(cruise, 0.5 * r * self.peak**2 + self.peak * (t - self.t_up), sigma)
        sigma = np.where(down, self.length - u * u / (2.0 * r), sigma)
        sigma = np.where(after, self.length, sigma)
        rate = np.where(up, t / r, 0.0)
        rate = np.where(cruise, self.peak, rate)
        rate = np.where(down, u / r, rate)
        rate2 = np.where(up, 1.0 / r, 0.0)
        rate2 = np.where(down, -1.0 / r, rate2)
        return sigma, rate, rate2


class Trajectory:
    """A reference ``X_d(t)`` through poses; build it with :meth:`from_poses`.

    Internally: ``K`` knots (the kept poses) at path times ``s_k`` [s], the
    segment velocities between them, and at each interior knot a blend
    half-width ``h_k`` [s] (all zero in ``"impulse"`` mode). On a segment the
    path is linear in ``s``; within ``h_k`` of knot ``k`` a quadratic
    correction ``dV_k (|s - s_k| - h_k)^2 / (4 h_k)`` is added (the parabolic
    blend). Time ``t`` maps to path time by the rate profile ``s = sigma(t)``
    (the identity in ``"impulse"`` mode), so that ``X_d(t) = p(sigma(t))``,
    ``Xdot_d = p' sigma'``, ``Xddot_d = p'' sigma'^2 + p' sigma''``.
    """

    def __init__(
        self,
        knot_times: np.ndarray,
        knots: np.ndarray,
        half_widths: np.ndarray,
        *,
        corner: CornerMode,
        timed_by_stamps: bool,
        ramp: float,
    ) -> None:
        """Use :meth:`from_poses`; this takes already validated knot arrays (path time from 0)."""
        self._s = np.ascontiguousarray(knot_times, dtype=float)  # (K,) [s] path time
        self._p = np.ascontiguousarray(knots, dtype=float)  # (K, 3)
        k = self._s.shape[0]
        seg_v = np.diff(self._p, axis=0) / np.diff(self._s)[:, None] if k > 1 else np.zeros((0, 3))
        zero = np.zeros((1, 3))
        self._v_out = np.concatenate((seg_v, zero))  # (K, 3) velocity leaving knot k (0 after the last)
        self._v_in = np.concatenate((zero, seg_v))  # (K, 3) velocity arriving at knot k (0 before the first)
        self._dv = self._v_out - self._v_in  # (K, 3) velocity jump at knot k
        self._h = np.ascontiguousarray(half_widths, dtype=float)  # (K,) [s]
        safe_h = np.where(self._h > 0.0, self._h, 1.0)
        self._acc = np.where((self._h > 0.0)[:, None], self._dv / (2.0 * safe_h)[:, None], 0.0)  # (K, 3)
        self._rate = _RateProfile(float(self._s[-1]), ramp)
        self.corner: CornerMode = corner
        self.timed_by_stamps = timed_by_stamps
        #: [s] time by which the timed poses are reached later than their path time (full-rate case)
        self.time_offset = 0.5 * ramp if self._rate.peak == 1.0 else float("nan")
        #: [s] time from rest at the first pose to rest at the last
        self.duration = float(self._rate.total)
        v_max = float(np.max(np.hypot(seg_v[:, 0], seg_v[:, 1]))) if k > 1 else 0.0
        blend = float(np.max(np.hypot(self._acc[:, 0], self._acc[:, 1]))) if k else 0.0
        #: [m/s^2] largest linear acceleration of a corner ramp or of the start/stop ramp
        self.peak_acceleration = max(blend, v_max / ramp if ramp > 0.0 else 0.0)

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def from_poses(  # noqa: PLR0912, PLR0915 (the checks and the knots of one path, in order)
        cls,
        poses: np.ndarray | Sequence[Sequence[float]],
        stamps: np.ndarray | Sequence[float] | None = None,
        *,
        nominal_speed: float = 1.0,
        nominal_yaw_rate: float = 1.0,
        corner: CornerMode = "blend",
        max_accel: float = 1.0,
        max_yaw_accel: float = 2.0,
    ) -> Trajectory:
        """Build a trajectory through ``poses``.

        Parameters
        ----------
        poses : array_like (N, 3)
            ``x [m], y [m], yaw [rad]`` in the inertial (``odom``) frame.
        stamps : array_like (N,) or None
            Times [s] of the poses; they are the timing only if strictly increasing.
        nominal_speed : float
            Linear speed [m/s] for untimed paths.
        nominal_yaw_rate : float
            Largest yaw rate [rad/s] for untimed paths.
        corner : {"blend", "impulse"}
            Corner handling, see the module docstring.
        max_accel : float
            ``"blend"``: linear acceleration [m/s^2] of the corner and start/stop ramps.
        max_yaw_accel : float
            ``"blend"``: yaw acceleration [rad/s^2] of the corner and start/stop ramps.

        Raises
        ------
        TrajectoryError
            On no poses, a wrong shape, a non-finite pose or stamp (named by index),
            or a non-positive parameter.
        """
        if corner not in _CORNERS:
            raise TrajectoryError(f"corner must be one of {_CORNERS}, got {corner!r}")
        nominal_speed = _positive("nominal_speed", nominal_speed, "m/s")
        nominal_yaw_rate = _positive("nominal_yaw_rate", nominal_yaw_rate, "rad/s")
        max_accel = _positive("max_accel", max_accel, "m/s^2")
        max_yaw_accel = _positive("max_yaw_accel", max_yaw_accel, "rad/s^2")
        try:
            p = np.array(poses, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TrajectoryError(f"poses must be an (N, 3) array of numbers: {exc}") from None
        if p.size == 0:
            raise TrajectoryError("no poses: a trajectory needs at least one pose")
        if p.ndim != 2 or p.shape[1] != _POSE_COLUMNS:  # noqa: PLR2004 (a 2-D array, not a magic value)
            raise TrajectoryError(f"poses must have shape (N, 3) (x [m], y [m], yaw [rad]), got {p.shape}")
        if not np.isfinite(p).all():
            i = _first_bad_row(p)
            raise TrajectoryError(f"pose {i} is not finite: {p[i].tolist()}")
        n = p.shape[0]
        s = None
        if stamps is not None:
            try:
                s = np.array(stamps, dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise TrajectoryError(f"stamps must be an (N,) array of numbers: {exc}") from None
            if s.shape != (n,):
                raise TrajectoryError(f"stamps must have one entry per pose ({n}), got {s.shape[0]}")
            if not np.isfinite(s).all():
                i = _first_bad_row(s)
                raise TrajectoryError(f"stamp of pose {i} is not finite: {s[i]!r}")
        p[:, 2] = np.unwrap(p[:, 2])
        timed = s is not None and n > 1 and bool(np.all(np.diff(s) > 0.0))
        if timed:
            t = s - s[0]
        else:
            step = np.abs(np.diff(p, axis=0))
            keep = np.ones(n, dtype=bool)
            keep[1:] = (step > _REPEAT_TOL).any(axis=1)
            p = p[keep]
            d = np.diff(p, axis=0)
            dur = np.maximum(np.hypot(d[:, 0], d[:, 1]) / nominal_speed, np.abs(d[:, 2]) / nominal_yaw_rate)
            t = np.concatenate(([0.0], np.cumsum(dur)))
        k = p.shape[0]
        h = np.zeros(k)
        ramp = 0.0
        if corner == "blend" and k > 1:
            dt = np.diff(t)
            v = np.diff(p, axis=0) / dt[:, None]
            if k >= _MIN_CORNER_POSES:
                dv = v[1:] - v[:-1]  # at the interior knots
                need = np.maximum(np.hypot(dv[:, 0], dv[:, 1]) / max_accel, np.abs(dv[:, 2]) / max_yaw_accel)
                room = np.minimum(dt[:-1], dt[1:])  # a ramp takes at most half of each neighbouring segment
                h[1:-1] = 0.5 * np.minimum(need, room)
            ramp = max(
                float(np.max(np.hypot(v[:, 0], v[:, 1]))) / max_accel,
                float(np.max(np.abs(v[:, 2]))) / max_yaw_accel,
            )
        return cls(t, p, h, corner=corner, timed_by_stamps=timed, ramp=ramp)

    # -- properties -----------------------------------------------------------------------------

    @property
    def knot_times(self) -> np.ndarray:
        """Path times [s] of the (kept) poses, shape (K,); equal to times for ``"impulse"``."""
        return self._s.copy()

    @property
    def knots(self) -> np.ndarray:
        """The kept poses, yaw unwrapped, shape (K, 3)."""
        return self._p.copy()

    @property
    def start(self) -> np.ndarray:
        """First pose (3,)."""
        return self._p[0].copy()

    @property
    def end(self) -> np.ndarray:
        """Last pose (3,), yaw unwrapped."""
        return self._p[-1].copy()

    @property
    def cruise_window(self) -> tuple[float, float]:
        """(start, end) [s] of the time between the start ramp and the stop ramp (whole trajectory if none)."""
        prof = self._rate
        if prof.ramp <= 0.0 or prof.length <= 0.0:
            return 0.0, self.duration
        return float(prof.t_up), float(prof.t_down)

    def time_of(self, path_time: np.ndarray | float) -> np.ndarray:
        """Times [s] at which the reference passes the given path times (inverse of ``sigma``)."""
        s = np.asarray(path_time, dtype=float)
        prof = self._rate
        if prof.ramp <= 0.0 or prof.length <= 0.0:
            return s.copy()
        r = prof.ramp
        s_up = 0.5 * r * prof.peak**2
        s_down = s_up + prof.peak * (prof.t_down - prof.t_up)
        up = np.sqrt(np.maximum(2.0 * r * s, 0.0))
        cruise = prof.t_up + (s - s_up) / prof.peak
        down = prof.total - np.sqrt(np.maximum(2.0 * r * (prof.length - s), 0.0))
        return np.where(s < s_up, up, np.where(s <= s_down, cruise, down))

    def corner_times(self, min_angle: float = math.radians(20.0)) -> np.ndarray:
        """Times [s] of the interior poses where the direction of travel turns by more than ``min_angle`` [rad]."""
        if self._s.shape[0] < _MIN_CORNER_POSES:
            return np.zeros(0)
        vin = self._v_in[1:-1, :2]
        vout = self._v_out[1:-1, :2]
        cross = vin[:, 0] * vout[:, 1] - vin[:, 1] * vout[:, 0]
        dot = np.einsum("ij,ij->i", vin, vout)
        moving = (np.hypot(vin[:, 0], vin[:, 1]) > 0.0) & (np.hypot(vout[:, 0], vout[:, 1]) > 0.0)
        turn = np.abs(np.arctan2(cross, dot))
        return self.time_of(self._s[1:-1][moving & (turn > min_angle)])

    def __len__(self) -> int:
        """Number of kept poses."""
        return int(self._s.shape[0])

    # -- sampling -------------------------------------------------------------------------------

    def _path_scalar(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sk = self._s
        i = int(np.searchsorted(sk, s, side="right")) - 1  # last knot at or before s, -1 if none
        if i < 0:
            return self._p[0].copy(), np.zeros(3), np.zeros(3)
        pos = self._p[i] + self._v_out[i] * (s - sk[i])
        vel = self._v_out[i].copy()
        acc = np.zeros(3)
        # blend of knot i (s after it) or of knot i + 1 (s before it); they never overlap
        h = self._h[i]
        since = s - sk[i]  # [s] path time since knot i
        if since < h:
            gap = since - h
            pos += self._dv[i] * (gap * gap / (4.0 * h))
            vel += self._dv[i] * (gap / (2.0 * h))
            acc[:] = self._acc[i]
        elif i + 1 < sk.shape[0]:
            h = self._h[i + 1]
            until = sk[i + 1] - s  # [s] path time until knot i + 1
            if until <= h:  # right-continuous: the ramp's acceleration from its first instant
                gap = h - until
                pos += self._dv[i + 1] * (gap * gap / (4.0 * h))
                vel += self._dv[i + 1] * (gap / (2.0 * h))
                acc[:] = self._acc[i + 1]
        return pos, vel, acc

    def _scalar(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sigma, rate, rate2 = self._rate.scalar(t)
        pos, vel, acc = self._path_scalar(sigma)
        if rate2 != 0.0 or rate != 1.0:
            acc *= rate * rate
            acc += vel * rate2
            vel *= rate
        return pos, vel, acc

    def sample(self, t: float, hold: float = 0.0) -> Reference:
        """The reference at time ``t`` [s] since the start (O(log N)).

        Before 0: the first pose, at rest. After :attr:`duration`: the last pose, at rest.

        ``hold`` [s] > 0 makes the acceleration the *mean* of ``Xddot_d`` over
        ``[t, t + hold]``, i.e. ``(Xdot_d(t + hold) - Xdot_d(t)) / hold`` in
        ``"blend"`` mode: the feed-forward a zero-order-hold controller of
        period ``hold`` needs so that its velocity change over the period is
        the reference's. Without it, a step of the reference acceleration
        (start of a corner ramp) falling between two control instants is
        applied up to one period late, and the velocity error it leaves
        decays only as fast as the feedback gains allow. In ``"impulse"`` mode
        the acceleration stays zero: the velocity jumps are impulses, not
        accelerations, whatever ``hold`` is.
        """
        t = float(t)
        pos, vel, acc = self._scalar(t)
        if hold > 0.0 and self.corner == "blend":
            _, vel_next, _ = self._scalar(t + hold)
            np.subtract(vel_next, vel, out=acc)
            acc /= hold
        return Reference(pos, vel, acc)

    def sample_many(self, t: np.ndarray | Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`sample`: ``(position, velocity, acceleration)``, each (T, 3)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        s, rate, rate2 = self._rate.many(t)
        sk = self._s
        kk = sk.shape[0]
        i = np.searchsorted(sk, s, side="right") - 1
        ic = np.maximum(i, 0)
        before = i < 0
        ds = np.where(before, 0.0, s - sk[ic])
        vel = np.where(before[:, None], 0.0, self._v_out[ic])
        pos = self._p[ic] + vel * ds[:, None]
        acc = np.zeros_like(pos)
        h = self._h[ic]
        on = (~before) & (ds < h)  # blend of knot i, s just after it
        if on.any():
            gap = ds[on] - h[on]
            dv = self._dv[ic[on]]
            pos[on] += dv * (gap * gap / (4.0 * h[on]))[:, None]
            vel[on] += dv * (gap / (2.0 * h[on]))[:, None]
            acc[on] = self._acc[ic[on]]
        jc = np.minimum(i + 1, kk - 1)
        until = np.where(i + 1 < kk, sk[jc] - s, np.inf)  # [s] path time until knot i + 1
        hj = self._h[jc]
        on = until <= hj  # blend of knot i + 1, s just before it (right-continuous)
        if on.any():
            gap = hj[on] - until[on]
            dv = self._dv[jc[on]]
            pos[on] += dv * (gap * gap / (4.0 * hj[on]))[:, None]
            vel[on] += dv * (gap / (2.0 * hj[on]))[:, None]
            acc[on] = self._acc[jc[on]]
        acc = acc * (rate * rate)[:, None] + vel * rate2[:, None]
        vel = vel * rate[:, None]
        return pos, vel, acc

"""Reference trajectories from a list of poses (what ``nav_msgs/Path`` carries), ROS-free.

A path is a sequence of poses ``(x [m], y [m], yaw [rad])`` with optional
stamps. :class:`Trajectory` turns it into a reference ``X_d(t)``,
``Xdot_d(t)``, ``Xddot_d(t)`` for the controllers of eqs. (32)-(34); ``t``
[s] is the trajectory time (0: the moment the path is taken).

Untimed paths
    No stamps, all zero as many tools publish them, or any repeated or
    decreasing stamp: the poses are timed at ``nominal_speed`` [m/s]: each
    segment lasts ``max(length / nominal_speed, |yaw change| /
    nominal_yaw_rate)``, so a pure turn on the spot is timed by
    ``nominal_yaw_rate`` [rad/s] and no segment turns faster than that.
    Between poses, ``(x, y, yaw)`` move along straight lines at constant
    rates; yaw comes from each pose, unwrapped (``np.unwrap``), so that a path
    crossing +-pi turns the short way and the reference never jumps.

Timed paths: the stamps are arrival times
    Strictly increasing stamps are the times the poses are due: pose ``k`` is
    due at ``first_due + stamps[k] - stamps[0]`` (``first_due`` [s], the
    trajectory time of the first pose, 0 by default; the controller derives it
    from absolute or relative stamps, :func:`asoc_ugv_control.timing.due_times`).
    The vehicle starts at rest, so where the path demands motion at its first
    pose (``"blend"`` mode):

    * if there is time before ``first_due``, a *lead-in* (a quintic in time,
      :class:`~asoc_ugv_control.spline_path.Quintic`, the shortest within the
      limits, see below) leaves the first pose at rest and comes back to it at
      ``first_due`` with the path's velocity and acceleration there (it backs
      up by at least ``v^2 / (2 max_accel)``); every pose is then reached at
      its stamp exactly;
    * otherwise the path is *late*: the reference leaves the first pose at
      rest along the path with a smooth progress-rate ramp (``dsigma/dt = 3u^2
      - 2u^3``, ``u = t / T_r``, ``T_r = 1.5 max(|v_0| / max_accel, |w_0| /
      max_yaw_accel)``: the ramp adds up to ``max_accel`` to the path's own
      acceleration), and the whole path is shifted late by the lateness
      :attr:`Trajectory.lateness` ``= T_r / 2 - first_due`` (poses due during
      the ramp lag by up to ``T_r / 2`` more). If ``first_due > T_r / 2`` the
      ramp starts at ``first_due - T_r / 2`` and nothing after it is late.

    After the last pose, a path still moving there is brought to rest by a
    quintic *lead-out* back to the last pose (it overshoots by at least ``v^2
    / (2 max_accel)``); the last pose is then held. Every stamp is honoured.

Sampled curves and corners (``"blend"``)
    :func:`~asoc_ugv_control.spline_path.is_sampled_curve` tells a smooth
    curve sampled densely (a planner's output) from a polyline whose corners
    are meant. A sampled curve is interpolated by a cubic spline in x, y and
    unwrapped yaw (continuous acceleration, it passes every pose at its
    stamp); a polyline is kept as straight segments with parabolic blends at
    the corners (below).

Preemption: a moving start
    ``start_velocity`` (the vehicle's velocity when the path is taken) makes the
    reference start where the vehicle is (``start_pose``, default the first
    pose) *with that velocity*: a quintic lead-in from ``(start_pose,
    start_velocity, 0)`` at ``t = 0`` joins the path at the
    earliest trajectory time (not before ``first_due``) at which it keeps the
    limits, on schedule (the path before the join is skipped); untimed paths
    are then run without their start ramp. Across a right-angle switch at speed
    ``v`` the lead-in leaves the new path's line by at least ``v^2 / (2
    max_accel)`` (the distance needed to stop the old velocity); the quintic
    takes about 2.3 times that, and catches up with the new path's schedule
    (up to about 1.6 times its speed, within ``max_speed``).

Limits
    Lead-ins, lead-outs, ramps and blends keep ``max_accel`` [m/s^2],
    ``max_yaw_accel`` [rad/s^2], ``max_speed`` [m/s] and ``max_yaw_rate``
    [rad/s]. ``time_scale`` ``f >= 1`` slows the path itself uniformly: its
    durations are multiplied by ``f`` (stamps: from the first, which stays due
    at ``first_due``), so that its speeds scale by ``1 / f`` and its
    accelerations by ``1 / f^2``; the lead-ins, ramps and blends are then
    planned for the slowed path within the same limits.
    :func:`asoc_ugv_control.timing.plan` chooses ``f`` from the limits.

Corners (velocity discontinuities of a polyline), two modes
    ``"impulse"``: corners as given. The velocity is piecewise constant and
    jumps exactly at the pose's time (:meth:`Trajectory.sample` is
    right-continuous: at a corner's time it returns the outgoing velocity).
    The feed-forward acceleration is zero everywhere: the impulse the jump
    would take is *not* represented, a controller meets it as a velocity
    error. The reference leaves the first pose already at the first
    segment's velocity (at ``first_due``, holding the first pose before; a
    late path is shifted by the lateness ``-first_due``) and stops dead at the
    last pose. No lead-in, lead-out or spline: this is the paper's step
    trajectory.

    ``"blend"``: continuous velocity, bounded acceleration.

    * Each interior velocity jump ``dV`` at pose ``k`` is replaced by a
      constant-acceleration ramp of duration ``T_k = max(|dV_xy| /
      max_accel, |dV_yaw| / max_yaw_accel)`` centred on the pose's time (a
      parabolic blend; the path cuts the corner by ``|dV_xy| T_k / 8``). A
      ramp may take at most half of each neighbouring segment, so that ramps
      never overlap; where segments are too short ``T_k`` is shortened and
      the acceleration exceeds ``max_accel``.
    * Untimed paths: the start and the stop are a time scaling ``sigma(t)`` of
      that trajectory: the progress rate ``dsigma/dt`` ramps linearly from 0 to 1
      over ``T_r = max(v_max / max_accel, w_max / max_yaw_accel)`` (``v_max``,
      ``w_max``: the fastest segment), cruises at 1, and ramps down to 0 over
      ``T_r`` at the end (a path too short to reach full rate is run with a
      triangular rate profile, slower throughout). The reference follows the
      path exactly during the ramps, at rest at ``t = 0``, and reaches each
      pose :attr:`Trajectory.time_offset` ``= T_r / 2`` later than its
      nominal time (full-rate case).

    :attr:`Trajectory.peak_acceleration` reports the largest linear
    acceleration of the path (corner ramps, spline, untimed start/stop ramp).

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

from asoc_ugv_sim.model import wrap_angle

from .path_pieces import Polyline, RateProfile, TimedMap
from .spline_path import Quintic, SplineBody, is_sampled_curve, shortest_join, shortest_quintic

__all__ = ["CornerMode", "Reference", "Trajectory", "TrajectoryError"]

CornerMode = Literal["blend", "impulse"]
_CORNERS = ("blend", "impulse")
_REPEAT_TOL = 1e-9  # [m] and [rad]: consecutive poses closer than this in x, y and yaw repeat
_REST = 1e-9  # [m/s], [rad/s], [m/s^2]: a boundary velocity or acceleration below this is rest
_RAMP_FACTOR = 1.5  # [-] peak of d2sigma/dt2 of the smooth ramp, times T_r / (peak rate)
Limits4 = tuple[float, float, float, float]  # max_speed, max_accel, max_yaw_rate, max_yaw_accel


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


def _positive(name: str, value: float, unit: str, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TrajectoryError(f"{name} [{unit}] must be a number, got {value!r}")
    value = float(value)
    if not ((math.isfinite(value) or (allow_inf and value == math.inf)) and value > 0.0):
        raise TrajectoryError(f"{name} [{unit}] must be finite and > 0, got {value!r}")
    return value


def _first_bad_row(a: np.ndarray) -> int:
    bad = ~np.isfinite(a)
    if bad.ndim > 1:
        bad = bad.any(axis=1)
    return int(np.argmax(bad))


def _moving(state: np.ndarray) -> bool:
    return bool(np.max(np.abs(state)) > _REST)


def _chain(tmap: RateProfile | TimedMap, body: Polyline | SplineBody, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Run the body through the time map at times ``t`` (T,).

    Returns ``p(sigma)``, ``p' sigma'`` and ``p'' sigma'^2 + p' sigma''``, each (T, 3).
    """
    s, rate, rate2 = tmap.many(t)
    pos, vel, acc = body.many(s)
    acc = acc * (rate * rate)[:, None] + vel * rate2[:, None]
    return pos, vel * rate[:, None], acc


def _validate(poses: object, stamps: object) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses (N, 3) and stamps (N,) or None as float arrays; raises TrajectoryError naming a bad index."""
    try:
        p = np.array(poses, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"poses must be an (N, 3) array of numbers: {exc}") from None
    if p.size == 0:
        raise TrajectoryError("no poses: a trajectory needs at least one pose")
    if p.ndim != 2 or p.shape[1] != 3:  # noqa: PLR2004 (x, y, yaw)
        raise TrajectoryError(f"poses must have shape (N, 3) (x [m], y [m], yaw [rad]), got {p.shape}")
    if not np.isfinite(p).all():
        i = _first_bad_row(p)
        raise TrajectoryError(f"pose {i} is not finite: {p[i].tolist()}")
    n = p.shape[0]
    if stamps is None:
        return p, None
    try:
        s = np.array(stamps, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"stamps must be an (N,) array of numbers: {exc}") from None
    if s.shape != (n,):
        raise TrajectoryError(f"stamps must have one entry per pose ({n}), got {s.shape[0]}")
    if not np.isfinite(s).all():
        i = _first_bad_row(s)
        raise TrajectoryError(f"stamp of pose {i} is not finite: {s[i]!r}")
    return p, s


def _half_widths(t: np.ndarray, p: np.ndarray, max_accel: float, max_yaw_accel: float) -> np.ndarray:
    """Blend half-widths (K,) [s] of the interior knots (the ends are never blended)."""
    k = p.shape[0]
    h = np.zeros(k)
    if k > 2:  # noqa: PLR2004 (interior knots exist)
        dt = np.diff(t)
        v = np.diff(p, axis=0) / dt[:, None]
        dv = v[1:] - v[:-1]
        need = np.maximum(np.hypot(dv[:, 0], dv[:, 1]) / max_accel, np.abs(dv[:, 2]) / max_yaw_accel)
        room = np.minimum(dt[:-1], dt[1:])  # a ramp takes at most half of each neighbouring segment
        h[1:-1] = 0.5 * np.minimum(need, room)
    return h


def _start_ramp(v0: np.ndarray, lim: Limits4) -> float:
    """[s] duration ``T_r`` of the smooth start ramp of a late timed path leaving at velocity ``v0``."""
    return _RAMP_FACTOR * max(math.hypot(v0[0], v0[1]) / lim[1], abs(v0[2]) / lim[3])


def _lead_in_timed(
    body: Polyline | SplineBody, first_due: float, start_v: np.ndarray | None, here: np.ndarray | None,
    lim: Limits4,
) -> tuple[TimedMap, Quintic | None, float]:
    """Time map, lead-in and lateness [s] of a timed ``"blend"`` path (see the module docstring)."""
    (p0, v0, a0), _ = body.end_states()
    zero = np.zeros(3)
    if start_v is not None and _moving(start_v):  # preemption: join the path on schedule
        start = (p0 if here is None else here, start_v, zero)
        tmap = TimedMap(first_due, body.length)
        t_join, end = shortest_join(start, lambda t: _chain(tmap, body, t), lim, t_min=max(first_due, 0.0))
        return tmap, Quintic(0.0, t_join, start, end), 0.0
    if not _moving(np.concatenate((v0, a0))):  # the path starts at rest: hold its first pose until due
        shift = max(first_due, 0.0)
        return TimedMap(shift, body.length), None, shift - first_due
    rest = (p0, zero, zero)
    t_lead = shortest_quintic(rest, (p0, v0, a0), lim)
    if first_due >= t_lead:  # time before the first stamp: honoured exactly
        return TimedMap(first_due, body.length), Quintic(first_due - t_lead, t_lead, rest, (p0, v0, a0)), 0.0
    ramp = _start_ramp(v0, lim)
    shift = max(first_due, 0.5 * ramp)
    return TimedMap(shift, body.length, ramp), None, shift - first_due


def _lead_out(body: Polyline | SplineBody, t_end: float, lim: Limits4) -> Quintic | None:
    """Make the quintic from the path's last state at ``t_end`` [s] to rest at its last pose, if it moves there."""
    _, (pn, vn, an) = body.end_states()
    if not _moving(np.concatenate((vn, an))):
        return None
    rest = (pn, np.zeros(3), np.zeros(3))
    return Quintic(t_end, shortest_quintic((pn, vn, an), rest, lim), (pn, vn, an), rest)


def _build(
    p: np.ndarray, s: np.ndarray | None, *, corner: CornerMode, nominal: tuple[float, float], lim: Limits4,
    first_due: float, start_v: np.ndarray | None, here: np.ndarray | None, scale: float,
) -> Trajectory:
    """Make the trajectory of validated poses (yaw unwrapped) and stamps; see :meth:`Trajectory.from_poses`."""
    n = p.shape[0]
    timed = s is not None and n > 1 and bool(np.all(np.diff(s) > 0.0))
    if timed:
        t = (s - s[0]) * scale  # type: ignore[operator]
    else:
        step = np.abs(np.diff(p, axis=0))
        keep = np.ones(n, dtype=bool)
        keep[1:] = (step > _REPEAT_TOL).any(axis=1)
        p = p[keep]
        d = np.diff(p, axis=0)
        dur = np.maximum(np.hypot(d[:, 0], d[:, 1]) / nominal[0], np.abs(d[:, 2]) / nominal[1])
        t = np.concatenate(([0.0], np.cumsum(dur))) * scale
    blend = corner == "blend"
    if blend and timed and is_sampled_curve(p, t, lim[1], lim[3]):
        body: Polyline | SplineBody = SplineBody(t, p)
    else:
        body = Polyline(t, p, _half_widths(t, p, lim[1], lim[3]) if blend else np.zeros(p.shape[0]))
    lead_in = lead_out = None
    lateness = 0.0
    if timed:
        if blend:
            tmap, lead_in, lateness = _lead_in_timed(body, first_due, start_v, here, lim)
            if lead_in is None or lead_in.t1 < tmap.end:
                lead_out = _lead_out(body, tmap.end, lim)
        else:  # impulse: the velocity jumps at the first stamp; a late path is shifted
            tmap = TimedMap(max(first_due, 0.0), body.length)
            lateness = tmap.shift - first_due
        return Trajectory(body, tmap, corner=corner, timed_by_stamps=True, lead_in=lead_in, lead_out=lead_out,
                          lateness=lateness, time_scale=scale)
    ramp = 0.0
    if blend and p.shape[0] > 1:
        ramp = max(body.v_max / lim[1], body.w_max / lim[3])  # type: ignore[union-attr]
    moving = blend and start_v is not None and _moving(start_v) and body.length > 0.0
    rate = RateProfile(body.length, ramp, start_ramp=not moving)
    if moving:
        start = (p[0] if here is None else here, start_v, np.zeros(3))
        t_join, end = shortest_join(start, lambda tt: _chain(rate, body, tt), lim)
        lead_in = Quintic(0.0, t_join, start, end)
    return Trajectory(body, rate, corner=corner, timed_by_stamps=False, lead_in=lead_in, ramp=ramp,
                      time_scale=scale)


class Trajectory:
    """A reference ``X_d(t)`` through poses; build it with :meth:`from_poses`.

    Internally: a *body* in path time ``s`` [s] (straight segments with
    parabolic blends, or a cubic spline), a time map ``s = sigma(t)`` (the
    untimed start/stop rate profile, or the timed shift with its optional
    start ramp), so that ``X_d(t) = p(sigma(t))``, ``Xdot_d = p' sigma'``,
    ``Xddot_d = p'' sigma'^2 + p' sigma''``, and optional quintic lead-in and
    lead-out pieces in trajectory time.
    """

    def __init__(
        self,
        body: Polyline | SplineBody,
        tmap: RateProfile | TimedMap,
        *,
        corner: CornerMode,
        timed_by_stamps: bool,
        lead_in: Quintic | None = None,
        lead_out: Quintic | None = None,
        lateness: float = 0.0,
        time_scale: float = 1.0,
        ramp: float = 0.0,
    ) -> None:
        """Use :meth:`from_poses`; this takes the already built pieces."""
        self._body = body
        self._map = tmap
        self._lead_in = lead_in
        self._lead_out = lead_out
        self._p0 = np.array(body.knots[0], dtype=float)
        self.corner: CornerMode = corner
        self.timed_by_stamps = timed_by_stamps
        #: whether the path is interpolated by a cubic spline (a sampled curve, ``"blend"``)
        self.smooth = isinstance(body, SplineBody)
        #: [s] by which the whole path is shifted late because the lead-in did not fit before its first stamp
        self.lateness = float(lateness)
        #: [-] uniform time scale factor applied to the path (>= 1; 1: as given)
        self.time_scale = float(time_scale)
        #: [ns] absolute time of ``t = 0`` in the controller's clock, if the builder fixed it (None: when started)
        self.origin_ns: int | None = None
        ends = [tmap.end, lead_in.t1 if lead_in is not None else 0.0]
        #: [s] time from the start to rest at the last pose
        self.duration = float(lead_out.t1 if lead_out is not None else max(ends))
        if isinstance(tmap, RateProfile):
            #: [s] time by which the poses are reached later than their path time (after the start)
            self.time_offset = 0.5 * ramp if tmap.peak == 1.0 and tmap.up > 0.0 else float("nan")
            if ramp <= 0.0:
                self.time_offset = 0.0
            ramp_acc = body.v_max / ramp if ramp > 0.0 else 0.0  # type: ignore[union-attr]
        else:
            self.time_offset = tmap.shift
            ramp_acc = 0.0
        #: [m/s^2] largest linear acceleration of the path (corner ramps, spline, untimed start/stop ramp)
        self.peak_acceleration = max(self._body_peak_acceleration(), ramp_acc)

    def _body_peak_acceleration(self) -> float:
        body = self._body
        if isinstance(body, SplineBody):  # piecewise-linear acceleration: its peaks are at the knots
            acc = body.many(body.knot_times)[2]
            return float(np.max(np.hypot(acc[:, 0], acc[:, 1])))
        return body.peak_acceleration

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def from_poses(
        cls,
        poses: np.ndarray | Sequence[Sequence[float]],
        stamps: np.ndarray | Sequence[float] | None = None,
        *,
        nominal_speed: float = 1.0,
        nominal_yaw_rate: float = 1.0,
        corner: CornerMode = "blend",
        max_accel: float = 1.0,
        max_yaw_accel: float = 2.0,
        max_speed: float = math.inf,
        max_yaw_rate: float = math.inf,
        first_due: float = 0.0,
        start_velocity: np.ndarray | Sequence[float] | None = None,
        start_pose: np.ndarray | Sequence[float] | None = None,
        time_scale: float = 1.0,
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
        max_accel, max_yaw_accel : float
            ``"blend"``: linear [m/s^2] and yaw [rad/s^2] acceleration of the corner
            ramps, the start/stop ramps and the lead-ins and lead-outs.
        max_speed, max_yaw_rate : float
            [m/s], [rad/s] the speeds the lead-ins and lead-outs keep (inf: none).
        first_due : float
            [s] trajectory time at which the first pose of a timed path is due.
        start_velocity : array_like (3,), optional
            ``Xdot [m/s], Ydot [m/s], phidot [rad/s]`` of the vehicle when the path
            is taken (preemption); None: at rest.
        start_pose : array_like (3,), optional
            The vehicle's pose then: a moving start's lead-in leaves from it
            (default: the first pose; unused at rest).
        time_scale : float
            Uniform slow-down factor ``f >= 1`` of the path, see the module docstring.

        Raises
        ------
        TrajectoryError
            On no poses, a wrong shape, a non-finite pose or stamp (named by index),
            or a non-positive parameter.
        """
        if corner not in _CORNERS:
            raise TrajectoryError(f"corner must be one of {_CORNERS}, got {corner!r}")
        nominal = (_positive("nominal_speed", nominal_speed, "m/s"),
                   _positive("nominal_yaw_rate", nominal_yaw_rate, "rad/s"))
        f = _positive("time_scale", time_scale, "-")
        lim = (_positive("max_speed", max_speed, "m/s", allow_inf=True),
               _positive("max_accel", max_accel, "m/s^2"),
               _positive("max_yaw_rate", max_yaw_rate, "rad/s", allow_inf=True),
               _positive("max_yaw_accel", max_yaw_accel, "rad/s^2"))
        if not math.isfinite(first_due):
            raise TrajectoryError(f"first_due [s] must be finite, got {first_due!r}")
        start_v = None
        if start_velocity is not None:
            start_v = np.array(start_velocity, dtype=float).reshape(-1)
            if start_v.shape != (3,) or not np.isfinite(start_v).all():
                raise TrajectoryError(f"start_velocity must be 3 finite numbers, got {start_velocity!r}")
        p, s = _validate(poses, stamps)
        p[:, 2] = np.unwrap(p[:, 2])
        here = None
        if start_pose is not None:
            here = np.array(start_pose, dtype=float).reshape(-1)
            if here.shape != (3,) or not np.isfinite(here).all():
                raise TrajectoryError(f"start_pose must be 3 finite numbers, got {start_pose!r}")
            here[2] = p[0, 2] + wrap_angle(here[2] - p[0, 2])  # the short way
        return _build(p, s, corner=corner, nominal=nominal, lim=lim, first_due=float(first_due),
                      start_v=start_v, here=here, scale=f)

    # -- properties -----------------------------------------------------------------------------

    @property
    def knot_times(self) -> np.ndarray:
        """Path times [s] of the (kept) poses from 0, shape (K,) (scaled by :attr:`time_scale`)."""
        return np.array(self._body.knot_times, dtype=float)

    @property
    def knots(self) -> np.ndarray:
        """The kept poses, yaw unwrapped, shape (K, 3)."""
        return np.array(self._body.knots, dtype=float)

    @property
    def start(self) -> np.ndarray:
        """First pose (3,)."""
        return self._p0.copy()

    @property
    def end(self) -> np.ndarray:
        """Last pose (3,), yaw unwrapped."""
        return np.array(self._body.knots[-1], dtype=float)

    @property
    def cruise_window(self) -> tuple[float, float]:
        """(start, end) [s] between the start ramp or lead-in and the stop ramp or last stamp."""
        lo, hi = self._map.window
        if self._lead_in is not None:
            lo = max(lo, self._lead_in.t1)
        return float(lo), float(max(lo, hi))

    @property
    def stamped_window(self) -> tuple[float, float]:
        """(start, end) [s] of the path itself: first (after a start ramp) to last pose (untimed: everything)."""
        if isinstance(self._map, RateProfile):
            return 0.0, self.duration
        return self._map.window

    def path_samples(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Sample the path itself (no lead-in, ramp or lead-out) at ``count`` path times over its length.

        Returns the velocity and acceleration, each (count, 3), as stamped (and time-scaled).
        """
        body = self._body
        _, vel, acc = body.many(np.linspace(0.0, body.length, max(2, count)))
        return vel, acc

    def time_of(self, path_time: np.ndarray | float) -> np.ndarray:
        """Invert ``sigma``: the times [s] at which the reference passes the given path times."""
        return self._map.time_of(np.asarray(path_time, dtype=float))

    def corner_times(self, min_angle: float = math.radians(20.0)) -> np.ndarray:
        """Find the times [s] of the interior poses where the direction of travel turns by over ``min_angle`` [rad]."""
        body = self._body
        if isinstance(body, SplineBody) or body.knot_times.shape[0] < 3:  # noqa: PLR2004 (interior knots)
            return np.zeros(0)
        vin = body.v_in[1:-1, :2]
        vout = body.v_out[1:-1, :2]
        cross = vin[:, 0] * vout[:, 1] - vin[:, 1] * vout[:, 0]
        dot = np.einsum("ij,ij->i", vin, vout)
        moving = (np.hypot(vin[:, 0], vin[:, 1]) > 0.0) & (np.hypot(vout[:, 0], vout[:, 1]) > 0.0)
        turn = np.abs(np.arctan2(cross, dot))
        return self.time_of(body.knot_times[1:-1][moving & (turn > min_angle)])

    def __len__(self) -> int:
        """Return the number of kept poses."""
        return int(self._body.knot_times.shape[0])

    # -- sampling -------------------------------------------------------------------------------

    def _scalar(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lead = self._lead_in
        if lead is not None and t < lead.t1:
            if t < 0.0:
                return self._p0.copy(), np.zeros(3), np.zeros(3)
            return lead.scalar(t)
        lead = self._lead_out
        if lead is not None and t >= lead.t0:
            return lead.scalar(t)
        sigma, rate, rate2 = self._map.scalar(t)
        pos, vel, acc = self._body.scalar(sigma)
        if rate2 != 0.0 or rate != 1.0:
            acc *= rate * rate
            acc += vel * rate2
            vel *= rate
        return pos, vel, acc

    def sample(self, t: float, hold: float = 0.0) -> Reference:
        """Sample the reference at time ``t`` [s] since the start (O(log N)).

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
        pos, vel, acc = _chain(self._map, self._body, t)
        lead = self._lead_out
        if lead is not None:
            on = t >= lead.t0
            if on.any():
                pos[on], vel[on], acc[on] = lead.many(t[on])
        lead = self._lead_in
        if lead is not None:
            on = t < lead.t1
            if on.any():
                pos[on], vel[on], acc[on] = lead.many(t[on])
                before = t < 0.0
                pos[before] = self._p0
                vel[before] = 0.0
                acc[before] = 0.0
        return pos, vel, acc

"""Pieces of a :class:`~asoc_ugv_control.trajectory.Trajectory`, ROS-free: polyline bodies and time maps.

A trajectory is a *body* ``p(s)`` in path time ``s`` [s] (:class:`Polyline`:
straight segments with parabolic corner blends; or a cubic spline,
:class:`~asoc_ugv_control.spline_path.SplineBody`) run through a *time map*
``s = sigma(t)``: :class:`RateProfile` (untimed paths: the linear start/stop
ramps of the progress rate) or :class:`TimedMap` (timed paths: a shift, with
an optional smooth start ramp for a late path). The rules are in the
docstring of :mod:`asoc_ugv_control.trajectory`.
"""

from __future__ import annotations

import math

import numpy as np

from ._path_kernels import polyline_at

__all__ = ["Polyline", "RateProfile", "TimedMap"]


class RateProfile:
    """Time scaling ``sigma(t)`` with a linear ramp of ``dsigma/dt`` over ``ramp`` [s] at the stop (and start).

    ``sigma`` runs over ``[0, length]`` [s of path time]; ``dsigma/dt`` goes
    0 -> ``peak`` -> 0 with slope ``1 / ramp``. Without ``start_ramp`` (a
    moving start) it begins at ``peak``. ``ramp = 0`` is the identity
    (``sigma = t``).
    """

    def __init__(self, length: float, ramp: float, *, start_ramp: bool = True) -> None:
        self.length = length
        self.ramp = ramp
        self.up = ramp if start_ramp else 0.0  # [s] of the start ramp at full rate
        if ramp > 0.0 and length > 0.0:
            need = 0.5 * (self.up + ramp)  # [s of path time] covered by both ramps at full rate
            self.peak = min(1.0, math.sqrt(length / need))
            self.t_up = self.up * self.peak  # [s] end of the ramp up
            cruise = (length - need * self.peak**2) / self.peak
            self.t_down = self.t_up + cruise  # [s] start of the ramp down
            self.total = self.t_down + ramp * self.peak
        else:
            self.peak = 1.0
            self.t_up = self.t_down = 0.0
            self.total = length

    @property
    def identity(self) -> bool:
        """Whether ``sigma = t``."""
        return self.ramp <= 0.0 or self.length <= 0.0

    def scalar(self, t: float) -> tuple[float, float, float]:
        """(sigma, dsigma/dt, d2sigma/dt2) at ``t`` [s]."""
        if self.identity:
            return t, 1.0, 0.0
        r = self.ramp
        if t < 0.0:
            return 0.0, 0.0, 0.0
        if t < self.t_up:
            return t * t / (2.0 * r), t / r, 1.0 / r
        if t < self.t_down:
            return 0.5 * self.up * self.peak**2 + self.peak * (t - self.t_up), self.peak, 0.0
        if t < self.total:
            u = self.total - t
            return self.length - u * u / (2.0 * r), u / r, -1.0 / r
        return self.length, 0.0, 0.0

    def many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`scalar`."""
        if self.identity:
            return t.copy(), np.ones_like(t), np.zeros_like(t)
        r = self.ramp
        up = (t >= 0.0) & (t < self.t_up)
        cruise = (t >= self.t_up) & (t < self.t_down)
        down = (t >= self.t_down) & (t < self.total)
        after = t >= self.total
        u = self.total - t
        sigma = np.where(up, t * t / (2.0 * r), 0.0)
        sigma = np.where(cruise, 0.5 * self.up * self.peak**2 + self.peak * (t - self.t_up), sigma)
        sigma = np.where(down, self.length - u * u / (2.0 * r), sigma)
        sigma = np.where(after, self.length, sigma)
        rate = np.where(up, t / r, 0.0)
        rate = np.where(cruise, self.peak, rate)
        rate = np.where(down, u / r, rate)
        rate2 = np.where(up, 1.0 / r, 0.0)
        rate2 = np.where(down, -1.0 / r, rate2)
        return sigma, rate, rate2

    def time_of(self, s: np.ndarray) -> np.ndarray:
        """Invert ``sigma``: the times [s] at which it passes the path times ``s``."""
        if self.identity:
            return s.copy()
        r = self.ramp
        s_up = 0.5 * self.up * self.peak**2
        s_down = s_up + self.peak * (self.t_down - self.t_up)
        up = np.sqrt(np.maximum(2.0 * self.up * s, 0.0))
        cruise = self.t_up + (s - s_up) / self.peak
        down = self.total - np.sqrt(np.maximum(2.0 * r * (self.length - s), 0.0))
        return np.where(s < s_up, up, np.where(s <= s_down, cruise, down))

    @property
    def window(self) -> tuple[float, float]:
        """(start, end) [s] of the cruise between the ramps (everything if none)."""
        if self.identity:
            return 0.0, self.total
        return float(self.t_up), float(self.t_down)

    @property
    def end(self) -> float:
        """[s] when ``sigma`` reaches ``length``."""
        return self.total


class TimedMap:
    """``sigma = t - shift`` (a timed path), with an optional smooth start ramp of ``ramp`` [s] from ``start``.

    In the ramp ``u = (t - start) / ramp``: ``dsigma/dt = 3u^2 - 2u^3``, ``sigma
    = ramp (u^3 - u^4 / 2)``, which ends at ``ramp / 2``: ``shift = start +
    ramp / 2``. Before the ramp ``sigma = 0`` at rest.
    """

    def __init__(self, shift: float, length: float, ramp: float = 0.0) -> None:
        self.shift = shift
        self.length = length
        self.ramp = ramp
        self.start = shift - 0.5 * ramp

    def scalar(self, t: float) -> tuple[float, float, float]:
        """(sigma, dsigma/dt, d2sigma/dt2) at ``t`` [s]."""
        if self.ramp > 0.0 and t < self.start + self.ramp:
            if t < self.start:
                return 0.0, 0.0, 0.0
            r = self.ramp
            u = (t - self.start) / r
            return r * u**3 * (1.0 - 0.5 * u), u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / r
        return t - self.shift, 1.0, 0.0

    def many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`scalar`."""
        sigma, rate, rate2 = t - self.shift, np.ones_like(t), np.zeros_like(t)
        if self.ramp > 0.0:
            r = self.ramp
            u = np.clip((t - self.start) / r, 0.0, 1.0)
            on = t < self.start + r
            sigma = np.where(on, r * u**3 * (1.0 - 0.5 * u), sigma)
            rate = np.where(on, u * u * (3.0 - 2.0 * u), rate)
            rate2 = np.where(on, 6.0 * u * (1.0 - u) / r, rate2)
        return sigma, rate, rate2

    def time_of(self, s: np.ndarray) -> np.ndarray:
        """Invert ``sigma``: the times [s] at which it passes the path times ``s``."""
        t = s + self.shift
        if self.ramp > 0.0:
            u = np.linspace(0.0, 1.0, 1001)
            in_ramp = s < 0.5 * self.ramp
            t = np.where(in_ramp, self.start + self.ramp * np.interp(s, self.ramp * u**3 * (1.0 - 0.5 * u), u), t)
        return t

    @property
    def window(self) -> tuple[float, float]:
        """(start, end) [s] of the stamped part after the ramp."""
        return self.shift + 0.5 * self.ramp, self.shift + self.length

    @property
    def end(self) -> float:
        """[s] when ``sigma`` reaches ``length``."""
        return self.shift + self.length


class Polyline:
    """Straight segments through knots at path times (K,) [s], with parabolic blends of half-widths (K,) [s].

    On a segment the path is linear in ``s``; within ``h_k`` of knot ``k`` a
    quadratic correction ``dV_k (|s - s_k| - h_k)^2 / (4 h_k)`` is added.
    Before the first knot: the first pose at rest; after the last: the last at rest.
    """

    def __init__(self, knot_times: np.ndarray, knots: np.ndarray, half_widths: np.ndarray) -> None:
        self._s = np.ascontiguousarray(knot_times, dtype=float)  # (K,) [s] path time
        self._p = np.ascontiguousarray(knots, dtype=float)  # (K, 3)
        k = self._s.shape[0]
        seg_v = np.diff(self._p, axis=0) / np.diff(self._s)[:, None] if k > 1 else np.zeros((0, 3))
        zero = np.zeros((1, 3))
        self.v_out = np.concatenate((seg_v, zero))  # (K, 3) velocity leaving knot k (0 after the last)
        self.v_in = np.concatenate((zero, seg_v))  # (K, 3) velocity arriving at knot k (0 before the first)
        self._dv = self.v_out - self.v_in  # (K, 3) velocity jump at knot k
        self._h = np.ascontiguousarray(half_widths, dtype=float)  # (K,) [s]
        safe_h = np.where(self._h > 0.0, self._h, 1.0)
        self._acc = np.where((self._h > 0.0)[:, None], self._dv / (2.0 * safe_h)[:, None], 0.0)  # (K, 3)
        self.knot_times = self._s
        self.knots = self._p
        self.length = float(self._s[-1])
        self.v_max = float(np.max(np.hypot(seg_v[:, 0], seg_v[:, 1]))) if k > 1 else 0.0
        self.w_max = float(np.max(np.abs(seg_v[:, 2]))) if k > 1 else 0.0
        #: [m/s^2] largest linear acceleration of a corner ramp
        self.peak_acceleration = float(np.max(np.hypot(self._acc[:, 0], self._acc[:, 1]))) if k else 0.0

    def end_states(self) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """((p, v, a) leaving the first knot, (p, v, a) arriving at the last); the ends are never blended."""
        zero = np.zeros(3)
        return (self._p[0], self.v_out[0], zero), (self._p[-1], self.v_in[-1], zero)

    def scalar(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (3,), at path time ``s`` [s] (right-continuous).

        Compiled (:func:`~asoc_ugv_control._path_kernels.polyline_at`): before the first knot the
        first pose at rest; on the segment after the last knot at or before ``s``, plus the blend
        of that knot (``s`` within its half-width after it) or of the next (within it before).
        """
        return polyline_at(self._s, self._p, self.v_out, self._dv, self._h, self._acc, float(s))

    def many(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`scalar`: each (T, 3)."""
        sk = self._s
        kk = sk.shape[0]
        i = np.searchsorted(sk, s, side="right") - 1
        ic = np.maximum(i, 0)
        before = i < 0
        ds = np.where(before, 0.0, s - sk[ic])
        vel = np.where(before[:, None], 0.0, self.v_out[ic])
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
        return pos, vel, acc

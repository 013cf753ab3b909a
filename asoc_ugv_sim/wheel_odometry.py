"""Wheel odometry of an n-caster vehicle: dead reckoning from wheel angle increments and swivel angles.

ROS-free (numpy in, numpy out). The simulator feeds it at every physics step and
publishes the result on ``/wheel_odom``; nothing of the ground truth is used.
The per-step update is a compiled kernel (numba, cached on disk like the model's
kernels); :meth:`WheelOdometry.body_velocity` is the same least-squares estimate in
numpy, which the tests compare it with.

Example::

    from asoc_ugv_sim import VehicleParams
    from asoc_ugv_sim.wheel_odometry import WheelOdometry
    odo = WheelOdometry(VehicleParams.table2())
    odo.reset((0.0, 0.0, 0.0))
    # 1 ms with every wheel turned by 0.0125 rad (r = 0.08 m), casters straight ahead: 1 m/s forward
    odo.update(np.full(8, 0.0125), np.zeros(4), np.zeros(4), dt=1e-3)
    print(odo.pose, odo.velocity)              # -> [0.001, 0, 0] [1, 0, 0]
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import _add_gram3, _solve3_sym, wrap_angle_kernel
from .params import VehicleParams

__all__ = ["WheelOdometry", "wrap_angle_kernel"]


class WheelOdometry:
    """Dead reckoning from wheel angle increments and swivel angles (no ground truth used).

    In the body frame (phi = 0, swivel angles ``beta_i = alpha_i - phi``) the
    wheel speeds are linear in the body velocity ``v = (v_x, v_y, w)``,
    ``omega = A G v`` (eq. (5); for caster i at ``p_i = (p_x, p_y)``, with
    ``c = cos beta_i``, ``s = sin beta_i``, ``h = L_S / 2``)::

        u_i = c v_x + s v_y + (p_x s - p_y c) w           # swivel point speed along c1
        a_i = (-s v_x + c v_y + (p_x c + p_y s) w) / L_O  # alpha_dot_i, eq. (2)
        omega_ir = (u_i + h a_i) / r,  omega_il = (u_i - h a_i) / r   # eq. (1)

    :meth:`update` takes the wheel angle increments over ``dt`` (what encoders
    give) and the swivel angles at both ends, estimates ``v = pinv(A G) omega``
    by least squares at the mid swivel angles, and integrates the pose with the
    mid-step heading. With n >= 2 casters ``A G`` has full column rank, so on a
    no-slip vehicle the estimate is exact up to the O(dt^2) integration error.

    Parameters
    ----------
    params : VehicleParams
        The vehicle (mounting points, wheel radius, wheel split, caster offset).

    Attributes
    ----------
    pose : numpy.ndarray
        (3,) X [m], Y [m], phi [rad] in the odometry frame, phi wrapped to (-pi, pi].
    velocity : numpy.ndarray
        (3,) v_x [m/s], v_y [m/s], w [rad/s] in the body frame: the mean over the last interval.
    """

    def __init__(self, params: VehicleParams) -> None:
        pts = params.mount_points
        self.n = params.n_casters
        self._px = np.ascontiguousarray(pts[:, 0])  # mounting points, body frame [m]
        self._py = np.ascontiguousarray(pts[:, 1])  # [m]
        self._r: float = params.wheel_radius  # [m]
        self._h_lo: float = 0.5 * params.wheel_split / params.caster_offset  # (L_S / 2) / L_O [1]
        self._m = np.empty((2 * self.n, 3))
        self.pose = np.zeros(3)  # X [m], Y [m], phi [rad] in odom
        self.velocity = np.zeros(3)  # v_x [m/s], v_y [m/s], w [rad/s] in base_link

    def reset(self, pose: np.ndarray | tuple[float, float, float]) -> None:
        """Restart at ``pose`` (3,) (X [m], Y [m], phi [rad]), at rest."""
        self.pose[:] = pose
        self.velocity[:] = 0.0

    def jacobian(self, swivel: np.ndarray) -> np.ndarray:
        """Return ``A G`` at phi = 0, eq. (5): wheel speeds (2n,) [rad/s] = this (2n, 3) @ body velocity.

        Parameters
        ----------
        swivel : numpy.ndarray
            (n,) swivel angles ``alpha_i - phi`` [rad].

        Returns
        -------
        numpy.ndarray
            (2n, 3), rows right then left wheel of each caster. A buffer of this object,
            overwritten by the next call.
        """
        c = np.cos(swivel)
        s = np.sin(swivel)
        m = self._m
        px, py, hl, r = self._px, self._py, self._h_lo, self._r
        u_w = px * s - py * c
        a_w = px * c + py * s
        m[0::2, 0] = (c - hl * s) / r
        m[0::2, 1] = (s + hl * c) / r
        m[0::2, 2] = (u_w + hl * a_w) / r
        m[1::2, 0] = (c + hl * s) / r
        m[1::2, 1] = (s - hl * c) / r
        m[1::2, 2] = (u_w - hl * a_w) / r
        return m

    def body_velocity(self, wheel_speeds: np.ndarray, swivel: np.ndarray) -> np.ndarray:
        """Least-squares body velocity (3,) [m/s, m/s, rad/s] from wheel speeds (2n,) [rad/s] at swivel angles (n,)."""
        m = self.jacobian(swivel)
        return np.linalg.solve(m.T @ m, m.T @ wheel_speeds)

    def update(self, dtheta: np.ndarray, swivel0: np.ndarray, swivel1: np.ndarray, dt: float) -> None:
        """Integrate one interval ``dt`` [s] with wheel angle increments ``dtheta`` (2n,) [rad].

        Compiled (the simulator calls it at every physics step); :meth:`body_velocity`
        is the same least-squares estimate in numpy, which the tests compare it with.

        Parameters
        ----------
        dtheta : numpy.ndarray
            (2n,) wheel angle increments over the interval [rad], right then left wheel of each caster.
        swivel0, swivel1 : numpy.ndarray
            (n,) swivel angles ``alpha_i - phi`` [rad] at the start and at the end of the interval
            (wrapped or not: their difference is wrapped).
        dt : float
            Length of the interval [s], > 0.
        """
        _odometry_step(self.pose, self.velocity, dtheta, swivel0, swivel1, dt, self._px, self._py, self._r, self._h_lo)

    def update_steps(self, dtheta: np.ndarray, swivel0: np.ndarray, swivel1: np.ndarray, dt: float) -> None:
        """:meth:`update` for each row of ``dtheta`` (S, 2n), ``swivel0``/``swivel1`` (S, n), in one compiled call."""
        _odometry_steps(self.pose, self.velocity, dtheta, swivel0, swivel1, dt, self._px, self._py, self._r,
                        self._h_lo)


@njit(cache=True, nogil=True)
def _odometry_steps(pose, vel, dtheta, sw0, sw1, dt, px, py, r, hl):  # noqa: ANN001, ANN202, PLR0917 (numba kernel: untyped positional arrays)
    """:func:`_odometry_step` for each row of ``dtheta``, ``sw0``, ``sw1`` in turn."""
    for k in range(dtheta.shape[0]):
        _odometry_step(pose, vel, dtheta[k], sw0[k], sw1[k], dt, px, py, r, hl)


@njit(cache=True, nogil=True)
def _odometry_step(pose, vel, dtheta, sw0, sw1, dt, px, py, r, hl):  # noqa: ANN001, ANN202, PLR0917 (numba kernel: untyped positional arrays)
    """Least-squares body velocity from wheel increments at the mid swivel angles, then a midpoint pose step.

    ``pose`` (3,) and ``vel`` (3,) are updated in place; ``r`` is the wheel radius [m],
    ``hl`` is (L_S / 2) / L_O. The normal equations ``(A G)^T (A G) v = (A G)^T omega`` (eq. (5))
    are accumulated caster by caster and solved as a 3x3 SPD system.
    """
    gram = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    b0 = b1 = b2 = 0.0
    for i in range(px.shape[0]):
        beta = sw0[i] + 0.5 * wrap_angle_kernel(sw1[i] - sw0[i])  # mid swivel angle [rad]
        c = math.cos(beta)
        s = math.sin(beta)
        u_w = px[i] * s - py[i] * c
        a_w = px[i] * c + py[i] * s
        for side in range(2):
            sign = 1.0 if side == 0 else -1.0  # right wheel +, left wheel -
            m0 = (c - sign * hl * s) / r
            m1 = (s + sign * hl * c) / r
            m2 = (u_w + sign * hl * a_w) / r
            w = dtheta[2 * i + side] / dt  # mean wheel speed [rad/s]
            gram = _add_gram3(gram, m0, m1, m2)
            b0 += m0 * w
            b1 += m1 * w
            b2 += m2 * w
    a00, a01, a02, a11, a12, a22 = gram
    _solve3_sym(a00, a01, a02, a11, a12, a22, b0, b1, b2, vel)  # normal equations, SPD
    vx = vel[0]
    vy = vel[1]
    wz = vel[2]
    dphi = wz * dt
    heading = pose[2] + 0.5 * dphi  # mid-step heading [rad]
    ch = math.cos(heading)
    sh = math.sin(heading)
    pose[0] += (ch * vx - sh * vy) * dt
    pose[1] += (sh * vx + ch * vy) * dt
    pose[2] = wrap_angle_kernel(pose[2] + dphi)

"""Compiled closed loop: the inverse-dynamics law, a torque distribution and the RK4 plant, for N vehicles.

One kernel, :func:`closed_loop_batch`, runs every vehicle in ``prange``: at each
control tick the law of ``InverseDynamicsController.compute`` (eqs. (32)-(34),
with the hold compensation if ``hold_period > 0``) with the same operations in
the same order, then the torque held over ``sub`` RK4 steps of the plant
(``asoc_ugv_sim._kernels.rk4_steps``). The public wrapper is
:func:`asoc_ugv_control.closed_loop.simulate_batch`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from asoc_ugv_sim import _kernels

from . import _alloc_kernels

__all__ = ["DIST_BOUNDED", "DIST_MIN_NORM", "DIST_PAPER", "checked_law", "closed_loop_batch"]

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}

DIST_PAPER = 0
DIST_MIN_NORM = 1
DIST_BOUNDED = 2
_TWO_PI = 2.0 * math.pi


@njit(**_OPTS)
def _law(x, pd, vd, ad, kp, kd, prm, pts, exact, dist, limit, yaw_weight, hold, xc, aq, tau, scratch, state, amat):  # noqa: PLR0912 (the controller's compute, step by step)
    """Torques ``tau`` for plant state ``x`` and reference ``(pd, vd, ad)``; returns the count of limited torques."""
    n = pts.shape[0]
    for j in range(6 + n):
        xc[j] = x[j]  # the controller's own state vector: pose, velocity, caster headings
    for j in range(3):
        aq[j] = kd[j] * (x[3 + j] - vd[j])
    e2 = _kernels.wrap_angle_kernel(x[2] - pd[2])
    aq[0] += kp[0] * (x[0] - pd[0])
    aq[1] += kp[1] * (x[1] - pd[1])
    aq[2] += kp[2] * e2
    for j in range(3):
        aq[j] = ad[j] - aq[j]  # eq. (34)
    acc = scratch[0:3]
    alpha_dot = scratch[3 : 3 + n]
    omega = scratch[3 + n : 3 + 3 * n]
    if hold > 0.0:
        h = 0.5 * hold
        zero = scratch[3 + 3 * n : 3 + 5 * n]
        zero[:] = 0.0
        _kernels.forward(xc[2], xc[3:6], xc[6 : 6 + n], zero, prm, pts, exact, acc, alpha_dot, omega)  # eq. (2)
        for j in range(3):
            xc[j] += h * xc[3 + j] + (0.5 * h * h) * aq[j]
        for j in range(3):
            xc[3 + j] += h * aq[j]
        for i in range(n):
            xc[6 + i] += h * alpha_dot[i]
    held = 0
    if dist == DIST_PAPER:
        _kernels.inverse(xc[2], xc[3:6], xc[6 : 6 + n], aq, prm, pts, exact, tau)  # eq. (32)
    else:
        c = acc
        _kernels.torque_map(xc[2], xc[3:6], xc[6 : 6 + n], prm, pts, exact, amat, c)
        rhs = scratch[3 + 5 * n : 6 + 5 * n]
        for j in range(3):
            rhs[j] = aq[j] - c[j]
        if dist == DIST_MIN_NORM or not limit < math.inf:
            _alloc_kernels.min_norm(amat, rhs, tau)
        else:
            held = _alloc_kernels.bounded(amat, rhs, limit, yaw_weight, tau, state)
    if limit < math.inf:
        for j in range(2 * n):
            if tau[j] > limit:
                tau[j] = limit
                held += 1
            elif tau[j] < -limit:
                tau[j] = -limit
                held += 1
    return held


@njit(**_OPTS)
def checked_law(pose, velocity, alpha, omega, pd, vd, ad, x, kp, kd, prm, pts, exact, dist, limit, yaw_weight, hold,
                xc, aq, tau, scratch, state, amat):
    """``InverseDynamicsController.compute`` in one call: the measured state into ``x``, the checks, :func:`_law`.

    Returns -1 if a measured value (pose, velocity, caster headings, wheel speeds) is not
    finite, -2 if the reference is not (``tau`` untouched either way: the caller raises, as
    its Python checks do), else :func:`_law`'s count of limited torques.
    """
    n = pts.shape[0]
    ok = True
    for j in range(3):
        x[j] = pose[j]
        x[3 + j] = velocity[j]
        ok = ok and math.isfinite(pose[j]) and math.isfinite(velocity[j])
    for i in range(n):
        x[6 + i] = alpha[i]
        ok = ok and math.isfinite(alpha[i])
    for i in range(omega.shape[0]):
        ok = ok and math.isfinite(omega[i])
    if not ok:
        return -1
    for j in range(3):
        if not (math.isfinite(pd[j]) and math.isfinite(vd[j]) and math.isfinite(ad[j])):
            return -2
    return _law(x, pd, vd, ad, kp, kd, prm, pts, exact, dist, limit, yaw_weight, hold, xc, aq, tau, scratch, state,
                amat)


@njit(parallel=True, **_OPTS)
def closed_loop_batch(
    xs, plant_prm, plant_pts, plant_exact, ctrl_prm, ctrl_pts, ctrl_exact, kp, kd, limit, yaw_weight, dist, hold,
    ref_pos, ref_vel, ref_acc, dt, sub, log_x, log_tau, saturation, sq_err, max_err, peak_tau,
):
    """Run N vehicles ``xs`` (N, 6 + 3n), advanced in place, over the T ticks of their references (N, T, 3).

    Logs (if ``log_x`` has T rows, else none) the state and torque at every
    tick (before the step), and accumulates per vehicle: torques limited
    (clipped or held at the bound), the sum of squared position errors [m^2],
    the largest position error [m] and the largest |tau| [N m].
    """
    nv = xs.shape[0]
    nx = xs.shape[1]
    n = plant_pts.shape[1]
    ticks = ref_pos.shape[1]
    logging = log_x.shape[1] == ticks
    for v in prange(nv):
        x = xs[v]
        work = np.empty((6, nx))
        xc = np.empty(nx)
        aq = np.empty(3)
        tau = np.empty(2 * n)
        scratch = np.empty(6 + 5 * n)
        amat = np.empty((3, 2 * n))
        state = np.empty(2 * n, dtype=np.int64)
        count = 0
        sq = 0.0
        worst = 0.0
        peak = 0.0
        for k in range(ticks):
            pd = ref_pos[v, k]
            count += _law(
                x, pd, ref_vel[v, k], ref_acc[v, k], kp[v], kd[v], ctrl_prm[v], ctrl_pts[v], ctrl_exact, dist,
                limit[v], yaw_weight[v], hold, xc, aq, tau, scratch, state, amat,
            )
            err2 = (x[0] - pd[0]) ** 2 + (x[1] - pd[1]) ** 2
            sq += err2
            worst = max(worst, math.sqrt(err2))
            for j in range(2 * n):
                peak = max(peak, abs(tau[j]))
            if logging:
                for j in range(nx):
                    log_x[v, k, j] = x[j]
                for j in range(2 * n):
                    log_tau[v, k, j] = tau[j]
            _kernels.rk4_steps(x, tau, dt, sub, plant_prm[v], plant_pts[v], plant_exact, work)
        saturation[v] = count
        sq_err[v] = sq
        max_err[v] = worst
        peak_tau[v] = peak

"""Compiled torque distributions: the minimum-norm split and its box-bounded version.

Both work on the affine map of eq. (24) at the current state, ``Xddot = A tau + c``
(``AsocModel.torque_map``, kernel ``asoc_ugv_sim._kernels.torque_map``), with
``A`` (3, m), ``m = 2n`` wheel torques, and the torque-made part of the demanded
acceleration ``rhs = a - c`` (3,).

* :func:`min_norm`: ``tau = A^T (A A^T)^-1 rhs``, the least-squares (smallest
  Euclidean norm) torques that give ``rhs`` exactly.
* :func:`bounded`: the smallest torques with ``|tau_i| <= limit`` that give ``rhs``.
  It is solved as the box-constrained, strictly convex QP::

      min_tau  1/2 |tau|^2 + 1/(2 eps) |W (A tau - rhs)|^2   s.t.  -limit <= tau_i <= limit

  with ``W = diag(1, 1, yaw_weight)`` and ``eps = PENALTY * trace(A A^T) / 3``
  (``PENALTY = 1e-6``). When ``rhs`` is reachable under the bound, the active
  set the penalised problem ends with is then *polished*: the free torques are
  re-solved with ``A tau = rhs`` as an equality (``tau_F = A_F^T (A_F A_F^T)^-1
  (rhs - A_B tau_B)``) and kept if they are within the bound and every bound
  torque's multiplier has the right sign, which makes ``tau`` the exact
  minimum-norm bounded torque (as OSQP's polishing does); when it is not, ``tau`` gives the
  reachable acceleration closest to the demand in the weighted norm
  ``|W (Xddot - a)|`` (the degradation priority: a yaw error counts
  ``yaw_weight`` [m] times a linear one), and the smallest torques among those.

  Solver: a primal active-set method on the box (Nocedal and Wright, Alg. 16.3),
  started at the clipped minimum-norm torques, which are feasible for the box.
  Each subproblem (free torques F, the others at a bound) has the closed form
  ``tau_F = A_F^T y``, ``(A_F A_F^T + eps W^-2) y = rhs - A_B tau_B``: one 3x3
  solve whatever n is, by Cholesky (the adjugate of the other kernels loses
  the small eigenvalue ``eps`` of a rank-deficient ``A_F A_F^T`` to rounding).
  Strict convexity makes it finite; it takes a few iterations (about 2m at
  most). If the minimum-norm torques are within the bound they are returned as
  they are (then ``bounded == min_norm`` exactly).

These kernels allocate nothing but a (3,) scratch, so the compiled closed loop
(:mod:`asoc_ugv_control.closed_loop`) calls them per vehicle in ``prange``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from asoc_ugv_sim._kernels import _add_gram3, _solve3_sym

__all__ = ["PENALTY", "bounded", "min_norm"]

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}

PENALTY = 1e-6  # eps / (mean eigenvalue of A A^T): weight of the torque norm against the acceleration residual
_RANK_TOL = 1e-9  # a Cholesky pivot below this (relative to the trace) means A_F A_F^T is singular: no polish
_MULT_TOL = 1e-12  # a bound's multiplier this far on the wrong side (relative) is not released
_MAX_ITER_PER_TORQUE = 8  # active-set iterations allowed per torque (it needs about 2 in all)


@njit(**_OPTS)
def min_norm(amat, rhs, tau):
    """Minimum-norm torques ``tau`` (m,) with ``amat tau = rhs``: ``A^T (A A^T)^-1 rhs``."""
    m = amat.shape[1]
    gram = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(m):
        gram = _add_gram3(gram, amat[0, j], amat[1, j], amat[2, j])
    s00, s01, s02, s11, s12, s22 = gram
    y = np.empty(3)
    _solve3_sym(s00, s01, s02, s11, s12, s22, rhs[0], rhs[1], rhs[2], y)
    for j in range(m):
        tau[j] = amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2]


@njit(**_OPTS)
def _chol3(s00, s01, s02, s11, s12, s22, r0, r1, r2, y):
    """Solve a symmetric positive (semi)definite 3x3 system by LDL^T; returns the smallest pivot."""
    d0 = s00
    l10 = s01 / d0
    l20 = s02 / d0
    d1 = s11 - l10 * s01
    l21 = (s12 - l20 * s01) / d1
    d2 = s22 - l20 * s02 - l21 * l21 * d1
    z0 = r0
    z1 = r1 - l10 * z0
    z2 = r2 - l20 * z0 - l21 * z1
    y[2] = z2 / d2
    y[1] = z1 / d1 - l21 * y[2]
    y[0] = z0 / d0 - l10 * y[1] - l20 * y[2]
    return min(d0, d1, d2)


@njit(**_OPTS)
def _subproblem(amat, rhs, tau, state, reg0, reg2, y):
    """Solve for the free torques (``state == 0``) with the bound ones held; writes ``y`` (3,), returns the pivot."""
    m = amat.shape[1]
    gram = (reg0, 0.0, 0.0, reg0, 0.0, reg2)
    r0 = rhs[0]
    r1 = rhs[1]
    r2 = rhs[2]
    for j in range(m):
        a0 = amat[0, j]
        a1 = amat[1, j]
        a2 = amat[2, j]
        if state[j] == 0:
            gram = _add_gram3(gram, a0, a1, a2)
        else:
            r0 -= a0 * tau[j]
            r1 -= a1 * tau[j]
            r2 -= a2 * tau[j]
    s00, s01, s02, s11, s12, s22 = gram
    return _chol3(s00, s01, s02, s11, s12, s22, r0, r1, r2, y)


@njit(**_OPTS)
def bounded(amat, rhs, limit, yaw_weight, tau, state):  # noqa: PLR0912, PLR0915 (one active-set method, in order)
    """Smallest torques ``tau`` (m,) within ``[-limit, limit]`` for ``rhs`` (see the module docstring).

    ``state`` (m,) int64 scratch: on return -1 / +1 for a torque at the lower /
    upper bound, 0 for a free one. Returns the number of torques at a bound.
    """
    m = amat.shape[1]
    min_norm(amat, rhs, tau)
    worst = 0.0
    for j in range(m):
        state[j] = 0
        worst = max(worst, abs(tau[j]))
    if worst <= limit:
        return 0
    trace = 0.0
    for j in range(m):
        trace += amat[0, j] ** 2 + amat[1, j] ** 2 + amat[2, j] ** 2
    eps = PENALTY * trace / 3.0
    reg0 = eps  # eps W^-2 on the linear rows ...
    reg2 = eps / (yaw_weight * yaw_weight)  # ... and on the yaw row
    # feasible start: the clipped minimum-norm torques, the clipped ones bound
    for j in range(m):
        if tau[j] > limit:
            tau[j] = limit
            state[j] = 1
        elif tau[j] < -limit:
            tau[j] = -limit
            state[j] = -1
    y = np.empty(3)
    scale = limit * limit  # multipliers are compared as limit * d objective / d tau_j [N^2 m^2]
    for _ in range(_MAX_ITER_PER_TORQUE * m):
        _subproblem(amat, rhs, tau, state, reg0, reg2, y)
        # step towards the subproblem's minimiser, stopped by the first free torque to meet a bound
        step = 1.0
        block = -1
        for j in range(m):
            if state[j] != 0:
                continue
            target = amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2]
            d = target - tau[j]
            if target > limit and d > 0.0:
                frac = (limit - tau[j]) / d
                if frac < step:
                    step = frac
                    block = j
            elif target < -limit and d < 0.0:
                frac = (-limit - tau[j]) / d
                if frac < step:
                    step = frac
                    block = j
        for j in range(m):
            if state[j] == 0:
                target = amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2]
                tau[j] += step * (target - tau[j])
        if block >= 0:
            state[block] = 1 if tau[block] > 0.0 else -1
            tau[block] = limit if state[block] > 0 else -limit
            continue
        # at the subproblem's minimum: release the bound torque whose multiplier has the wrong sign the most
        release = -1
        most = _MULT_TOL * scale
        for j in range(m):
            if state[j] == 0:
                continue
            g = tau[j] - (amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2])  # d objective / d tau_j
            viol = g * limit if state[j] > 0 else -g * limit  # > 0: moving inside would lower the objective
            if viol > most:
                most = viol
                release = j
        if release < 0:
            break
        state[release] = 0
    _polish(amat, rhs, limit, tau, state, trace, y)
    count = 0
    for j in range(m):
        tau[j] = min(limit, max(-limit, tau[j]))  # rounding of the steps only
        if state[j] != 0:
            count += 1
    return count


@njit(**_OPTS)
def _polish(amat, rhs, limit, tau, state, trace, y):
    """Re-solve the free torques with ``A tau = rhs`` exactly on the final active set, if that is consistent."""
    m = amat.shape[1]
    pivot = _subproblem(amat, rhs, tau, state, 0.0, 0.0, y)
    if not pivot > _RANK_TOL * trace:  # free torques span less than the 3 accelerations: the demand is unreachable
        return
    for j in range(m):
        a_y = amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2]
        if state[j] == 0 and abs(a_y) > limit:
            return
        if state[j] * (tau[j] - a_y) > 0.0:  # a bound torque whose multiplier says it should come off the bound
            return
    for j in range(m):
        if state[j] == 0:
            tau[j] = amat[0, j] * y[0] + amat[1, j] * y[1] + amat[2, j] * y[2]

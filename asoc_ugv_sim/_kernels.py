"""Compiled kernels of the vehicle model: forward dynamics, inverse dynamics, RK4.

These are the hot paths of the simulator, the controllers and the batch
simulation. They use the block structure of the model: every caster
contributes a rank-2 term ``H_i^T N H_i`` to the 3x3 mass matrix, where

* ``H_i = E_i G_i`` (2x3) maps the body velocity ``Xdot`` to the caster's
  ``q_i = [c.o.m. speed along c1, alpha_dot_i]`` (eqs. (3), (14)),
* ``N = diag(m + 2 j_W / r^2, J_C + m b^2 + j_W L_S^2 / (2 r^2))`` is the
  caster's inertia seen through ``q_i`` (caster plus its two spinning wheels).

With ``W = [[1, L_S/2], [1, -L_S/2]]`` the wheel speeds are ``omega_i = W q_i / r``
(eq. (1)) and ``S_i = W^-T``. Substituting ``D_i = S_i diag(1, L_O)``,
``B_i = S_i diag(m, J_C + m b^2)`` and ``T_i D_i^-1 / r = A_i^T`` (docs/model.md,
correction 8) into eqs. (24)-(26) gives exactly::

    [M + sum_i H_i^T N H_i] Xddot = sum_i H_i^T (W^T k tau_i / r - N Hdot_i Xdot - g_i)

with ``g_i = [-m b alpha_dot^2, m b alpha_dot xdot_m]`` in the exact model and
``g_i = 0`` in the paper's. No dense 2n x 2n product is formed; the 3x3 system
is solved by its adjugate. ``asoc_ugv_sim.reference`` holds the literal dense
transcription of the paper's equations that the tests compare these against.

Layouts (float64, C-contiguous):

* ``prm`` (10,): m_u, J, m, J_C, b, L_S, L_O, r, j_W, k
* ``pts`` (n, 2): caster mounting points in the body frame [m]
* state (6 + 3n,): X, Y, phi, Xdot, Ydot, phidot, alpha_1..n, theta_1r, theta_1l, ..., theta_nr, theta_nl
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}



@njit(cache=True, nogil=True)
def wrap_angle_kernel(angle: float) -> float:
    """Wrap ``angle`` [rad] to (-pi, pi]: the compiled twin of :func:`asoc_ugv_sim.model.wrap_angle`.

    The same formula (``a - 2 pi rint(a / 2 pi)``, ``-pi`` to ``pi``), so both give the same float
    for every input; this one is callable from numba kernels.
    """
    wrapped = angle - 2.0 * math.pi * np.rint(angle / (2.0 * math.pi))
    if wrapped <= -math.pi:
        wrapped += 2.0 * math.pi
    return wrapped

@njit(**_OPTS)
def _solve3_sym(a00, a01, a02, a11, a12, a22, b0, b1, b2, out):
    """Solve a symmetric positive definite 3x3 system by its adjugate."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    out[0] = (c00 * b0 + c01 * b1 + c02 * b2) * inv_det
    out[1] = (c01 * b0 + c11 * b1 + c12 * b2) * inv_det
    out[2] = (c02 * b0 + c12 * b1 + c22 * b2) * inv_det


@njit(inline="always")
def _add_gram3(s, a0, a1, a2):
    """Add ``a a^T`` (``a = (a0, a1, a2)``) to the upper triangle ``s = (s00, s01, s02, s11, s12, s22)``.

    The accumulation of a 3x3 normal-equation matrix, one column at a time; returns the new tuple.
    """
    s00, s01, s02, s11, s12, s22 = s
    return s00 + a0 * a0, s01 + a0 * a1, s02 + a0 * a2, s11 + a1 * a1, s12 + a1 * a2, s22 + a2 * a2


@njit(inline="always")
def _constants(prm):
    """Unpack ``prm`` with the caster inertia ``N = diag(n1, n2)`` seen through ``q_i`` (module docstring)."""
    m = prm[2]
    j_c = prm[3]
    b = prm[4]
    l_s = prm[5]
    r = prm[7]
    j_w = prm[8]
    n1 = m + 2.0 * j_w / (r * r)
    n2 = j_c + m * b * b + j_w * l_s * l_s / (2.0 * r * r)
    return prm[0], prm[1], m, b, l_s, prm[6], r, prm[9], n1, n2


@njit(inline="always")
def _caster_rows(cph, sph, px, py, alpha_i, vel, l_o):
    """One caster's ``H_i`` rows, ``q_i = H_i Xdot`` and the lever terms of ``Hdot_i Xdot``.

    Returns ``(rpx, rpy)`` (the mounting point rotated to the world frame [m]), ``(ca, sa)``
    (cos, sin of ``alpha_i``), ``h = (h10, h11, h12, h20, h21, h22)`` (eq. (3), note 1),
    ``u`` [m/s], ``ad`` [rad/s] (``q_i``) and ``(c1p, c2p)`` (``c1^T R p_i``, ``c2^T R p_i`` [m],
    eq. (17)). Inlined, so the kernels that share it keep their single loop.
    """
    rpx = cph * px - sph * py
    rpy = sph * px + cph * py
    ca = math.cos(alpha_i)
    sa = math.sin(alpha_i)
    # H_i rows: c1^T G_i and c2^T G_i / L_O, with G_i = [I, J R p_i] (eq. (3), note 1)
    h10 = ca
    h11 = sa
    h12 = rpx * sa - rpy * ca
    h20 = -sa / l_o
    h21 = ca / l_o
    h22 = (rpx * ca + rpy * sa) / l_o
    u = h10 * vel[0] + h11 * vel[1] + h12 * vel[2]
    ad = h20 * vel[0] + h21 * vel[1] + h22 * vel[2]
    c1p = ca * rpx + sa * rpy
    c2p = ca * rpy - sa * rpx
    return rpx, rpy, ca, sa, (h10, h11, h12, h20, h21, h22), u, ad, c1p, c2p


@njit(inline="always")
def _add_caster(system, h, u, ad, c1p, c2p, w, f1, f2, m, b, l_o, n1, n2, exact):
    """Add one caster to eq. (24): ``H_i^T N H_i`` to ``Mbar``, ``H_i^T s_i`` to the right-hand side.

    ``system`` is ``(a00, a01, a02, a11, a12, a22, b0, b1, b2)`` (``Mbar`` upper triangle, right-hand
    side); ``f1``, ``f2`` are the generalized forces of the wheel torques on ``q_i`` (``W^T k tau_i / r``).
    Returns the updated tuple.
    """
    a00, a01, a02, a11, a12, a22, b0, b1, b2 = system
    h10, h11, h12, h20, h21, h22 = h
    w2 = w * w
    # Hdot_i Xdot = (Edot G + E Gdot) Xdot, eq. (17)
    cu = l_o * ad * ad - w2 * c1p
    ca_ = -(ad * u + w2 * c2p) / l_o
    s1 = f1 - n1 * cu
    s2 = f2 - n2 * ca_
    if exact:
        # rotating-frame terms dropped by eqs. (6)-(7), docs/model.md "Two variants"
        s1 += m * b * ad * ad
        s2 -= m * b * ad * u
    return (
        a00 + (n1 * h10 * h10 + n2 * h20 * h20),
        a01 + (n1 * h10 * h11 + n2 * h20 * h21),
        a02 + (n1 * h10 * h12 + n2 * h20 * h22),
        a11 + (n1 * h11 * h11 + n2 * h21 * h21),
        a12 + (n1 * h11 * h12 + n2 * h21 * h22),
        a22 + (n1 * h12 * h12 + n2 * h22 * h22),
        b0 + (h10 * s1 + h20 * s2),
        b1 + (h11 * s1 + h21 * s2),
        b2 + (h12 * s1 + h22 * s2),
    )


@njit(**_OPTS)
def state_joints(x, applied, prm, pts, jv, alpha_dot, omega):
    """The simulator's /joint_states values of state ``x`` in ``jv`` (9n,), with the rates of eqs. (1)-(5).

    ``alpha_dot`` (n,) and ``omega`` (2n,) get the rates :func:`forward` writes (the same
    rows); ``jv``: positions (swivel ``alpha_i - phi`` wrapped (n), wheel angles (2n)),
    velocities (swivel ``alpha_dot_i - phidot`` (n), wheel speeds (2n)), efforts (0 (n), the
    wheel torques ``applied`` (2n)). One call for what a lock-step period publishes.
    """
    n = pts.shape[0]
    l_s = prm[5]
    l_o = prm[6]
    r = prm[7]
    half = 0.5 * l_s
    phi = x[2]
    vel = x[3:6]
    cph = math.cos(phi)
    sph = math.sin(phi)
    for i in range(n):
        _, _, _, _, _, u, ad, _, _ = _caster_rows(cph, sph, pts[i, 0], pts[i, 1], x[6 + i], vel, l_o)
        alpha_dot[i] = ad
        omega[2 * i] = (u + half * ad) / r
        omega[2 * i + 1] = (u - half * ad) / r
        jv[i] = wrap_angle_kernel(x[6 + i] - phi)
        jv[3 * n + i] = ad - vel[2]
        jv[6 * n + i] = 0.0
    for j in range(2 * n):
        jv[n + j] = x[6 + n + j]
        jv[4 * n + j] = omega[j]
        jv[7 * n + j] = applied[j]
    return jv


@njit(cache=True, nogil=True)
def state_messages(x, applied, prm, pts, jv, alpha_dot, omega, joints, joints_at, odom, odom_at):
    """:func:`state_joints`, and the values of both state messages written where their templates hold them.

    ``joints[joints_at[j]] = jv[j]`` (the /joint_states template's 9n values) and ``odom[odom_at[j]]``
    the /odom template's 7 values of state ``x``: X, Y, the yaw quaternion's z = sin(phi/2) and
    w = cos(phi/2), the twist in the body frame (REP 105) ``v_x, v_y, w_z``. One call for
    what :class:`~asoc_ugv_sim.vehicle_output.VehicleOutput` publishes first in a period, with
    the operations of its Python writer (the same floats).
    """
    state_joints(x, applied, prm, pts, jv, alpha_dot, omega)
    for j in range(jv.shape[0]):
        joints[joints_at[j]] = jv[j]
    phi = x[2]
    half = 0.5 * phi
    cph = math.cos(phi)
    sph = math.sin(phi)
    vx = x[3]
    vy = x[4]
    odom[odom_at[0]] = x[0]
    odom[odom_at[1]] = x[1]
    odom[odom_at[2]] = math.sin(half)
    odom[odom_at[3]] = math.cos(half)
    odom[odom_at[4]] = cph * vx + sph * vy
    odom[odom_at[5]] = -sph * vx + cph * vy
    odom[odom_at[6]] = x[5]


@njit(**_OPTS)
def forward(phi, vel, alpha, tau, prm, pts, exact, acc, alpha_dot, omega):
    """Forward dynamics, eq. (24): body acceleration ``acc`` (3,) under wheel torques ``tau`` (2n,).

    Also writes ``alpha_dot`` (n,) [rad/s] and the wheel speeds ``omega`` (2n,) [rad/s]
    (eqs. (1)-(5)). ``exact`` selects the exact model (with ``g_i``) over the paper's.
    """
    m_u, j_body, m, b, l_s, l_o, r, k, n1, n2 = _constants(prm)
    gain = k / r
    half = 0.5 * l_s
    cph = math.cos(phi)
    sph = math.sin(phi)
    system = (m_u, 0.0, 0.0, m_u, 0.0, j_body, 0.0, 0.0, 0.0)
    for i in range(alpha.shape[0]):
        _, _, _, _, h, u, ad, c1p, c2p = _caster_rows(cph, sph, pts[i, 0], pts[i, 1], alpha[i], vel, l_o)
        # W^T k tau_i / r: generalized forces of the two wheel torques on q_i
        tr = tau[2 * i]
        tl = tau[2 * i + 1]
        system = _add_caster(system, h, u, ad, c1p, c2p, vel[2], gain * (tr + tl), gain * half * (tr - tl),
                             m, b, l_o, n1, n2, exact)
        alpha_dot[i] = ad
        omega[2 * i] = (u + half * ad) / r
        omega[2 * i + 1] = (u - half * ad) / r
    a00, a01, a02, a11, a12, a22, b0, b1, b2 = system
    _solve3_sym(a00, a01, a02, a11, a12, a22, b0, b1, b2, acc)


@njit(**_OPTS)
def inverse(phi, vel, alpha, acc, prm, pts, exact, tau):
    """Inverse dynamics, eqs. (29)-(31): wheel torques ``tau`` (2n,) that give ``acc`` (3,).

    The body force is split over the casters by ``G# = G (G^T G)^-1`` (eq. (27)):
    ``F_i = G_i (G^T G)^-1 M acc``. Per caster, eq. (28) and (22) then read
    ``tau_i = (r / k) S_i [N qdot_i + g_i + diag(1, L_O) T_i^T F_i]``.
    """
    m_u, j_body, m, b, l_s, l_o, r, k, n1, n2 = _constants(prm)
    scale = r / k
    cph = math.cos(phi)
    sph = math.sin(phi)
    w2 = vel[2] * vel[2]
    n = alpha.shape[0]
    # G^T G = [[n, 0, -sum Rp_y], [0, n, sum Rp_x], [., ., sum |p|^2]]
    sx = 0.0
    sy = 0.0
    sq = 0.0
    for i in range(n):
        rpx = cph * pts[i, 0] - sph * pts[i, 1]
        rpy = sph * pts[i, 0] + cph * pts[i, 1]
        sx += rpx
        sy += rpy
        sq += rpx * rpx + rpy * rpy
    y = np.empty(3)
    _solve3_sym(float(n), 0.0, -sy, float(n), sx, sq, m_u * acc[0], m_u * acc[1], j_body * acc[2], y)
    for i in range(n):
        rpx, rpy, ca, sa, h, u, ad, c1p, c2p = _caster_rows(cph, sph, pts[i, 0], pts[i, 1], alpha[i], vel, l_o)
        h10, h11, h12, h20, h21, h22 = h
        qd1 = h10 * acc[0] + h11 * acc[1] + h12 * acc[2] + l_o * ad * ad - w2 * c1p
        qd2 = h20 * acc[0] + h21 * acc[1] + h22 * acc[2] - (ad * u + w2 * c2p) / l_o
        fx = y[0] - y[2] * rpy
        fy = y[1] + y[2] * rpx
        z1 = n1 * qd1 + ca * fx + sa * fy
        z2 = n2 * qd2 + l_o * (ca * fy - sa * fx)
        if exact:
            z1 -= m * b * ad * ad
            z2 += m * b * ad * u
        tau[2 * i] = scale * (0.5 * z1 + z2 / l_s)
        tau[2 * i + 1] = scale * (0.5 * z1 - z2 / l_s)


@njit(**_OPTS)
def _deriv(x, tau, prm, pts, exact, n, dx, acc, ad, om):
    forward(x[2], x[3:6], x[6 : 6 + n], tau, prm, pts, exact, acc, ad, om)
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = acc[0]
    dx[4] = acc[1]
    dx[5] = acc[2]
    for i in range(n):
        dx[6 + i] = ad[i]
        dx[6 + n + 2 * i] = om[2 * i]
        dx[6 + n + 2 * i + 1] = om[2 * i + 1]


@njit(**_OPTS)
def rk4_steps(x, tau, dt, steps, prm, pts, exact, work):
    """Advance state ``x`` in place by ``steps`` classical RK4 steps of ``dt`` [s].

    ``tau`` is held constant over the interval (zero-order hold, as a motor
    driver applies a command). ``work`` is a scratch array of shape (6, 6 + 3n)
    so that the loop allocates nothing.
    """
    n = pts.shape[0]
    nx = x.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    scratch = work[5]
    acc = scratch[0:3]
    ad = scratch[3 : 3 + n]
    om = scratch[3 + n : 3 + 3 * n]
    for _ in range(steps):
        _deriv(x, tau, prm, pts, exact, n, k1, acc, ad, om)
        for j in range(nx):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        _deriv(xt, tau, prm, pts, exact, n, k2, acc, ad, om)
        for j in range(nx):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        _deriv(xt, tau, prm, pts, exact, n, k3, acc, ad, om)
        for j in range(nx):
            xt[j] = x[j] + dt * k3[j]
        _deriv(xt, tau, prm, pts, exact, n, k4, acc, ad, om)
        for j in range(nx):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(parallel=True, **_OPTS)
def rk4_steps_batch(xs, taus, dt, steps, prm, pts, exact):
    """Advance many vehicles ``xs`` (N, 6 + 3n) in place under torques ``taus`` (N, 2n)."""
    nv = xs.shape[0]
    nx = xs.shape[1]
    for v in prange(nv):
        work = np.empty((6, nx))
        rk4_steps(xs[v], taus[v], dt, steps, prm, pts, exact, work)


@njit(**_OPTS)
def kinetic_energy(phi, vel, alpha, prm, pts):
    """Kinetic energy [J]: body plus sum over casters of q_i^T N q_i / 2."""
    m_u, j_body, _, _, _, l_o, _, _, n1, n2 = _constants(prm)
    cph = math.cos(phi)
    sph = math.sin(phi)
    e = 0.5 * (m_u * (vel[0] * vel[0] + vel[1] * vel[1]) + j_body * vel[2] * vel[2])
    for i in range(alpha.shape[0]):
        rpx = cph * pts[i, 0] - sph * pts[i, 1]
        rpy = sph * pts[i, 0] + cph * pts[i, 1]
        ca = math.cos(alpha[i])
        sa = math.sin(alpha[i])
        u = ca * vel[0] + sa * vel[1] + (rpx * sa - rpy * ca) * vel[2]
        ad = (-sa * vel[0] + ca * vel[1] + (rpx * ca + rpy * sa) * vel[2]) / l_o
        e += 0.5 * (n1 * u * u + n2 * ad * ad)
    return e


@njit(**_OPTS)
def torque_map(phi, vel, alpha, prm, pts, exact, amat, c):
    """The affine torque-to-acceleration map of eq. (24): ``Xddot = amat tau + c``.

    Writes ``amat`` (3, 2n) [1/(kg m) and 1/(kg m^2)] and ``c`` (3,) (the body
    acceleration at zero torque: the velocity terms). Eq. (24) is linear in
    ``tau`` at a given state: column ``2i`` (right wheel) is
    ``Mbar^-1 (k / r) (h1_i + (L_S/2) h2_i)``, column ``2i + 1`` (left) the same with
    ``-(L_S/2)``, where ``h1_i``, ``h2_i`` are the rows of ``H_i``; ``c`` is computed by
    the very operations of :func:`forward` with ``tau = 0``.
    """
    m_u, j_body, m, b, l_s, l_o, r, k, n1, n2 = _constants(prm)
    gain = k / r
    half = 0.5 * l_s
    cph = math.cos(phi)
    sph = math.sin(phi)
    system = (m_u, 0.0, 0.0, m_u, 0.0, j_body, 0.0, 0.0, 0.0)
    n = alpha.shape[0]
    for i in range(n):
        _, _, _, _, h, u, ad, c1p, c2p = _caster_rows(cph, sph, pts[i, 0], pts[i, 1], alpha[i], vel, l_o)
        # as forward() with tau = 0, bit for bit
        system = _add_caster(system, h, u, ad, c1p, c2p, vel[2], gain * 0.0, gain * half * 0.0,
                             m, b, l_o, n1, n2, exact)
        h10, h11, h12, h20, h21, h22 = h
        # generalized forces of a unit torque on the right (+) and left (-) wheel
        amat[0, 2 * i] = gain * (h10 + half * h20)
        amat[1, 2 * i] = gain * (h11 + half * h21)
        amat[2, 2 * i] = gain * (h12 + half * h22)
        amat[0, 2 * i + 1] = gain * (h10 - half * h20)
        amat[1, 2 * i + 1] = gain * (h11 - half * h21)
        amat[2, 2 * i + 1] = gain * (h12 - half * h22)
    a00, a01, a02, a11, a12, a22, b0, b1, b2 = system
    _solve3_sym(a00, a01, a02, a11, a12, a22, b0, b1, b2, c)
    col = np.empty(3)
    for j in range(2 * n):
        _solve3_sym(a00, a01, a02, a11, a12, a22, amat[0, j], amat[1, j], amat[2, j], col)
        amat[0, j] = col[0]
        amat[1, j] = col[1]
        amat[2, j] = col[2]

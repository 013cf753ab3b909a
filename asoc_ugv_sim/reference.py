"""Literal dense transcription of the paper's matrices and eqs. (24)-(31), for checking.

Every matrix of Section II is built as printed (with the corrections of
docs/model.md, "Corrections to the printed paper"), block-diagonal and all. It is slow (hundreds of microseconds per
call) and exists so that the tests can compare the compiled kernels of
``asoc_ugv_sim._kernels`` against the paper's own formulation, and so that a
reader can find each equation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import AsocModel
from .params import VehicleParams

__all__ = ["PaperMatrices", "paper_matrices", "reference_derivative", "reference_forward", "reference_inverse"]


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    i = j = 0
    for b in blocks:
        out[i : i + b.shape[0], j : j + b.shape[1]] = b
        i += b.shape[0]
        j += b.shape[1]
    return out


@dataclass(frozen=True)
class PaperMatrices:
    """The matrices of Section II at one state (shapes for n casters in brackets)."""

    A: np.ndarray  # (2n, 2n) eq. (1), (4)
    A_dot: np.ndarray  # (2n, 2n)
    G: np.ndarray  # (2n, 3) eq. (3)
    G_dot: np.ndarray  # (2n, 3)
    E: np.ndarray  # (2n, 2n) eq. (14), (15)
    E_dot: np.ndarray  # (2n, 2n)
    B: np.ndarray  # (2n, 2n) eq. (10), (13)
    D_inv: np.ndarray  # (2n, 2n) eq. (13): Diag(T_iC^I D_i^-1)
    D: np.ndarray  # (2n, 2n) eqs. (28), (31): Diag(D_i T_i^T) (note 6)
    S: np.ndarray  # (2n, 2n) Diag(S_i), exact model
    M: np.ndarray  # (3, 3)
    R: np.ndarray  # (2n, 2n) eq. (18)
    K: np.ndarray  # (2n, 2n) eq. (19)
    J_W: np.ndarray  # (2n, 2n) eq. (21)
    G_pinv: np.ndarray  # (2n, 3) G# = G (G^T G)^-1, eq. (27) (note 3)
    g: np.ndarray  # (2n,) rotating-frame terms of the exact model
    alpha_dot: np.ndarray  # (n,)


def paper_matrices(params: VehicleParams, x: np.ndarray) -> PaperMatrices:
    """Build every matrix of Section II at state ``x`` (layout of ``asoc_ugv_sim.model``)."""
    n = params.n_casters
    pose, xdot, alpha, _ = AsocModel(params).split(x)
    phi = pose[2]
    r = params.wheel_radius
    l_s = params.wheel_split
    l_o = params.caster_offset
    m = params.caster_mass
    b = params.caster_com_offset
    jc = params.caster_inertia
    ratio = l_s / (2.0 * l_o)
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    rot_d = np.array([[-np.sin(phi), -np.cos(phi)], [np.cos(phi), -np.sin(phi)]])  # dR/dphi
    g_blocks, gd_blocks = [], []
    for p in params.mount_points:
        # x_i = X + R(phi) p_i  =>  dx_i/dphi = R'(phi) p_i (note 1)
        g_blocks.append(np.column_stack((np.eye(2), rot_d @ p)))
        gd_blocks.append(np.column_stack((np.zeros((2, 2)), -(rot @ p) * xdot[2])))
    G = np.vstack(g_blocks)
    G_dot = np.vstack(gd_blocks)
    xc_dot = G @ xdot
    a_blk, ad_blk, e_blk, ed_blk, b_blk, dinv_blk, d_blk, s_blk = ([] for _ in range(8))
    alpha_dot = np.empty(n)
    g = np.empty(2 * n)
    for i in range(n):
        c, s = np.cos(alpha[i]), np.sin(alpha[i])
        T = np.array([[c, -s], [s, c]])
        alpha_dot[i] = (-s * xc_dot[2 * i] + c * xc_dot[2 * i + 1]) / l_o
        ad = alpha_dot[i]
        a_blk.append(np.array([[c - ratio * s, s + ratio * c], [c + ratio * s, s - ratio * c]]) / r)
        ad_blk.append(ad * np.array([[-s - ratio * c, c - ratio * s], [-s + ratio * c, c + ratio * s]]) / r)
        e_blk.append(np.array([[c, s], [-s / l_o, c / l_o]]))  # note 2
        ed_blk.append(ad * np.array([[-s, c], [-c / l_o, -s / l_o]]))
        jb = jc + m * b * b
        b_blk.append(0.5 * np.array([[m, 2.0 * jb / l_s], [m, -2.0 * jb / l_s]]))
        D_i = 0.5 * np.array([[1.0, 2.0 * l_o / l_s], [1.0, -2.0 * l_o / l_s]])
        dinv_blk.append(T @ np.linalg.inv(D_i))
        d_blk.append(D_i @ T.T)
        s_blk.append(0.5 * np.array([[1.0, 2.0 / l_s], [1.0, -2.0 / l_s]]))
        u = c * xc_dot[2 * i] + s * xc_dot[2 * i + 1]
        g[2 * i] = -m * b * ad * ad
        g[2 * i + 1] = m * b * ad * u
    eye = np.eye(2 * n)
    return PaperMatrices(
        A=_block_diag(a_blk),
        A_dot=_block_diag(ad_blk),
        G=G,
        G_dot=G_dot,
        E=_block_diag(e_blk),
        E_dot=_block_diag(ed_blk),
        B=_block_diag(b_blk),
        D_inv=_block_diag(dinv_blk),
        D=_block_diag(d_blk),
        S=_block_diag(s_blk),
        M=np.diag([params.chassis_mass, params.chassis_mass, params.chassis_inertia]),
        R=r * eye,
        K=params.gear_ratio * eye,
        J_W=params.wheel_inertia * eye,
        G_pinv=G @ np.linalg.inv(G.T @ G),
        g=g,
        alpha_dot=alpha_dot,
    )


def reference_derivative(params: VehicleParams, x: np.ndarray, tau: np.ndarray, *, exact: bool) -> np.ndarray:
    """The state derivative ``dx/dt`` (6 + 3n,) from one build of the dense matrices: eqs. (24)-(26), (1)-(5).

    The body acceleration is eq. (24) (plus ``- S g`` inside the bracket for the exact model,
    docs/model.md, "Two variants"); the caster and wheel rates come from the same matrices.
    """
    P = paper_matrices(params, x)
    xdot = AsocModel(params).split(x)[1]
    R_inv = np.linalg.inv(P.R)
    inertia = R_inv @ P.J_W @ P.A + P.B @ P.E
    Y = np.linalg.solve(P.M + P.G.T @ P.D_inv @ inertia @ P.G, P.G.T @ P.D_inv)  # eq. (25)
    Z = (R_inv @ P.J_W @ P.A_dot + P.B @ P.E_dot) @ P.G + inertia @ P.G_dot  # eq. (26)
    rhs = R_inv @ P.K @ tau - Z @ xdot
    if exact:
        rhs = rhs - P.S @ P.g
    acc = Y @ rhs  # eq. (24)
    omega = P.A @ P.G @ xdot  # eqs. (1), (3): wheel speeds
    return np.concatenate((xdot, acc, P.alpha_dot, omega))


def reference_forward(params: VehicleParams, x: np.ndarray, tau: np.ndarray, *, exact: bool) -> np.ndarray:
    """Eqs. (24)-(26): the body acceleration (3,); ``- S g`` added for the exact model (docs/model.md)."""
    return reference_derivative(params, x, tau, exact=exact)[3:6]


def reference_inverse(params: VehicleParams, x: np.ndarray, accel: np.ndarray, *, exact: bool) -> np.ndarray:
    """Eqs. (29)-(31), plus ``R S g`` for the exact model."""
    P = paper_matrices(params, x)
    xdot = AsocModel(params).split(x)[1]
    inertia = P.J_W @ P.A + P.R @ P.B @ P.E
    P_mat = (P.J_W @ P.A_dot + P.R @ P.B @ P.E_dot) @ P.G + inertia @ P.G_dot  # eq. (30)
    Q_mat = P.R @ P.D @ P.G_pinv @ P.M + inertia @ P.G  # eq. (31)
    out = P_mat @ xdot + Q_mat @ accel
    if exact:
        out = out + P.R @ P.S @ P.g
    return np.linalg.solve(P.K, out)  # eq. (29)

"""The vehicle model: kernels against the paper's dense equations, closed forms, invariants.

Symbols (Table I): m_u, J body mass and inertia; m, J_C caster mass and inertia; b caster
c.o.m. ahead of the axle; L_S wheel split; L_O caster offset; r wheel radius; j_W wheel
spin inertia; k gear ratio; caster i swivels at p_i = L_i (cos t_i, sin t_i) in the body.
Per caster ``q_i = [u_i, alpha_dot_i]`` (c.o.m. speed along c1, swivel rate), and
``N = diag(m + 2 j_W / r^2, J_C + m b^2 + j_W L_S^2 / (2 r^2))`` (see _kernels.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from vehicles import random_params

from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import VehicleParams
from asoc_ugv_sim.reference import paper_matrices, reference_forward, reference_inverse

VARIANTS = ("exact", "paper")
NS = (2, 3, 4, 6)


# -- vehicles and states -------------------------------------------------------------------


def symmetric_params(n: int, *, radii: tuple[float, ...] | None = None, **changes: float) -> VehicleParams:
    """Table II casters on n equally spaced mounts (optionally other radii, other constants)."""
    base = VehicleParams.table2().to_mapping()
    base.update(changes)
    base["caster_mount_radius"] = list(radii) if radii is not None else [0.415] * n
    base["caster_mount_angle"] = [2.0 * math.pi * i / n for i in range(n)]
    return VehicleParams(**base)


def random_state(rng: np.random.Generator, model: AsocModel, speed: float = 3.0, yaw_rate: float = 2.0) -> np.ndarray:
    """Random pose, random (misaligned) caster headings and wheel angles, body speed ``speed`` [m/s]."""
    heading = rng.uniform(-np.pi, np.pi)
    velocity = (speed * np.cos(heading), speed * np.sin(heading), yaw_rate * rng.uniform(-1.0, 1.0))
    x = model.initial_state(
        pose=(rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)),
        velocity=velocity,
        caster_headings=rng.uniform(-np.pi, np.pi, model.n),
    )
    model.split(x)[3][:] = rng.uniform(-10.0, 10.0, 2 * model.n)  # wheel angles
    return x


def caster_point_velocity(params: VehicleParams, x: np.ndarray, i: int) -> np.ndarray:
    """xdot_i = (Xdot, Ydot) + phidot * dR/dphi p_i: velocity of caster i's swivel point."""
    phi, phid = x[2], x[5]
    px, py = params.mount_points[i]
    return np.array(
        [x[3] - phid * (np.sin(phi) * px + np.cos(phi) * py), x[4] + phid * (np.cos(phi) * px - np.sin(phi) * py)]
    )


def aligned_headings(params: VehicleParams, x: np.ndarray) -> np.ndarray:
    """Caster headings along the velocity of each swivel point: every alpha_dot_i = 0."""
    out = np.empty(params.n_casters)
    for i in range(params.n_casters):
        v = caster_point_velocity(params, x, i)
        out[i] = math.atan2(v[1], v[0])
    return out


def mass_matrix_from_energy(model: AsocModel, x: np.ndarray) -> np.ndarray:
    """The 3x3 mass matrix of T = 1/2 Xdot^T Mbar Xdot, by polarisation of kinetic_energy."""
    y = x.copy()
    velocity = model.split(y)[1]

    def energy(v: np.ndarray) -> float:
        velocity[:] = v
        return model.kinetic_energy(y)

    e = np.eye(3)
    out = np.empty((3, 3))
    for j in range(3):
        out[j, j] = 2.0 * energy(e[j])
        for k in range(j):
            out[j, k] = out[k, j] = energy(e[j] + e[k]) - 0.5 * out[j, j] - 0.5 * out[k, k]
    return out


def rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(got) - np.asarray(want)) / max(np.linalg.norm(want), 1e-300))


# -- kernels against the dense transcription of the paper ----------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", NS)
def test_kernels_match_dense_reference(variant: str, n: int) -> None:
    # reference.py builds every block matrix of eqs. (24)-(31) as printed (with the
    # corrections of docs/model.md) and solves densely; the kernels use the rank-2 block form
    # and a 3x3 adjugate. Same maths, different arithmetic: agreement to rounding
    # (1e-10 relative is ~1e5 eps; conditions of the 3x3 systems are below 1e4).
    rng = np.random.default_rng(1000 + n)
    exact = variant == "exact"
    for trial in range(10):
        params = symmetric_params(4) if (n == 4 and trial == 0) else random_params(rng, n)
        model = AsocModel(params, variant=variant)
        for speed, yaw_rate in ((0.0, 0.0), (0.7, 0.0), (3.0, 3.0)):
            x = random_state(rng, model, speed, yaw_rate)
            tau = rng.normal(0.0, 3.0, 2 * n)
            accel = rng.normal(0.0, 2.0, 3)
            assert rel(model.forward_dynamics(x, tau), reference_forward(params, x, tau, exact=exact)) < 1e-10
            assert rel(model.inverse_dynamics(x, accel), reference_inverse(params, x, accel, exact=exact)) < 1e-10


def test_reference_accepts_ratio_one_and_other_ratio() -> None:
    # Table II has L_S / (2 L_O) = 0.285 / 0.285 = 1 exactly (docs/model.md, correction 7), which
    # makes A_i^T A_i = 2 / r^2 I and can hide a misplaced ratio. Change only L_O: the
    # kernels must follow the reference at both ratios, and the result must change.
    rng = np.random.default_rng(3)
    one = VehicleParams.table2()
    other = symmetric_params(4, caster_offset=0.1)
    assert one.wheel_split / (2 * one.caster_offset) == 1.0
    results = []
    for params in (one, other):
        model = AsocModel(params, variant="exact")
        x = model.initial_state(velocity=(2.0, -1.0, 1.0), caster_headings=[0.3, 2.0, -1.0, 2.8])
        tau = rng.normal(0.0, 2.0, 8)
        got = model.forward_dynamics(x, tau)
        assert rel(got, reference_forward(params, x, tau, exact=True)) < 1e-10
        results.append(got)
    assert rel(results[0], results[1]) > 1e-2


# -- the Jacobian G and its pseudo-inverse -------------------------------------------------


def test_printed_four_caster_jacobian() -> None:
    # Section III-B prints G for the prototype (casters at body angles 0, pi/2, pi, 3 pi/2,
    # radius L). Caster 1 at angle 0: x_1 = X + L cos(phi), y_1 = Y + L sin(phi), so
    # d x_1/d phi = -L sin(phi) and d y_1/d phi = +L cos(phi): the printed row 2,
    # [0, 1, L sin(phi)], is a typo (docs/model.md, correction 1); rows 1 and 3-8 are as printed.
    params = VehicleParams.table2()
    big_l = 0.415
    for phi in (0.0, 0.3, 1.9, -2.6):
        s, c = big_l * math.sin(phi), big_l * math.cos(phi)
        printed = np.array(
            [
                [1, 0, -s],
                [0, 1, s],  # as printed; corrected below
                [1, 0, -c],
                [0, 1, -s],
                [1, 0, s],
                [0, 1, -c],
                [1, 0, c],
                [0, 1, s],
            ],
            dtype=float,
        )
        corrected = printed.copy()
        corrected[1] = [0, 1, c]
        x = AsocModel(params).initial_state(pose=(0.5, -0.2, phi))
        g = paper_matrices(params, x).G
        np.testing.assert_allclose(g, corrected, atol=1e-15)
        if abs(math.sin(phi) - math.cos(phi)) > 1e-3:
            assert not np.allclose(g[1], printed[1])  # the printed row 2 is indeed wrong


@pytest.mark.parametrize("n", NS)
def test_g_transpose_times_pseudo_inverse_is_identity(n: int) -> None:
    # G# = G (G^T G)^-1 (docs/model.md, correction 3) so that F = G# M Xddot satisfies eq. (12),
    # G^T F = M Xddot, for every mounting with distinct points.
    rng = np.random.default_rng(40 + n)
    for _ in range(5):
        params = random_params(rng, n)
        x = random_state(rng, AsocModel(params))
        mats = paper_matrices(params, x)
        np.testing.assert_allclose(mats.G.T @ mats.G_pinv, np.eye(3), atol=1e-12)
        # and G is the Jacobian of the swivel points: G Xdot = xdot_c
        xc = np.concatenate([caster_point_velocity(params, x, i) for i in range(n)])
        np.testing.assert_allclose(mats.G @ AsocModel(params).split(x)[1], xc, atol=1e-12)


# -- mass matrix ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", NS)
def test_mass_matrix_is_symmetric_positive_definite(n: int) -> None:
    # The matrix of eq. (25), M + G^T D^-1 (R^-1 J_W A + B E) G, is symmetric (docs/model.md,
    # correction 8: T_i D_i^-1 / r = A_i^T and T_i D_i^-1 B_i = E_i^T diag(m, J_C + m b^2)) and
    # positive definite (it is M plus a sum of Gram matrices). It must also be the matrix of
    # the model's kinetic energy, and the one its forward dynamics inverts:
    # Mbar (Xddot(tau) - Xddot(0)) = G^T A^T K tau (generalised force of the torques,
    # from the power tau^T K omega = tau^T K A G Xdot).
    rng = np.random.default_rng(50 + n)
    for _ in range(5):
        params = random_params(rng, n)
        model = AsocModel(params, variant="exact")
        x = random_state(rng, model)
        mats = paper_matrices(params, x)
        mbar = mats.M + mats.G.T @ mats.D_inv @ (np.linalg.inv(mats.R) @ mats.J_W @ mats.A + mats.B @ mats.E) @ mats.G
        scale = np.abs(mbar).max()
        np.testing.assert_allclose(mbar, mbar.T, atol=1e-12 * scale)
        assert np.linalg.eigvalsh(0.5 * (mbar + mbar.T)).min() > 0.0
        np.testing.assert_allclose(mass_matrix_from_energy(model, x), mbar, atol=1e-10 * scale)
        tau = rng.normal(0.0, 2.0, 2 * n)
        response = model.forward_dynamics(x, tau) - model.forward_dynamics(x, np.zeros(2 * n))
        force = mats.G.T @ mats.A.T @ mats.K @ tau
        np.testing.assert_allclose(mbar @ response, force, atol=1e-10 * np.abs(force).max())


# -- closed forms --------------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize(
    "params",
    [
        VehicleParams.table2(),
        symmetric_params(2, radii=(0.3, 0.3)),
        symmetric_params(3, caster_offset=0.1, gear_ratio=3.0),
        symmetric_params(6, radii=(0.3, 0.5, 0.3, 0.5, 0.3, 0.5), wheel_inertia=0.01),
    ],
    ids=["table2", "n2", "n3_ratio", "n6_unequal"],
)
def test_pure_translation_closed_form(variant: str, params: VehicleParams) -> None:
    # Casters aligned with the motion (heading psi), no yaw rate, equal torque tau on all
    # 2n wheels, mount points with sum p_i = 0. Then alpha_dot_i = 0, each caster pushes
    # 2 k tau / r along psi and, by the symmetry of the mounting, about the c.o.m. the
    # pushes cancel: the vehicle translates. Kinetic energy
    #   T = 1/2 (m_u + n m) v^2 + 2n * 1/2 j_W (v / r)^2,
    # power 2n k tau v / r, so dT/dt = (m_u + n m + 2n j_W / r^2) v a = 2n k tau v / r:
    #   a = 2 n k tau / r / (m_u + n m + 2 n j_W / r^2).
    # Table II, tau = 1 N m: a = 8 / 0.08 / (1.98 + 30.24 + 8 * 0.0027 / 0.0064)
    #                          = 100 / 35.595 = 2.80938... m/s^2.
    # Both variants: g_i vanishes with alpha_dot_i. The motion stays a translation, so
    # RK4 (exact for a constant acceleration) must give v = v0 + a t, s = v0 t + a t^2 / 2.
    assert np.abs(params.mount_points.sum(axis=0)).max() < 1e-12
    model = AsocModel(params, variant=variant)
    n, r, k, tau = params.n_casters, params.wheel_radius, params.gear_ratio, 1.3
    a = 2 * n * k * tau / r / (params.chassis_mass + n * params.caster_mass + 2 * n * params.wheel_inertia / r**2)
    if params == VehicleParams.table2():
        assert 2 * n * k * 1.0 / r / (1.98 + 30.24 + 8 * 0.0027 / 0.0064) == pytest.approx(2.80938334, rel=1e-8)
    psi, v0 = 0.6, 1.5
    x = model.initial_state(
        pose=(1.0, 2.0, -0.4), velocity=(v0 * math.cos(psi), v0 * math.sin(psi), 0.0), caster_headings=psi
    )
    torques = np.full(2 * n, tau)
    np.testing.assert_allclose(
        model.forward_dynamics(x, torques), [a * math.cos(psi), a * math.sin(psi), 0.0], atol=1e-12 * a
    )
    # the kinetic energy is the closed form too
    t_closed = 0.5 * (params.chassis_mass + n * params.caster_mass + 2 * n * params.wheel_inertia / r**2) * v0**2
    assert model.kinetic_energy(x) == pytest.approx(t_closed, rel=1e-13)
    t_end = 0.5
    model.step(x, torques, dt=1e-3, steps=500)
    s = v0 * t_end + 0.5 * a * t_end**2
    pose, velocity, alpha, _ = model.split(x)
    np.testing.assert_allclose(pose, [1.0 + s * math.cos(psi), 2.0 + s * math.sin(psi), -0.4], atol=1e-9)
    v_end = v0 + a * t_end
    np.testing.assert_allclose(velocity, [v_end * math.cos(psi), v_end * math.sin(psi), 0.0], atol=1e-9)
    np.testing.assert_allclose(alpha, psi, atol=1e-9)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize(
    "params",
    [
        VehicleParams.table2(),
        symmetric_params(3, caster_offset=0.1, gear_ratio=3.0),
        symmetric_params(6, radii=(0.3, 0.5, 0.3, 0.5, 0.3, 0.5), caster_com_offset=0.0),
    ],
    ids=["table2", "n3_ratio", "n6_unequal"],
)
@pytest.mark.parametrize("yaw_rate", [0.0, 2.0])
def test_pure_rotation_closed_form(variant: str, params: VehicleParams, yaw_rate: float) -> None:
    # Casters tangent to their mounting circles: alpha_i = phi + t_i + pi/2, so c1_i is the
    # tangent e_t and c2_i = -e_r. With Xdot = (0, 0, w) the swivel point moves at L_i w e_t,
    # along c1: alpha_dot_i = c2 . xdot_i / L_O = 0 and u_i = L_i w. Kinetic energy
    #   T = 1/2 (J + (m + 2 j_W / r^2) sum L_i^2) w^2
    # (each caster translates with its swivel point, J_C does not enter), power
    #   sum_i 2 k tau u_i / r = 2 k tau w sum L_i / r, so
    #   phi_ddot = 2 k tau sum L_i / r / (J + (m + 2 j_W / r^2) sum L_i^2).
    # The linear acceleration is zero when sum L_i e_t,i = 0 and sum L_i e_r,i = 0 (equally
    # spaced triples here). At w != 0 the caster's swivel acceleration L_i w^2 / L_O acts
    # along c2 = -e_r only, through rows that have no yaw component (c2 . R'p_i = 0), so
    # the yaw closed form holds at any w. Table II, tau = 1 N m:
    #   41.5 / (0.145 + 4 * 8.40375 * 0.172225) = 41.5 / 5.9343434 = 6.993192 rad/s^2.
    model = AsocModel(params, variant=variant)
    n, r, k, tau = params.n_casters, params.wheel_radius, params.gear_ratio, 0.8
    radii = np.asarray(params.caster_mount_radius)
    n1 = params.caster_mass + 2.0 * params.wheel_inertia / r**2
    phidd = 2 * k * tau * radii.sum() / r / (params.chassis_inertia + n1 * (radii**2).sum())
    if params == VehicleParams.table2():
        table2_phidd = 2 * 4 * 1.0 * 0.415 / 0.08 / (0.145 + 4 * 8.40375 * 0.415**2)
        assert table2_phidd == pytest.approx(6.993192, rel=1e-6)
    phi = 0.9
    x = model.initial_state(
        pose=(0.2, 0.1, phi),
        velocity=(0.0, 0.0, yaw_rate),
        caster_headings=phi + np.asarray(params.caster_mount_angle) + 0.5 * math.pi,
    )
    alpha_dot, _ = model.caster_rates(x)
    np.testing.assert_allclose(alpha_dot, 0.0, atol=1e-12)
    got = model.forward_dynamics(x, np.full(2 * n, tau))
    np.testing.assert_allclose(got, [0.0, 0.0, phidd], atol=1e-12 * phidd)


# -- energy and power ----------------------------------------------------------------------


def misaligned_fast_state(model: AsocModel) -> np.ndarray:
    """Table II at ~3 m/s with casters far from their trailing directions."""
    return model.initial_state(
        pose=(0.0, 0.0, 0.2),
        velocity=(3.0 * math.cos(0.4), 3.0 * math.sin(0.4), 0.5),
        caster_headings=[1.0, -2.0, 2.5, 0.3],
    )


@pytest.mark.parametrize("variant", VARIANTS)
def test_energy_is_conserved_with_zero_torque(variant: str) -> None:
    # Zero torque, no friction: T must be constant (the g_i of the exact model do no work,
    # u g_1 + alpha_dot g_2 = -m b alpha_dot^2 u + m b alpha_dot u alpha_dot = 0). The only
    # change is RK4's error. Its fastest time scale is the swivel rate, ~v / L_O = 21 rad/s
    # at the start, so w dt = 0.021 at dt = 1 ms; the local error per step is of order
    # (w dt)^5 / 120 = 3.4e-11 of T, and even if all 1e4 steps added up (they do not: the
    # motion is bounded and the errors partly cancel) the drift would stay below 3.4e-7.
    # Measured: ~1e-10 (exact) and ~3e-10 (paper). Asserted: 1e-8 relative, with RK4's
    # fourth order shown by halving dt (error ratio 2^4 = 16, accepted in 8..32): a model
    # that leaked energy would give a drift that does not shrink as dt^4.
    model = AsocModel(VehicleParams.table2(), variant=variant)
    drift = {}
    for dt in (2e-3, 1e-3):
        x = misaligned_fast_state(model)
        e0 = model.kinetic_energy(x)
        alpha_dot, _ = model.caster_rates(x)
        assert np.abs(alpha_dot).max() > 10.0  # really misaligned: swivel rates of tens of rad/s
        worst = 0.0
        for _ in range(100):  # 10 s in 100 chunks, watching the whole run, not only its end
            model.step(x, np.zeros(8), dt, steps=round(0.1 / dt))
            worst = max(worst, abs(model.kinetic_energy(x) - e0) / e0)
        drift[dt] = worst
    assert drift[1e-3] < 1e-8, drift
    assert 8.0 < drift[2e-3] / drift[1e-3] < 32.0, drift


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", NS)
def test_power_balance(variant: str, n: int) -> None:
    # dT/dt = tau^T K omega. Central difference of T along the simulated trajectory,
    # (T(t + h) - T(t - h)) / 2h, has truncation error h^2/6 |T'''| ~ h^2 w^3 T / 6 and
    # rounding ~ eps T / h; with h = 1e-5 s and w ~ 40 rad/s both are ~1e-8 of the power
    # (RK4's own local error, O(h^5), is far smaller). Asserted: 1e-6 relative. gear_ratio
    # is random (k != 1), so a missing K would show.
    rng = np.random.default_rng(60 + n)
    h = 1e-5
    for _ in range(4):
        params = random_params(rng, n)
        model = AsocModel(params, variant=variant)
        x0 = random_state(rng, model)
        tau = rng.normal(0.0, 3.0, 2 * n)
        x1 = model.step(x0.copy(), tau, h)
        x2 = model.step(x1.copy(), tau, h)
        dtdt = (model.kinetic_energy(x2) - model.kinetic_energy(x0)) / (2 * h)
        _, omega = model.caster_rates(x1)
        power = float(tau @ (params.gear_ratio * omega))
        assert dtdt == pytest.approx(power, rel=1e-6, abs=1e-6 * model.kinetic_energy(x1))


# -- no-slip and rolling along a trajectory ------------------------------------------------


def five_point_derivative(f: np.ndarray, idx: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central difference (f(t-2h) - 8 f(t-h) + 8 f(t+h) - f(t+2h)) / 12h."""
    return (f[idx - 2] - 8.0 * f[idx - 1] + 8.0 * f[idx + 1] - f[idx + 2]) / (12.0 * dt)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize(
    "params", [VehicleParams.table2(), random_params(np.random.default_rng(70), 3)], ids=["table2", "n3_random"]
)
def test_no_slip_and_rolling_along_a_trajectory(variant: str, params: VehicleParams) -> None:
    # Simulate 2 s at dt = 0.5 ms from ~3 m/s with misaligned casters under piecewise
    # constant random torques, keep every state, and check the kinematics of eqs. (1)-(5)
    # on the record itself, by finite differences of the integrated angles and positions:
    #  1. alpha_i - r (theta_ri - theta_li) / L_S is constant: its derivative,
    #     alpha_dot - r (w_r - w_l) / L_S, is zero at every RK4 stage, and RK4 preserves
    #     linear invariants exactly, so it holds to rounding (1e-9 over 2000 steps).
    #  2. alpha_dot_i (from the integrated alpha) = (xdot_i . c2_i) / L_O (no lateral slip
    #     of the axle, eqs. (2)-(3)), xdot_i from the body state.
    #  3. the axle centre A_i = C_i - L_O c1 (from the integrated pose and alpha) moves
    #     along c1 at r (w_r + w_l) / 2 (the wheels roll, w from the integrated wheel angles)
    #     and not at all along c2.
    # The 5-point difference errs by dt^4 / 30 |f^(5)|; for a motion at w ~ 40 rad/s that
    # is ~(w dt)^4 / 30 ~ 5e-9 relative, but the swivel transients are sharper than one
    # frequency (measured up to 2e-6 at dt = 1 ms on the random 3-caster vehicle, 3e-8 on
    # Table II), hence dt = 0.5 ms (16x less). RK4's own O(dt^4) error in the record is
    # smaller still. Asserted: 1e-6 relative, only on samples whose stencil stays inside
    # one torque segment (a torque step is a kink in the acceleration).
    model = AsocModel(params, variant=variant)
    n, r, l_s, l_o = params.n_casters, params.wheel_radius, params.wheel_split, params.caster_offset
    rng = np.random.default_rng(71)
    dt, seg, nseg = 5e-4, 400, 10
    x = model.initial_state(
        pose=(0.1, 0.2, 0.3), velocity=(3.0, 0.5, 0.8), caster_headings=rng.uniform(-np.pi, np.pi, n)
    )
    record = [x.copy()]
    for _ in range(nseg):
        tau = rng.normal(0.0, 3.0, 2 * n)
        for _ in range(seg):
            model.step(x, tau, dt)
            record.append(x.copy())
    xs = np.asarray(record)
    _, _, alpha_t, theta_t = model.split(xs.T)  # (n, K), (2n, K): split along the state axis
    alpha, theta = alpha_t.T, theta_t.T

    invariant = alpha - r * (theta[:, 0::2] - theta[:, 1::2]) / l_s
    assert np.abs(invariant - invariant[0]).max() < 1e-9
    assert np.abs(theta[-1] - theta[0]).max() > 10.0  # the wheels really turned

    idx = np.array([j for j in range(2, len(xs) - 2) if 2 <= j % seg <= seg - 2])
    alpha_dot = five_point_derivative(alpha, idx, dt)
    omega = five_point_derivative(theta, idx, dt)
    phi = xs[:, 2]
    for i in range(n):
        a = alpha[idx, i]
        c1 = np.column_stack((np.cos(a), np.sin(a)))
        c2 = np.column_stack((-np.sin(a), np.cos(a)))
        xdot_i = np.array([caster_point_velocity(params, s, i) for s in xs[idx]])
        from_no_slip = np.einsum("ij,ij->i", xdot_i, c2) / l_o
        scale = np.abs(from_no_slip).max()
        assert scale > 1.0
        assert np.abs(alpha_dot[:, i] - from_no_slip).max() < 1e-6 * scale
        px, py = params.mount_points[i]
        axle = np.column_stack(
            (
                xs[:, 0] + np.cos(phi) * px - np.sin(phi) * py - l_o * np.cos(alpha[:, i]),
                xs[:, 1] + np.sin(phi) * px + np.cos(phi) * py - l_o * np.sin(alpha[:, i]),
            )
        )
        axle_velocity = five_point_derivative(axle, idx, dt)
        forward = np.einsum("ij,ij->i", axle_velocity, c1)
        lateral = np.einsum("ij,ij->i", axle_velocity, c2)
        rolling = r * (omega[:, 2 * i] + omega[:, 2 * i + 1]) / 2.0
        speed = np.abs(forward).max()
        assert speed > 0.5
        assert np.abs(forward - rolling).max() < 1e-6 * speed
        assert np.abs(lateral).max() < 1e-6 * speed


# -- inverse dynamics ----------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", NS)
def test_forward_of_inverse_gives_back_the_acceleration(variant: str, n: int) -> None:
    # Eq. (29)-(33): tau = K^-1 (P Xdot + Q a) makes Xddot = a, whatever the split G# of
    # the body force over the casters (for n > 2 it is one of many), because the caster
    # equations give back exactly the F_i the split chose. Checked at rest and at speed.
    rng = np.random.default_rng(80 + n)
    for _ in range(6):
        params = random_params(rng, n)
        model = AsocModel(params, variant=variant)
        for speed in (0.0, 3.0):
            x = random_state(rng, model, speed=speed)
            accel = rng.normal(0.0, 2.0, 3)
            tau = model.inverse_dynamics(x, accel)
            np.testing.assert_allclose(
                model.forward_dynamics(x, tau), accel, atol=1e-10 * max(1.0, np.abs(accel).max())
            )


def test_inverse_dynamics_tracks_along_a_simulated_run() -> None:
    # Closing the loop without feedback: recompute the inverse-dynamics torques for a
    # constant commanded acceleration every 1 ms (held between updates, as a controller
    # does) and simulate. The velocity must follow v0 + a t to within the zero-order-hold
    # error: torque held over dt while the state moves, O(dt) per step in the acceleration
    # but averaging out; asserted 1e-3 m/s after 1 s.
    params = VehicleParams.table2()
    model = AsocModel(params, variant="exact")
    x = model.initial_state(velocity=(1.0, 0.0, 0.0), caster_headings=[0.3, -0.4, 1.2, 0.0])
    accel = np.array([0.5, -0.8, 0.3])
    velocity = model.split(x)[1]
    v0 = velocity.copy()
    for _ in range(1000):
        model.step(x, model.inverse_dynamics(x, accel), 1e-3)
    np.testing.assert_allclose(velocity, v0 + accel * 1.0, atol=1e-3)


# -- the two variants ----------------------------------------------------------------------


@pytest.mark.parametrize("n", NS)
def test_variants_agree_without_swivel_rates(n: int) -> None:
    # g_i = [-m b alpha_dot^2, m b alpha_dot u] is zero when alpha_dot_i = 0: with each
    # caster aligned with its swivel point's velocity (any body velocity, yaw rate too) the
    # two variants are the same model, forward and inverse.
    rng = np.random.default_rng(90 + n)
    params = random_params(rng, n)
    exact, paper = AsocModel(params, "exact"), AsocModel(params, "paper")
    x = random_state(rng, exact, speed=2.5, yaw_rate=3.0)
    exact.split(x)[2][:] = aligned_headings(params, x)
    alpha_dot, _ = exact.caster_rates(x)
    np.testing.assert_allclose(alpha_dot, 0.0, atol=1e-12)
    tau = rng.normal(0.0, 2.0, 2 * n)
    accel = rng.normal(0.0, 2.0, 3)
    assert rel(exact.forward_dynamics(x, tau), paper.forward_dynamics(x, tau)) < 1e-12
    assert rel(exact.inverse_dynamics(x, accel), paper.inverse_dynamics(x, accel)) < 1e-12


@pytest.mark.parametrize("n", NS)
def test_variants_differ_by_exactly_the_g_terms(n: int) -> None:
    # From eq. (24) with "- S g" in the bracket (docs/model.md, "Two variants"): Xddot_paper - Xddot_exact = Y S g
    # with Y of eq. (25); from eq. (29) with "+ R S g": tau_exact - tau_paper = K^-1 R S g.
    # g is quadratic in the velocity, so doubling every velocity multiplies both
    # differences by exactly 4.
    rng = np.random.default_rng(95 + n)
    params = random_params(rng, n)
    exact, paper = AsocModel(params, "exact"), AsocModel(params, "paper")
    x = random_state(rng, exact, speed=1.5, yaw_rate=1.0)
    tau = rng.normal(0.0, 2.0, 2 * n)
    accel = rng.normal(0.0, 2.0, 3)
    mats = paper_matrices(params, x)
    y = np.linalg.solve(
        mats.M + mats.G.T @ mats.D_inv @ (np.linalg.inv(mats.R) @ mats.J_W @ mats.A + mats.B @ mats.E) @ mats.G,
        mats.G.T @ mats.D_inv,
    )
    d_forward = paper.forward_dynamics(x, tau) - exact.forward_dynamics(x, tau)
    d_inverse = exact.inverse_dynamics(x, accel) - paper.inverse_dynamics(x, accel)
    assert np.linalg.norm(d_forward) > 1e-3
    np.testing.assert_allclose(d_forward, y @ mats.S @ mats.g, atol=1e-10 * np.abs(d_forward).max())
    np.testing.assert_allclose(
        d_inverse, np.linalg.solve(mats.K, mats.R @ mats.S @ mats.g), atol=1e-10 * np.abs(d_inverse).max()
    )
    x2 = x.copy()
    exact.split(x2)[1][:] *= 2.0
    d_forward2 = paper.forward_dynamics(x2, tau) - exact.forward_dynamics(x2, tau)
    np.testing.assert_allclose(d_forward2, 4.0 * d_forward, rtol=1e-9, atol=1e-12)


def test_variants_differ_a_lot_at_speed() -> None:
    # Table II at 3 m/s, random misaligned casters, torques ~ N(0, 2 N m): the g_i terms
    # (m b alpha_dot^2 ~ 7.56 * 0.051 * 21^2 ~ 170 N) are of the size of everything else;
    # docs/model.md ("Two variants") gives a median difference of ~44 % in Xddot (see test_model_oracle for
    # which one is right). Asserted: median relative difference above 20 %.
    rng = np.random.default_rng(99)
    params = VehicleParams.table2()
    exact, paper = AsocModel(params, "exact"), AsocModel(params, "paper")
    diffs = []
    for _ in range(200):
        x = random_state(rng, exact, speed=3.0, yaw_rate=0.0)
        tau = rng.normal(0.0, 2.0, 8)
        a_exact = exact.forward_dynamics(x, tau)
        diffs.append(rel(paper.forward_dynamics(x, tau), a_exact))
    assert np.median(diffs) > 0.2, np.median(diffs)


@pytest.mark.parametrize("variant", VARIANTS)
def test_zero_torque_dynamics_are_quadratic_in_velocity(variant: str) -> None:
    # With tau = 0 every term of Xddot is a product of two velocities (Coriolis,
    # centripetal, g_i), and alpha_dot is linear: scaling Xdot by s scales Xddot by s^2.
    # A velocity-independent or linear term (e.g. a stray damping) would break it.
    rng = np.random.default_rng(123)
    params = random_params(rng, 4)
    model = AsocModel(params, variant)
    x = random_state(rng, model, speed=1.0, yaw_rate=1.0)
    base = model.forward_dynamics(x, np.zeros(8))
    for s in (0.5, 3.0, -2.0):
        y = x.copy()
        model.split(y)[1][:] *= s
        np.testing.assert_allclose(model.forward_dynamics(y, np.zeros(8)), s * s * base, rtol=1e-11, atol=1e-12)
        assert model.kinetic_energy(y) == pytest.approx(s * s * model.kinetic_energy(x), rel=1e-13)


# -- integration and batch -----------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
def test_step_is_classical_rk4_with_torque_held(variant: str) -> None:
    # One step must be x + dt/6 (k1 + 2 k2 + 2 k3 + k4) with the derivative at the four
    # classical stages and tau held (zero-order hold); derivative() = [Xdot, Xddot,
    # alpha_dot, omega].
    rng = np.random.default_rng(124)
    params = random_params(rng, 3)
    model = AsocModel(params, variant)
    x = random_state(rng, model)
    tau = rng.normal(0.0, 2.0, 6)
    d = model.derivative(x, tau)
    alpha_dot, omega = model.caster_rates(x)
    d_pose, d_velocity, d_alpha, d_wheels = model.split(d)  # dx/dt has the state's layout
    np.testing.assert_array_equal(d_pose, model.split(x)[1])
    np.testing.assert_allclose(d_velocity, model.forward_dynamics(x, tau), rtol=1e-15)
    np.testing.assert_allclose(d_alpha, alpha_dot, rtol=1e-15)
    np.testing.assert_allclose(d_wheels, omega, rtol=1e-15)
    dt = 2e-3
    k1 = model.derivative(x, tau)
    k2 = model.derivative(x + 0.5 * dt * k1, tau)
    k3 = model.derivative(x + 0.5 * dt * k2, tau)
    k4 = model.derivative(x + dt * k3, tau)
    want = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(model.step(x.copy(), tau, dt), want, rtol=1e-13, atol=1e-13)
    # several steps in one call equal as many single calls
    many = model.step(x.copy(), tau, dt, steps=7)
    one_by_one = x.copy()
    for _ in range(7):
        model.step(one_by_one, tau, dt)
    np.testing.assert_array_equal(many, one_by_one)


@pytest.mark.parametrize("variant", VARIANTS)
def test_step_batch_equals_stepping_each_vehicle(variant: str) -> None:
    # The batch kernel runs the same RK4 per vehicle in parallel threads; vehicles do not
    # interact, so each row must equal its own single-vehicle run (to rounding: the
    # parallel compilation may order operations differently, 1e-12).
    rng = np.random.default_rng(125)
    params = random_params(rng, 4)
    model = AsocModel(params, variant)
    xs = np.ascontiguousarray([random_state(rng, model) for _ in range(7)])
    taus = rng.normal(0.0, 2.0, (7, 8))
    singles = xs.copy()
    for j in range(7):
        model.step(singles[j], taus[j], 1e-3, steps=300)
    out = model.step_batch(xs, taus, 1e-3, steps=300)
    assert out is xs  # in place
    np.testing.assert_allclose(xs, singles, rtol=1e-12, atol=1e-12)
    assert np.abs(xs - random_state(np.random.default_rng(125), model)).max() > 0.1  # it moved


# -- helpers and input validation ----------------------------------------------------------


def test_initial_state_and_split() -> None:
    model = AsocModel(VehicleParams.table2())
    x = model.initial_state(pose=(1, 2, 3), velocity=(4, 5, 6), caster_headings=[0.1, 0.2, 0.3, 0.4])
    assert x.shape == (6 + 3 * 4,) and x.dtype == np.float64
    pose, vel, alpha, wheels = model.split(x)
    assert pose.tolist() == [1, 2, 3] and vel.tolist() == [4, 5, 6]
    assert alpha.tolist() == [0.1, 0.2, 0.3, 0.4] and wheels.tolist() == [0.0] * 8
    pose[0] = 9.0  # views, not copies
    assert x[0] == 9.0
    assert model.split(model.initial_state(caster_headings=0.7))[2].tolist() == [0.7] * 4


def test_swivel_angles_are_wrapped_to_minus_pi_pi() -> None:
    # JointState convention (docs/architecture.md): alpha_i - phi wrapped to (-pi, pi]; pi itself stays
    # pi and -pi maps to pi.
    model = AsocModel(VehicleParams.table2())
    phi = 0.5
    x = model.initial_state(pose=(0, 0, phi), caster_headings=[phi + math.pi, phi - math.pi, phi + 7.0, phi - 0.25])
    got = model.swivel_angles(x)
    np.testing.assert_allclose(got, [math.pi, math.pi, 7.0 - 2 * math.pi, -0.25], atol=1e-12)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert isinstance(wrap_angle(0.1), float)


def test_model_rejects_bad_input() -> None:
    model = AsocModel(VehicleParams.table2())
    x = model.initial_state()
    with pytest.raises(ValueError, match="variant must be one of"):
        AsocModel(VehicleParams.table2(), variant="Exact")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"state must have shape \(18,\) for 4 casters, got \(17,\)"):
        model.forward_dynamics(x[:-1], np.zeros(8))
    with pytest.raises(ValueError, match="state must have shape"):
        model.kinetic_energy(np.zeros((1, 18)))
    with pytest.raises(ValueError, match=r"tau must have shape \(8,\), got \(6,\)"):
        model.forward_dynamics(x, np.zeros(6))
    with pytest.raises(ValueError, match=r"accel must have shape \(3,\), got \(2,\)"):
        model.inverse_dynamics(x, [1.0, 0.0])
    for dt in (0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match="dt must be > 0"):
            model.step(x, np.zeros(8), dt)
        with pytest.raises(ValueError, match="dt must be > 0"):
            model.step_batch(np.zeros((2, 18)), np.zeros((2, 8)), dt)
    with pytest.raises(ValueError, match="tau must have shape"):
        model.step(x, np.zeros(7), 1e-3)
    # step works in place, so it must refuse what it cannot write back into
    for bad in (list(x), x.astype(np.float32), np.zeros(36)[::2], np.zeros(17)):
        with pytest.raises(ValueError, match="C-contiguous float64 array of shape"):
            model.step(bad, np.zeros(8), 1e-3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="C-contiguous float64"):
        model.step_batch(np.zeros((18, 2)).T, np.zeros((2, 8)), 1e-3)
    with pytest.raises(ValueError, match=r"xs must have shape \(N, 18\)"):
        model.step_batch(np.zeros((2, 17)), np.zeros((2, 8)), 1e-3)
    with pytest.raises(ValueError, match=r"taus must have shape \(2, 8\)"):
        model.step_batch(np.zeros((2, 18)), np.zeros((3, 8)), 1e-3)


@pytest.mark.parametrize("steps", [2.5, -1, True, "3"])
def test_step_count_must_be_a_non_negative_integer(steps: object) -> None:
    # int(2.5) would silently run 2 steps and -1 would run none: both are refused.
    model = AsocModel(VehicleParams.table2())
    x = model.initial_state()
    with pytest.raises(ValueError, match="steps"):
        model.step(x, np.zeros(8), 1e-3, steps)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="steps"):
        model.step_batch(x[None, :].copy(), np.zeros((1, 8)), 1e-3, steps)  # type: ignore[arg-type]

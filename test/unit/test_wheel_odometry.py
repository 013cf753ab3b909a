"""Wheel odometry (``asoc_ugv_sim.wheel_odometry``): the model's kinematics, closed forms, ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asoc_ugv_sim._kernels import wrap_angle_kernel
from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import VehicleParams
from asoc_ugv_sim.wheel_odometry import WheelOdometry, _odometry_step

TABLE2 = VehicleParams.table2()
# n != 4, unequal mounting radii, L_S / (2 L_O) != 1 (Table II has exactly 1, see docs/model.md)
THREE = VehicleParams(
    chassis_mass=5.0, chassis_inertia=0.3, caster_mass=2.0, caster_inertia=0.05, caster_com_offset=0.03,
    wheel_split=0.2, caster_offset=0.13, wheel_radius=0.06, wheel_inertia=0.001, gear_ratio=2.0,
    caster_mount_radius=(0.4, 0.3, 0.5), caster_mount_angle=(0.1, 2.2, 4.0),
)
VEHICLES = pytest.mark.parametrize("params", [TABLE2, THREE], ids=["table2", "three_casters"])


def body_velocity(state: np.ndarray) -> np.ndarray:
    """Body-frame velocity (v_x, v_y, w) of a model state."""
    c, s = math.cos(state[2]), math.sin(state[2])
    return np.array((c * state[3] + s * state[4], -s * state[3] + c * state[4], state[5]))


@VEHICLES
def test_wheel_jacobian_is_the_models_kinematics(params: VehicleParams) -> None:
    # omega = A G Xdot (eq. (5)); in the body frame the map depends on the swivel angles only.
    # The model computes the wheel speeds its own way (kernels); on random states both must agree.
    model = AsocModel(params)
    odo = WheelOdometry(params)
    rng = np.random.default_rng(7)
    for _ in range(20):
        phi = rng.uniform(-math.pi, math.pi)
        x = model.initial_state(pose=(rng.normal(), rng.normal(), phi), velocity=rng.normal(size=3),
                                caster_headings=rng.uniform(-math.pi, math.pi, params.n_casters))
        _, omega = model.caster_rates(x)
        swivel = model.split(x)[2] - phi
        v_body = body_velocity(x)
        np.testing.assert_allclose(odo.jacobian(swivel) @ v_body, omega, rtol=0, atol=1e-12)
        # and least squares gives the body velocity back exactly (A G has full column rank)
        np.testing.assert_allclose(odo.body_velocity(omega, swivel), v_body, rtol=0, atol=1e-12)


@VEHICLES
def test_dead_reckoning_follows_ground_truth(params: VehicleParams) -> None:
    # Drive the plant with changing torques for 3 s at 1 kHz, feeding the odometry what the
    # simulator feeds it (wheel angle increments, swivel angles before and after each step).
    # The velocity estimate is exact (no slip); the pose error is the midpoint rule's, O(dt^2)
    # per step with speeds ~1 m/s and swivel rates of several rad/s: well below 0.1 mm in 3 s.
    model = AsocModel(params)
    n = params.n_casters
    odo = WheelOdometry(params)
    x = model.initial_state(pose=(0.5, -0.2, 0.3), caster_headings=0.3 + 0.4)
    pose, _, alpha, wheels = model.split(x)
    odo.reset(pose)
    rng = np.random.default_rng(3)
    dt = 1e-3
    for k in range(3000):
        if k % 250 == 0:
            tau = rng.normal(scale=0.8, size=2 * n)
        prev = x.copy()
        pose0, _, alpha0, wheels0 = model.split(prev)
        model.step(x, tau, dt)
        odo.update(wheels - wheels0, alpha0 - pose0[2], alpha - pose[2], dt)
    speed = math.hypot(x[3], x[4])
    assert speed > 0.2  # it did move
    assert math.hypot(odo.pose[0] - x[0], odo.pose[1] - x[1]) < 1e-4
    assert abs(float(wrap_angle(odo.pose[2] - x[2]))) < 1e-4
    # The velocity estimate is the mean over the last step (from the wheel increments): it lies
    # between the body velocities at the step's two ends, here to within 1e-4 of their mean.
    np.testing.assert_allclose(odo.velocity, 0.5 * (body_velocity(prev) + body_velocity(x)), atol=1e-4)


@VEHICLES
@pytest.mark.parametrize("reversed_caster", [False, True], ids=["trailing", "caster0_reversed"])
def test_straight_line_closed_form(params: VehicleParams, reversed_caster: bool) -> None:
    # Every caster along the direction of travel psi (body frame), at rest about its swivel
    # (alpha_dot = 0, eq. (2)): both wheels of a caster roll the swivel point's speed, omega = +-v / r
    # (eq. (1); a caster turned by pi rolls backwards). The odometry must give the straight line
    # X = X0 + v t cos(phi0 + psi), Y = Y0 + v t sin(phi0 + psi), phi = phi0, v_body = v (cos psi, sin psi, 0).
    n, r = params.n_casters, params.wheel_radius
    v, psi, dt, steps = 0.8, 0.6, 1e-3, 2000  # [m/s], [rad], [s]
    start = np.array((1.0, -2.0, 2.5))
    swivel = np.full(n, psi)
    direction = np.ones(n)
    if reversed_caster:
        swivel[0] = wrap_angle(psi + math.pi)
        direction[0] = -1.0
    dtheta = np.repeat(direction * v * dt / r, 2)  # right and left wheel of each caster [rad]
    odo = WheelOdometry(params)
    odo.reset(start)
    for _ in range(steps):
        odo.update(dtheta, swivel, swivel, dt)
    t = steps * dt
    expected = start + np.array((v * t * math.cos(start[2] + psi), v * t * math.sin(start[2] + psi), 0.0))
    np.testing.assert_allclose(odo.pose, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(odo.velocity, (v * math.cos(psi), v * math.sin(psi), 0.0), rtol=0, atol=1e-12)


@VEHICLES
def test_pure_rotation_closed_form(params: VehicleParams) -> None:
    # Turning on the spot at w with every swivel angle constant needs alpha_dot_i = w, i.e.
    # p_x c + p_y s = L_O (eq. (2) with v = 0): beta_i = angle(p_i) + acos(L_O / |p_i|). Then the
    # swivel point moves at u_i = (p_x s - p_y c) w and omega_ir,l = (u_i +- (L_S / 2) w) / r
    # (eq. (1)). The odometry must stay at (X0, Y0) with phi = phi0 + w t (wrapped: it crosses pi).
    pts, r, h, lo = params.mount_points, params.wheel_radius, 0.5 * params.wheel_split, params.caster_offset
    w, dt, steps = 1.5, 1e-3, 3000  # [rad/s], [s]: 4.5 rad
    radius = np.hypot(pts[:, 0], pts[:, 1])
    swivel = np.arctan2(pts[:, 1], pts[:, 0]) + np.arccos(lo / radius)
    c, s = np.cos(swivel), np.sin(swivel)
    np.testing.assert_allclose(pts[:, 0] * c + pts[:, 1] * s, lo, atol=1e-12)  # the steady condition
    u = (pts[:, 0] * s - pts[:, 1] * c) * w  # [m/s]
    dtheta = np.column_stack(((u + h * w) / r, (u - h * w) / r)).ravel() * dt  # right, left of each caster [rad]
    start = np.array((0.3, 0.4, 0.2))
    odo = WheelOdometry(params)
    odo.reset(start)
    for _ in range(steps):
        odo.update(dtheta, swivel, swivel, dt)
    np.testing.assert_allclose(odo.pose[:2], start[:2], rtol=0, atol=1e-9)
    assert odo.pose[2] == pytest.approx(wrap_angle(start[2] + w * steps * dt), abs=1e-9)
    assert -math.pi < odo.pose[2] <= math.pi
    np.testing.assert_allclose(odo.velocity, (0.0, 0.0, w), rtol=0, atol=1e-12)
    # the compiled estimate is the numpy least squares
    np.testing.assert_allclose(odo.body_velocity(dtheta / dt, swivel), odo.velocity, rtol=0, atol=1e-12)


def test_swivel_increment_is_wrapped() -> None:
    # Swivel angles may come wrapped (as in /joint_states): a step across +-pi is a small one.
    n = TABLE2.n_casters
    dtheta = np.linspace(-0.01, 0.02, 2 * n)
    a = WheelOdometry(TABLE2)
    b = WheelOdometry(TABLE2)
    before = np.full(n, math.pi - 0.001)
    after = np.full(n, math.pi + 0.001)
    a.update(dtheta, before, after, 1e-3)
    b.update(dtheta, before, np.asarray(wrap_angle(after)), 1e-3)
    np.testing.assert_allclose(b.pose, a.pose, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=1e-12)


def test_reset_restarts_at_rest() -> None:
    odo = WheelOdometry(THREE)
    odo.update(np.full(6, 0.01), np.zeros(3), np.zeros(3), 1e-3)
    assert np.any(odo.velocity != 0.0)
    odo.reset((1.0, 2.0, -0.5))
    np.testing.assert_array_equal(odo.pose, (1.0, 2.0, -0.5))
    np.testing.assert_array_equal(odo.velocity, 0.0)


def test_kernel_wrap_is_wrap_angle() -> None:
    # the compiled twin gives the very same floats as model.wrap_angle
    rng = np.random.default_rng(11)
    angles = np.concatenate((
        rng.uniform(-50.0, 50.0, 2000),
        [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi, 1e-300, -1e-300, 1e6, -1e6],
        np.nextafter(math.pi, (0.0, 4.0)), np.nextafter(-math.pi, (-4.0, 0.0)),
    ))
    compiled = np.array([wrap_angle_kernel(float(a)) for a in angles])
    np.testing.assert_array_equal(compiled, wrap_angle(angles))
    assert wrap_angle_kernel(-math.pi) == math.pi  # (-pi, pi]


def test_kernels_are_cached_on_disk() -> None:
    # the simulator loads the compiled kernels at start-up: they must come from numba's disk cache
    for kernel in (_odometry_step, wrap_angle_kernel):
        assert type(kernel._cache).__name__ == "FunctionCache"

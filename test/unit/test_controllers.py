"""Inverse-dynamics and kinematic controllers: control laws, closed-loop behaviour, input checks.

Closed loops run as the ``reproduce`` tool runs them: controller at 200 Hz with a
zero-order hold, plant ``AsocModel.step`` (RK4) at 1 kHz, on the Table II vehicle.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from asoc_ugv_control.controllers import ControllerError, InverseDynamicsController, KinematicController
from asoc_ugv_control.metrics import tracking_metrics
from asoc_ugv_control.reproduce import aligned_headings, simulate
from asoc_ugv_control.shapes import make_path
from asoc_ugv_control.trajectory import Reference, Trajectory
from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import VehicleParams

PARAMS = VehicleParams.table2()
KP, KD = 3.0, 1.0  # Table II
DT_CONTROL = 0.005  # [s], 200 Hz


def _state(model: AsocModel, rng: np.random.Generator) -> np.ndarray:
    x = model.initial_state(
        pose=(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)),
        velocity=(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-0.5, 0.5)),
        caster_headings=rng.uniform(-math.pi, math.pi, model.n),
    )
    return x


def _ref(rng: np.random.Generator) -> Reference:
    return Reference(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))


# -- the laws ------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["paper", "exact"])
def test_id_torque_is_inverse_dynamics_of_eq34(variant: str) -> None:
    # eq. (34): a_q = Xddot_d - K_D (Xdot - Xdot_d) - K_P (X - X_d); eq. (32): tau = ID(x, a_q).
    model = AsocModel(PARAMS, variant)
    ctrl = InverseDynamicsController(model, kp=(3.0, 2.0, 4.0), kd=(1.0, 0.5, 2.0))
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = _state(model, rng)
        ref = _ref(rng)
        ref = Reference(np.array([*ref.position[:2], x[2] - 0.3]), ref.velocity, ref.acceleration)
        _, omega = model.caster_rates(x)
        e = x[0:3] - ref.position
        aq = ref.acceleration - np.array([1.0, 0.5, 2.0]) * (x[3:6] - ref.velocity) - np.array([3.0, 2.0, 4.0]) * e
        np.testing.assert_allclose(
            ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref), model.inverse_dynamics(x, aq), rtol=1e-12, atol=1e-12
        )


def test_heading_error_is_wrapped() -> None:
    # phi = pi - 0.1 tracking phi_d = -pi + 0.1: the error is -0.2 rad (the short way), so the
    # torque must equal the one for phi_d = pi + 0.1 (the same heading, unwrapped), and differ
    # from the one for an error of 2 pi - 0.2.
    model = AsocModel(PARAMS, "exact")
    x = model.initial_state(pose=(0.0, 0.0, math.pi - 0.1), caster_headings=0.2)
    _, omega = model.caster_rates(x)
    zero = np.zeros(3)
    for ctrl in (InverseDynamicsController(model), KinematicController(model)):
        near = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, Reference(np.array([0, 0, -math.pi + 0.1]), zero, zero))
        same = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, Reference(np.array([0, 0, math.pi + 0.1]), zero, zero))
        np.testing.assert_allclose(near, same, atol=1e-12)
    # ID: the yaw component of a_q is -K_P * (-0.2) = +0.6 rad/s^2 -> model forward dynamics says so
    ctrl = InverseDynamicsController(model)
    tau = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, Reference(np.array([0, 0, -math.pi + 0.1]), zero, zero))
    np.testing.assert_allclose(model.forward_dynamics(x, tau), [0.0, 0.0, 3.0 * 0.2], atol=1e-9)


def test_kinematic_law_and_silent_servo_on_the_reference() -> None:
    # Xdot_c = Xdot_d - K e; omega_d = A G Xdot_c (eq. (5), the model's caster_rates at Xdot_c);
    # tau = K_w (omega_d - omega). On the reference (e = 0, Xdot = Xdot_d) omega_d = omega: tau = 0.
    model = AsocModel(PARAMS, "paper")
    ctrl = KinematicController(model, kp=2.0, wheel_gain=1.5)
    rng = np.random.default_rng(5)
    for _ in range(10):
        x = _state(model, rng)
        _, omega = model.caster_rates(x)
        on_ref = Reference(x[0:3].copy(), x[3:6].copy(), rng.normal(size=3))
        np.testing.assert_allclose(ctrl.compute(x[0:3], x[3:6], x[6:10], omega, on_ref), 0.0, atol=1e-12)
        ref = _ref(rng)
        e = x[0:3] - ref.position
        e[2] = math.remainder(e[2], 2 * math.pi)
        xc = x.copy()
        xc[3:6] = ref.velocity - 2.0 * e
        _, omega_d = model.caster_rates(xc)
        np.testing.assert_allclose(
            ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref), 1.5 * (omega_d - omega), atol=1e-12
        )
        np.testing.assert_allclose(ctrl.commanded_velocity(), xc[3:6])


def test_kinematic_feedforward_adds_the_model_torque() -> None:
    model = AsocModel(PARAMS, "exact")
    rng = np.random.default_rng(6)
    x = _state(model, rng)
    _, omega = model.caster_rates(x)
    ref = _ref(rng)
    plain = KinematicController(model).compute(x[0:3], x[3:6], x[6:10], omega, ref)
    ff = KinematicController(model, feedforward=True).compute(x[0:3], x[3:6], x[6:10], omega, ref)
    np.testing.assert_allclose(ff - plain, model.inverse_dynamics(x, ref.acceleration), atol=1e-12)


# -- closed loop -----------------------------------------------------------------------------------


def _perturbed_run(
    control_rate: float, e0: np.ndarray, e0dot: np.ndarray, t_end: float
) -> tuple[np.ndarray, np.ndarray]:
    """ID (exact model on the exact plant) along a 0.5 m/s straight line from a perturbed start."""
    plant = AsocModel(PARAMS, "exact")
    ctrl = InverseDynamicsController(AsocModel(PARAMS, "exact"), kp=KP, kd=KD)
    traj = Trajectory.from_poses([(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)], nominal_speed=0.5, corner="impulse")
    ref0 = traj.sample(0.0)
    x = plant.initial_state(pose=ref0.position + e0, velocity=ref0.velocity + e0dot)
    x[6:10] = aligned_headings(plant, x[0:3], x[3:6], ref0.velocity)
    sub = round(1000.0 / control_rate)
    n = round(t_end * control_rate) + 1
    err = np.empty((n, 3))
    for k in range(n):
        ref = traj.sample(k / control_rate)
        _, omega = plant.caster_rates(x)
        err[k] = x[0:3] - ref.position
        tau = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref)
        plant.step(x, tau, 1e-3, sub)
    return np.arange(n) / control_rate, err


def test_perturbed_start_follows_eq35() -> None:
    # With the controller's model equal to the plant's, eq. (33) gives Xddot = a_q and the error
    # obeys eq. (35), e'' + K_D e' + K_P e = 0, per axis. For K_P = 3, K_D = 1 (underdamped,
    # sigma = K_D / 2 = 1/2, w_d = sqrt(K_P - K_D^2 / 4) = sqrt(11/4)) the solution is
    #   e(t) = e^{-t/2} (e0 cos(w_d t) + ((e0dot + e0 / 2) / w_d) sin(w_d t)).
    # The loop is sampled: a_q is computed every T = 5 ms and the torque held in between. To
    # first order a zero-order hold is a delay of T / 2 in the loop, so the simulated error
    # trails the analytic one by about (T / 2) |e'|; we allow T * max|e'| (twice that) per axis.
    # Making T five times shorter (1 kHz control) must shrink the deviation about five times
    # (it is first order in T): we require at least three.
    e0 = np.array([0.10, -0.05, 0.05])  # [m, m, rad]
    e0dot = np.array([-0.02, 0.03, 0.0])  # [m/s, m/s, rad/s]
    wd = math.sqrt(KP - KD**2 / 4)
    t, err = _perturbed_run(200.0, e0, e0dot, t_end=10.0)
    decay = np.exp(-KD * t / 2)[:, None]
    analytic = decay * (e0 * np.cos(wd * t)[:, None] + ((e0dot + KD * e0 / 2) / wd) * np.sin(wd * t)[:, None])
    analytic_rate = np.gradient(analytic, t, axis=0)
    bound = DT_CONTROL * np.max(np.abs(analytic_rate), axis=0)
    deviation = np.max(np.abs(err - analytic), axis=0)
    assert np.all(deviation <= bound), (deviation, bound)
    assert np.all(deviation > 0.0)  # it is a sampled loop: not exact
    # the error really is decaying as eq. (35) says: after 10 s, e^{-5} = 0.7 % of the start
    assert np.all(np.abs(err[-1]) < 0.01 * np.abs(e0) + 1e-4)
    t_fast, err_fast = _perturbed_run(1000.0, e0, e0dot, t_end=10.0)
    decay = np.exp(-KD * t_fast / 2)[:, None]
    analytic_fast = decay * (
        e0 * np.cos(wd * t_fast)[:, None] + ((e0dot + KD * e0 / 2) / wd) * np.sin(wd * t_fast)[:, None]
    )
    deviation_fast = np.max(np.abs(err_fast - analytic_fast), axis=0)
    assert np.all(deviation / deviation_fast > 3.0), deviation / deviation_fast


def test_id_tracks_a_smooth_trajectory_with_a_matching_model() -> None:
    # Circle of radius 2 m at 1 m/s, blended (continuous velocity, max 0.5 m/s^2 ramps), the
    # controller's model the plant's. The plain law (eq. (32) at the sampled state) is off
    # only by the zero-order hold: the held torque acts like a T/2 = 2.5 ms delay, and on
    # the circle the acceleration turns with jerk v^3 / R^2 = 0.25 m/s^3, an acceleration
    # error of 0.25 * 2.5e-3 = 0.6 mm/s^2, i.e. |0.6e-3 / (K_P - w^2 + i w K_D)| = 0.2 mm at
    # w = v / R = 0.5 rad/s (plus the start and stop ramps): measured 0.29 mm RMS. With the
    # hold compensation (state predicted to the middle of the hold, reference acceleration
    # averaged over it) the error is second order in T: measured ~ 3 um.
    traj = Trajectory.from_poses(make_path("circle", size=2.0), nominal_speed=1.0, max_accel=0.5)
    plant = AsocModel(PARAMS, "exact")
    plain = simulate(plant, InverseDynamicsController(AsocModel(PARAMS, "exact")), traj, t_end=traj.duration)
    comp_ctrl = InverseDynamicsController(AsocModel(PARAMS, "exact"), hold_period=DT_CONTROL)
    comp = simulate(plant, comp_ctrl, traj, t_end=traj.duration, hold=True)
    rms_plain = tracking_metrics(plain.t, plain.pose, plain.pose_d, plain.velocity)["rms_position_error_m"]
    rms_comp = tracking_metrics(comp.t, comp.pose, comp.pose_d, comp.velocity)["rms_position_error_m"]
    assert rms_plain < 0.5e-3, rms_plain
    assert rms_comp < 0.02e-3, rms_comp
    assert rms_comp < rms_plain / 10


def test_kinematic_error_several_times_id_on_blended_corners() -> None:
    # Trajectory 1 (corners blended, 1 m/s, 1 m/s^2), matching model. The kinematic
    # controller has no acceleration feed-forward: its velocity servo (time constant
    # J_w / K_w = 14 ms) lags every acceleration a by ~14 ms * a, which its position loop
    # (K = 3 /s) turns into an error of ~a * 14 ms / 3 ~ 5 mm during the ramps: measured
    # ~1.9 mm RMS. The ID controller feeds the acceleration forward: measured 0.75 mm RMS
    # plain (its zero-order-hold error, see above) and ~6 um with the hold compensation.
    traj = Trajectory.from_poses(make_path("trajectory1"), nominal_speed=1.0, corner="blend", max_accel=1.0)
    plant = AsocModel(PARAMS, "paper")
    runs = {
        "kinematic": simulate(plant, KinematicController(AsocModel(PARAMS, "paper")), traj, t_end=traj.duration),
        "id": simulate(plant, InverseDynamicsController(AsocModel(PARAMS, "paper")), traj, t_end=traj.duration),
        "id_comp": simulate(
            plant,
            InverseDynamicsController(AsocModel(PARAMS, "paper"), hold_period=DT_CONTROL),
            traj,
            t_end=traj.duration,
            hold=True,
        ),
    }
    rms = {k: tracking_metrics(r.t, r.pose, r.pose_d, r.velocity)["rms_position_error_m"] for k, r in runs.items()}
    assert rms["kinematic"] > 2.0 * rms["id"], rms
    assert rms["kinematic"] > 50.0 * rms["id_comp"], rms


@pytest.mark.parametrize("plant_variant", ["paper", "exact"])
def test_heading_held_on_the_step_trajectory(plant_variant: str) -> None:
    # The step trajectory at 3 m/s with the heading held at 0 (paper: "negligible error for
    # both"). The corners ask for pure translation; whatever yaw moment the casters' swivelling
    # makes is rejected by the phi loop. We require |phi| < 1 mrad throughout for both
    # controllers, with corners as given (velocity jumps) and blended.
    path = make_path("step", size=3.0, steps=1, heading=0.0)
    for corner in ("impulse", "blend"):
        traj = Trajectory.from_poses(path, nominal_speed=3.0, corner=corner, max_accel=3.0)
        for ctrl in (
            InverseDynamicsController(AsocModel(PARAMS, plant_variant)),
            KinematicController(AsocModel(PARAMS, "paper")),
        ):
            run = simulate(AsocModel(PARAMS, plant_variant), ctrl, traj, t_end=traj.duration + 1.0)
            assert np.max(np.abs(run.pose[:, 2])) < 1e-3, (corner, type(ctrl).__name__)
            # and it did go round the corner (3 m along X, then 3 m along Y)
            assert np.max(run.pose[:, 0]) > 2.5
            assert np.max(run.pose[:, 1]) > 2.5


def test_heading_held_on_an_unsymmetric_vehicle_with_model_mismatch() -> None:
    # The Table II vehicle is symmetric, so translation never excites yaw (above, |phi| stays
    # at round-off). On a 3-caster vehicle with unequal mounting radii it does, and an ID
    # controller with the paper's model on the exact plant leaves a yaw moment unmodelled.
    # The phi loop must hold the heading: with Table II's gains |phi| < 5 mrad (measured
    # 1.2 mrad) along a blended step at 1 m/s; with the phi gains (almost) off the same run
    # drifts at least three times further (measured 8 mrad), which shows the yaw was excited.
    params = VehicleParams(
        **{**PARAMS.to_mapping(), "caster_mount_radius": [0.3, 0.45, 0.5], "caster_mount_angle": [0.0, 2.0, 4.0]}
    )
    traj = Trajectory.from_poses(make_path("step", size=2.0, steps=1), nominal_speed=1.0, corner="blend", max_accel=1.0)
    held = simulate(
        AsocModel(params, "exact"), InverseDynamicsController(AsocModel(params, "paper")), traj, t_end=traj.duration
    )
    loose_ctrl = InverseDynamicsController(AsocModel(params, "paper"), kp=(KP, KP, 1e-9), kd=(KD, KD, 0.0))
    loose = simulate(AsocModel(params, "exact"), loose_ctrl, traj, t_end=traj.duration)
    held_max = np.max(np.abs(held.pose[:, 2]))
    assert held_max < 5e-3
    assert np.max(np.abs(loose.pose[:, 2])) > 3.0 * held_max


# -- torque limit and input checks -----------------------------------------------------------------


@pytest.mark.parametrize("cls", [InverseDynamicsController, KinematicController])
def test_torque_limit_clips_and_counts(cls: type) -> None:
    # Count = number of wheel torque values whose magnitude exceeded the limit, computed from an
    # identical controller without limit.
    model = AsocModel(PARAMS, "exact")
    limited = cls(model, torque_limit=0.3)
    free = cls(AsocModel(PARAMS, "exact"))
    rng = np.random.default_rng(11)
    expected = 0
    for _ in range(30):
        x = _state(model, rng)
        _, omega = model.caster_rates(x)
        ref = _ref(rng)
        raw = free.compute(x[0:3], x[3:6], x[6:10], omega, ref)
        got = limited.compute(x[0:3], x[3:6], x[6:10], omega, ref)
        expected += int(np.count_nonzero(np.abs(raw) > 0.3))
        np.testing.assert_allclose(got, np.clip(raw, -0.3, 0.3))
    assert expected > 0
    assert limited.saturation_count == expected
    assert free.saturation_count == 0
    limited.reset()
    assert limited.saturation_count == 0


@pytest.mark.parametrize("cls", [InverseDynamicsController, KinematicController])
def test_an_infinite_torque_limit_is_no_limit(cls: type) -> None:
    model = AsocModel(PARAMS, "exact")
    ctrl = cls(model, torque_limit=math.inf)
    assert ctrl.torque_limit == math.inf == cls(model).torque_limit  # the default: none
    x = _state(model, np.random.default_rng(3))
    _, omega = model.caster_rates(x)
    pose, velocity, alpha, _ = model.split(x)
    ref = Reference(pose + 1e3, np.zeros(3), np.zeros(3))  # far away: large torques
    assert np.abs(ctrl.compute(pose, velocity, alpha, omega, ref)).max() > 100.0
    assert ctrl.saturation_count == 0


@pytest.mark.parametrize("cls", [InverseDynamicsController, KinematicController])
def test_non_finite_or_misshaped_input_raises(cls: type) -> None:
    model = AsocModel(PARAMS, "exact")
    ctrl = cls(model)
    x = model.initial_state()
    _, omega = model.caster_rates(x)
    ok = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ok)
    for bad in (math.nan, math.inf):
        pose = np.array([0.0, bad, 0.0])
        with pytest.raises(ValueError, match="not finite"):
            ctrl.compute(pose, x[3:6], x[6:10], omega, ok)
        with pytest.raises(ValueError, match="not finite"):
            ctrl.compute(x[0:3], x[3:6], x[6:10], np.full(8, bad), ok)
        with pytest.raises(ValueError, match="reference is not finite"):
            ctrl.compute(x[0:3], x[3:6], x[6:10], omega, Reference(np.zeros(3), np.zeros(3), np.array([0, bad, 0])))
    with pytest.raises(ValueError, match="alpha"):
        ctrl.compute(x[0:3], x[3:6], x[6:9], omega, ok)
    with pytest.raises(ValueError, match="wheel_speeds"):
        ctrl.compute(x[0:3], x[3:6], x[6:10], omega[:6], ok)


def test_bad_gains_and_limits() -> None:
    model = AsocModel(PARAMS, "exact")
    for kw in (
        {"kp": 0.0},
        {"kp": (3.0, 3.0)},
        {"kd": -1.0},
        {"kp": math.nan},
        {"torque_limit": 0.0},
        {"hold_period": 0.0},
    ):
        with pytest.raises(ControllerError):
            InverseDynamicsController(model, **kw)
    for kw in ({"kp": -1.0}, {"wheel_gain": 0.0}, {"torque_limit": -1.0}, {"torque_limit": math.nan},
               {"torque_limit": None}):
        with pytest.raises(ControllerError):
            KinematicController(model, **kw)
    with pytest.raises(ControllerError, match="AsocModel"):
        InverseDynamicsController(PARAMS)  # type: ignore[arg-type]
    # per-axis gains are accepted
    assert InverseDynamicsController(model, kp=(1.0, 2.0, 3.0)).kp.tolist() == [1.0, 2.0, 3.0]


def test_compute_cost() -> None:
    # The controller node calls compute at 200 Hz; the target is well under 0.2 ms per call
    # (measured ~15-30 us for both laws, ~40 us with the hold compensation). The machine is
    # shared, so the bound on the median is 10x generous: it catches a gross regression only.
    model = AsocModel(PARAMS, "exact")
    x = model.initial_state(velocity=(1.0, 0.2, 0.1), caster_headings=0.3)
    _, omega = model.caster_rates(x)
    ref = Reference(np.array([0.01, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    for ctrl in (
        InverseDynamicsController(model),
        InverseDynamicsController(model, hold_period=DT_CONTROL),
        KinematicController(model),
    ):
        times = []
        for _ in range(500):
            start = time.perf_counter()
            ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref)
            times.append(time.perf_counter() - start)
        assert float(np.median(times)) < 2e-3


def _law_in_numpy(model: AsocModel, ctl: InverseDynamicsController, x: np.ndarray, ref: Reference) -> np.ndarray:
    """Eqs. (34) and (32) written out step by step with the model's public calls (the reference of the kernel)."""
    from asoc_ugv_control.distribution import distribute

    pose, velocity, _, _ = model.split(x.copy())
    e = pose - ref.position
    e[2] = wrap_angle(float(e[2]))
    aq = np.asarray(ref.acceleration) - (ctl.kd * (velocity - ref.velocity) + ctl.kp * e)
    xc = x.copy()
    xc[6 + model.n :] = 0.0
    if ctl.hold_period is not None:
        h = 0.5 * ctl.hold_period
        alpha_dot, _ = model.caster_rates(xc)
        p, v, a, _ = model.split(xc)
        p += h * v + (0.5 * h * h) * aq
        v += h * aq
        a += h * alpha_dot
    if ctl.torque_distribution == "paper":
        tau = model.inverse_dynamics(xc, aq)
    else:
        tau, _ = distribute(model, xc, aq, ctl.torque_distribution, limit=ctl.torque_limit, yaw_weight=ctl.yaw_weight)
    return np.clip(tau, -ctl.torque_limit, ctl.torque_limit)


@pytest.mark.parametrize("distribution", ["paper", "min_norm", "bounded"])
@pytest.mark.parametrize("hold", [None, 0.005])
@pytest.mark.parametrize("limit", [math.inf, 1.0])
def test_compiled_law_is_the_numpy_steps(distribution: str, hold: float | None, limit: float) -> None:
    rng = np.random.default_rng(11)
    model = AsocModel(PARAMS)
    ctl = InverseDynamicsController(model, kp=(3.0, 2.0, 4.0), kd=(1.0, 0.5, 2.0), torque_limit=limit,
                                    hold_period=hold, torque_distribution=distribution)  # type: ignore[arg-type]
    for _ in range(50):
        x, ref = _state(model, rng), _ref(rng)
        pose, velocity, alpha, _ = model.split(x)
        got = ctl.compute(pose, velocity, alpha, np.zeros(2 * model.n), ref)
        np.testing.assert_allclose(got, _law_in_numpy(model, ctl, x, ref), rtol=1e-12, atol=1e-12)


def test_controller_settings_are_read_only() -> None:
    ctl = InverseDynamicsController(AsocModel(PARAMS))
    with pytest.raises(AttributeError):
        ctl.kp = 5.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        ctl.kd[0] = 5.0


@pytest.mark.parametrize("distribution", ["paper", "bounded"])
def test_compiled_checks_and_python_checks_give_the_same_torques(distribution: str) -> None:
    # compute takes float64 arrays of the right shapes in one compiled call (checks and law) and
    # anything else (lists, int arrays, read-only or strided views) through the Python checks:
    # the same torques and the same saturation count either way
    rng = np.random.default_rng(5)
    model = AsocModel(PARAMS)
    fast, slow = (InverseDynamicsController(model, torque_limit=0.5, torque_distribution=distribution)  # type: ignore[arg-type]
                  for _ in range(2))
    for _ in range(30):
        x, ref = _state(model, rng), _ref(rng)
        pose, velocity, alpha, _ = model.split(x)
        omega = rng.normal(size=2 * model.n)
        got = fast.compute(pose, velocity, alpha, omega, ref)
        as_lists = Reference(list(ref.position), list(ref.velocity), list(ref.acceleration))
        want = slow.compute(list(pose), list(velocity), list(alpha), list(omega), as_lists)
        np.testing.assert_array_equal(got, want)
        strided = np.repeat(omega, 2)[::2]  # (a view of another layout)
        np.testing.assert_array_equal(fast.compute(pose, velocity, alpha, strided, ref), want)
    assert fast.saturation_count == 2 * slow.saturation_count > 0

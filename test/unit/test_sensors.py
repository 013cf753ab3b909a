"""Wheel odometry sensor models (``asoc_ugv_sim.sensors``) against their closed forms."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import ParameterError, VehicleParams
from asoc_ugv_sim.sensors import (
    OdometryOutput,
    OdometrySensor,
    SensorConfig,
    WheelEncoders,
    dead_reckoning,
    draw_radius_errors,
)
from asoc_ugv_sim.wheel_odometry import WheelOdometry

TABLE2 = VehicleParams.table2()
R = TABLE2.wheel_radius  # [m]
DT = 1e-3  # [s]


def drive_straight(sensor: OdometrySensor, speed: float, seconds: float) -> None:
    """Feed the sensor a straight run along X at ``speed`` [m/s], casters straight ahead (swivel 0)."""
    n = TABLE2.n_casters
    dtheta = np.full(2 * n, speed * DT / R)
    zeros = np.zeros(n)
    for k in range(round(seconds / DT)):
        sensor.update(dtheta, zeros, zeros, DT, round((k + 1) * DT * 1e9))


@pytest.mark.parametrize("e", [0.01, -0.02, 0.003])
def test_radius_error_on_every_wheel_is_that_distance_error_per_unit_distance(e: float) -> None:
    sensor = OdometrySensor(TABLE2, SensorConfig(wheel_radius_error=(e,) * 8))
    sensor.reset((0.0, 0.0, 0.0))
    drive_straight(sensor, 1.0, 2.0)
    true_distance = 2.0  # [m]
    np.testing.assert_allclose(sensor.pose[0] / true_distance - 1.0, e, rtol=0, atol=1e-12)
    assert abs(sensor.pose[1]) < 1e-12 and abs(sensor.pose[2]) < 1e-12


def test_radius_error_with_the_plant_as_ground_truth() -> None:
    # The model driven straight by equal torques: the odometry's distance is (1 + e) times the plant's.
    model = AsocModel(TABLE2)
    x = model.initial_state()
    pose, _, alpha, wheels = model.split(x)
    sensor = OdometrySensor(TABLE2, SensorConfig(wheel_radius_error=(0.01,) * 8))
    sensor.reset(pose)
    tau = np.full(8, 0.3)
    for _ in range(1500):
        w0, sw0 = wheels.copy(), alpha - pose[2]
        model.step(x, tau, DT)
        sensor.update(wheels - w0, sw0, alpha - pose[2], DT)
    assert x[0] > 0.5  # it moved
    np.testing.assert_allclose(sensor.pose[0] / x[0], 1.01, rtol=1e-6)


def test_quantisation_error_is_bounded_by_half_a_count() -> None:
    counts = 1024
    q = 2.0 * math.pi / counts
    enc = WheelEncoders(np.zeros(8), counts_per_rev=counts)
    rng = np.random.default_rng(5)
    true = np.zeros(8)
    read = np.zeros(8)
    for _ in range(5000):
        d = rng.normal(0.0, 0.01, 8)  # forwards and backwards
        true += d
        inc = enc.measure(d, DT)
        read += inc
        np.testing.assert_allclose(inc / q, np.rint(inc / q), atol=1e-9)  # whole counts
        assert np.max(np.abs(read - true)) <= 0.5 * q + 1e-12
    np.testing.assert_allclose(read, enc.read(), atol=1e-12)


def test_slip_noise_is_a_random_walk_with_variance_linear_in_time() -> None:
    # Var(angle error at t) = sigma^2 omega^2 t for a constant wheel speed omega, at any step.
    # 20 seeds x 200 independent wheels: the sample variance of 4000 normals is within 4.5 of its
    # relative sd sqrt(2 / 4000) = 2.2 % of the truth (fails by chance about once in 10^5 runs).
    sigma, omega = 0.05, 12.0  # [1/sqrt(s)], [rad/s]
    wheels = 200
    checkpoints: dict[float, list] = {250 * DT: [], 1000 * DT: [], 2000 * DT: []}
    d = np.full(wheels, omega * DT)
    for seed in range(20):
        enc = WheelEncoders(np.zeros(wheels), slip_noise=sigma, seed=seed)
        for k in range(1, 2001):
            enc.measure(d, DT)
            if k * DT in checkpoints:
                checkpoints[k * DT].append(enc.angle - omega * k * DT)
    rel_sd = math.sqrt(2.0 / (20 * wheels))
    for tc, errors in checkpoints.items():
        var = float(np.var(np.concatenate(errors)))
        expected = sigma**2 * omega**2 * tc
        assert abs(var / expected - 1.0) < 4.5 * rel_sd, (tc, var, expected)


def test_slip_noise_step_independence_and_rest() -> None:
    sigma = 0.05
    ends = {}
    for dt in (1e-3, 1e-2):
        enc = WheelEncoders(np.zeros(4000), slip_noise=sigma, seed=1)
        for _ in range(round(1.0 / dt)):
            enc.measure(np.full(4000, 10.0 * dt), dt)
        ends[dt] = float(np.var(enc.angle - 10.0))
    np.testing.assert_allclose(ends[1e-3], ends[1e-2], rtol=0.15)
    np.testing.assert_allclose(ends[1e-3], sigma**2 * 100.0, rtol=0.15)
    still = WheelEncoders(np.zeros(8), slip_noise=sigma, seed=1)
    assert not np.any(still.measure(np.zeros(8), DT))  # a wheel at rest does not slip


def test_defaults_are_the_ideal_odometry_bit_for_bit() -> None:
    sensor = OdometrySensor(TABLE2)
    plain = WheelOdometry(TABLE2)
    assert sensor.encoders is None
    rng = np.random.default_rng(2)
    for k in range(200):
        d, sw0, sw1 = rng.normal(0, 0.01, 8), rng.normal(0, 0.3, 4), rng.normal(0, 0.3, 4)
        sensor.update(d, sw0, sw1, DT, k)
        plain.update(d, sw0, sw1, DT)
    assert np.array_equal(sensor.pose, plain.pose) and np.array_equal(sensor.velocity, plain.velocity)
    (sample,) = sensor.deliver(123)  # one sample per published state, the estimate now, stamped now
    assert sample.stamp_ns == 123 and np.array_equal(sample.pose, plain.pose)


@pytest.mark.parametrize("config", [None, SensorConfig(wheel_slip_noise=0.01, sensor_seed=4),
                                    SensorConfig(wheel_odom_rate=50.0, wheel_odom_latency=0.004)])
def test_steps_in_one_call_are_the_steps_one_by_one_bit_for_bit(config: SensorConfig | None) -> None:
    # The simulator hands a lock-step period's physics steps to the sensor in one call: the
    # ideal default in one compiled loop, other settings step by step; the estimate and the
    # samples are those of the steps one by one
    batch, single = OdometrySensor(TABLE2, config), OdometrySensor(TABLE2, config)
    rng = np.random.default_rng(8)
    for period in range(40):
        d, sw0, sw1 = rng.normal(0, 0.01, (5, 8)), rng.normal(0, 0.3, (5, 4)), rng.normal(0, 0.3, (5, 4))
        times = [round((5 * period + k + 1) * DT * 1e9) for k in range(5)]
        batch.update_steps(d, sw0, sw1, DT, times.__getitem__)
        for k in range(5):
            single.update(d[k], sw0[k], sw1[k], DT, times[k])
        assert batch.pose.tobytes() == single.pose.tobytes() and batch.velocity.tobytes() == single.velocity.tobytes()
        got, want = list(batch.deliver(times[-1])), list(single.deliver(times[-1]))
        assert [(a.stamp_ns, a.pose.tobytes()) for a in got] == [(b.stamp_ns, b.pose.tobytes()) for b in want]


def test_seeded_noise_is_reproducible_and_seeds_differ() -> None:
    def run(seed: int) -> np.ndarray:
        cfg = SensorConfig(encoder_counts_per_rev=2048, wheel_radius_error_sd=0.01, wheel_slip_noise=0.05,
                           sensor_seed=seed)
        sensor = OdometrySensor(TABLE2, cfg)
        sensor.reset((0.0, 0.0, 0.0))
        drive_straight(sensor, 1.0, 0.5)
        return sensor.pose.copy()

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
    # turning the slip noise on does not change the radius draws (separate streams)
    a = SensorConfig(wheel_radius_error_sd=0.01, sensor_seed=9).radius_errors(8)
    b = SensorConfig(wheel_radius_error_sd=0.01, wheel_slip_noise=0.1, sensor_seed=9).radius_errors(8)
    assert np.array_equal(a, b) and np.all(np.abs(a) <= 0.03)
    assert not np.any(draw_radius_errors(0.0, 8, 1))


def test_output_rate_and_latency() -> None:
    out = OdometryOutput(rate=50.0, latency=0.03)  # a sample every 20 ms, delivered 30 ms late
    odo = WheelOdometry(TABLE2)
    out.reset(0)
    delivered = []
    for k in range(1, 201):  # 200 ms at 1 kHz, a publication every 5 ms
        now = k * 1_000_000
        odo.velocity[:] = (k, 0.0, 0.0)  # the mean over each 20 ms sample period is checked below
        odo.pose[0] = k
        out.after_step(now, odo)
        if k % 5 == 0:
            delivered += [(now, s) for s in out.deliver(now, odo)]
    stamps = [s.stamp_ns for _, s in delivered]
    assert stamps == [20_000_000 * i for i in range(1, 9)]  # 20 .. 160 ms; 180 and 200 ms still pending
    for now, s in delivered:
        assert now >= s.stamp_ns + 30_000_000 > now - 5_000_000  # at the first publication after its due time
        k = s.stamp_ns // 1_000_000
        assert s.pose[0] == k
        assert s.velocity[0] == pytest.approx(k - 9.5)  # mean of k - 19 .. k
    out.reset(200_000_000)
    assert list(out.deliver(10**12, odo)) == []


def test_latency_without_rate_delays_each_published_state() -> None:
    out = OdometryOutput(rate=0.0, latency=0.012)
    odo = WheelOdometry(TABLE2)
    got = []
    for now in range(0, 40_000_001, 5_000_000):
        odo.pose[0] = now
        got += [(now, s.stamp_ns, s.pose[0]) for s in out.deliver(now, odo)]
    assert [g[1] for g in got] == [0, 5_000_000, 10_000_000, 15_000_000, 20_000_000, 25_000_000]
    assert all(now - stamp >= 12_000_000 and p == stamp for now, stamp, p in got)


def test_dead_reckoning_replays_a_log() -> None:
    # 1 m straight at 5 ms samples: ideal -> exact; radius error e -> (1 + e).
    t = np.arange(201) * 5e-3
    wheels = np.outer(t / R, np.ones(8))
    swivel = np.zeros((201, 4))
    ideal = dead_reckoning(TABLE2, None, np.zeros(3), swivel, wheels, dt=5e-3)
    np.testing.assert_allclose(ideal[:, 0], t, atol=1e-12)
    off = dead_reckoning(TABLE2, SensorConfig(wheel_radius_error=(0.02,) * 8), np.zeros(3), swivel, wheels, dt=5e-3)
    np.testing.assert_allclose(off[-1, 0], 1.02, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"encoder_counts_per_rev": -1}, "encoder_counts_per_rev"),
        ({"encoder_counts_per_rev": 1.5}, "encoder_counts_per_rev"),
        ({"wheel_radius_error": (0.6,)}, "wheel_radius_error[0]"),
        ({"wheel_radius_error_sd": 0.2}, "wheel_radius_error_sd"),
        ({"wheel_slip_noise": -0.1}, "wheel_slip_noise"),
        ({"wheel_odom_rate": math.nan}, "wheel_odom_rate"),
        ({"wheel_odom_latency": -1.0}, "wheel_odom_latency"),
        ({"sensor_seed": -3}, "sensor_seed"),
    ],
)
def test_bad_settings_name_the_parameter(kwargs: dict, name: str) -> None:
    with pytest.raises(ParameterError, match="^" + re.escape(name)):
        SensorConfig(**kwargs)


def test_radius_errors_need_one_per_wheel() -> None:
    with pytest.raises(ParameterError, match="one value per wheel"):
        OdometrySensor(TABLE2, SensorConfig(wheel_radius_error=(0.01, 0.02)))

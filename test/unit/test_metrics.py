"""Tracking metrics on synthetic time series whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asoc_ugv_control.metrics import MetricsError, detect_corners, tracking_metrics
from asoc_ugv_sim.model import wrap_angle

DT = 0.001  # [s]


def _run(t_end: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, t_end + DT / 2, DT)
    pose_d = np.column_stack((t, np.zeros_like(t), np.zeros_like(t)))  # 1 m/s along X
    vel = np.column_stack((np.ones_like(t), np.zeros_like(t), np.zeros_like(t)))
    return t, pose_d, vel


def test_constant_offset_and_heading_error() -> None:
    # A constant offset (3, 4) mm -> |e| = 5 mm at every sample: RMS = max = final = 5 mm.
    # Heading phi = pi - 0.01 against phi_d = -pi + 0.01: wrapped error -0.02 -> 0.02 rad.
    t, pose_d, vel = _run()
    pose = pose_d + np.array([3e-3, 4e-3, 0.0])
    pose[:, 2] = math.pi - 0.01
    pose_d = pose_d.copy()
    pose_d[:, 2] = -math.pi + 0.01
    m = tracking_metrics(t, pose, pose_d, vel)
    assert m["rms_position_error_m"] == pytest.approx(5e-3, rel=1e-12)
    assert m["max_position_error_m"] == pytest.approx(5e-3, rel=1e-12)
    assert m["final_position_error_m"] == pytest.approx(5e-3, rel=1e-12)
    assert m["rms_heading_error_rad"] == pytest.approx(0.02, rel=1e-9)
    assert m["max_heading_error_rad"] == pytest.approx(0.02, rel=1e-9)
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["rms_speed_mps"] == pytest.approx(1.0)
    assert m["n_corners"] == 0.0


def test_sinusoidal_error_rms_is_amplitude_over_root_two() -> None:
    # e_y = A sin(2 pi t / P) sampled uniformly over whole periods: RMS = A / sqrt 2, max = A.
    t = np.arange(0.0, 10.0, DT)  # 10 whole periods of 1 s, the end point excluded
    pose_d = np.zeros((t.size, 3))
    pose = pose_d.copy()
    pose[:, 1] = 0.02 * np.sin(2 * math.pi * t)
    m = tracking_metrics(t, pose, pose_d, np.zeros((t.size, 3)))
    assert m["rms_position_error_m"] == pytest.approx(0.02 / math.sqrt(2), rel=1e-9)
    assert m["max_position_error_m"] == pytest.approx(0.02, rel=1e-6)


def test_rms_speed_and_speed_window() -> None:
    # Speed 2 m/s for t < 5 and 4 m/s after: RMS over all = sqrt((4 + 16) / 2) = sqrt 10
    # (5000 samples of each, plus the end sample at 4), mean about 3; over [6, 10] only: 4.
    t = np.arange(0.0, 10.0, DT)
    speed = np.where(t < 5.0, 2.0, 4.0)
    vel = np.column_stack((speed * 0.6, speed * 0.8, np.zeros_like(t)))  # |v| = speed, any direction
    pose = np.zeros((t.size, 3))
    m = tracking_metrics(t, pose, pose, vel)
    assert m["rms_speed_mps"] == pytest.approx(math.sqrt(10.0), rel=1e-9)
    assert m["mean_speed_mps"] == pytest.approx(3.0, rel=1e-9)
    m = tracking_metrics(t, pose, pose, vel, speed_window=(6.0, 10.0))
    assert m["rms_speed_mps"] == pytest.approx(4.0)
    with pytest.raises(MetricsError, match="speed_window"):
        tracking_metrics(t, pose, pose, vel, speed_window=(20.0, 30.0))


def _corner_run() -> dict[str, np.ndarray]:
    """The step path at 1 m/s with one corner at t_c = 5 s: +X then +Y.

    Speed: a triangular dip at the corner, s(t) = 1 - 0.7 max(0, 1 - |t - 5| / 0.4): minimum
    0.3 m/s = 30 % of 1 m/s. Below 95 % (0.95) while 0.7 (1 - |d| / 0.4) > 0.05, i.e.
    |d| < 0.4 (1 - 0.05 / 0.7) = 0.371 43 s: the dip lasts 0.742 86 s.
    Caster 0 turns its heading by +pi/2 linearly over [4.9, 5.5] (0.6 s): 5 % .. 95 % of
    the turn takes 0.9 * 0.6 = 0.54 s. Caster 1 turns by -pi/2 over 0.2 s, starting at
    pi - 0.05 so that, wrapped as a joint state would be, it crosses +-pi: 0.18 s.
    """
    t = np.arange(0.0, 10.0 + DT / 2, DT)
    tc = 5.0
    before = t < tc
    pose_d = np.column_stack((np.where(before, t, tc), np.where(before, 0.0, t - tc), np.zeros_like(t)))
    vel_d = np.column_stack((before.astype(float), (~before).astype(float), np.zeros_like(t)))
    speed = 1.0 - 0.7 * np.maximum(0.0, 1.0 - np.abs(t - tc) / 0.4)
    vel = vel_d * speed[:, None]
    a0 = (math.pi / 2) * np.clip((t - 4.9) / 0.6, 0.0, 1.0)
    a1 = wrap_angle(math.pi - 0.05 - (math.pi / 2) * np.clip((t - 5.0) / 0.2, 0.0, 1.0))
    return {"t": t, "pose_d": pose_d, "vel_d": vel_d, "vel": vel, "alpha": np.column_stack((a0, a1))}


@pytest.mark.parametrize("corners_given", [True, False])
def test_corner_speed_regain_and_caster_turn(corners_given: bool) -> None:
    r = _corner_run()
    kwargs = {"corner_times": [5.0]} if corners_given else {"velocity_d": r["vel_d"]}
    for caster, expected in ((0, 0.54), (1, 0.18)):
        m = tracking_metrics(
            r["t"],
            r["pose_d"],
            r["pose_d"],
            r["vel"],
            desired_speed=1.0,
            alpha=r["alpha"],
            caster_index=caster,
            **kwargs,
        )
        assert m["n_corners"] == 1.0
        assert m["min_corner_speed_pct"] == pytest.approx(30.0, abs=1e-6)
        assert m["time_to_regain_speed_s"] == pytest.approx(2 * 0.4 * (1 - 0.05 / 0.7), abs=1e-6)
        assert m["max_time_to_regain_speed_s"] == pytest.approx(m["time_to_regain_speed_s"])
        assert m["caster_quarter_turn_time_s"] == pytest.approx(expected, abs=1e-6)


def test_corner_found_from_positions_only() -> None:
    # Without velocity_d the corner is found from differences of pose_d: still at 5 s.
    r = _corner_run()
    m = tracking_metrics(r["t"], r["pose_d"], r["pose_d"], r["vel"], desired_speed=1.0)
    assert m["n_corners"] == 1.0
    assert m["min_corner_speed_pct"] == pytest.approx(30.0, abs=1e-6)


def test_no_dip_means_zero_regain_and_no_return_means_nan() -> None:
    r = _corner_run()
    steady = r["vel_d"].copy()  # never slows down
    m = tracking_metrics(r["t"], r["pose_d"], r["pose_d"], steady, desired_speed=1.0, corner_times=[5.0])
    assert m["min_corner_speed_pct"] == pytest.approx(100.0)
    assert m["time_to_regain_speed_s"] == 0.0
    stops = r["vel_d"] * np.where(r["t"] < 5.0, 1.0, 0.5)[:, None]  # halves its speed for good
    m = tracking_metrics(r["t"], r["pose_d"], r["pose_d"], stops, desired_speed=1.0, corner_times=[5.0])
    assert m["min_corner_speed_pct"] == pytest.approx(50.0)
    assert math.isnan(m["time_to_regain_speed_s"])


def test_corner_windows_split_between_corners() -> None:
    # Corners at 2, 4, 6 s: windows [1, 3), [3, 5), [5, 7). A dip to 20 % at 4 s is seen at that
    # corner only; a stop to 0 at t = 0 (the start, outside the first window) is not a corner.
    t = np.arange(0.0, 8.0, DT)
    speed = 1.0 - 0.8 * np.maximum(0.0, 1.0 - np.abs(t - 4.0) / 0.2)
    speed[t < 0.5] = 0.0
    vel = np.column_stack((speed, np.zeros_like(t), np.zeros_like(t)))
    pose = np.zeros((t.size, 3))
    m = tracking_metrics(t, pose, pose, vel, desired_speed=1.0, corner_times=[2.0, 4.0, 6.0])
    assert m["n_corners"] == 3.0
    assert m["min_corner_speed_pct"] == pytest.approx(20.0, abs=1e-6)
    # dips at 2 s and 6 s: none -> 0; at 4 s: |d| < 0.2 (1 - 0.05 / 0.8) -> 0.375 s; mean 0.125 s
    assert m["time_to_regain_speed_s"] == pytest.approx(0.375 / 3, abs=1e-6)
    assert m["max_time_to_regain_speed_s"] == pytest.approx(0.375, abs=1e-6)
    # a single corner's window is the whole record, start included (speed 0 at t < 0.5) ...
    m = tracking_metrics(t, pose, pose, vel, desired_speed=1.0, corner_times=[6.0])
    assert m["min_corner_speed_pct"] == pytest.approx(0.0)
    # ... unless a speed_window (the cruise) bounds it: [1, 8) holds the 20 % dip at 4 s
    m = tracking_metrics(t, pose, pose, vel, desired_speed=1.0, corner_times=[6.0], speed_window=(1.0, 8.0))
    assert m["min_corner_speed_pct"] == pytest.approx(20.0, abs=1e-6)


def test_detect_corners_sharp_and_blended_but_not_smooth_curves() -> None:
    t = np.arange(0.0, 20.0, 0.005)
    # sharp 90 degree turn at 5 s, a 0.3 s blended 90 degree turn centred at 12 s
    theta = np.where(t < 5.0, 0.0, math.pi / 2)
    theta = theta + np.where(t > 10.0, -(math.pi / 2) * np.clip((t - 11.85) / 0.3, 0.0, 1.0), 0.0)
    v = np.column_stack((np.cos(theta), np.sin(theta)))
    found = detect_corners(t, v)
    np.testing.assert_allclose(found, [5.0, 12.0], atol=0.01)
    # a circle at 0.5 rad/s turns 0.25 rad per 0.5 s window, below 30 degrees: no corners
    circle = np.column_stack((np.cos(0.5 * t), np.sin(0.5 * t)))
    assert detect_corners(t, circle).size == 0
    # at rest there is no direction, no corner
    assert detect_corners(t, np.zeros((t.size, 3))).size == 0


def test_bad_input() -> None:
    t, pose_d, vel = _run(1.0)
    with pytest.raises(MetricsError, match="pose must have shape"):
        tracking_metrics(t, pose_d[:-1], pose_d, vel)
    with pytest.raises(MetricsError, match="strictly increasing"):
        tracking_metrics(t[::-1], pose_d, pose_d, vel)
    with pytest.raises(MetricsError, match="at least 2"):
        tracking_metrics(t[:1], pose_d[:1], pose_d[:1], vel[:1])
    with pytest.raises(MetricsError, match="desired_speed"):
        tracking_metrics(t, pose_d, pose_d, vel, desired_speed=0.0)
    with pytest.raises(MetricsError, match="caster_index"):
        tracking_metrics(t, pose_d, pose_d, vel, alpha=np.zeros((t.size, 4)), caster_index=4)


def test_wrap() -> None:
    angles = np.array([math.pi, -math.pi, 3 * math.pi, 0.5, -0.5 - 2 * math.pi])
    np.testing.assert_allclose(wrap_angle(angles), [math.pi, math.pi, math.pi, 0.5, -0.5])

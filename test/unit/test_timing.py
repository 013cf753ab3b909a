"""Timed paths: splines through sampled curves, lead-ins, preemption, limits and time scaling.

Every expected number below is derived in the comment beside it.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from asoc_ugv_control.path_tracker import PathTracker, TrackerConfig
from asoc_ugv_control.spline_path import Quintic, is_sampled_curve, shortest_quintic
from asoc_ugv_control.timing import InfeasiblePathError, Limits, due_times, peaks, plan
from asoc_ugv_control.trajectory import Trajectory
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams

R, V = 2.0, 1.2  # [m], [m/s]: centripetal acceleration V^2 / R = 0.72 m/s^2 < max_accel 1


def circle(dt: float = 0.02, turns: float = 1.0, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Poses every ``dt`` [s] on a circle of radius R at speed V, heading along the tangent."""
    t = np.arange(0.0, turns * 2.0 * math.pi * R / V + 1e-9, dt)
    th = V * t / R
    poses = np.column_stack((R * np.sin(th), R * (1.0 - np.cos(th)), th))
    return poses, t + t0


def test_sampled_curve_rule_tells_a_circle_from_a_square() -> None:
    poses, t = circle()
    assert is_sampled_curve(poses, t, 1.0, 2.0)
    square = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], dtype=float)
    assert not is_sampled_curve(square, np.arange(4.0), 1.0, 2.0)
    # a dwell (repeated pose) is a corner: the velocity drops to 0
    dwell = np.vstack((poses[:50], poses[49:50], poses[50:]))
    assert not is_sampled_curve(dwell, np.concatenate((t[:50], [t[49] + 0.5], t[50:] + 0.5)), 1.0, 2.0)


def test_spline_through_circle_samples_reproduces_its_acceleration() -> None:
    poses, t = circle()
    traj = Trajectory.from_poses(poses, t, first_due=10.0)
    assert traj.smooth
    lo, hi = traj.stamped_window
    tt = np.linspace(lo + 0.5, hi - 0.5, 5001)  # away from the not-a-knot ends
    _, vel, acc = traj.sample_many(tt)
    a = np.hypot(acc[:, 0], acc[:, 1])
    np.testing.assert_allclose(a, V**2 / R, rtol=0.01)  # |a| = v^2 / R within 1 %
    np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), V, rtol=1e-4)
    # continuous acceleration: no jump between 1 ms apart samples larger than jerk * 1 ms (jerk = V^3 / R^2)
    fine = traj.sample_many(np.arange(lo + 1.0, lo + 3.0, 1e-3))[2]
    assert np.max(np.abs(np.diff(fine, axis=0))) < 2.0 * V**3 / R**2 * 1e-3


def test_future_first_stamp_lead_in_then_every_pose_exactly_at_its_stamp() -> None:
    poses, t = circle()
    traj = Trajectory.from_poses(poses, t, first_due=10.0)  # due 10 s after the start: time for the lead-in
    assert traj.lateness == 0.0
    ref = traj.sample(0.0)
    np.testing.assert_array_equal(ref.velocity, np.zeros(3))  # starts at rest
    pos, _, _ = traj.sample_many(10.0 + t)
    np.testing.assert_allclose(pos, poses, atol=1e-12)  # reference at stamp k equals pose k
    # lead-in keeps the acceleration limit (max_accel 1, max_yaw_accel 2) and is continuous with the spline
    _, _, acc = traj.sample_many(np.linspace(0.0, 10.0, 20001))
    assert np.max(np.hypot(acc[:, 0], acc[:, 1])) <= 1.0 + 1e-6
    assert np.max(np.abs(acc[:, 2])) <= 2.0 + 1e-6
    np.testing.assert_allclose(traj.sample(10.0 - 1e-9).velocity, traj.sample(10.0).velocity, atol=1e-6)


def test_late_first_stamp_is_shifted_by_the_lateness_with_a_warning() -> None:
    poses, t = circle()
    planned = plan(poses, t, limits=Limits(), first_due=0.0)  # due now: no time for a lead-in
    traj = planned.trajectory
    # smooth ramp T_r = 1.5 V / max_accel = 1.8 s: lateness T_r / 2 = 0.9 s
    assert traj.lateness == pytest.approx(0.9)
    assert any("late by 0.900 s" in w for w in planned.warnings)
    k = np.arange(200, 400)  # poses due after the ramp
    pos, _, _ = traj.sample_many(t[k] + traj.lateness)
    np.testing.assert_allclose(pos, poses[k], atol=1e-9)


def test_relative_and_absolute_stamps() -> None:
    s = np.array([0.0, 1.0, 2.0])
    np.testing.assert_array_equal(due_times(s, 500.0)[0], s)
    assert due_times(s, 500.0)[1] == "relative"
    due, kind = due_times(s + 503.0, 500.0)  # absolute, in the controller's clock: due 3 s from now
    assert kind == "absolute"
    np.testing.assert_allclose(due, [3.0, 4.0, 5.0])
    due, kind = due_times(s + 1.7e9, 500.0)  # another clock (wall time to a sim-time controller)
    assert kind == "relative"
    np.testing.assert_allclose(due, s)
    assert due_times(np.zeros(3), 500.0)[1] == "untimed"


def test_preemption_keeps_the_vehicle_velocity_and_joins_the_new_path() -> None:
    # Vehicle at the origin moving at 1.5 m/s along x; the new path goes along y at 1.5 m/s (right angle).
    v0 = np.array([1.5, 0.0, 0.0])
    for stamps in (None, [0.0, 30.0 / 1.5]):
        traj = Trajectory.from_poses([(0, 0, 0), (0, 30, 0)], stamps, nominal_speed=1.5, start_velocity=v0)
        ref = traj.sample(0.0)
        np.testing.assert_allclose(ref.position, [0.0, 0.0, 0.0])
        np.testing.assert_allclose(ref.velocity, v0)  # no step of velocity error at the switch
        tt = np.linspace(0.0, traj.duration, 20001)
        pos, _, acc = traj.sample_many(tt)
        assert np.max(np.hypot(acc[:, 0], acc[:, 1])) <= 1.0 + 1e-6
        excursion = np.max(pos[:, 0])
        assert excursion >= 1.5**2 / 2.0 - 1e-9  # at least v^2 / (2 a_max) to stop the old velocity
        assert excursion < 2.5 * 1.5**2 / 2.0  # the quintic: about 2.3 times that
        np.testing.assert_allclose(pos[-1], [0.0, 30.0, 0.0], atol=1e-9)


def test_tracker_passes_the_velocity_on_preemption() -> None:
    tracker = PathTracker(TrackerConfig())
    tracker.set_path(np.array([(0.0, 0.0, 0.0), (0.0, 5.0, 0.0)]), np.zeros(2))
    out = tracker.update(10_000_000_000, np.zeros(3), velocity=np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(out.reference.velocity, [1.0, 0.0, 0.0])  # type: ignore[union-attr]


def test_time_scaling_meets_every_limit_and_says_so() -> None:
    model = AsocModel(VehicleParams.table2(), "exact")
    poses, t = circle(turns=0.5)
    fast = t / 20.0  # 24 m/s: far over every limit
    lim = Limits(max_speed=2.0, max_accel=1.0, max_yaw_rate=1.0, max_yaw_accel=2.0, torque_limit=5.0, model=model)
    planned = plan(poses, fast, limits=lim, first_due=30.0)
    traj = planned.trajectory
    assert traj.time_scale >= math.sqrt(V**2 / R * 400.0)  # 20 times too fast: the accel 0.72 x 400 sets it
    assert any(f"time-scaled x{traj.time_scale:.2f}" in w for w in planned.warnings)
    pk = peaks(traj, lim)
    assert pk.speed <= 2.0
    assert pk.accel <= 1.0
    assert pk.yaw_rate <= 1.0
    assert pk.yaw_accel <= 2.0
    assert pk.torque <= 5.0
    with pytest.raises(InfeasiblePathError, match="needs a time scale"):
        plan(poses, fast, limits=lim, infeasible="reject")
    # within the limits: untouched
    ok = plan(poses, t, limits=Limits(max_speed=2.0), first_due=30.0)
    assert ok.trajectory.time_scale == 1.0
    assert ok.warnings == []


def test_impulse_over_speed_is_scaled_too() -> None:
    planned = plan([(0, 0, 0), (100, 0, 0)], [0.0, 1.0], limits=Limits(max_speed=10.0), corner="impulse")
    assert planned.trajectory.time_scale == pytest.approx(10.0, rel=0.01)
    assert peaks(planned.trajectory).speed <= 10.0


def test_quintic_meets_its_boundary_states_and_is_shortest_within_limits() -> None:
    start = (np.zeros(3), np.zeros(3), np.zeros(3))
    end = (np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    lim = (math.inf, 1.0, math.inf, 2.0)
    dur = shortest_quintic(start, end, lim)
    assert dur == pytest.approx(3.94, rel=0.05)  # peak of the v1 term: 3.94 v / T
    q = Quintic(2.0, dur, start, end)
    for tq, state in ((2.0, start), (2.0 + dur, end)):
        for got, want in zip(q.scalar(tq), state, strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)


def test_tracker_warns_of_a_late_path() -> None:
    tracker = PathTracker(TrackerConfig())
    poses, t = circle(turns=0.25)
    tracker.set_path(poses, t)  # relative (first stamp 0): due now, late by the ramp
    out = tracker.update(10_000_000_000, np.zeros(3))
    assert any(e.level == logging.WARNING and "late by" in e.text for e in out.events)

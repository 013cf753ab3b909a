"""The fail-safe controller without ROS: the stop profile, the safety monitor, path validation, completion."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from asoc_ugv_control.controller_node import PathDeduplicator
from asoc_ugv_control.path_tracker import PathTracker, ProgressChecker, TrackerConfig, check_path
from asoc_ugv_control.safety import SafetyConfig, SafetyMonitor, non_finite_output
from asoc_ugv_control.stop import StopProfile, StopProfileError
from asoc_ugv_control.trajectory import Reference
from asoc_ugv_sim.path_codec import PathConversionError, decode_path

MS = 1_000_000  # [ns]
T0 = 10_000_000_000  # [ns]
LINE = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
UNTIMED = np.zeros(2)


# -- the stop profile -------------------------------------------------------------------------------


def test_stop_profile_stops_in_v_squared_over_2a_along_the_velocity_and_holds() -> None:
    v = np.array((3.0 * math.cos(0.3), 3.0 * math.sin(0.3), 0.0))  # 3 m/s at 0.3 rad
    stop = StopProfile(np.array((1.0, 2.0, 0.5)), v, max_decel=2.0, max_yaw_decel=4.0)
    assert stop.distance == pytest.approx(9.0 / 4.0, rel=1e-15)  # v^2 / (2 a)
    assert stop.duration == pytest.approx(1.5, rel=1e-15)  # v / a
    u = v[:2] / 3.0
    for t in (0.0, 0.5, 1.0, 1.4999):
        ref = stop.sample(t)
        np.testing.assert_allclose(ref.position[:2], (1.0, 2.0) + (3.0 * t - t * t) * u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ref.velocity[:2], (3.0 - 2.0 * t) * u, atol=1e-12)
        np.testing.assert_allclose(ref.acceleration[:2], -2.0 * u, atol=1e-12)
        assert ref.position[2] == 0.5
    rest = stop.sample(10.0)
    np.testing.assert_allclose(rest.position[:2], np.array((1.0, 2.0)) + 2.25 * u, atol=1e-12)
    assert not rest.velocity.any()
    assert not rest.acceleration.any()
    # continuous at the end: the profile's last position is the rest pose
    np.testing.assert_allclose(stop.sample(1.5 - 1e-9).position, rest.position, atol=1e-8)


def test_stop_profile_yaw_rate_and_a_vehicle_at_rest() -> None:
    stop = StopProfile(np.zeros(3), np.array((0.0, 0.0, -2.0)), 1.0, 4.0)
    assert stop.duration == pytest.approx(0.5)
    assert stop.yaw_distance == pytest.approx(-0.5)  # -w^2 / (2 a)
    assert stop.sample(0.25).velocity[2] == pytest.approx(-1.0)
    assert stop.sample(1.0).position[2] == pytest.approx(-0.5)
    still = StopProfile(np.array((4.0, 5.0, 1.0)), np.zeros(3), 1.0, 1.0)
    assert still.duration == 0.0
    np.testing.assert_array_equal(still.sample(0.0).position, (4.0, 5.0, 1.0))
    with pytest.raises(StopProfileError):
        StopProfile(np.zeros(3), np.array((math.nan, 0.0, 0.0)), 1.0, 1.0)
    with pytest.raises(StopProfileError):
        StopProfile(np.zeros(3), np.zeros(3), 0.0, 1.0)


# -- the safety monitor ------------------------------------------------------------------------------


def _monitor(**kw: float) -> SafetyMonitor:
    return SafetyMonitor(SafetyConfig(**kw))


def test_a_paused_or_backwards_control_clock_aborts() -> None:
    mon = _monitor(max_tick_gap=0.1)
    assert mon.tick(T0) is None
    assert mon.tick(T0 + 5 * MS) is None
    assert mon.tick(T0 + 5 * MS + 1020 * MS) == "control paused 1.02 s"
    assert mon.tick(T0) == "control clock went backwards 1.025 s"


def test_state_stamp_jumps_and_pose_jumps_abort() -> None:
    mon = _monitor(max_tick_gap=0.1, pose_jump_margin=0.1)
    p = np.array((0.0, 0.0))
    assert mon.observe(T0, T0, p, 3.0) is None
    # 3 m/s over 10 ms: 3 cm + margin 10 cm allowed
    assert mon.observe(T0 + 10 * MS, T0 + 10 * MS, np.array((0.12, 0.0)), 3.0) is None
    assert mon.observe(T0 + 20 * MS, T0 + 20 * MS, np.array((2.42, 0.0)), 3.0) == "pose jumped 2.30 m"
    assert mon.observe(T0 + 30 * MS, T0 + 10 * MS, np.array((2.42, 0.0)), 0.0) == "state stamp went backwards 0.010 s"
    assert mon.observe(T0 + 40 * MS, T0 + 500 * MS, np.array((2.42, 0.0)), 0.0) == "state stamp jumped 0.49 s"
    # the same stamp again (odometry slower than the control rate): the pose may not move beyond the margin
    assert mon.observe(T0 + 45 * MS, T0 + 500 * MS, np.array((2.45, 0.0)), 0.0) is None


def test_a_reset_count_change_aborts_also_when_seen_without_a_state() -> None:
    mon = _monitor()
    p = np.zeros(2)
    assert mon.observe(T0, T0, p, resets=3) is None  # the first count is the baseline
    assert mon.observe(T0 + 5 * MS, T0 + 5 * MS, p, resets=3) is None
    assert mon.observe(T0 + 10 * MS, T0 + 10 * MS, p, resets=4) == "simulator reset"
    assert mon.observe(T0 + 15 * MS, None, None, resets=5) is None  # no state: kept for the next valid tick
    assert mon.observe(T0 + 20 * MS, T0 + 20 * MS, p, resets=5) == "simulator reset"
    assert mon.observe(T0 + 25 * MS, T0 + 25 * MS, p, resets=5) is None


def test_tracking_error_bound_and_non_finite_output() -> None:
    mon = _monitor(max_tracking_error=1.0)
    ref = Reference(np.array((1.23, 0.0, 0.0)), np.zeros(3), np.zeros(3))
    assert mon.tracking_error(np.zeros(3), ref) == "tracking error 1.23 m > max_tracking_error 1 m"
    assert mon.tracking_error(np.array((0.5, 0.0, 0.0)), ref) is None
    assert _monitor(max_tracking_error=math.inf).tracking_error(np.array((1e9, 0.0, 0.0)), ref) is None
    assert non_finite_output(np.zeros(8), ref) is None
    assert non_finite_output(np.array([0.0, math.nan]), ref) == "non-finite torque"
    bad = Reference(np.array((math.nan, 0.0, 0.0)), np.zeros(3), np.zeros(3))
    assert non_finite_output(np.zeros(8), bad) == "non-finite reference"


# -- the tracker: abort into the stop, completion by tolerance, progress ----------------------------


def _tracker(**kw: float) -> PathTracker:
    return PathTracker(TrackerConfig(corner="impulse", **kw))  # type: ignore[arg-type]


def test_abort_stops_from_the_measured_state_and_holds() -> None:
    tracker = _tracker(max_decel=2.0)
    tracker.set_path(LINE, UNTIMED)
    tracker.update(T0, np.zeros(3))
    here, v = np.array((0.4, 0.0, 0.0)), np.array((3.0, 0.0, 0.0))
    out = tracker.abort("simulator reset", T0 + 400 * MS, here, v)
    assert out.statuses == ["aborted: simulator reset"]
    assert [e.text for e in out.events] == [
        "path aborted: simulator reset; stopping at x 2.650 m, y 0.000 m until a new path comes"]
    assert tracker.trajectory is None
    assert not tracker.tracking
    ref = tracker.update(T0 + 900 * MS, np.array((1.6, 0.0, 0.0)), velocity=np.array((2.0, 0.0, 0.0))).reference
    assert ref.position[0] == pytest.approx(0.4 + 3.0 * 0.5 - 0.25)  # type: ignore[union-attr]
    assert tracker.holding.position[0] == pytest.approx(0.4 + 2.25)  # type: ignore[union-attr]
    assert tracker.status == "aborted: simulator reset"
    # a hold is aborted too (a reset while holding re-anchors the hold where the vehicle is)
    out = tracker.abort("pose jumped 2.65 m", T0 + 1000 * MS, np.zeros(3), np.zeros(3))
    assert out.events[0].text.startswith("hold aborted: pose jumped 2.65 m")
    np.testing.assert_array_equal(tracker.holding.position, np.zeros(3))  # type: ignore[union-attr]
    assert _tracker().abort("x", T0, np.zeros(3), np.zeros(3)).statuses == []  # nothing to abort


def test_an_empty_path_at_speed_is_the_active_stop() -> None:
    tracker = _tracker(max_decel=2.0)
    tracker.set_path(np.empty((0, 3)), np.empty(0))
    out = tracker.update(T0, np.zeros(3), velocity=np.array((3.0, 0.0, 0.0)))
    assert tracker.status == "idle"
    assert [e.text for e in out.events] == ["stopping from 3.000 m/s within 2.250 m", "holding x 2.250 m, y 0.000 m"]
    np.testing.assert_allclose(out.reference.velocity, (3.0, 0.0, 0.0))  # type: ignore[union-attr]


def test_complete_only_at_the_goal_within_both_tolerances() -> None:
    tracker = _tracker(xy_goal_tolerance=0.05, yaw_goal_tolerance=0.05)
    tracker.set_path(LINE, UNTIMED)
    tracker.update(T0, np.zeros(3))
    assert tracker.update(T0 + 2000 * MS, np.array((0.9, 0.0, 0.0))).statuses == []  # ended, 10 cm short
    assert tracker.status == "tracking"
    assert tracker.update(T0 + 2100 * MS, np.array((0.96, 0.0, 0.06))).statuses == []  # heading 0.06 rad off
    out = tracker.update(T0 + 2200 * MS, np.array((0.96, 0.0, 0.04)))
    assert out.statuses == ["complete"]


def test_the_progress_check_aborts_a_vehicle_that_does_not_follow() -> None:
    tracker = _tracker(required_movement_radius=0.5, movement_time_allowance=2.0)
    long_line = np.array([(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)])
    tracker.set_path(long_line, np.zeros(2))
    tracker.update(T0, np.zeros(3))
    assert tracker.update(T0 + 2000 * MS, np.zeros(3)).statuses == []
    out = tracker.update(T0 + 2010 * MS, np.array((0.1, 0.0, 0.0)))
    assert out.statuses == ["aborted: no progress: moved 0.10 m < required_movement_radius 0.5 m in "
                            "movement_time_allowance 2 s"]
    # a vehicle following keeps the window moving; a standing reference asks for no motion
    checker = ProgressChecker(0.5, 2.0)
    checker.start(T0, np.zeros(2), np.zeros(2))
    assert checker.check(T0 + 3000 * MS, np.zeros(2), np.zeros(2), should_move=False) is None
    assert checker.check(T0 + 6000 * MS, np.zeros(2), np.zeros(2), should_move=True) is not None


# -- validation ----------------------------------------------------------------------------------


def test_check_path_rejects_absurd_paths_with_a_reason() -> None:
    ok = check_path(LINE, UNTIMED, 1e5, 86400.0)
    assert ok is None
    huge = np.array([(0.0, 0.0, 0.0), (1e308, 0.0, 0.0)])
    assert check_path(huge, UNTIMED, 1e5, 86400.0) == "pose 1: coordinate (1e+308, 0) m beyond max_coordinate 100000 m"
    assert "not finite" in check_path(np.array([(0.0, math.inf, 0.0)]), np.zeros(1), 1e5, 1.0)  # type: ignore[operator]
    assert "not finite" in check_path(LINE, np.array((0.0, math.nan)), 1e5, 1.0)  # type: ignore[operator]
    assert check_path(LINE, np.array((0.0, 2.0 * 86400.0)), 1e5, 86400.0) == (
        "path stamps span 172800 s > max_path_duration 86400 s")
    # an untimed path that would take longer than the bound at the nominal speed: rejected at the build
    tracker = _tracker(max_path_duration=5.0)
    tracker.set_path(np.array([(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)]), np.zeros(2))
    out = tracker.update(T0, np.zeros(3))
    assert out.statuses == ["rejected: path duration 10 s > max_path_duration 5 s"]


def test_malformed_path_bytes_are_a_conversion_error_not_a_crash() -> None:
    header = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 5) + b"odom\x00\x00\x00\x00"
    for data in (b"\x00\x01\x00\x00garbage", header + struct.pack("<I", 2**32 - 1), b"\x00\x00\x00\x00xx", b""):
        with pytest.raises(PathConversionError, match="does not decode"):
            decode_path(data)


def test_path_deduplicator_takes_each_message_once() -> None:
    dedup = PathDeduplicator()
    a, b = b"path a", b"path b"
    assert dedup.first(0, a)  # the latched subscription first
    assert not dedup.first(1, a)  # its copy through the volatile one
    assert dedup.first(1, b)  # a volatile publisher: only one copy
    assert dedup.first(0, a)  # the same bytes sent again: taken again, once
    assert not dedup.first(1, a)
    assert dedup.first(1, b)

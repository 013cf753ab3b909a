"""The FollowPath goal bookkeeping (goal_tracker) and the velocity commands (velocity_command), ROS-free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asoc_ugv_control.goal_tracker import (
    EMPTY_PATH,
    PREEMPTED_BY_GOAL,
    PREEMPTED_BY_PATH,
    CancelTag,
    Ending,
    ErrorCode,
    GoalTracker,
    PathProgress,
    error_code,
)
from asoc_ugv_control.path_tracker import PathTracker, TrackerConfig
from asoc_ugv_control.velocity_command import VelocityCommand, VelocityCommandError, VelocityLimits, arc_step

XY = np.array([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])


def test_error_codes_are_the_follow_path_constants() -> None:
    from nav2_msgs.action import FollowPath

    for code in ErrorCode:
        assert getattr(FollowPath.Result, code.name) == code.value


@pytest.mark.parametrize(("why", "code"), [
    ("no progress: moved 0.10 m < required_movement_radius 0.5 m in ...", ErrorCode.FAILED_TO_MAKE_PROGRESS),
    ("no valid state while tracking", ErrorCode.NO_VALID_CONTROL),
    ("non-finite torque", ErrorCode.NO_VALID_CONTROL),
    ("tracking error 1.23 m > max_tracking_error 1 m", ErrorCode.NO_VALID_CONTROL),
    ("control paused 1.02 s", ErrorCode.CONTROLLER_TIMED_OUT),
    ("pose jumped 2.30 m", ErrorCode.UNKNOWN),
    ("simulator reset", ErrorCode.UNKNOWN),
])
def test_abort_reasons_map_to_codes(why: str, code: ErrorCode) -> None:
    assert error_code(why) == code


def test_success_preemption_and_rejection() -> None:
    g = GoalTracker()
    assert g.accept("a", XY) == []
    assert g.observe([("a", None)], None, stopped=False) == ([], False)
    # a second goal preempts the first: aborted, NONE (Nav2's SimpleActionServer)
    assert g.accept("b", XY) == [Ending("a", "aborted", 0, PREEMPTED_BY_GOAL)]
    assert g.observe([], ("a", "complete"), stopped=False) == ([], False)  # the old path's end: not b's
    assert g.observe([("b", None)], ("b", "complete"), stopped=False) == ([Ending("b", "succeeded", 0, "")], False)
    assert g.active is None
    # a rejected path: INVALID_PATH with the reason, and the vehicle must stop
    g.accept("c", XY)
    assert g.observe([("c", "path frame 'map' is not the odometry frame 'odom'")], None, False) == (
        [Ending("c", "aborted", 103, "path frame 'map' is not the odometry frame 'odom'")], True)
    # an empty path fails at once
    assert g.accept("d", np.zeros((0, 2))) == [Ending("d", "aborted", 103, EMPTY_PATH)]


def test_abort_path_preemption_cancel_and_shutdown() -> None:
    g = GoalTracker()
    g.accept("a", XY)
    assert g.observe([("a", None)], ("a", "aborted: no progress: moved 0.1 m"), False) == (
        [Ending("a", "aborted", 105, "no progress: moved 0.1 m")], False)
    g.accept("b", XY)
    assert g.observe([(None, None)], None, False) == ([Ending("b", "aborted", 0, PREEMPTED_BY_PATH)], False)
    g.accept("c", XY)
    assert not g.cancel("other")
    assert g.cancel("c")
    assert not g.cancel("c")  # once
    assert g.observe([(CancelTag("c"), None)], None, stopped=False) == ([], False)  # the stop began
    assert g.observe([], None, stopped=True) == ([Ending("c", "canceled", 0, "")], False)  # at rest
    g.accept("d", XY)
    assert g.shutdown() == [Ending("d", "aborted", 100, "controller shutting down")]


def test_feedback_rate_and_distance() -> None:
    g = GoalTracker(feedback_period=0.1)
    assert g.feedback(0, np.zeros(2), 0.0) is None  # no goal
    g.accept("a", XY)
    assert g.feedback(0, np.array((0.2, 0.1)), 0.5) == (2.0, 0.5)
    assert g.feedback(50_000_000, np.array((0.9, 0.0)), 0.5) is None  # 50 ms later: not due
    assert g.feedback(100_000_000, np.array((0.9, 0.0)), 0.7) == (1.0, 0.7)


def test_progress_searches_ahead_only() -> None:
    # a loop: the path passes the origin twice; the search does not jump to the second pass
    th = np.linspace(0.0, 4.0 * math.pi, 401)
    xy = np.column_stack((np.sin(th), 1.0 - np.cos(th)))
    p = PathProgress(xy, search_window=1.0)
    assert p.distance_to_goal(np.zeros(2)) == pytest.approx(p.length)
    assert p.distance_to_goal(np.zeros(2)) == pytest.approx(p.length)  # still the first pass


def test_tracker_reports_taken_and_ended() -> None:
    tr = PathTracker(TrackerConfig(movement_time_allowance=math.inf))
    tr.set_path(np.array([(0.0, 0.0, 0.0), (0.01, 0.0, 0.0)]), np.zeros(2), tag="a")
    out = tr.update(0, np.zeros(3))
    assert out.taken == [("a", None)] and tr.tag == "a"
    t = 0
    while out.ended is None:
        t += 10_000_000
        out = tr.update(t, np.array((0.01, 0.0, 0.0)))
    assert out.ended == ("a", "complete")
    assert tr.reject("bad", tag="b").taken == [("b", "bad")]
    assert tr.release("cmd_vel").statuses == ["cmd_vel"] and not tr.active


LIM = VelocityLimits(max_speed=2.0, max_yaw_rate=1.0, max_accel=1.0, max_yaw_accel=2.0, timeout=0.5, period=0.1)
MS = 1_000_000  # [ns]


def test_velocity_ramp_and_integration_exact() -> None:
    v = VelocityCommand(LIM)
    assert v.set_command(1.0, 0.0, 0.0, 0) is None
    ref = v.update(0, np.zeros(3), np.zeros(3))  # starts at the vehicle, at rest
    np.testing.assert_allclose(ref.position, 0.0)
    np.testing.assert_allclose(ref.acceleration, (1.0, 0.0, 0.0))  # the ramp at max_accel
    for k in range(1, 11):
        ref = v.update(100 * MS * k, np.zeros(3), np.zeros(3))
        v.set_command(1.0, 0.0, 0.0, 100 * MS * k)
    # after 1 s at 1 m/s^2: 1 m/s, 0.5 m (the trapezoid is exact for a ramp)
    np.testing.assert_allclose(ref.velocity, (1.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(ref.position, (0.5, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(ref.acceleration, 0.0, atol=1e-12)
    ref = v.update(1100 * MS, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(ref.position, (0.6, 0.0, 0.0), atol=1e-12)


def test_velocity_constant_turn_is_an_arc() -> None:
    v = VelocityCommand(LIM)
    v.set_command(0.5, 0.0, 0.5, 0)
    v.update(0, np.zeros(3), np.array((0.5, 0.0, 0.5)))  # already at the command: no ramp
    t = 0
    for _ in range(int(math.pi / 0.5 / 0.1)):  # half a turn nearly (pi rad at 0.5 rad/s)
        t += 100 * MS
        v.set_command(0.5, 0.0, 0.5, t)
        ref = v.update(t, np.zeros(3), np.zeros(3))
    phi = 0.5 * t * 1e-9
    # a circle of radius 1 m about (0, 1)
    np.testing.assert_allclose(ref.position, (math.sin(phi), 1.0 - math.cos(phi), phi), atol=1e-12)
    np.testing.assert_allclose(ref.velocity, (0.5 * math.cos(phi), 0.5 * math.sin(phi), 0.5), atol=1e-12)
    np.testing.assert_allclose(ref.acceleration[:2], 0.25 * np.array((-math.sin(phi), math.cos(phi))), atol=1e-12)
    np.testing.assert_allclose(arc_step(0.0, np.array((1.0, 0.0)), 0.0, 0.1), (0.1, 0.0))


def test_velocity_limits_timeout_and_bad_command() -> None:
    v = VelocityCommand(LIM)
    note = v.set_command(3.0, 4.0, -2.0, 0)
    assert "max_speed" in note and "max_yaw_rate" in note  # type: ignore[operator]
    np.testing.assert_allclose(v.command, (1.2, 1.6, -1.0))
    with pytest.raises(VelocityCommandError):
        v.set_command(math.nan, 0.0, 0.0, 0)
    np.testing.assert_allclose(v.command, (1.2, 1.6, -1.0))  # the command in force stays
    assert v.update(500 * MS, np.zeros(3), np.zeros(3)) is not None  # 0.5 s old: still in force
    assert v.update(501 * MS, np.zeros(3), np.zeros(3)) is None  # older than the timeout: the mode ends
    assert not v.active

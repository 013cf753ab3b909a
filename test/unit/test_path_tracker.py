"""The controller's path state machine (PathTracker, PathBuilder) and its state reading, without ROS."""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from asoc_ugv_control.path_tracker import Event, PathBuilder, PathTracker, PreparedPath, TrackerConfig, describe_path
from asoc_ugv_control.state_input import JointMap, MeasuredState, NoState, odom_pose, read_state
from asoc_ugv_sim.interface import joint_names
from asoc_ugv_sim.state_codec import JointSample, OdometrySample, decode_joint_state, decode_odometry

T0 = 10_000_000_000  # [ns] time of the first tick
LINE = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])  # 1 m along x
UNTIMED = np.zeros(2)  # all-zero stamps, as many tools publish them: timed at nominal_speed
AT_START = np.zeros(3)
AT_END = np.array((1.0, 0.0, 0.0))  # the end of LINE: within the goal tolerances


def _tracker(**kw: Any) -> PathTracker:
    return PathTracker(TrackerConfig(corner="impulse", **kw))  # impulse: the 1 m line lasts exactly 1 s


def _texts(events: list[Event]) -> list[str]:
    return [e.text for e in events]


def _tracking(tracker: PathTracker) -> None:
    tracker.set_path(LINE, UNTIMED)
    out = tracker.update(T0, AT_START)
    assert out.statuses == ["tracking"]
    assert tracker.status == "tracking"


# -- idle -> tracking -> complete --------------------------------------------------------------------


def test_idle_tracking_complete_at_exact_times() -> None:
    tracker = _tracker()
    assert tracker.status == "idle"
    assert not tracker.active
    out = tracker.update(T0 - 5_000_000, AT_START)  # nothing to track: zero torque
    assert out.reference is None
    assert out.statuses == []
    assert out.events == []
    tracker.set_path(LINE, UNTIMED)
    assert tracker.pending
    assert tracker.status == "idle"
    out = tracker.update(T0, AT_START)
    assert out.started
    assert out.statuses == ["tracking"]
    assert _texts(out.events) == ["tracking 2 poses over 1.00 s (at 1 m/s, corners impulse)"]
    assert out.t == 0.0
    np.testing.assert_array_equal(out.reference.position, [0.0, 0.0, 0.0])  # type: ignore[union-attr]
    np.testing.assert_array_equal(out.reference.velocity, [1.0, 0.0, 0.0])  # type: ignore[union-attr]
    out = tracker.update(T0 + 999_999_999, AT_START)
    assert out.statuses == []
    assert not out.started
    assert out.t == pytest.approx(1.0 - 1e-9)
    out = tracker.update(T0 + 1_000_000_000, AT_END)  # t = duration and at the goal: complete
    assert out.t == 1.0
    assert out.statuses == ["complete"]
    assert _texts(out.events) == ["path complete (t = 1.000 s); holding the last pose"]
    np.testing.assert_array_equal(out.reference.position, [1.0, 0.0, 0.0])  # type: ignore[union-attr]
    np.testing.assert_array_equal(out.reference.velocity, np.zeros(3))  # type: ignore[union-attr]
    out = tracker.update(T0 + 2_000_000_000, AT_END)  # holds the last pose, says it once
    assert out.statuses == []
    assert out.events == []
    assert out.reference is not None


def test_the_trajectory_is_sampled_with_the_configured_hold() -> None:
    tracker = PathTracker(TrackerConfig(sample_hold=0.005))
    tracker.set_path(LINE, UNTIMED)
    out = tracker.update(T0, AT_START)
    ref = tracker.trajectory.sample(0.0, hold=0.005)  # type: ignore[union-attr]
    np.testing.assert_array_equal(out.reference.acceleration, ref.acceleration)  # type: ignore[union-attr]
    assert ref.acceleration[0] > 0.0  # blend: the start ramp, averaged over the hold


# -- the prepend rule ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "lead"),
    [
        ((0.06, 0.0, 0.0), 0.06),  # beyond start_tolerance: dist / nominal_speed
        ((0.0, 0.0, 0.3), 0.6),  # beyond start_yaw_tolerance: |dyaw| / nominal_yaw_rate
        ((0.3, 0.0, -0.4), 0.8),  # both: the larger
        ((0.3, 0.0, 0.0), 0.3),
    ],
)
def test_a_vehicle_away_from_the_start_is_prepended_with_the_lead_time(pose: tuple[float, ...], lead: float) -> None:
    tracker = _tracker(nominal_speed=1.0, nominal_yaw_rate=0.5)
    stamps = np.array([100.0, 101.0])  # timed: the lead goes before the first stamp
    tracker.set_path(LINE, stamps)
    out = tracker.update(T0, np.array(pose))
    traj = tracker.trajectory
    assert traj is not None
    assert len(traj) == 3
    np.testing.assert_allclose(traj.knot_times, [0.0, lead, lead + 1.0], atol=1e-12)
    np.testing.assert_allclose(traj.start, pose, atol=1e-15)  # the reference starts at the vehicle
    dist = math.hypot(pose[0], pose[1])
    assert _texts(out.events)[0] == (f"vehicle {dist:.3f} m, {pose[2]:.3f} rad from the path's start: "
                                     "prepending the current pose")


def test_the_prepended_heading_is_the_short_way_round() -> None:
    # Vehicle at phi = pi - 0.1, path starting at -pi + 0.1: 0.2 rad apart, not 2 pi - 0.2.
    tracker = _tracker(nominal_yaw_rate=1.0)
    poses = np.array([(0.0, 0.0, -math.pi + 0.1), (1.0, 0.0, -math.pi + 0.1)])
    tracker.set_path(poses, np.array([0.0, 1.0]))
    tracker.update(T0, np.array((0.0, 0.0, math.pi - 0.1)))
    traj = tracker.trajectory
    assert traj is not None
    assert len(traj) == 3
    assert traj.start[2] == pytest.approx(-math.pi - 0.1)
    assert traj.knot_times[1] == pytest.approx(0.2)


def test_within_both_tolerances_nothing_is_prepended() -> None:
    tracker = _tracker()
    tracker.set_path(LINE, np.array([0.0, 1.0]))
    out = tracker.update(T0, np.array((0.04, -0.02, 0.09)))  # 0.045 m < 0.05 m, 0.09 rad < 0.1 rad
    assert tracker.trajectory is not None
    assert len(tracker.trajectory) == 2
    assert not any("prepending" in t for t in _texts(out.events))


# -- empty path, rejections --------------------------------------------------------------------------


def test_an_empty_path_holds_the_current_pose_idle() -> None:
    tracker = _tracker()
    _tracking(tracker)
    tracker.set_path(np.empty((0, 3)), np.empty(0))
    here = np.array((0.5, -0.25, 0.1))
    out = tracker.update(T0 + 300_000_000, here)
    assert out.statuses == ["idle"]
    assert not out.started
    assert _texts(out.events) == ["holding x 0.500 m, y -0.250 m"]
    assert tracker.trajectory is None
    assert tracker.holding is not None
    np.testing.assert_array_equal(out.reference.position, here)  # type: ignore[union-attr]
    np.testing.assert_array_equal(out.reference.velocity, np.zeros(3))  # type: ignore[union-attr]
    here[0] = 9.0  # the hold is a copy
    assert tracker.update(T0 + 400_000_000, here).reference.position[0] == 0.5  # type: ignore[union-attr]


def test_a_rejected_path_keeps_the_current_one() -> None:
    tracker = _tracker()
    _tracking(tracker)
    traj = tracker.trajectory
    out = tracker.reject("path frame 'map' is not the odometry frame 'odom'")
    assert out.statuses == ["rejected: path frame 'map' is not the odometry frame 'odom'"]
    out = tracker.update(T0 + 500_000_000, AT_START)
    assert tracker.trajectory is traj
    assert out.reference.position[0] == pytest.approx(0.5)
    assert out.statuses == []  # the rejection stays the status until something else happens
    # A path that cannot make a trajectory is rejected at the tick; the current one goes on.
    tracker.set_path(np.array([(0.0, 0.0, 0.0), (1.0, math.nan, 0.0)]), np.zeros(2))
    out = tracker.update(T0 + 600_000_000, AT_START)
    assert out.events == [Event(logging.ERROR, "path rejected: pose 1 is not finite: [1.0, nan, 0.0]")]
    assert out.statuses == ["rejected: pose 1 is not finite: [1.0, nan, 0.0]"]
    assert tracker.trajectory is traj
    assert out.reference.position[0] == pytest.approx(0.6)


# -- no valid state ------------------------------------------------------------------------------------


def test_no_state_while_tracking_aborts_and_the_returning_state_is_held() -> None:
    tracker = _tracker()
    _tracking(tracker)
    out = tracker.no_state("odometry or joint states 0.300 s old")
    assert out.reference is None
    assert out.statuses == ["stale_odometry"]
    assert out.events == [
        Event(logging.WARNING, "zero torque: odometry or joint states 0.300 s old", throttle=True),
        Event(logging.ERROR, "path aborted: no valid state while tracking; "
                             "the vehicle will stop where it is when the state comes back"),
    ]
    assert tracker.trajectory is None
    assert tracker.active
    out = tracker.no_state("odometry or joint states 0.305 s old")  # again: warned (throttled), no second abort
    assert _texts(out.events) == ["zero torque: odometry or joint states 0.305 s old"]
    assert out.statuses == []
    back = np.array((0.7, 0.1, 0.0))  # the vehicle coasted on
    out = tracker.update(T0 + 800_000_000, back)  # at rest: the stop is a hold where it is
    assert out.statuses == ["aborted: no valid state while tracking"]
    assert _texts(out.events) == ["path aborted: no valid state while tracking; stopping at x 0.700 m, "
                                  "y 0.100 m until a new path comes"]
    np.testing.assert_array_equal(out.reference.position, back)  # type: ignore[union-attr]


def test_after_stale_odometry_the_base_status_comes_back() -> None:
    tracker = _tracker()
    tracker.set_path(np.empty((0, 3)), np.empty(0))
    tracker.update(T0, AT_START)  # holding, idle
    tracker.reject("bad path")
    assert tracker.no_state("no odometry or joint states yet").statuses == ["stale_odometry"]
    assert tracker.holding is not None  # a hold is not aborted
    out = tracker.update(T0 + 5_000_000, AT_START)
    assert out.statuses == ["idle"]  # the base status, not the rejection before it
    # A completed path comes back as complete (also aborted by a lost state: its reference ended).
    tracker = _tracker()
    _tracking(tracker)
    tracker.update(T0 + 1_000_000_000, AT_END)
    assert tracker.status == "complete"
    tracker.set_path(LINE, UNTIMED)  # a new path pending: no abort, the status comes back first
    tracker.no_state("why")
    out = tracker.update(T0 + 1_100_000_000, AT_START)
    assert out.statuses == ["complete", "tracking"]
    assert out.started


def test_no_state_with_nothing_to_track_says_nothing_unless_a_path_is_being_built() -> None:
    tracker = _tracker()
    out = tracker.no_state("no odometry or joint states yet")
    assert out.events == []
    assert out.statuses == []
    assert tracker.status == "idle"
    out = tracker.no_state("no odometry or joint states yet", building=True)
    assert _texts(out.events) == ["zero torque: no odometry or joint states yet"]
    assert out.statuses == ["stale_odometry"]


def test_describe_path() -> None:
    poses = np.zeros((3, 3))
    assert _texts(describe_path(poses, np.array([0.0, 1.0, 2.0]), 1.0)) == ["path received: 3 poses"]
    assert _texts(describe_path(np.empty((0, 3)), np.empty(0), 1.0)) == ["empty path: stopping"]
    events = describe_path(poses, np.array([0.0, 2.0, 1.0]), 0.5)
    assert events[0] == Event(logging.WARNING, "path stamps are not strictly increasing (pose 2's stamp goes "
                                               "backwards): the stamps are ignored and the path is timed at "
                                               "nominal_speed 0.5 m/s")
    assert "(pose 1's stamp repeats)" in describe_path(poses, np.array([1.0, 1.0, 2.0]), 1.0)[0].text


# -- timer mode: the worker ----------------------------------------------------------------------------


def _line(n: int) -> PreparedPath:
    xs = np.arange(n) * 0.1  # [m]
    return PreparedPath(poses=np.column_stack((xs, np.zeros(n), np.zeros(n))), stamps=np.zeros(n))


def test_a_path_superseded_before_it_is_built_is_dropped() -> None:
    tracker = _tracker()
    logged: list[Event] = []
    builder = PathBuilder(tracker, AT_START.copy, logged.extend)
    built: list[tuple[str, int]] = []
    build = tracker.build

    def spy(poses: np.ndarray, stamps: np.ndarray, pose: np.ndarray, *rest: Any) -> Any:
        built.append((threading.current_thread().name, poses.shape[0]))
        return build(poses, stamps, pose, *rest)

    tracker.build = spy  # type: ignore[method-assign]
    try:
        gate = threading.Event()
        builder.executor.submit(gate.wait, 30.0)  # hold the worker until every path is queued
        for n in (5, 3, 7):
            builder.submit(lambda n=n: _line(n))
        assert builder.busy
        assert builder.take() is None
        gate.set()
        builder.future.result(timeout=30.0)  # type: ignore[union-attr]
        ready = builder.take()
        assert ready is not None
        assert ready.trajectory is not None
        assert len(ready.trajectory) == 7
        assert not builder.busy
        assert builder.take() is None
        assert builder.paths == 3  # decoded and counted, but only the last was built, on the worker
        assert len(built) == 1
        assert built[0][0].startswith("path_builder")
        assert built[0][1] == 7
        out = tracker.update(T0, AT_START, ready)
        assert out.started
        assert out.statuses == ["tracking"]
        assert len(tracker.trajectory) == 7
        assert len(built) == 1  # installed as built
    finally:
        builder.shutdown()


def test_the_worker_starts_a_path_from_the_vehicles_velocity() -> None:
    # Timer mode, as lock-step: a path taken at speed starts its reference at the vehicle's velocity
    # (here 0.8 m/s along +y, across a path along +x), not from rest.
    tracker = PathTracker(TrackerConfig())
    moving = np.array((0.0, 0.8, 0.0))  # [m/s, m/s, rad/s]
    builder = PathBuilder(tracker, AT_START.copy, lambda events: None, moving.copy)
    try:
        builder.submit(lambda: _line(11))
        builder.future.result(timeout=30.0)  # type: ignore[union-attr]
        ready = builder.take()
        assert ready is not None and ready.trajectory is not None
        np.testing.assert_allclose(ready.trajectory.sample(0.0).velocity, moving, atol=1e-12)
        still = PathBuilder(tracker, AT_START.copy, lambda events: None)  # no velocity known: from rest
        still.submit(lambda: _line(11))
        still.future.result(timeout=30.0)  # type: ignore[union-attr]
        np.testing.assert_allclose(still.take().trajectory.sample(0.0).velocity, 0.0, atol=1e-12)  # type: ignore[union-attr]
        still.shutdown()
    finally:
        builder.shutdown()


def test_the_worker_without_a_pose_leaves_the_build_to_the_tick_and_reports_its_failures() -> None:
    tracker = _tracker()
    logged: list[Event] = []
    builder = PathBuilder(tracker, lambda: None, logged.extend)
    try:
        builder.submit(lambda: _line(4))
        builder.future.result(timeout=30.0)  # type: ignore[union-attr]
        ready = builder.take()
        assert ready is not None
        assert ready.trajectory is None
        tracker.update(T0, AT_START, ready)
        assert tracker.trajectory is not None
        assert tracker.status == "tracking"

        def broken() -> PreparedPath:
            raise RuntimeError("boom")

        builder.submit(broken)
        assert isinstance(builder.future.exception(timeout=30.0), RuntimeError)  # type: ignore[union-attr]
        ready = builder.take()
        assert ready == PreparedPath(why="boom")
        assert logged[-1] == Event(logging.ERROR, "path rejected: RuntimeError: boom")
        assert tracker.update(T0 + 5_000_000, AT_START, ready).statuses == ["rejected: boom"]
        assert tracker.trajectory is not None  # the current path goes on
    finally:
        builder.shutdown()


# -- the measured state from /odom and /joint_states ------------------------------------------------


N = 4


def _odom(stamp_ns: int = T0, **odom: float) -> OdometrySample:
    """A real nav_msgs/Odometry, serialized by rclpy and decoded as the controller does."""
    o = {"x": 1.0, "y": 2.0, "qz": math.sin(0.25), "qw": math.cos(0.25), "vx": 0.5, "vy": 0.0, "wz": 0.1, **odom}
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.pose.pose.position.x, msg.pose.pose.position.y = o["x"], o["y"]
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = o["qz"], o["qw"]
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z = o["vx"], o["vy"], o["wz"]
    return decode_odometry(serialize_message(msg))


def _joints_msg(stamp_ns: int = T0) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = joint_names(N)[::-1]  # any order: matched by name
    msg.position = [0.1 * i for i in range(3 * N)]
    msg.velocity = [1.0 * i for i in range(3 * N)]
    return msg


def _joints(msg: JointState) -> JointSample:
    return decode_joint_state(serialize_message(msg))


def test_read_state_converts_and_matches_joints_by_name() -> None:
    odom, msg = _odom(), _joints_msg()
    joints = _joints(msg)
    jm = JointMap(N)
    assert jm.match_sample(joints) is None
    assert jm.ok
    assert jm.key == joints.names_key
    state = read_state(odom, joints, jm, T0, 0.25)
    assert isinstance(state, MeasuredState)
    np.testing.assert_allclose(state.pose, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(state.velocity, [0.5 * math.cos(0.5), 0.5 * math.sin(0.5), 0.1])  # base_link -> odom
    swivel0 = list(msg.name).index("caster0_swivel_joint")
    assert state.alpha[0] == pytest.approx(0.1 * swivel0 + 0.5)  # absolute heading: swivel + phi
    assert state.wheel_speeds[1] == list(msg.name).index("caster0_left_wheel_joint")
    np.testing.assert_allclose(odom_pose(odom), [1.0, 2.0, 0.5])  # type: ignore[arg-type]


def test_read_state_says_why_there_is_none() -> None:
    odom, msg = _odom(), _joints_msg()
    joints = _joints(msg)
    jm = JointMap(N)
    assert read_state(None, joints, jm, T0, 0.25) == NoState("no odometry or joint states yet")
    fewer = _joints_msg()
    fewer.name = msg.name[1:]
    assert jm.match_sample(_joints(fewer)) == (f"joint_states lacks joint(s) {msg.name[0]}: "
                                               "no control until they come")
    assert read_state(odom, joints, jm, T0, 0.25) == NoState("joint_states lacks joints of this vehicle")
    assert jm.match_sample(joints) is None  # the names changed back: matched again
    old = read_state(odom, joints, jm, T0 + 300_000_000, 0.25)
    assert isinstance(old, NoState)
    assert old.why.startswith("odometry or joint states 0.300 s old (> odom_timeout 0.25 s)")
    assert isinstance(read_state(odom, joints, jm, T0 + 300_000_000, None), MeasuredState)  # lock-step: no age check
    odom = _odom(qz=0.0, qw=0.0)
    assert read_state(odom, joints, jm, T0, 0.25).why.startswith("odometry orientation: ")  # type: ignore[union-attr]
    assert odom_pose(odom) is None
    odom = _odom(vy=math.nan)
    assert read_state(odom, joints, jm, T0, 0.25).why.startswith("/odom twist (linear.x 0.5, linear.y nan")  # type: ignore[union-attr]
    odom = _odom(x=math.inf)
    assert read_state(odom, joints, jm, T0, 0.25).why.startswith("/odom pose.position (x inf, y 2.0)")  # type: ignore[union-attr]
    odom = _odom()
    velocity = list(msg.velocity)
    velocity[list(msg.name).index("caster2_right_wheel_joint")] = math.inf
    msg.velocity = velocity
    assert read_state(odom, _joints(msg), jm, T0, 0.25) == NoState(
        "/joint_states velocity of caster2_right_wheel_joint is not finite (inf)")
    msg.velocity = velocity[:-1]
    short = read_state(odom, _joints(msg), jm, T0, 0.25)
    assert short == NoState("joint_states without positions or velocities for every joint", malformed=True)


# -- prefetched reference (lock-step: sampled when /joint_states comes, before /odom) ----------------


def test_a_prefetched_reference_is_the_one_update_samples() -> None:
    plain, early = _tracker(), _tracker()
    _tracking(plain)
    _tracking(early)
    for k in range(1, 12):
        now = T0 + k * 5_000_000
        early.prefetch(now)
        a, b = plain.update(now, AT_START), early.update(now, AT_START)
        for field in ("position", "velocity", "acceleration"):
            assert np.array_equal(getattr(a.reference, field), getattr(b.reference, field))
    early.prefetch(T0 + 100 * 5_000_000)  # another time than the tick's: sampled anew
    a, b = plain.update(T0 + 60_000_000, AT_START), early.update(T0 + 60_000_000, AT_START)
    np.testing.assert_array_equal(a.reference.position, b.reference.position)  # type: ignore[union-attr]
    assert 0.0 < b.reference.position[0] < 0.1  # type: ignore[union-attr]  # 60 ms into the 1 s line


def test_a_prefetched_reference_of_the_old_path_is_not_used_for_a_new_one() -> None:
    tracker = _tracker()
    _tracking(tracker)
    tracker.prefetch(T0 + 500_000_000)  # halfway along LINE
    tracker.set_path(np.array([(0.0, 0.0, 0.0), (0.0, -2.0, 0.0)]), UNTIMED)  # a new path from the same start
    out = tracker.update(T0 + 500_000_000, AT_START)
    assert out.started
    np.testing.assert_allclose(out.reference.position, [0.0, 0.0, 0.0], atol=1e-12)  # type: ignore[union-attr]


def test_compiled_read_state_is_the_python_one_bit_for_bit() -> None:
    from asoc_ugv_control.state_input import _read_state
    from asoc_ugv_sim.cdr_templates import joint_state_template, odometry_template

    rng = np.random.default_rng(3)
    jm = JointMap(N)
    odom_t, joints_t = odometry_template(), joint_state_template(N)
    for _ in range(500):
        v, q = rng.normal(scale=10.0, size=5), rng.normal(size=2)
        odom = decode_odometry(odom_t.fill(T0, [v[0], v[1], q[0], q[1], v[2], v[3], v[4]]))
        joints = decode_joint_state(joints_t.fill(T0, rng.normal(scale=30.0, size=9 * N)))
        assert jm.match_sample(joints) is None
        timeout = 0.25 if rng.random() < 0.5 else None  # timer mode (fresh state) or lock-step
        fast, slow = read_state(odom, joints, jm, T0, timeout), _read_state(odom, joints, jm, T0, timeout)
        assert isinstance(fast, MeasuredState)
        for field in ("pose", "velocity", "alpha", "wheel_speeds"):
            assert np.array_equal(getattr(fast, field), getattr(slow, field))

"""Trajectory timing, corners, yaw unwrapping, degenerate input, cost; and the named shapes.

Every expected number below is derived by hand in the comment beside it.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from asoc_ugv_control.shapes import SHAPES, ShapeError, make_path
from asoc_ugv_control.trajectory import Reference, Trajectory, TrajectoryError

L_PATH = [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (3.0, 3.0, 0.0)]  # a right-angle corner, 3 m legs


def _dense(traj: Trajectory, margin: float = 0.5, n: int = 40001) -> np.ndarray:
    return np.linspace(-margin, traj.duration + margin, n)


# -- timing ------------------------------------------------------------------------------------


def test_strictly_increasing_stamps_are_the_timing() -> None:
    # Stamps 10, 11, 13 s -> knots at 0, 1, 3 s; leg 1 is 3 m in 1 s (3 m/s along X), leg 2 is
    # 3 m in 2 s (1.5 m/s along Y), whatever nominal_speed says.
    traj = Trajectory.from_poses(L_PATH, [10.0, 11.0, 13.0], nominal_speed=0.1, corner="impulse")
    assert traj.timed_by_stamps
    assert traj.duration == pytest.approx(3.0)
    np.testing.assert_allclose(traj.knot_times, [0.0, 1.0, 3.0])
    ref = traj.sample(0.5)
    np.testing.assert_allclose(ref.position, [1.5, 0.0, 0.0])
    np.testing.assert_allclose(ref.velocity, [3.0, 0.0, 0.0])
    ref = traj.sample(2.0)  # halfway along leg 2
    np.testing.assert_allclose(ref.position, [3.0, 1.5, 0.0])
    np.testing.assert_allclose(ref.velocity, [0.0, 1.5, 0.0])


@pytest.mark.parametrize(
    "stamps",
    [None, [0.0, 0.0, 0.0], [5.0, 5.0, 6.0], [2.0, 1.0, 3.0]],
    ids=["none", "all_zero", "repeated", "decreasing"],
)
def test_untimed_or_bad_stamps_use_nominal_speed(stamps: list[float] | None) -> None:
    # Not strictly increasing -> 6 m at 2 m/s: legs of 1.5 s each, duration 3 s (impulse: no ramps).
    traj = Trajectory.from_poses(L_PATH, stamps, nominal_speed=2.0, corner="impulse")
    assert not traj.timed_by_stamps
    np.testing.assert_allclose(traj.knot_times, [0.0, 1.5, 3.0])
    np.testing.assert_allclose(traj.sample(0.75).velocity, [2.0, 0.0, 0.0])


def test_pure_turn_timed_by_yaw_rate_and_turning_segment_by_the_slower_limit() -> None:
    # A turn on the spot by pi/2 at 0.5 rad/s takes pi s; then 1 m while turning by 2 rad:
    # max(1 m / 1 m/s, 2 rad / 0.5 rad/s) = 4 s.
    poses = [(0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (1.0, 0.0, math.pi / 2 + 2.0)]
    traj = Trajectory.from_poses(poses, nominal_speed=1.0, nominal_yaw_rate=0.5, corner="impulse")
    np.testing.assert_allclose(traj.knot_times, [0.0, math.pi, math.pi + 4.0])
    np.testing.assert_allclose(traj.sample(1.0).velocity, [0.0, 0.0, 0.5])
    np.testing.assert_allclose(traj.sample(math.pi + 1.0).velocity, [0.25, 0.0, 0.5])


def test_yaw_is_unwrapped_across_pi() -> None:
    # Yaw 3.0 -> -3.0 rad is a turn of 2 pi - 6 = +0.283 rad the short way, not -6 rad.
    # At 1 rad/s (no translation) it takes 0.283 s; the reference yaw rises monotonically
    # from 3.0 to 2 pi - 3.0 = 3.283 and never jumps.
    traj = Trajectory.from_poses([(0, 0, 3.0), (0, 0, -3.0), (0, 0, -2.9)], corner="blend", nominal_yaw_rate=1.0)
    np.testing.assert_allclose(traj.knots[:, 2], [3.0, 2 * math.pi - 3.0, 2 * math.pi - 2.9])
    pos, _, _ = traj.sample_many(_dense(traj))
    assert np.all(np.diff(pos[:, 2]) >= -1e-12)
    assert np.max(np.abs(np.diff(pos[:, 2]))) < 1e-3
    assert pos[-1, 2] == pytest.approx(2 * math.pi - 2.9)


def test_before_start_and_after_end_at_rest() -> None:
    for corner in ("impulse", "blend"):
        traj = Trajectory.from_poses(L_PATH, corner=corner)
        before = traj.sample(-1.0)
        after = traj.sample(traj.duration + 1.0)
        np.testing.assert_allclose(before.position, L_PATH[0])
        np.testing.assert_allclose(after.position, L_PATH[-1])
        for ref in (before, after):
            np.testing.assert_array_equal(ref.velocity, 0.0)
            np.testing.assert_array_equal(ref.acceleration, 0.0)


# -- corners -----------------------------------------------------------------------------------


def test_impulse_corner_is_an_exact_velocity_jump_with_zero_feedforward() -> None:
    # 1 m/s: corner at t = 3 s. Right-continuous: at t = 3 the outgoing velocity (0, 1).
    traj = Trajectory.from_poses(L_PATH, nominal_speed=1.0, corner="impulse")
    np.testing.assert_allclose(traj.sample(3.0 - 1e-9).velocity, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(traj.sample(3.0).velocity, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(traj.sample(3.0).position, [3.0, 0.0, 0.0])
    np.testing.assert_allclose(traj.sample(0.0).velocity, [1.0, 0.0, 0.0])  # leaves already moving
    _, _, acc = traj.sample_many(_dense(traj))
    np.testing.assert_array_equal(acc, 0.0)
    np.testing.assert_array_equal(traj.sample(3.0, hold=0.005).acceleration, 0.0)  # hold keeps it zero
    np.testing.assert_allclose(traj.corner_times(), [3.0])


def test_blended_corner_continuous_velocity_bounded_acceleration_and_known_cut() -> None:
    # 1 m/s, max_accel 1 m/s^2. Corner: dV = (-1, 1), |dV| = sqrt 2 -> ramp T = sqrt 2 s,
    # acceleration dV / T = (-1, 1) / sqrt 2 (magnitude 1). At the corner's time the
    # reference is at P_k + dV T / 8 = (3, 0) + (-1, 1) sqrt 2 / 8, i.e. |dV| T / 8 = 0.25 m
    # inside the corner. Start/stop ramps: T_r = 1 m/s / 1 m/s^2 = 1 s, so the path time
    # s maps to t = s + 0.5 in the cruise: the corner (s = 3) is at t = 3.5 s and the
    # duration is 6 s of path + 1 s = 7 s.
    traj = Trajectory.from_poses(L_PATH, nominal_speed=1.0, corner="blend", max_accel=1.0)
    assert traj.duration == pytest.approx(7.0)
    assert traj.time_offset == pytest.approx(0.5)
    np.testing.assert_allclose(traj.corner_times(), [3.5])
    assert traj.cruise_window == pytest.approx((1.0, 6.0))
    mid = traj.sample(3.5)
    np.testing.assert_allclose(mid.position[:2], np.array([3.0, 0.0]) + np.array([-1.0, 1.0]) * math.sqrt(2) / 8)
    np.testing.assert_allclose(mid.velocity[:2], [0.5, 0.5])  # halfway through the ramp
    np.testing.assert_allclose(mid.acceleration[:2], np.array([-1.0, 1.0]) / math.sqrt(2))
    t = _dense(traj, n=80001)  # 0.1 ms apart
    dt = t[1] - t[0]
    pos, vel, acc = traj.sample_many(t)
    # continuous velocity: between samples it changes by at most |a| dt = 1 m/s^2 * 0.1 ms
    assert np.max(np.hypot(*np.diff(vel[:, :2], axis=0).T)) <= 1.0 * dt * (1 + 1e-9)
    assert np.max(np.hypot(acc[:, 0], acc[:, 1])) <= 1.0 + 1e-12
    assert traj.peak_acceleration == pytest.approx(1.0)
    # the three outputs are consistent: the trapezoid rule is exact for the piecewise-quadratic
    # position except on intervals where the acceleration steps (error <= |a| dt / 8 there)
    np.testing.assert_allclose(np.diff(pos, axis=0) / dt, 0.5 * (vel[1:] + vel[:-1]), atol=dt / 8 + 1e-12)
    jerk_free = np.all(np.isclose(acc[1:], acc[:-1]), axis=1)  # skip samples where the acceleration steps
    np.testing.assert_allclose((np.diff(vel, axis=0) / dt)[jerk_free], acc[1:][jerk_free], atol=1e-6)
    # starts and ends at rest at the first and last pose
    np.testing.assert_array_equal(traj.sample(0.0).velocity, 0.0)
    np.testing.assert_allclose(traj.sample(traj.duration).position, L_PATH[-1])


def test_blend_ramps_shortened_when_segments_are_short() -> None:
    # Legs of 0.5 m at 1 m/s last 0.5 s; the corner needs sqrt 2 s but a ramp may take only
    # half of each neighbouring leg -> T = 0.5 s, acceleration |dV| / T = 2 sqrt 2 m/s^2.
    poses = [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.5, 0.5, 0.0)]
    traj = Trajectory.from_poses(poses, nominal_speed=1.0, corner="blend", max_accel=1.0)
    assert traj.peak_acceleration == pytest.approx(2 * math.sqrt(2))
    _, vel, _ = traj.sample_many(_dense(traj))
    assert np.max(np.abs(np.diff(vel, axis=0))) < 1e-3  # still continuous


def test_hold_averaged_acceleration() -> None:
    # sample(t, hold=T).acceleration = (v(t + T) - v(t)) / T; across the start of the corner
    # ramp (t = 3.5 - sqrt2/2 = 2.793 s) it is the ramp acceleration times the covered fraction.
    traj = Trajectory.from_poses(L_PATH, nominal_speed=1.0, corner="blend", max_accel=1.0)
    t_ramp = 3.5 - math.sqrt(2) / 2
    hold = 0.005
    t = t_ramp - 0.4 * hold  # 60 % of the hold is inside the ramp
    got = traj.sample(t, hold=hold).acceleration
    np.testing.assert_allclose(got[:2], 0.6 * np.array([-1.0, 1.0]) / math.sqrt(2), atol=1e-9)
    np.testing.assert_array_equal(traj.sample(t).acceleration, 0.0)  # the instantaneous one is still zero


def test_sample_many_matches_sample() -> None:
    rng = np.random.default_rng(1)
    path = make_path("figure_eight", size=2.0, points=41)
    for corner in ("impulse", "blend"):
        traj = Trajectory.from_poses(path, nominal_speed=1.3, corner=corner, max_accel=0.7)
        t = np.concatenate((rng.uniform(-1.0, traj.duration + 1.0, 500), traj.knot_times, [0.0, traj.duration]))
        pos, vel, acc = traj.sample_many(t)
        for k, tk in enumerate(t):
            ref = traj.sample(tk)
            np.testing.assert_allclose(ref.position, pos[k], atol=1e-12)
            np.testing.assert_allclose(ref.velocity, vel[k], atol=1e-12)
            np.testing.assert_allclose(ref.acceleration, acc[k], atol=1e-12)


# -- degenerate input --------------------------------------------------------------------------


def test_no_poses_is_an_error() -> None:
    with pytest.raises(TrajectoryError, match="no poses"):
        Trajectory.from_poses(np.zeros((0, 3)))
    with pytest.raises(TrajectoryError, match="no poses"):
        Trajectory.from_poses([])


def test_wrong_shape_is_an_error() -> None:
    with pytest.raises(TrajectoryError, match=r"shape \(N, 3\)"):
        Trajectory.from_poses([(0.0, 0.0), (1.0, 0.0)])
    with pytest.raises(TrajectoryError, match="one entry per pose"):
        Trajectory.from_poses(L_PATH, [0.0, 1.0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_pose_or_stamp_names_the_index(bad: float) -> None:
    poses = np.array(make_path("square", size=1.0))
    poses[3, 1] = bad
    with pytest.raises(TrajectoryError, match="pose 3 "):
        Trajectory.from_poses(poses)
    stamps = np.arange(5.0)
    stamps[2] = bad
    with pytest.raises(TrajectoryError, match="pose 2 "):
        Trajectory.from_poses(make_path("square"), stamps)


def test_one_pose_holds_it() -> None:
    for corner in ("impulse", "blend"):
        traj = Trajectory.from_poses([(1.0, 2.0, 7.0)], corner=corner)
        assert traj.duration == 0.0
        for t in (-1.0, 0.0, 5.0):
            ref = traj.sample(t)
            np.testing.assert_allclose(ref.position, [1.0, 2.0, 7.0])
            np.testing.assert_array_equal(ref.velocity, 0.0)
            np.testing.assert_array_equal(ref.acceleration, 0.0)
    # poses that all repeat the first are one pose too
    assert len(Trajectory.from_poses([(1.0, 2.0, 0.5)] * 4)) == 1


def test_repeated_consecutive_poses_dropped_untimed_kept_as_dwell_when_stamped() -> None:
    poses = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0)]
    untimed = Trajectory.from_poses(poses, corner="impulse")
    assert len(untimed) == 3
    np.testing.assert_allclose(untimed.knot_times, [0.0, 1.0, 2.0])
    # stamped: the repeats are a 2 s wait at (1, 0)
    stamped = Trajectory.from_poses(poses, [0.0, 1.0, 2.0, 3.0, 4.0], corner="impulse")
    assert len(stamped) == 5
    np.testing.assert_allclose(stamped.sample(2.0).position, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(stamped.sample(2.0).velocity, 0.0)


def test_bad_parameters_are_errors() -> None:
    with pytest.raises(TrajectoryError, match="corner"):
        Trajectory.from_poses(L_PATH, corner="smooth")  # type: ignore[arg-type]
    for name in ("nominal_speed", "nominal_yaw_rate", "max_accel", "max_yaw_accel"):
        for value in (0.0, -1.0, math.nan):
            with pytest.raises(TrajectoryError, match=name):
                Trajectory.from_poses(L_PATH, **{name: value})


# -- cost --------------------------------------------------------------------------------------


def test_large_path_builds_fast_and_samples_correctly() -> None:
    # 100 000 poses on ten turns of a unit circle, yaw turning with the path. Building is
    # vectorised (measured ~40-80 ms on the 2-core machine), sampling is one searchsorted
    # (~10-20 us). The bounds here are 10x generous because the machine is shared; what
    # they catch is an O(N^2) build or an O(N) sample.
    n = 100_000
    th = np.linspace(0.0, 20.0 * math.pi, n)
    poses = np.column_stack((np.cos(th), np.sin(th), th))
    start = time.perf_counter()
    traj = Trajectory.from_poses(poses, nominal_speed=1.0, nominal_yaw_rate=1.0)
    build = time.perf_counter() - start
    assert build < 1.0, f"building 100 000 poses took {build:.3f} s"
    rng = np.random.default_rng(0)
    ts = rng.uniform(0.0, traj.duration, 2000)
    start = time.perf_counter()
    refs = [traj.sample(t) for t in ts]
    per_sample = (time.perf_counter() - start) / ts.size
    assert per_sample < 500e-6, f"sample took {per_sample * 1e6:.0f} us"
    # On the cruise (yaw rate 1 rad/s = speed 1 m/s on the unit circle) the reference is on the
    # circle: blends cut each 0.000 63 rad chord by a negligible amount.
    lo, hi = traj.cruise_window
    for t, ref in zip(ts, refs, strict=True):
        assert isinstance(ref, Reference)
        assert math.hypot(ref.position[0], ref.position[1]) == pytest.approx(1.0, abs=1e-6)
        if lo < t < hi:
            assert np.linalg.norm(ref.velocity[:2]) == pytest.approx(1.0, abs=1e-6)


# -- shapes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", SHAPES)
def test_shapes_start_at_origin_with_the_heading(shape: str) -> None:
    path = make_path(shape, size=2.0, heading=0.3)
    assert path.ndim == 2
    assert path.shape[1] == 3
    assert path.shape[0] >= 2
    np.testing.assert_allclose(path[0, :2], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(path[:, 2], 0.3)
    Trajectory.from_poses(path)  # and it makes a trajectory


def test_step_shape_is_a_staircase_of_right_angle_corners() -> None:
    path = make_path("step", size=6.0, steps=2)
    np.testing.assert_allclose(path[:, :2], [(0, 0), (6, 0), (6, 6), (12, 6), (12, 12)])
    traj = Trajectory.from_poses(path, nominal_speed=3.0, corner="impulse")
    np.testing.assert_allclose(traj.corner_times(), [2.0, 4.0, 6.0])  # 6 m legs at 3 m/s


def test_trajectory1_corners() -> None:
    # The documented reconstruction: five corners of 45, 45, 56.3, 67.4, 56.3 degrees, 10.02 m.
    path = make_path("trajectory1")
    d = np.diff(path[:, :2], axis=0)
    assert np.sum(np.hypot(d[:, 0], d[:, 1])) == pytest.approx(2 + math.sqrt(2) + 1 + 2 * math.hypot(1.5, 1) + 2)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    np.testing.assert_allclose(np.degrees(np.diff(heading)), [45, 45, 56.31, 67.38, 56.31], atol=0.01)


def test_bad_shape_arguments() -> None:
    with pytest.raises(ShapeError, match="unknown shape"):
        make_path("triangle")
    with pytest.raises(ShapeError, match="size"):
        make_path("square", size=0.0)
    with pytest.raises(ShapeError, match="steps"):
        make_path("step", steps=0)


def _spline_in_numpy(body: object, s: float) -> tuple[np.ndarray, ...]:
    """SplineBody.scalar as it was written in numpy (the reference of its compiled sample)."""
    x, c3 = body._x, body._c  # type: ignore[attr-defined]
    i = min(int(np.searchsorted(x, s, side="right")) - 1, x.shape[0] - 2)
    c = c3[:, i, :]
    d = s - x[i]
    return (((c[0] * d + c[1]) * d + c[2]) * d + c[3], (3.0 * c[0] * d + 2.0 * c[1]) * d + c[2],
            6.0 * c[0] * d + 2.0 * c[1])


def _polyline_in_numpy(body: object, s: float) -> tuple[np.ndarray, ...]:
    """Polyline.scalar as it was written in numpy (the reference of its compiled sample)."""
    b: object = body
    sk = b._s  # type: ignore[attr-defined]
    i = int(np.searchsorted(sk, s, side="right")) - 1
    if i < 0:
        return b._p[0].copy(), np.zeros(3), np.zeros(3)  # type: ignore[attr-defined]
    pos = b._p[i] + b.v_out[i] * (s - sk[i])  # type: ignore[attr-defined]
    vel, acc = b.v_out[i].copy(), np.zeros(3)  # type: ignore[attr-defined]
    h, since = b._h[i], s - sk[i]  # type: ignore[attr-defined]
    if since < h:
        gap = since - h
        pos += b._dv[i] * (gap * gap / (4.0 * h))  # type: ignore[attr-defined]
        vel += b._dv[i] * (gap / (2.0 * h))  # type: ignore[attr-defined]
        acc[:] = b._acc[i]  # type: ignore[attr-defined]
    elif i + 1 < sk.shape[0]:
        h, until = b._h[i + 1], sk[i + 1] - s  # type: ignore[attr-defined]
        if until <= h:
            gap = h - until
            pos += b._dv[i + 1] * (gap * gap / (4.0 * h))  # type: ignore[attr-defined]
            vel += b._dv[i + 1] * (gap / (2.0 * h))  # type: ignore[attr-defined]
            acc[:] = b._acc[i + 1]  # type: ignore[attr-defined]
    return pos, vel, acc


@pytest.mark.parametrize(("shape", "timed"), [("circle", True), ("figure_eight", True), ("circle", False),
                                              ("step", False)])
def test_compiled_point_samples_are_the_numpy_ones_bit_for_bit(shape: str, timed: bool) -> None:
    # The lock-step controller samples its reference every period: the bodies' scalar() is
    # compiled, with the operations of the numpy it replaced, coordinate by coordinate
    # (timed curves: a spline; untimed paths: segments with blends)
    from asoc_ugv_control.path_pieces import Polyline
    from asoc_ugv_control.spline_path import SplineBody

    poses = make_path(shape, size=5.0)
    stamps = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T)))) if timed else None
    traj = Trajectory.from_poses(poses, stamps, nominal_speed=1.0)
    body = traj._body  # type: ignore[attr-defined]
    reference = _spline_in_numpy if isinstance(body, SplineBody) else _polyline_in_numpy
    assert isinstance(body, SplineBody if timed else Polyline)
    rng = np.random.default_rng(3)
    knots = np.asarray(body.knot_times)
    points = np.concatenate([rng.uniform(-0.5, body.length + 0.5, 400), knots, np.nextafter(knots, -np.inf),
                             np.nextafter(knots, np.inf), [0.0, body.length]])
    for s in points:
        if isinstance(body, SplineBody) and not 0.0 <= s <= body.length:
            continue  # (out of range: the first or last pose at rest, in Python as before)
        for got, want in zip(body.scalar(float(s)), reference(body, float(s)), strict=True):
            assert got.view(np.int64).tolist() == np.asarray(want).view(np.int64).tolist(), (shape, s)

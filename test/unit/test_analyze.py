"""The bag analysis on synthetic bags with known answers, and its errors on bad bags.

The synthetic run (written with our BagWriter, no ROS) is the paper's step path at
1 m/s: +X for 2 s, a 90 degree corner at t_c = 2 s, +Y for 2 s; odometry, reference,
joint states and tracking error at 100 Hz, torque commands at ~200 Hz. What it is
built with, and so what the analysis must find:

* the vehicle is offset from the reference by a constant vector of length e = 50 mm
  -> RMS and max position error = e;
* its heading is 0.1 rad, the reference's 0 -> RMS heading error 0.1 rad;
* its speed follows the path direction with a triangular dip at the corner,
  s(t) = 1 - 0.6 max(0, 1 - |t - t_c| / 0.3) -> minimum 0.4 m/s = 40 % of 1 m/s;
  below 95 % (0.95 m/s) while 0.6 (1 - |d|/0.3) > 0.05, i.e. |d| < 0.275 s -> the speed
  is regained 0.55 s after it dropped;
* caster k turns its absolute heading by pi/2 linearly over D_k = 0.3 + 0.1 k s around
  the corner -> 5 %..95 % of the turn takes 0.9 D_k = 0.27, 0.36, 0.45, 0.54 s. The
  joint states carry swivel = wrap(alpha - phi), so caster 2 (pi - 0.05 -> 3pi/2 - 0.05)
  crosses the +-pi wrap: the analysis must unwrap and add phi back;
* wheel j's torque is A_j sin(2 pi t + j), A_j = 0.5 + 0.1 j, clipped at the limit
  0.9 N m given in the bag's metadata -> peak 0.9 N m, and the saturation count is the
  number of samples with |A_j sin| >= 0.9, counted from the constructed arrays;
* the status "tracking" is received 1.5 s late (a late recorder gets the latched message)
  but was sent before the first odometry -> the window still starts at t = 0: 4 s long;
* torque commands arrive (inside the window: from 3 ms, after the first odometry is
  received at 2 ms) with periods alternating 4.5 ms and 5.5 ms -> control rate
  1 / 5 ms = 200 Hz, jitter (std of the period) 0.5 ms, max period 5.5 ms; they were
  sent on an exact 5 ms grid -> send jitter 0;
* odometry stamps are exactly 10 ms apart -> 100 Hz, jitter 0.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from bag_messages import odometry_cdr
from synthetic_bags import (
    DT,
    LATENCY_NS,
    LIMIT,
    LOG0_NS,
    STAMP0_NS,
    SWING_DURATIONS,
    synthetic_run,
    write_synthetic_bag,
)

from asoc_ugv_control.analyze import analyze_bag, main
from asoc_ugv_sim.bag import BagWriter, make_qos


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    run = synthetic_run()
    path = tmp_path_factory.mktemp("analyze") / "run_id"
    write_synthetic_bag(path, run, custom={"label": "inverse_dynamics"})
    return path, run


def test_known_answers(synthetic: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, run = synthetic
    m = analyze_bag(path, desired_speed=1.0).metrics
    assert m["duration_s"] == pytest.approx(4.0, abs=1e-9)
    assert m["rms_position_error_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["max_position_error_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["rms_heading_error_rad"] == pytest.approx(0.1, abs=1e-9)
    assert m["controller_rms_position_error_m"] == pytest.approx(0.05, abs=1e-9)
    # RMS absolute speed: sqrt(mean s_k^2) of the constructed samples (the body-frame twist
    # in the bag must be rotated back by yaw to give these).
    assert m["rms_speed_mps"] == pytest.approx(float(np.sqrt(np.mean(run["speed"] ** 2))), abs=1e-9)
    assert m["n_corners"] == 1
    assert m["min_corner_speed_pct"] == pytest.approx(40.0, abs=1e-6)
    assert m["time_to_regain_speed_s"] == pytest.approx(0.55, abs=1e-6)
    for k, d in enumerate(SWING_DURATIONS):
        assert m[f"caster{k}_swing_time_s"] == pytest.approx(0.9 * d, abs=1e-6), k
    assert m["max_caster_swing_time_s"] == pytest.approx(0.9 * 0.6, abs=1e-6)
    assert m["max_abs_torque_nm"] == pytest.approx(LIMIT, abs=1e-12)
    assert m["wheel0_max_abs_torque_nm"] == pytest.approx(float(np.max(np.abs(run["tau"][:, 0]))), abs=1e-12)
    assert m["saturation_count"] == np.count_nonzero(np.abs(run["tau_raw"]) >= LIMIT)
    assert m["saturation_count"] > 0
    assert m["control_rate_hz"] == pytest.approx(200.0, rel=1e-6)
    assert m["control_jitter_ms"] == pytest.approx(0.5, abs=1e-6)
    assert m["control_max_period_ms"] == pytest.approx(5.5, abs=1e-6)
    assert m["control_send_jitter_ms"] == pytest.approx(0.0, abs=1e-6)  # sent on an exact grid
    assert m["odom_rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert m["odom_jitter_ms"] == pytest.approx(0.0, abs=1e-6)
    # Receive times alternate +0 / +0.3 ms on top of the 10 ms stamps: periods 10.3 and 9.7 ms.
    assert m["odom_receive_jitter_ms"] == pytest.approx(0.3, abs=1e-3)


def test_rms_speed_is_over_the_cruise(tmp_path: Path) -> None:
    # With a 0.5 s start ramp the reference reaches its peak (1 m/s) at t = 0.5 s: the RMS
    # speed is that of the samples from 0.5 s on; the ramp would pull it down.
    run = synthetic_run(ramp=0.5)
    write_synthetic_bag(tmp_path / "ramp", run)
    m = analyze_bag(tmp_path / "ramp", desired_speed=1.0).metrics
    cruise = run["t"] >= 0.5 - 1e-9
    assert m["cruise_start_s"] == pytest.approx(0.5, abs=1e-9)
    assert m["cruise_end_s"] == pytest.approx(4.0, abs=1e-9)
    assert m["rms_speed_mps"] == pytest.approx(float(np.sqrt(np.mean(run["speed"][cruise] ** 2))), abs=1e-9)
    assert m["rms_speed_mps"] > float(np.sqrt(np.mean(run["speed"] ** 2))) + 0.01
    assert m["min_corner_speed_pct"] == pytest.approx(40.0, abs=1e-6)  # the corner is unchanged


def test_desired_speed_defaults_to_reference_peak(synthetic: tuple[Path, dict[str, np.ndarray]]) -> None:
    # Without --desired-speed and without metadata, the peak reference speed (1 m/s here) is used.
    path, _ = synthetic
    result = analyze_bag(path)
    assert result.metrics["desired_speed_mps"] == pytest.approx(1.0)
    assert result.metrics["min_corner_speed_pct"] == pytest.approx(40.0, abs=1e-6)
    assert any("peak reference speed" in n for n in result.notes)
    assert result.label == "inverse_dynamics"  # from the bag's metadata


def test_cli_two_bags_table_json_plots(
    tmp_path: Path, synthetic: tuple[Path, dict[str, np.ndarray]], capsys: pytest.CaptureFixture[str]
) -> None:
    path_a, _ = synthetic
    path_b = tmp_path / "run_kin"
    write_synthetic_bag(path_b, synthetic_run(e=0.02, dip=0.3))  # 20 mm error, dip to 70 %
    out = tmp_path / "analysis"
    code = main(
        [
            str(path_a),
            str(path_b),
            "--labels",
            "inverse_dynamics",
            "kinematic",
            "--out",
            str(out),
            "--desired-speed",
            "1.0",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0
    header = text.splitlines()[0]
    assert "inverse_dynamics" in header and "kinematic" in header
    row = next(line for line in text.splitlines() if line.startswith("RMS position error [mm]"))
    assert row.split()[-2:] == ["50", "20"]
    data = json.loads((out / "metrics.json").read_text())
    by_label = {b["label"]: b["metrics"] for b in data["bags"]}
    assert by_label["kinematic"]["rms_position_error_m"] == pytest.approx(0.02, abs=1e-9)
    assert by_label["kinematic"]["min_corner_speed_pct"] == pytest.approx(70.0, abs=1e-6)
    assert by_label["inverse_dynamics"]["min_corner_speed_pct"] == pytest.approx(40.0, abs=1e-6)
    for name in ("xy", "error", "speed", "heading", "casters", "torques"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert png.stat().st_size > 5000, name  # a drawn figure, not an empty canvas


def test_help_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "usage: analyze" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("missing", "no such bag"),
        ("empty_file", "empty (0 bytes)"),
        ("no_messages", "holds no messages"),
        ("truncated", "truncated MCAP file"),
        ("not_mcap", "not an MCAP file"),
        ("no_reference", "/controller/reference"),
    ],
)
def test_bad_bags_exit_nonzero_naming_the_problem(
    case: str,
    expected: str,
    tmp_path: Path,
    synthetic: tuple[Path, dict[str, np.ndarray]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    good, run = synthetic
    bag = tmp_path / case
    if case == "empty_file":
        shutil.copytree(good, bag)
        (bag / "run_id_0.mcap").write_bytes(b"")
    elif case == "no_messages":
        with BagWriter(bag) as w:
            w.add_topic("/odom", "nav_msgs/msg/Odometry")
    elif case == "truncated":
        shutil.copytree(good, bag)
        f = bag / "run_id_0.mcap"
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif case == "not_mcap":
        bag.mkdir()
        (bag / "x.mcap").write_text("this is not a bag\n")
    elif case == "no_reference":
        write_synthetic_bag(bag, run, skip=("/controller/reference",))
    code = main([str(bag), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1
    assert expected in err, err
    if case == "no_reference":
        assert "needed topic(s) missing" in err and "/odom" in err  # names what is missing and what is there
    if case == "truncated":
        assert "recorder --recover" in err  # says how to fix it


# ---------------------------------------------------------------------------- corners from the goal path

STAIRS = np.array([[0, 0], [3, 0], [3, 3], [6, 3], [6, 6], [9, 6], [9, 9]], dtype=float)  # 5 corners [m]


def _path_cdr(points: np.ndarray, stamp_ns: int) -> bytes:
    from asoc_ugv_sim.bag.metadata import typestore

    ts = typestore()
    header = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    pose = ts.types["geometry_msgs/msg/Pose"]
    point, quat = ts.types["geometry_msgs/msg/Point"], ts.types["geometry_msgs/msg/Quaternion"]
    poses = [
        ts.types["geometry_msgs/msg/PoseStamped"](
            header=header(stamp=stamp, frame_id="odom"),
            pose=pose(position=point(x=float(x), y=float(y), z=0.0), orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)),
        )
        for x, y in points
    ]
    msg = ts.types["nav_msgs/msg/Path"](header=header(stamp=stamp, frame_id="odom"), poses=poses)
    return bytes(ts.serialize_cdr(msg, "nav_msgs/msg/Path"))


def _blended_stairs(path: Path, *, plan_topic: str | None) -> None:
    """Write the staircase at 1 m/s, corners blended over 2.5 s (90 degrees at 18 degrees per 0.5 s), vehicle on it."""
    t = np.arange(0.0, 18.0, DT)
    seg = np.clip(np.floor(t / 3.0).astype(int), 0, len(STAIRS) - 2)
    frac = np.clip(t / 3.0 - seg, 0.0, 1.0)[:, None]
    sharp = STAIRS[seg] + frac * (STAIRS[seg + 1] - STAIRS[seg])
    k = int(2.5 / DT)
    padded = np.vstack([np.repeat(sharp[:1], k, 0), sharp, np.repeat(sharp[-1:], k, 0)])
    kernel = np.ones(k) / k
    pos_d = np.column_stack([np.convolve(padded[:, j], kernel, mode="same")[k:-k] for j in range(2)])
    vel_d = np.gradient(pos_d, t, axis=0)
    latched = make_qos(durability="transient_local", depth=1)
    with BagWriter(path) as bag:
        bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos=[make_qos()])
        bag.add_topic("/controller/reference", "nav_msgs/msg/Odometry", qos=[make_qos()])
        if plan_topic is not None:
            bag.add_topic(plan_topic, "nav_msgs/msg/Path", qos=[latched])
            bag.write(plan_topic, LOG0_NS - 1000, _path_cdr(STAIRS, STAMP0_NS))
        for i, ti in enumerate(t):
            stamp, log = STAMP0_NS + round(ti * 1e9), LOG0_NS + round(ti * 1e9) + LATENCY_NS
            bag.write("/odom", log, odometry_cdr(stamp, (*pos_d[i], 0.0), (*vel_d[i], 0.0)))
            bag.write("/controller/reference", log + 1000, odometry_cdr(stamp, (*pos_d[i], 0.0), (*vel_d[i], 0.0)))


@pytest.mark.parametrize("plan_topic", ["/controller/plan", "/path"])
def test_corners_come_from_the_goal_path_whatever_the_blend(tmp_path: Path, plan_topic: str) -> None:
    _blended_stairs(tmp_path / "bag", plan_topic=plan_topic)
    result = analyze_bag(tmp_path / "bag", desired_speed=1.0)
    assert result.metrics["n_corners"] == 5
    assert any(f"corners from the path on {plan_topic}: 5 in the path, 5 passed" in n for n in result.notes)
    # The corner speed dip of the blend is seen (the reference slows in the corners, the vehicle with it).
    assert result.metrics["min_corner_speed_pct"] < 90.0


def test_without_a_path_corners_fall_back_to_the_reference_turning(tmp_path: Path) -> None:
    # A slow blend turns by 18 degrees per 0.5 s, below the 30 degree threshold: the fallback finds
    # none, which is why the analysis prefers the goal path (and notes when there is none).
    _blended_stairs(tmp_path / "bag", plan_topic=None)
    result = analyze_bag(tmp_path / "bag", desired_speed=1.0)
    assert result.metrics["n_corners"] == 0
    assert any("corners found from the reference's turning" in n for n in result.notes)


def test_corner_times_follow_the_path_order() -> None:
    from asoc_ugv_control.metrics import corner_times_from_points, path_corners

    corners = path_corners(np.vstack([STAIRS, STAIRS[-1:]]))  # a repeated last point is no corner
    np.testing.assert_array_equal(corners, STAIRS[1:-1])
    t = np.linspace(0.0, 6.0, 601)
    seg = np.minimum((t // 1.0).astype(int), 5)
    pos = STAIRS[seg] + (t - seg)[:, None] * (STAIRS[seg + 1] - STAIRS[seg])
    np.testing.assert_allclose(corner_times_from_points(t, pos, corners), [1.0, 2.0, 3.0, 4.0, 5.0], atol=0.011)
    # A record that stops before the last corners leaves them out.
    np.testing.assert_allclose(corner_times_from_points(t[:260], pos[:260], corners), [1.0, 2.0], atol=0.011)


# -- the window from the controller's ticks, simulated rates, the table's rows -----------------


def test_window_ends_are_the_stamps_of_the_ticks_that_started_and_completed() -> None:
    from asoc_ugv_control.analysis_window import status_window_ns

    # Ticks every 10 ms of send time, stamps 5 ms apart (simulated time runs slower here):
    # the status goes out in a tick before its reference, which carries the tick's stamp.
    ref_sent = 1_000 + 10_000 * np.arange(20)
    ref_stamp = 7_000_000 + 5_000_000 * np.arange(20)
    texts = ["idle", "tracking", "complete"]
    sent = np.array([0, ref_sent[3] - 50, ref_sent[15] - 50])
    notes: list[str] = []
    assert status_window_ns(texts, sent, ref_sent, ref_stamp, notes=notes) == (int(ref_stamp[3]), int(ref_stamp[15]))
    assert notes == []
    # However late the recording stops (more references after 'complete'), the window is the same.
    longer = 1_000 + 10_000 * np.arange(40), 7_000_000 + 5_000_000 * np.arange(40)
    assert status_window_ns(texts, sent, *longer, notes=notes) == (int(ref_stamp[3]), int(ref_stamp[15]))
    # Without 'complete' the window runs on (the caller clips it to the reference), noted.
    assert status_window_ns(texts[:2], sent[:2], ref_sent, ref_stamp, notes=notes) == (int(ref_stamp[3]), None)
    assert "no 'complete' status" in notes[-1]


def test_a_command_takes_the_stamp_of_its_ticks_reference() -> None:
    from asoc_ugv_control.analysis_window import NO_STAMP, command_stamps_ns

    # Ticks 0..4 send a command then a reference; tick 2 (idle) sends a command only.
    cmd_sent = np.array([10, 20, 30, 40, 50])
    ref_sent = np.array([11, 21, 41, 51])
    ref_stamp = np.array([100, 200, 400, 500])
    assert command_stamps_ns(cmd_sent, ref_sent, ref_stamp).tolist() == [100, 200, NO_STAMP, 400, 500]


def test_simulated_run_table_shows_stamp_rates_and_no_wall_clock_rows(tmp_path: Path) -> None:
    from asoc_ugv_control.analyze import format_table

    write_synthetic_bag(tmp_path / "sim", synthetic_run(), custom={"time_mode": "lockstep"})
    result = analyze_bag(tmp_path / "sim", desired_speed=1.0)
    assert result.simulated
    table = format_table([result])
    assert "odom publish rate, simulated [Hz]" in table
    assert "wall clock" not in table
    assert "control rate, wall clock" not in table
    assert result.metrics["control_rate_hz"] > 0  # kept in the JSON
    wall = analyze_bag(tmp_path / "sim", desired_speed=1.0)
    wall.simulated = False
    assert "control rate, wall clock [Hz]" in format_table([wall])
    assert "odom publish rate, stamp time [Hz]" in format_table([wall])


def test_wheel_labels_and_the_minimum_heading_span() -> None:
    from asoc_ugv_control.analyze_plots import min_span_limits, wheel_labels

    assert wheel_labels(6) == ["c0 R", "c0 L", "c1 R", "c1 L", "c2 R", "c2 L"]
    lo, hi = min_span_limits([np.array([1e-15, -1e-15, 0.0])], 2.0)
    assert (lo, hi) == pytest.approx((-1.0, 1.0))
    assert min_span_limits([np.array([0.0, 10.0])], 2.0) is None

"""Reliability: bad and extreme paths at the running controller.

One controller (200 Hz timer, wall time) runs for the whole module. A probe in the
test process plays the vehicle (``FakeVehicle``: /odom and /joint_states at 100 Hz, at
rest at a fixed pose, stamped now), publishes ``/path`` and records the torque commands,
``/controller/status`` and ``/controller/reference``. The vehicle standing still makes
every case reproducible: the reference moves along the path, the vehicle does not, so
what we look at is the controller's handling of the path (the simulator's part is in
test_reliability_faults.py). For every case we check what the controller says (status
and log), that it keeps running and commanding finite torques, and, for a rejected
path, that the path it was tracking goes on.

The vehicle standing still while the reference moves on is what the fail-safe rules
abort (the tracking error bound, the progress check): this module runs the controller
with both off (``max_tracking_error:=.inf``, ``movement_time_allowance:=.inf``); they are
tested in test_reliability_failsafe.py.

Sharing the processes keeps the module at a few tens of seconds instead of one
start-up per case; the module fixture uses the same ``Processes`` class (start in its
own session, SIGINT -> SIGTERM -> SIGKILL on teardown) as the ``processes`` fixture.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, Processes, executable
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from reliability_common import LATCHED, FakeVehicle, Probe, make_path, wait, yaw_of
from std_msgs.msg import Float64MultiArray, String

COMMAND_RATE = 200.0  # [Hz] the controller's default control_rate
COMMAND_TIMEOUT = 0.25  # [s] the simulator's default command_timeout
VEHICLE_POSE = (1.0, -2.0, 0.0)  # where the fake vehicle stands [m, m, rad]


def _ref(m: Odometry) -> tuple[float, float, float, float]:
    p = m.pose.pose.position
    return (p.x, p.y, yaw_of(m.pose.pose.orientation), math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y))


@dataclass
class System:
    group: Processes
    probe: Probe
    path_pub: object
    status: object
    commands: object
    reference: object
    vehicle: FakeVehicle

    def log(self) -> str:
        return self.group.log("controller")

    def alive(self) -> bool:
        return self.group.get("controller").proc.poll() is None

    def pose(self) -> np.ndarray:
        return np.array(self.vehicle.pose)

    def statuses_since(self, t: float) -> list[str]:
        return self.status.since(t)

    def send(self, msg: PathMsg) -> float:
        t = time.monotonic()
        self.path_pub.publish(msg)
        return t

    def wait_status(self, t: float, predicate, timeout: float = 10.0) -> str | None:
        found: list[str] = []

        def check() -> bool:
            found[:] = [s for s in self.statuses_since(t) if predicate(s)]
            return bool(found)

        return found[-1] if wait(check, timeout) else None

    def wait_log_count(self, text: str, count: int, timeout: float = 10.0) -> bool:
        return wait(lambda: self.log().count(text) >= count, timeout, period=0.05)

    def settle(self) -> None:
        """Controller holding the vehicle's pose (an empty path), as before each case."""
        holds = self.log().count("holding x")
        self.send(make_path([]))
        assert self.wait_log_count("holding x", holds + 1), self.log()[-2000:]
        time.sleep(0.1)

    def commands_since(self, t: float) -> np.ndarray:
        return np.array(self.commands.since(t))


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Iterator[System]:
    logs = tmp_path_factory.mktemp("paths_logs")
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    group = Processes(logs, env)
    probe = Probe("paths_probe")
    try:
        group.start("controller", [executable("controller"), "--ros-args", "--params-file", str(CONFIG),
                                   "-p", "max_tracking_error:=.inf", "-p", "movement_time_allowance:=.inf"])
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        commands = probe.record(Float64MultiArray, "/wheel_torque_controller/commands", keep=lambda m: list(m.data))
        reference = probe.record(Odometry, "/controller/reference", keep=_ref)
        vehicle = FakeVehicle(probe)
        vehicle.set(pose=list(VEHICLE_POSE))
        path_pub = probe.publisher(PathMsg, "/path", LATCHED)
        sysm = System(group, probe, path_pub, status, commands, reference, vehicle)
        ok = wait(lambda: len(commands) > 20 and path_pub.get_subscription_count() > 0, 60.0)
        assert ok, group.dump_logs()
        yield sysm
    finally:
        probe.close()
        group.stop_all()


def _line_from(pose: np.ndarray, length: float, n: int = 2) -> list[tuple[float, float, float]]:
    xs = np.linspace(0.0, length, n)
    return [(pose[0] + x, pose[1], pose[2]) for x in xs]


def _start_tracking(s: System, length: float = 20.0) -> float:
    """Settle, then send a long straight path along +X; returns when the controller tracks it."""
    s.settle()
    t = s.send(make_path(_line_from(s.pose(), length, 5)))
    assert s.wait_status(t, lambda st: st == "tracking"), s.log()[-2000:]
    return t


def _keeps_commanding(s: System, seconds: float = 0.5) -> np.ndarray:
    """Torque commands keep coming at about the control rate, finite; returns them."""
    t = time.monotonic()
    time.sleep(seconds)
    cmds = s.commands_since(t)
    # 200 Hz over 0.5 s is 100 commands; on a busy machine we ask for a third of that.
    assert len(cmds) >= COMMAND_RATE * seconds / 3, len(cmds)
    assert cmds.shape[1] == 8
    assert np.isfinite(cmds).all()
    assert s.alive(), s.group.dump_logs()
    return cmds


# -- no poses, one pose -----------------------------------------------------------------------


def test_path_without_poses_stops_and_holds(system: System) -> None:
    t0 = _start_tracking(system)
    time.sleep(1.5)  # under way
    assert system.reference.last()[3] > 0.2  # the reference is moving
    holds = system.log().count("empty path: stopping")
    t = system.send(make_path([]))
    assert system.wait_status(t, lambda st: st == "idle"), system.statuses_since(t0)
    assert system.wait_log_count("empty path: stopping", holds + 1)
    time.sleep(0.3)
    # The reference is the pose where the path came, at rest: constant, zero velocity.
    refs = np.array(system.reference.since(time.monotonic() - 0.2))
    assert len(refs) > 5
    assert np.ptp(refs[:, 0]) < 1e-9 and np.all(refs[:, 3] == 0.0)
    np.testing.assert_allclose(refs[-1, :3], system.pose(), atol=1e-9)  # held where the vehicle is
    cmds = _keeps_commanding(system)
    # At rest on its reference, the ID law's torque is the inverse dynamics of zero acceleration: 0.
    assert np.abs(cmds[-10:]).max() < 1e-9


def test_path_of_one_pose_is_reached_and_held(system: System) -> None:
    system.settle()
    target = system.pose() + np.array([0.03, -0.02, 0.05])  # within the start tolerances (0.05 m, 0.1 rad)
    t = system.send(make_path([tuple(target)]))
    assert system.wait_status(t, lambda st: st == "complete"), (system.statuses_since(t), system.log()[-1500:])
    time.sleep(0.3)
    ref = system.reference.last()
    np.testing.assert_allclose(ref[:3], target, atol=1e-9)
    assert ref[3] == 0.0
    cmds = _keeps_commanding(system)
    assert np.abs(cmds).max() > 0.0  # pushing the vehicle towards the pose


# -- non-finite and degenerate orientation ------------------------------------------------------

BAD_POSES = {
    "nan_position": ((math.nan, 0.0), (0.0, 0.0, 0.0, 1.0), "not finite"),
    "inf_position": ((0.0, math.inf), (0.0, 0.0, 0.0, 1.0), "not finite"),
    "nan_quaternion": ((0.0, 0.0), (0.0, 0.0, math.nan, 1.0), "not finite"),
    "inf_quaternion": ((0.0, 0.0), (0.0, 0.0, 0.0, -math.inf), "not finite"),
    "zero_quaternion": ((0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "zero norm"),
}


@pytest.mark.parametrize("case", list(BAD_POSES))
def test_non_finite_or_zero_quaternion_pose_is_rejected_and_the_current_path_goes_on(system: System, case: str) -> None:
    offset, quat, why = BAD_POSES[case]
    _start_tracking(system)
    time.sleep(0.5)
    pose = system.pose()
    bad_index = 2
    poses = [(pose[0] + k * 0.5, pose[1], 0.0) for k in range(4)]
    quats = [(0.0, 0.0, 0.0, 1.0)] * 4
    poses[bad_index] = (poses[bad_index][0] + offset[0], poses[bad_index][1] + offset[1], 0.0)
    quats[bad_index] = quat
    ref_before = system.reference.last()
    t = system.send(make_path(poses, quaternions=quats))
    status = system.wait_status(t, lambda st: st.startswith("rejected"))
    assert status is not None, system.log()[-1500:]
    assert f"pose {bad_index}" in status and why in status, status
    assert wait(lambda: f"path rejected: pose {bad_index}" in system.log(), 10.0), system.log()[-2000:]
    # The path being tracked goes on: the reference keeps moving along +X.
    time.sleep(0.5)
    assert system.reference.last()[0] > ref_before[0] + 0.1, (ref_before, system.reference.last())
    cmds = _keeps_commanding(system)
    assert np.abs(cmds).max() > 0.0  # still driving, not zero torque


def test_non_normalised_quaternion_is_normalised(system: System) -> None:
    system.settle()
    pose = system.pose()
    yaw = 0.08
    scale = 3.7  # |q| = 3.7: a quaternion that was not normalised
    q = (0.0, 0.0, scale * math.sin(0.5 * yaw), scale * math.cos(0.5 * yaw))
    t = system.send(make_path([(pose[0], pose[1], yaw)], quaternions=[q]))
    assert system.wait_status(t, lambda st: st == "complete"), (system.statuses_since(t), system.log()[-1500:])
    time.sleep(0.2)
    assert system.reference.last()[2] == pytest.approx(yaw, abs=1e-9)
    _keeps_commanding(system)


# -- frames -------------------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["path", "pose"])
def test_path_in_another_frame_is_rejected(system: System, where: str) -> None:
    _start_tracking(system)
    pose = system.pose()
    msg = make_path(_line_from(pose, 2.0, 3))
    if where == "path":
        msg.header.frame_id = "map"
        expected = "path frame 'map' is not the odometry frame 'odom'"
    else:
        msg.poses[1].header.frame_id = "base_link"
        expected = "pose 1: frame 'base_link' is not the odometry frame 'odom'"
    ref_before = system.reference.last()
    t = system.send(msg)
    status = system.wait_status(t, lambda st: st.startswith("rejected"))
    assert status == f"rejected: {expected}", status
    time.sleep(0.5)
    assert system.reference.last()[0] > ref_before[0] + 0.1  # the old path goes on
    _keeps_commanding(system)


# -- repeated poses, bad stamps -----------------------------------------------------------------


def test_repeated_consecutive_poses_are_dropped(system: System) -> None:
    system.settle()
    p = system.pose()
    a, b, c = (p[0], p[1], 0.0), (p[0] + 0.5, p[1], 0.0), (p[0] + 1.0, p[1], 0.0)
    tracking = system.log().count("tracking ")
    t = system.send(make_path([a, a, b, b, b, c, c]))  # untimed (every pose carries the path's stamp)
    assert system.wait_status(t, lambda st: st == "tracking"), system.log()[-1500:]
    assert system.wait_log_count("tracking ", tracking + 1)
    line = [ln for ln in system.log().splitlines() if "]: tracking " in ln][-1]
    assert "tracking 3 poses" in line, line  # the 7 poses have 3 distinct consecutive ones
    # The reference ends at c (the standing vehicle is not there, so the path does not complete).
    assert wait(lambda: abs(system.reference.last()[0] - c[0]) < 1e-9 and system.reference.last()[3] == 0.0, 20.0)
    _keeps_commanding(system)


@pytest.mark.parametrize(("case", "stamps"), [("backwards", [0.0, 2.0, 1.0, 3.0]), ("repeating", [0.0, 1.0, 1.0, 2.0])])
def test_stamps_going_backwards_or_repeating_fall_back_to_nominal_speed_with_a_warning(
    system: System, case: str, stamps: list[float]
) -> None:
    system.settle()
    p = system.pose()
    poses = [(p[0] + 0.5 * k, p[1], 0.0) for k in range(4)]
    tracking = system.log().count("tracking ")
    t = system.send(make_path(poses, stamps_s=stamps))
    assert system.wait_status(t, lambda st: st == "tracking"), system.log()[-1500:]
    assert system.wait_log_count("tracking ", tracking + 1)
    lines = system.log().splitlines()
    line = [ln for ln in lines if "]: tracking " in ln][-1]
    assert "at 1 m/s" in line, line  # timed at nominal_speed, not by the stamps
    _keeps_commanding(system)
    # The sender meant a timing and it was not used: that must be said, naming the stamps.
    recent = "\n".join(lines[-10:])
    assert "WARN" in recent and "stamp" in recent.lower(), recent


# -- far away, huge, frequent -------------------------------------------------------------------


def test_path_far_away_is_led_to_from_the_current_pose_with_bounded_torque(system: System) -> None:
    """A path 5e4 m away in X and Y (within max_coordinate): the controller prepends the current pose.

    The reference must start where the vehicle is (no jump of 7e4 m into the feedback),
    head towards (+5e4, +5e4), and the torques of the first 0.5 s stay those of the start
    ramp: max_accel 1 m/s^2 on M = 1.98 + 4 * 7.56 = 32.2 kg is 32 N, ~4 N per wheel,
    r F = 0.32 N m per wheel, plus the casters' part and a feedback on errors of
    millimetres. 20 N m (1/5 of the simulator's limit) is a generous bound.
    """
    system.settle()
    p = system.pose()
    far = [(p[0] + 5e4, p[1] + 5e4, 0.0), (p[0] + 5e4 + 1.0, p[1] + 5e4, 0.0)]
    t = system.send(make_path(far))
    assert system.wait_status(t, lambda st: st == "tracking"), system.log()[-1500:]
    assert wait(lambda: "prepending the current pose" in system.log(), 10.0), system.log()[-2000:]
    cmds = _keeps_commanding(system, 0.5)
    refs = np.array(system.reference.since(t))
    assert np.linalg.norm(refs[0, :2] - p[:2]) < 0.05, (refs[0], p)  # starts at the vehicle
    assert np.all(np.abs(np.diff(refs[:, 0])) < 0.05)  # moves smoothly (200 Hz, <= 1 m/s)
    heading = math.atan2(refs[-1, 1] - p[1], refs[-1, 0] - p[0])
    assert heading == pytest.approx(math.pi / 4, abs=1e-3)  # towards (+5e4, +5e4)
    print(f"far path: peak |tau| over the first 0.5 s {np.abs(cmds).max():.3f} N m")
    assert np.abs(cmds).max() < 20.0
    assert np.abs(cmds).max() > 0.0


def test_path_of_100000_poses_does_not_stall_the_control_loop(system: System, tmp_path: Path) -> None:
    """A 100 000-pose path (a 100 m line, 1 mm apart) sent with ``send_path --file``.

    The controller takes it raw, and decodes it and builds the trajectory in its
    worker thread while the control ticks go on (timer mode). We measure the largest gap
    between consecutive torque commands (their middleware reception times at the probe)
    from the moment the path is sent until the
    controller tracks it. The simulator zeroes the torque after its command timeout,
    0.25 s, so a gap beyond that stops the vehicle; we assert that bound.
    """
    system.settle()
    p = system.pose()
    n = 100_000
    x = p[0] + np.arange(n) * 1e-3
    csv = tmp_path / "long.csv"
    csv.write_text("x,y,yaw\n" + "\n".join(f"{xi:.6f},{p[1]:.6f},0.0" for xi in x) + "\n")
    tracking = system.log().count("tracking ")
    log_at = len(system.log())
    k0 = len(system.commands)
    sender = system.group.start("send_path_100k", [executable("send_path"), "--file", str(csv), "--wait", "20",
                                                    "--linger", "20"])
    assert sender.wait(timeout=90) == 0, system.group.log("send_path_100k")
    assert system.wait_log_count("tracking ", tracking + 1, timeout=60.0), system.log()[-2000:]
    time.sleep(0.5)
    t_ns = np.array(system.commands.received_ns[k0:])
    gaps = np.diff(t_ns) * 1e-9
    src_gaps = np.diff(np.array(system.commands.source_ns[k0:])) * 1e-9  # publication times at the controller
    line = [ln for ln in system.log().splitlines() if "]: tracking " in ln][-1]
    print(f"100k path: largest gap between torque commands {gaps.max() * 1e3:.1f} ms "
          f"(median {np.median(gaps) * 1e3:.2f} ms, {len(t_ns)} commands over {(t_ns[-1] - t_ns[0]) * 1e-9:.2f} s; "
          f"largest gap between their publications {src_gaps.max() * 1e3:.1f} ms); {line}")
    assert "tracking 100000 poses" in line, line  # every pose kept (none repeats; the vehicle is at the start)
    assert system.alive(), system.group.dump_logs()
    # The loop's own share of the largest gap must stay below the timeout. Not the loop's: (a) a
    # torque publish() that blocked inside Fast DDS, which the controller reports; (b) a pause of
    # the whole machine or middleware, seen as the same gap in an independent publisher at the
    # same moment: the FakeVehicle's 100 Hz ticks in this process. Both happen now and then while
    # the 8 MB message is in transit (finding 7 of docs/reliability.md, ~300 ms); they are printed.
    blocked = [float(b) for b in re.findall(r"publishing the torque command blocked (\d+) ms in the middleware",
                                            system.log()[log_at:])]
    dds_s = max(blocked, default=0.0) * 1e-3
    src = np.array(system.commands.source_ns[k0:])
    i = int(np.argmax(np.diff(src)))
    a_ns, b_ns = int(src[i]), int(src[i + 1])
    ticks = np.array(system.vehicle.publish_ns)
    witness_s = 0.0
    for v0, v1 in itertools.pairwise(ticks):
        if v0 < b_ns and v1 > a_ns:
            witness_s = max(witness_s, (min(b_ns, v1) - max(a_ns, v0)) * 1e-9)
    own_s = (b_ns - a_ns) * 1e-9 - max(dds_s, witness_s)
    if blocked or witness_s > 0.05:
        print(f"100k path: largest command gap {(b_ns - a_ns) * 1e-6:.0f} ms, of which blocked in the controller's "
              f"DDS write {dds_s * 1e3:.0f} ms, the vehicle's own publications paused {witness_s * 1e3:.0f} ms")
    assert own_s < COMMAND_TIMEOUT, (
        f"control loop stalled {(b_ns - a_ns) * 1e-9:.3f} s, {own_s:.3f} s of it its own "
        f"(DDS write block {dds_s:.3f} s, machine pause {witness_s:.3f} s) (> command timeout {COMMAND_TIMEOUT} s)")


def test_new_path_every_control_tick(system: System) -> None:
    """A fresh path every 5 ms (the control period) for 3 s: each preempts the last.

    The controller must keep commanding at about its rate, take the paths (diagnostics
    ``paths`` grows), report ``tracking``, and stay alive; the vehicle barely moves
    (each path restarts at rest), so the torques stay those of the start ramp.
    """
    system.settle()
    p = system.pose()
    received = system.log().count("path received")
    t0 = time.monotonic()
    sent = 0
    while time.monotonic() - t0 < 3.0:
        system.path_pub.publish(make_path(_line_from(p, 2.0, 3)))
        sent += 1
        time.sleep(0.005)
    cmds = system.commands_since(t0)
    rate = len(cmds) / (time.monotonic() - t0)
    time.sleep(0.5)
    got = system.log().count("path received") - received
    print(f"new path every tick: {sent} sent, {got} taken, command rate {rate:.0f} Hz")
    assert rate > COMMAND_RATE / 3, rate
    assert got > sent / 4, (got, sent)  # transient local depth 1: a late one may replace an earlier one
    assert "tracking" in system.statuses_since(t0) or system.status.last() == "tracking"
    assert np.isfinite(cmds).all() and np.abs(cmds).max() < 20.0
    _keeps_commanding(system)
    assert "Traceback" not in system.log()


# -- fail-safe: absurd, malformed, volatile, a second publisher -----------------------------------


@pytest.mark.parametrize(("case", "why"), [
    ("huge", "beyond max_coordinate 100000 m"),
    ("long", "> max_path_duration 86400 s"),
])
def test_absurd_path_is_rejected(system: System, case: str, why: str) -> None:
    _start_tracking(system)
    p = system.pose()
    if case == "huge":
        msg = make_path([tuple(p), (1e308, p[1], 0.0)])
    else:
        msg = make_path([tuple(p), (p[0] + 1.0, p[1], 0.0)], stamps_s=[0.0, 2.0 * 86400.0])
    t = system.send(msg)
    status = system.wait_status(t, lambda st: st.startswith("rejected"))
    print(f"absurd path ({case}): {status!r}")
    assert status is not None and why in status, (status, system.log()[-1500:])
    _keeps_commanding(system)


def test_malformed_path_bytes_are_rejected_in_timer_mode(system: System) -> None:
    _start_tracking(system)
    raw = system.probe.publisher(PathMsg, "/path", LATCHED)
    assert system.probe.wait_for_subscribers(raw, 2)
    t = time.monotonic()
    raw.publish(b"\x00\x01\x00\x00garbage")
    status = system.wait_status(t, lambda st: st.startswith("rejected"))
    assert status is not None and "does not decode" in status, status
    _keeps_commanding(system)
    system.probe.node.destroy_publisher(raw)


def test_volatile_path_publisher_is_taken(system: System) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    system.settle()
    volatile = system.probe.publisher(PathMsg, "/path", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    assert system.probe.wait_for_subscribers(volatile, 1)
    time.sleep(0.5)
    received = system.log().count("path received")
    t = time.monotonic()
    volatile.publish(make_path(_line_from(system.pose(), 1.0, 2)))
    assert system.wait_status(t, lambda st: st == "tracking"), system.log()[-1500:]
    assert system.wait_log_count("path received", received + 1)
    # a latched publisher reaches both subscriptions: still taken once
    time.sleep(0.5)
    received = system.log().count("path received")
    system.send(make_path(_line_from(system.pose(), 1.0, 2)))
    assert system.wait_log_count("path received", received + 1)
    time.sleep(1.0)
    assert system.log().count("path received") == received + 1
    assert "incompatible" not in system.log()
    system.probe.node.destroy_publisher(volatile)


def test_second_odometry_publisher_is_named_once(system: System) -> None:
    from rclpy.node import Node

    other = Node("second_odometry", context=system.probe.context)
    try:
        other.create_publisher(Odometry, "/odom", 10)
        assert system.wait_log_count("publishers on /odom", 1, timeout=15.0), system.log()[-1500:]
        line = [ln for ln in system.log().splitlines() if "publishers on /odom" in ln][-1]
        print(f"second /odom publisher: {line}")
        assert "/second_odometry" in line and "/paths_probe" in line, line
        time.sleep(2.5)  # two more diagnostics periods: said once
        assert system.log().count("publishers on /odom") == 1
    finally:
        other.destroy_node()

"""Reliability: the fail-safe controller against the faults that used to make it run away.

Each test starts a real simulator and controller (or a controller and a probe playing
the vehicle) and injects one fault: a simulator reset at speed, a paused controller, a
stop at 3 m/s, a torque limit it cannot track under, a malformed latched path. The
figures printed are those in docs/reliability.md, section "Fail-safe controller".
"""

from __future__ import annotations

import math
import os
import signal
import struct
import time

import numpy as np
from conftest import CONFIG, Processes, executable
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from reliability_common import LATCHED, FakeVehicle, Probe, make_path, wait
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

MAX_DECEL = 2.0  # [m/s^2] the controller's default max_decel


def _sim(processes: Processes, *extra: str) -> None:
    processes.start("simulator", [executable("simulator"), "--ros-args", "--params-file", str(CONFIG), *extra])


def _ctl(processes: Processes, *extra: str) -> None:
    processes.start("controller", [executable("controller"), "--ros-args", "--params-file", str(CONFIG), *extra])


def _odom(m: Odometry) -> tuple[int, float, float, float]:
    p, v = m.pose.pose.position, m.twist.twist.linear
    return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, p.x, p.y, math.hypot(v.x, v.y))


def _line(length: float) -> PathMsg:
    return make_path([(x, 0.0, 0.0) for x in np.linspace(0.0, length, 3)])  # untimed: at nominal_speed


def _speed_since(odom: object, t: float) -> np.ndarray:
    rows = np.array(odom.since(t))  # type: ignore[attr-defined]
    return rows[:, 3] if len(rows) else np.zeros(1)


def test_empty_path_at_3_m_s_stops_in_v_squared_over_2a(processes: Processes) -> None:
    """Lock-step: a straight path at 3 m/s, then an empty path: rest after ~v^2 / (2 max_decel)."""
    _sim(processes, "-p", "time_mode:=lockstep")
    _ctl(processes, "-p", "lockstep:=true", "-p", "nominal_speed:=3.0", "-p", "max_accel:=2.0",
         "-p", "reference_decimation:=1")
    with Probe("stop_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom)
        refs = probe.record(Odometry, "/controller/reference", keep=_odom)
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0, 60.0), processes.dump_logs()
        pub.publish(_line(200.0))
        # at cruise speed: the reference at 3 m/s (a lock-step run at 10x real time covers the last
        # 25 ms of the ramp in the probe's few milliseconds of reaction: waiting for the measured
        # speed near 3 m/s would let the stop begin on the ramp)
        assert wait(lambda: len(refs) > 0 and refs.last()[3] > 2.99, 60.0), processes.dump_logs()
        pub.publish(make_path([]))
        assert wait(lambda: status.last() == "idle", 20.0), status.messages
        assert wait(lambda: len(odom) > 0 and odom.last()[3] < 1e-3, 30.0), odom.last()
        time.sleep(1.0)
        ref = np.array(refs.messages)
        # the stop begins at the last reference at the cruise speed (the first stop reference is the
        # measured state, within a control period of it)
        k = int(np.nonzero(ref[:, 3] > 2.99)[0][-1])
        rows = np.array(odom.messages)
        at = int(np.searchsorted(rows[:, 0], ref[k, 0]))
        x0, v0 = rows[at, 1], rows[at, 3]
        after = rows[at:, 1]
        distance = after[-1] - x0
        expected = v0 * v0 / (2.0 * MAX_DECEL)
        reversal = after.max() - after[-1]
        print(f"stop at {v0:.3f} m/s: distance to rest {distance:.3f} m (v^2 / 2a = {expected:.3f} m), "
              f"reversal {reversal * 1e3:.1f} mm")
        assert abs(distance - expected) <= 0.1 * expected + 0.05
        assert reversal <= 0.02


def test_reset_at_speed_aborts_and_stops(processes: Processes) -> None:
    """Wall mode: /simulator/reset while tracking at 2 m/s: abort, hold where the vehicle is, no surge."""
    _sim(processes)
    # odom_timeout and max_tick_gap at 1 s: a loaded machine's late odometry is not the fault under test.
    _ctl(processes, "-p", "nominal_speed:=2.0", "-p", "max_accel:=2.0", "-p", "odom_timeout:=1.0",
         "-p", "max_tick_gap:=1.0")
    with Probe("reset_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom)
        cmds = probe.record(Float64MultiArray, "/wheel_torque_controller/commands", keep=lambda m: list(m.data))
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        client = probe.node.create_client(Trigger, "/simulator/reset")
        assert wait(lambda: pub.get_subscription_count() > 0 and client.service_is_ready(), 60.0), processes.dump_logs()
        pub.publish(_line(100.0))
        assert wait(lambda: len(odom) > 0 and odom.last()[3] > 1.9, 30.0), processes.dump_logs()
        before = float(odom.last()[3])
        t = time.monotonic()
        future = client.call_async(Trigger.Request())
        assert wait(future.done, 10.0)
        assert wait(lambda: (status.last() or "").startswith("aborted"), 5.0), status.messages
        time.sleep(2.0)
        peak = float(_speed_since(odom, t + 0.05).max())
        tau = np.abs(np.array(cmds.since(t + 0.05))).max()
        print(f"reset at {before:.2f} m/s: status {status.last()!r}, peak speed after {peak:.3f} m/s, "
              f"peak |tau| after {tau:.2f} N m")
        assert peak < before
        assert peak < 0.5
        assert tau < 20.0


def test_paused_controller_aborts_and_does_not_surge(processes: Processes) -> None:
    """Wall mode: SIGSTOP of the controller for 1 s while tracking at 1 m/s, then SIGCONT."""
    _sim(processes)
    _ctl(processes)
    with Probe("pause_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom)
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0, 60.0), processes.dump_logs()
        pub.publish(_line(50.0))
        assert wait(lambda: len(odom) > 0 and odom.last()[3] > 0.95, 30.0), processes.dump_logs()
        before = float(odom.last()[3])
        pid = processes.get("controller").proc.pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(1.0)
        t = time.monotonic()
        os.kill(pid, signal.SIGCONT)
        assert wait(lambda: (status.last() or "").startswith("aborted"), 5.0), status.messages
        time.sleep(2.0)
        peak = float(_speed_since(odom, t).max())
        print(f"pause 1 s at {before:.2f} m/s: status {status.last()!r}, peak speed after the resume {peak:.3f} m/s")
        assert "control paused" in status.last() or "stamp jumped" in status.last()
        assert peak <= before + 0.1


def test_tracking_error_bound_aborts_under_a_torque_limit(processes: Processes) -> None:
    """Lock-step: motors weaker than the controller believes (5 N m), a 20 m/s path: aborted at the bound, at rest.

    The controller plans with no torque limit and no speed limit (``max_speed:=.inf``), so its
    time scaling does not see the motors' limits: the simulator's envelope (5 N m stall, 6 m/s
    no-load) leaves the vehicle behind its reference until ``max_tracking_error`` aborts.
    """
    _sim(processes, "-p", "time_mode:=lockstep", "-p", "torque_limit:=5.0")
    _ctl(processes, "-p", "lockstep:=true", "-p", "max_speed:=.inf", "-p", "nominal_speed:=20.0",
         "-p", "max_accel:=20.0")
    with Probe("bound_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom)
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0, 60.0), processes.dump_logs()
        pub.publish(_line(100.0))
        assert wait(lambda: (status.last() or "").startswith("aborted"), 60.0), (status.messages,
                                                                                 processes.log("controller")[-2000:])
        assert wait(lambda: len(odom) > 0 and odom.last()[3] < 1e-3, 60.0), odom.last()
        rows = np.array(odom.messages)
        print(f"torque limit 5 N m at 20 m/s: {status.last()!r}; peak speed {rows[:, 3].max():.2f} m/s, "
              f"at rest at x {rows[-1, 1]:.2f} m")
        assert status.last().startswith("aborted: tracking error")
        assert rows[-1, 1] < 100.0  # it stopped before the path's end instead of running on


def test_malformed_latched_path_does_not_kill_a_lockstep_controller(processes: Processes) -> None:
    """Raw bytes latched on /path before a lock-step controller starts: rejected, alive, a good path works."""
    with Probe("malformed_probe") as probe:
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        count = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 5) + b"odom\x00\x00\x00\x00"
        pub.publish(count + struct.pack("<I", 2**32 - 1))  # a pose count of 2^32-1: MemoryError before
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        FakeVehicle(probe)
        _ctl(processes, "-p", "lockstep:=true")
        assert wait(lambda: (status.last() or "").startswith("rejected"), 60.0), processes.dump_logs()
        print(f"malformed latched path: {status.last()!r}")
        assert "does not decode" in status.last()
        pub.publish(b"\x00\x01\x00\x00garbage")  # RMWError before
        assert wait(lambda: "unpack_from" in (status.last() or "") or "RMWError" in (status.last() or ""),
                    10.0), status.messages
        assert processes.get("controller").proc.poll() is None
        pub.publish(make_path([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]))
        assert wait(lambda: status.last() == "tracking", 20.0), (status.messages, processes.log("controller")[-1500:])
        assert processes.get("controller").proc.poll() is None

"""Reliability: processes killed mid-run (SIGKILL): controller, simulator, recorder.

The real nodes run as separate processes; a probe in the test process sends paths and
records what the nodes publish with reception times. SIGKILL is what a crash, the
out-of-memory killer or a power loss of a companion computer looks like: no last
message, no clean-up.

* controller killed at 3 m/s (wall time): within its ``command_timeout`` (0.25 s) the
  simulator must drop the last command and brake (``-brake_gain * omega`` clipped to
  ``brake_torque`` = 2 N m per wheel: at 3 m/s, omega = 37.5 rad/s, the brake is saturated,
  every wheel effort is exactly -2 N m), and the vehicle must stop. We measure the time
  until the applied torque (joint_states effort) is the brake, and the stopping time and
  distance. Expected from the model: 8 wheels x 2 N m / r (0.08 m) = 200 N on the total
  mass 32.2 kg plus the wheels' inertia 8 j_W / r^2 = 3.4 kg: ~5.6 m/s^2, so 0.54 s and
  0.8 m of braking after the 0.25 s (0.75 m) of the timeout.
* simulator killed: the controller must see stale odometry (``odom_timeout`` 0.25 s),
  command zero torque and report ``stale_odometry``; a new simulator comes up and
  control resumes on a new path.
* recorder killed (lock-step system): the others keep running; after ``recorder
  --recover`` the bag holds every state published more than flush_period + 1 s before
  the kill, as an unbroken sequence.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, Processes, executable
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from reliability_common import LATCHED, Probe, diagnostic_values, make_path, wait
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from asoc_ugv_sim.bag import BagReader, BagTruncatedError
from asoc_ugv_sim.bag.views import read_odometry

COMMAND_TIMEOUT = 0.25  # [s] simulator default
ODOM_TIMEOUT = 0.25  # [s] controller default
FLUSH_PERIOD = 0.2  # [s] recorder --flush-period here
N = 4


def _odom_sample(m: Odometry) -> tuple[int, float, float, float]:
    p, v = m.pose.pose.position, m.twist.twist.linear
    return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, p.x, p.y, math.hypot(v.x, v.y))


def _sim(processes: Processes, name: str = "simulator", *extra: str) -> None:
    processes.start(name, [executable("simulator"), "--ros-args", "--params-file", str(CONFIG), *extra])


def _ctl(processes: Processes, name: str = "controller", *extra: str) -> None:
    processes.start(name, [executable("controller"), "--ros-args", "--params-file", str(CONFIG), *extra])


def _line(length: float, speed: float, n: int = 11) -> PathMsg:
    xs = np.linspace(0.0, length, n)
    return make_path([(x, 0.0, 0.0) for x in xs], stamps_s=xs / speed)


def test_controller_killed_at_speed_brakes_within_the_timeout_and_the_vehicle_stops(processes: Processes) -> None:
    _sim(processes)
    _ctl(processes, "controller", "-p", "max_accel:=3.0")
    with Probe("kill_controller_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom_sample)
        effort = probe.record(JointState, "/joint_states", keep=lambda m: list(m.effort)[N:])
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0 and len(odom) > 10, 60.0), processes.dump_logs()
        # 60 m timed at 3 m/s: 1 s ramp at 3 m/s^2, then cruise
        pub.publish(_line(60.0, 3.0))
        assert wait(lambda: status.last() == "tracking", 10.0), processes.dump_logs()
        assert wait(lambda: odom.last()[3] > 2.9, 15.0), (odom.last(), processes.log("controller")[-1500:])
        time.sleep(0.5)  # cruising
        ctl = processes.get("controller").proc
        k0 = len(effort)
        t_kill = time.monotonic()
        kill_ns = time.time_ns()
        ctl.send_signal(signal.SIGKILL)
        assert ctl.wait(timeout=10) == -signal.SIGKILL
        before = [o for t, o in zip(odom.received_ns, odom.messages, strict=False) if t < kill_ns]
        x0, speed0 = before[-1][1], before[-1][3]  # the last state received before the kill
        # the applied torque, as the simulator reports it, becomes the (saturated) brake
        def braking(e: list[float]) -> bool:
            return bool(np.all(np.abs(np.abs(np.asarray(e)) - 2.0) < 1e-9))

        assert wait(lambda: any(braking(e) for e in effort.messages[k0:]), COMMAND_TIMEOUT + 2.0), effort.last()
        brake_after = next((t - kill_ns) * 1e-9 for t, e in effort.received_after(kill_ns) if braking(e))
        # then the vehicle: wait until it is below 5 cm/s, at most 5 s (a braked 3 m/s stop at
        # even 1 m/s^2 takes 3 s and 4.5 m)
        stopped = wait(lambda: odom.last()[3] < 0.05, 5.0)
        t_end = time.monotonic() - t_kill
        x1, speed1 = odom.last()[1], odom.last()[3]
        first_stop = next(((t, o) for t, o in odom.received_after(kill_ns) if o[3] < 0.05), None)
        t_stop = (first_stop[0] - kill_ns) * 1e-9 if first_stop else float("nan")
        x_stop = first_stop[1][1] - x0 if first_stop else float("nan")
        assert wait(lambda: not np.any(effort.last()), 3.0)  # and the brake lets go once the wheels stand
        print(f"controller SIGKILL at {speed0:.2f} m/s: brake after {brake_after * 1e3:.0f} ms "
              f"(command_timeout {COMMAND_TIMEOUT * 1e3:.0f} ms); "
              + (f"below 5 cm/s {t_stop:.2f} s and {x_stop:.2f} m after the kill" if stopped else
                 f"NOT stopped after {t_end:.2f} s, {x1 - x0:.2f} m, speed {speed1:.3f} m/s"))
        # timeout + one publish period (10 ms) + delivery; the probe's own scheduling on a busy machine
        assert brake_after <= COMMAND_TIMEOUT + 0.25, brake_after
        assert processes.get("simulator").proc.poll() is None
        assert stopped, f"the vehicle goes on at {speed1:.3f} m/s {t_end:.1f} s after the controller died"
        # 0.25 s at 3 m/s, then ~0.54 s of braking: generous bounds of 2 s and 3 m
        assert t_stop < 2.0 and x_stop < 3.0, (t_stop, x_stop)


def test_simulator_killed_controller_goes_stale_then_resumes_on_a_new_path(processes: Processes) -> None:
    _sim(processes, "simulator1")
    _ctl(processes)
    with Probe("kill_simulator_probe") as probe:
        odom = probe.record(Odometry, "/odom", keep=_odom_sample)
        cmds = probe.record(Float64MultiArray, "/wheel_torque_controller/commands", keep=lambda m: list(m.data))
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        stale_ticks = probe.record(
            DiagnosticArray, "/diagnostics", keep=lambda m: (diagnostic_values(m, "control") or {}).get("stale_ticks")
        )
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0 and len(odom) > 10, 60.0), processes.dump_logs()
        pub.publish(_line(20.0, 1.0))
        assert wait(lambda: status.last() == "tracking", 10.0), processes.dump_logs()
        assert wait(lambda: odom.last()[3] > 0.5, 10.0)
        sim = processes.get("simulator1").proc
        t_kill = time.monotonic()
        kill_ns = time.time_ns()
        sim.send_signal(signal.SIGKILL)
        assert sim.wait(timeout=10) == -signal.SIGKILL
        assert wait(lambda: status.last() == "stale_odometry", 5.0), (
            status.messages,
            processes.log("controller")[-1500:],
        )
        stale_after = next((t - kill_ns) * 1e-9 for t, st in status.received_after(kill_ns) if st == "stale_odometry")
        assert wait(lambda: cmds.last() is not None and not np.any(cmds.last()), 2.0)
        zero_after = next((t - kill_ns) * 1e-9 for t, c in cmds.received_after(kill_ns) if not np.any(c))
        time.sleep(0.5)
        assert all(not np.any(c) for c in cmds.since(t_kill + zero_after + 0.05))  # zero from then on
        assert processes.get("controller").proc.poll() is None
        assert wait(lambda: "zero torque: odometry or joint states" in processes.log("controller"), 10.0), (
            processes.log("controller")[-2000:]
        )
        print(f"simulator SIGKILL: controller stale after {stale_after * 1e3:.0f} ms, zero torque after "
              f"{zero_after * 1e3:.0f} ms (odom_timeout {ODOM_TIMEOUT * 1e3:.0f} ms)")
        # the same bound as for the simulator: timeout, one control period, delivery, the probe
        assert zero_after <= ODOM_TIMEOUT + 0.25 and stale_after <= ODOM_TIMEOUT + 0.25

        # A new simulator: a fresh vehicle at rest at the origin, metres behind the old path's reference.
        t_back = time.monotonic()
        _sim(processes, "simulator2")
        assert wait(lambda: len(odom) > 0 and odom.local_s[-1] > t_back, 60.0), processes.log("simulator2")
        # The controller discovers the new publishers 0.5 to 2 s after they appear: wait until its
        # diagnostics (1 s period) show that it reads fresh odometry (stale_ticks stops growing).
        def fresh() -> bool:
            samples = zip(stale_ticks.messages, stale_ticks.local_s, strict=False)
            ticks = [int(v) for v, t in samples if v is not None and t > t_back]
            return len(ticks) >= 2 and ticks[-1] == ticks[-2]

        assert wait(fresh, 20.0), (stale_ticks.messages[-5:], processes.log("controller")[-1500:])
        t_up = time.monotonic()
        time.sleep(1.0)
        back = np.array(cmds.since(t_back))
        peak_back = float(np.abs(back).max()) if len(back) else 0.0
        status_back = status.last()
        moved_back = math.hypot(odom.last()[1], odom.last()[2])
        print(
            f"simulator back: status {status_back!r}, {t_up - t_back:.1f} s after its start and 1 s later: "
            f"peak |tau| {peak_back:.2f} N m, "
            f"vehicle moved {moved_back:.3f} m without a new path"
        )
        # A new path from where the vehicle is now: control resumes on it.
        x_now, y_now = odom.last()[1], odom.last()[2]
        t_new = time.monotonic()
        pub.publish(make_path([(x_now, y_now, 0.0), (x_now, y_now + 1.0, 0.0)]))  # 1 m along +Y, untimed
        assert wait(lambda: "tracking" in status.since(t_new) or status.last() == "tracking", 10.0), status.messages
        assert wait(lambda: status.last() == "complete", 20.0), (status.messages, processes.log("controller")[-1500:])
        # The hold settles: with the ID law the error obeys e'' + kd e' + kp e = 0 (kp 3, kd 1),
        # decaying as exp(-t / 2): from ~1 m to 5 cm in about 6 s.
        aim = (x_now, y_now + 1.0)
        wait(lambda: math.hypot(odom.last()[1] - aim[0], odom.last()[2] - aim[1]) < 0.05, 20.0)
        end = odom.last()
        print(f"new path after the restart: vehicle at ({end[1]:.3f}, {end[2]:.3f}) m, {end[3]:.3f} m/s; "
              f"aim ({x_now:.3f}, {y_now + 1.0:.3f}) m")
        assert math.hypot(end[1] - x_now, end[2] - y_now - 1.0) < 0.05, end
        # When odometry came back the old path was over for this vehicle: its reference had run
        # on without it (1 m/s for the seconds of the outage). Resuming it pulls a fresh vehicle
        # towards a reference metres away, harder the longer the outage; the controller must
        # wait for a new path instead, leaving the vehicle where it is.
        assert status_back != "tracking", (
            f"the interrupted path was resumed on the new simulator's vehicle (moved {moved_back:.2f} m, "
            f"{peak_back:.1f} N m, before any new path)")
        assert moved_back < 0.01, moved_back


def test_recorder_killed_mid_run_loses_at_most_the_last_flush_and_recovers(
    processes: Processes, tmp_path: Path
) -> None:
    """Lock-step system with the recorder; SIGKILL the recorder while the vehicle drives.

    Bound (docs/bags.md): everything received more than flush_period before the kill is
    in the file. The probe's reception time stands in for the recorder's, plus a delivery
    margin of 1 s on a busy machine: every /odom stamp the probe saw more than
    flush_period + 1 s before the kill (middleware reception time at the probe) must be in
    the recovered bag, and the bag's stamps
    must be an unbroken run of lock-step periods (5 ms) from the first.
    """
    bag = tmp_path / "bag"
    _sim(processes, "simulator", "-p", "time_mode:=lockstep")
    _ctl(processes, "controller", "-p", "lockstep:=true", "-p", "use_sim_time:=true")
    with Probe("kill_recorder_probe") as probe:
        odom = probe.record(
            Odometry, "/odom", keep=lambda m: m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        )
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        processes.start("recorder", [executable("recorder"), "-o", str(bag), "--flush-period", str(FLUSH_PERIOD),
                                     "--status-period", "0", "/odom", "/wheel_torque_controller/commands"])
        assert processes.wait_for_log("recorder", "recording /odom", 60), processes.log("recorder")
        assert processes.wait_for_log("recorder", "recording /wheel_torque_controller/commands", 60), processes.log(
            "recorder"
        )
        pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: pub.get_subscription_count() > 0, 60.0)
        # The subscription is matched some time after it is created; the waiting simulator
        # republishes its initial state every 0.5 s, so after 1 s the recorder has it.
        time.sleep(1.0)
        pub.publish(make_path([(0.0, 0.0, 0.0), (50.0, 0.0, 0.0)]))
        assert wait(lambda: status.last() == "tracking", 10.0), processes.dump_logs()
        time.sleep(3.0)
        rec = processes.get("recorder").proc
        kill_ns = time.time_ns()
        rec.send_signal(signal.SIGKILL)
        assert rec.wait(timeout=10) == -signal.SIGKILL
        n_before = len(odom)
        time.sleep(1.0)
        # the system did not notice: still stepping
        assert len(odom) > n_before + 20
        assert all(processes.get(n).proc.poll() is None for n in ("simulator", "controller"))
        # reception times by the middleware (system clock), not when the probe's Python got to them
        with probe.lock:
            pairs = list(zip(odom.messages, odom.received_ns, strict=False))
        must = {s for s, t in pairs if t < kill_ns - (FLUSH_PERIOD + 1.0) * 1e9}
        seen_before_kill = {s for s, t in pairs if t < kill_ns}

    with pytest.raises(BagTruncatedError, match="recorder --recover"):  # a killed recorder's bag is not complete
        BagReader(bag).open()
    r = subprocess.run(
        [executable("recorder"), "--recover", str(bag)], capture_output=True, text=True, timeout=60, check=False
    )
    assert r.returncode == 0, r.stdout + r.stderr
    with BagReader(bag) as reader:
        stamps = read_odometry(reader).stamp_ns
        n_cmd = reader.topics["/wheel_torque_controller/commands"].message_count
    unique = np.unique(stamps)
    steps = np.diff(unique)
    assert np.all(steps == 5_000_000), np.unique(steps)  # an unbroken run of 5 ms lock-step states
    missing = must - set(unique.tolist())
    lost = len(seen_before_kill - set(unique.tolist()))
    print(f"recorder SIGKILL: {len(unique)} states and {n_cmd} commands recovered; "
          f"{lost} of {len(seen_before_kill)} states the probe saw before the kill are not in the bag "
          f"(flush period {FLUSH_PERIOD} s)")
    assert not missing, f"{len(missing)} states older than flush_period + 1 s are missing"
    assert len(must) > 50

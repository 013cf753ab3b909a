"""Reliability: bad torque commands at the simulator.

The simulator runs (wall time, ``diagnostics_period`` 0.2 s) alone for the whole
module; the probe in the test process is the controller: it publishes torque commands
(a 50 Hz timer repeating the command the test sets, or bursts from the test thread)
and records ``/joint_states`` (the effort of a wheel joint is the torque the simulator
applied in its last physics step; with the wheel speed), ``/odom`` and ``/diagnostics``
(the simulator's counters). Each test starts from rest (``/simulator/reset``).

Once a command is ``command_timeout`` (0.25 s) old the simulator drops it and brakes:
each wheel gets ``-brake_gain * omega`` clipped to ``+-brake_torque`` (1 N m s/rad,
2 N m), exactly zero once the wheel is below 1e-3 rad/s (docs/ros_interface.md). So
"no command in force" shows as efforts that are the brake law of the wheel speeds, and
then zeros.

The wheel motors' envelope (docs/model.md, "Actuators"): stall torque ``torque_limit``
10 N m, no-load speed ``wheel_speed_limit`` 75 rad/s; a driving torque is clamped to
``10 (1 - |omega| / 75)`` N m at every physics step, a braking one to 10 N m.

The fail-safe cases (a reset announced on ``simulator/resets``, the speed warning) run on a
second simulator of their own in the namespace ``/fresh`` (node-qualified overrides there,
``.inf`` for ``wheel_speed_limit``), so that they do not disturb the shared one.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import CONFIG, Processes, executable
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from reliability_common import LATCHED, Probe, diagnostic_values, wait
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt32
from std_srvs.srv import Trigger

from asoc_ugv_sim.actuators import MotorLimits

N_CASTERS = 4
TORQUE_LIMIT = 10.0  # [N m] the simulator's default torque_limit (stall torque)
WHEEL_SPEED_LIMIT = 75.0  # [rad/s] the simulator's default wheel_speed_limit (no-load speed)
WHEEL_RADIUS = 0.08  # [m] Table II
MOTOR = MotorLimits(TORQUE_LIMIT, WHEEL_SPEED_LIMIT)
BRAKE_TORQUE = 2.0  # [N m] the simulator's default brake_torque
BRAKE_GAIN = 1.0  # [N m s/rad] the simulator's default brake_gain
COMMAND_TIMEOUT = 0.25  # [s] the simulator's default command_timeout


def _group(tmp_path_factory: pytest.TempPathFactory, name: str) -> Processes:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return Processes(tmp_path_factory.mktemp(name), env)




@dataclass
class Sim:
    group: Processes
    probe: Probe
    pub: object
    joints: object
    odom: object
    diag: object
    reset_client: object
    command: list[float] | None = None

    def set_command(self, values: list[float] | None) -> None:
        with self.probe.lock:
            self.command = values

    def log(self) -> str:
        return self.group.log("simulator")

    def alive(self) -> bool:
        return self.group.get("simulator").proc.poll() is None

    def effort_since(self, t: float) -> np.ndarray:
        return np.array([e for e, _ in self.joints.since(t)])

    def odom_speed(self) -> float:
        return float(self.odom.last()[1])

    def reset(self) -> None:
        """At rest at the origin, no command in force (the service drops it)."""
        self.set_command(None)
        time.sleep(0.05)
        future = self.reset_client.call_async(Trigger.Request())
        assert wait(future.done, 10.0), "no answer from /simulator/reset"
        assert future.result().success
        assert self.wait_effort([0.0] * 8, 5.0)

    def wait_braked_then_zero(self, t_ns: int, timeout: float = 8.0) -> tuple[float, float]:
        """After ``t_ns`` (system clock): efforts follow the brake law until they are all zero.

        Returns (t_brake, t_zero) [s after t_ns], from the middleware reception times.
        """
        assert self.wait_effort([0.0] * 8, timeout), self.joints.last()
        t_brake = t_zero = None
        with self.probe.lock:
            samples = self.joints.received_after(t_ns)
        for ts, (e_raw, w_raw) in samples:
            e, w = np.asarray(e_raw), np.asarray(w_raw)
            if t_brake is None and _is_brake(e, w):
                t_brake = (ts - t_ns) * 1e-9
            if t_zero is None and not np.any(e):
                t_zero = (ts - t_ns) * 1e-9
        assert t_zero is not None
        return (t_zero if t_brake is None else t_brake), t_zero

    def counters(self) -> dict[str, float]:
        msg = self.diag.last()
        values = diagnostic_values(msg, "physics") if msg is not None else None
        return {k: float(v) for k, v in (values or {}).items() if k != "time_mode"}

    def wait_counter(self, key: str, above: float, timeout: float = 5.0) -> float:
        wait(lambda: self.counters().get(key, -1) > above, timeout)
        return self.counters().get(key, -1)

    def wait_effort(self, values: list[float], timeout: float = 5.0) -> bool:
        want = np.asarray(values)
        return wait(lambda: self.joints.last() is not None and np.array_equal(self.joints.last()[0], want), timeout)


def _is_brake(effort: np.ndarray, omega: np.ndarray) -> bool:
    """Efforts are the brake law of the wheel speeds: -gain * omega clipped, zero below 1e-3 rad/s.

    The effort is that of the last physics step (1 ms) and the speed that of the state
    after it, so the unsaturated part matches to the speed change of one step.
    """
    expected = np.clip(-BRAKE_GAIN * np.where(np.abs(omega) < 1e-3, 0.0, omega), -BRAKE_TORQUE, BRAKE_TORQUE)
    return (
        bool(np.any(effort))
        and bool(np.all(np.abs(effort - expected) < 0.05))
        and bool(np.all(np.abs(effort) <= BRAKE_TORQUE))
    )


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sim]:
    group = _group(tmp_path_factory, "sim_logs")
    probe = Probe("commands_probe")
    try:
        group.start("simulator", [executable("simulator"), "--ros-args", "--params-file", str(CONFIG),
                                  "-p", "diagnostics_period:=0.2"])
        joints = probe.record(JointState, "/joint_states",
                              keep=lambda m: (list(m.effort)[N_CASTERS:], list(m.velocity)[N_CASTERS:]))
        odom = probe.record(
            Odometry,
            "/odom",
            keep=lambda m: (m.pose.pose.position.x, math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)),
        )
        diag = probe.record(DiagnosticArray, "/diagnostics",
                            keep=lambda m: m if diagnostic_values(m, "physics") is not None else None)
        pub = probe.publisher(Float64MultiArray, "/wheel_torque_controller/commands")
        reset_client = probe.node.create_client(Trigger, "/simulator/reset")
        s = Sim(group, probe, pub, joints, odom, diag, reset_client)
        msg = Float64MultiArray()

        def tick() -> None:
            if s.command is not None:
                msg.data = [float(v) for v in s.command]
                pub.publish(msg)

        probe.timer(0.02, tick)
        ok = wait(lambda: len(joints) > 20 and pub.get_subscription_count() > 0 and s.counters()
                  and reset_client.service_is_ready(), 60.0)
        assert ok, group.dump_logs()
        yield s
    finally:
        probe.close()
        group.stop_all()


def _diag_last(sim: Sim) -> None:
    # keep only the simulator's DiagnosticArrays in the record (the keep() above maps others to None)
    with sim.probe.lock:
        pairs = [(m, t) for m, t in zip(sim.diag.messages, sim.diag.local_s, strict=False) if m is not None]
        sim.diag.messages[:] = [m for m, _ in pairs]
        sim.diag.local_s[:] = [t for _, t in pairs]


def _apply_good(sim: Sim, value: float = 1.0) -> list[float]:
    sim.reset()
    good = [value] * (2 * N_CASTERS)
    sim.set_command(good)
    assert sim.wait_effort(good), (sim.joints.last(), sim.log()[-1500:])
    return good


@pytest.mark.parametrize("length", [0, 3, 9])
def test_torque_command_of_wrong_length_is_rejected_and_counted(sim: Sim, length: int) -> None:
    _apply_good(sim)
    _diag_last(sim)
    before = sim.counters()["commands_rejected_length"]
    warned = sim.log().count(f"expected 8 torques, got {length}")
    t = time.monotonic()
    t_ns = time.time_ns()
    sim.set_command([5.0] * length)
    # The rejected commands do not refresh the timeout: the last good one ends after 0.25 s,
    # then the brake, then zero.
    t_brake, _ = sim.wait_braked_then_zero(t_ns)
    assert t_brake <= COMMAND_TIMEOUT + 0.25, t_brake
    efforts = sim.effort_since(t)
    assert not np.any(efforts == 5.0)  # never applied
    assert sim.wait_counter("commands_rejected_length", before) > before
    assert wait(lambda: sim.log().count(f"expected 8 torques, got {length}") > warned, 5.0), sim.log()[-1500:]
    sim.set_command(None)
    assert sim.alive()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_command_is_rejected_and_counted(sim: Sim, bad: float) -> None:
    _apply_good(sim, 2.0)
    _diag_last(sim)
    before = sim.counters()["commands_rejected_nonfinite"]
    t = time.monotonic()
    t_ns = time.time_ns()
    cmd = [3.0] * 8
    cmd[5] = bad
    sim.set_command(cmd)
    t_brake, _ = sim.wait_braked_then_zero(t_ns)
    assert t_brake <= COMMAND_TIMEOUT + 0.25, t_brake
    efforts = sim.effort_since(t)
    assert np.isfinite(efforts).all() and not np.any(efforts == 3.0)
    assert sim.wait_counter("commands_rejected_nonfinite", before) > before
    # the warning is throttled to one a second: wait for it
    assert wait(lambda: f"torque 5 is {bad!r}" in sim.log(), 3.0), sim.log()[-1500:]
    sim.set_command(None)
    assert sim.alive()


def test_absurd_torque_is_clamped_to_the_motor_envelope_and_counted(sim: Sim) -> None:
    """Values beyond the envelope are clamped at every step (driving: 10 (1 - |w|/75) N m), counted, warned about."""
    sim.reset()
    _diag_last(sim)
    before = sim.counters()
    cmd = [1e9, -1e9, 1e300, -5e2, 1.0, -1.0, 0.0, 10.0 + 1e-9]
    t = time.monotonic()
    sim.set_command(cmd)
    assert wait(lambda: len(sim.joints.since(t)) > 30 and np.any(sim.joints.last()[0]), 5.0), sim.joints.last()
    time.sleep(0.3)
    sim.set_command(None)
    with sim.probe.lock:
        samples = [(np.asarray(e), np.asarray(w)) for e, w in sim.joints.since(t)]
    applied = [(e, w) for e, w in samples if np.any(e)][:20]  # under the command (before its timeout)
    assert applied, samples[:5]
    for effort, omega in applied:
        # the effort is the last 1 ms step's torque, the speed the state after it: one step of speed change
        assert np.all(np.abs(effort - MOTOR.clamp(np.asarray(cmd), omega)) < 0.1), (effort, omega)
    assert np.array_equal(np.sign(applied[0][0]), np.sign(cmd))
    after = sim.counters()
    clamped = after["torque_values_clamped"] - before["torque_values_clamped"]
    accepted = after["commands_accepted"] - before["commands_accepted"]
    # the four absurd values of every command at least (the 10 N m one too at any speed), at 50 Hz
    assert accepted > 0
    assert 4 * accepted <= clamped <= 8 * accepted, (clamped, accepted)
    assert wait(lambda: "torque command clamped to the motor limits (stall torque 10 N m, no-load speed 75 rad/s)"
                in sim.log(), 10.0), sim.log()[-2000:]
    sim.reset()
    assert sim.alive()


def test_absurd_torque_on_every_wheel_stays_below_the_no_load_speed(sim: Sim) -> None:
    """1e12 N m on all eight wheels for 2 s (it reached 122 m/s in 0.2 s with the old 100 N m clamp alone)."""
    sim.reset()
    t = time.monotonic()
    sim.set_command([1e12] * 8)
    time.sleep(2.0)
    sim.set_command(None)
    with sim.probe.lock:
        speeds = [m[1] for m in sim.odom.since(t)]
    top = max(speeds)
    t_half = next((i for i, v in enumerate(speeds) if v > 3.0), None)
    print(f"1e12 N m on every wheel: {top:.3f} m/s at most over 2 s (no-load speed "
          f"{WHEEL_SPEED_LIMIT * WHEEL_RADIUS:g} m/s), 3 m/s after {t_half} states of 10 ms")
    assert top <= WHEEL_SPEED_LIMIT * WHEEL_RADIUS * 1.001, top
    assert top > 0.9 * WHEEL_SPEED_LIMIT * WHEEL_RADIUS, top  # it did drive, up to near the no-load speed
    assert "exceeds max_speed_warning" not in sim.log()  # 6 m/s < 10 m/s
    sim.reset()
    assert sim.alive()


def test_two_publishers_on_the_command_topic_are_named_in_a_warning(sim: Sim) -> None:
    """A second controller feeding the same vehicle: the simulator warns once, naming both nodes."""
    sim.reset()
    sim.set_command([0.5] * 8)
    other = Probe("commands_probe_b")
    try:
        pub = other.publisher(Float64MultiArray, "/wheel_torque_controller/commands")
        msg = Float64MultiArray(data=[-0.5] * 8)
        other.timer(0.02, lambda: pub.publish(msg))
        text = "2 publishers on /wheel_torque_controller/commands: /commands_probe, /commands_probe_b"
        assert wait(lambda: text in sim.log(), 10.0), sim.log()[-2000:]
        assert wait(lambda: sim.counters().get("command_publishers") == 2.0, 5.0), sim.counters()
        time.sleep(0.5)  # more diagnostics periods: still one warning for this pair
        assert sim.log().count(text) == 1
    finally:
        other.close()
        sim.set_command(None)
    assert wait(lambda: sim.counters().get("command_publishers") == 1.0, 10.0), sim.counters()
    sim.reset()
    assert sim.alive()


def test_reset_is_announced_latched_and_the_speed_warning_fires(tmp_path_factory: pytest.TempPathFactory) -> None:
    """A simulator of its own (``/fresh``): two resets -> a late subscriber of simulator/resets gets 2.

    Also: with ``wheel_speed_limit:=.inf`` and ``max_speed_warning:=1.0`` (node-qualified, under a
    namespace) 10 N m on every wheel passes 1 m/s in about 0.05 s, and the warning says so.
    """
    group = _group(tmp_path_factory, "fresh_logs")
    probe = Probe("fresh_probe")
    try:
        group.start("simulator", [executable("simulator"), "--ros-args", "--params-file", str(CONFIG),
                                  "-r", "__ns:=/fresh", "-p", "simulator:wheel_speed_limit:=.inf",
                                  "-p", "simulator:max_speed_warning:=1.0", "-p", "simulator:diagnostics_period:=0.2"])
        pub = probe.publisher(Float64MultiArray, "/fresh/wheel_torque_controller/commands")
        client = probe.node.create_client(Trigger, "/fresh/simulator/reset")
        assert wait(lambda: client.service_is_ready() and pub.get_subscription_count() > 0, 60.0), group.dump_logs()
        first = probe.record(UInt32, "/fresh/simulator/resets", LATCHED, keep=lambda m: m.data)
        assert wait(lambda: first.last() == 0, 10.0), first.messages  # 0 at the start
        for _ in range(int(0.6 / 0.02)):  # 10 N m, all wheels, 0.6 s: beyond 1 m/s
            pub.publish(Float64MultiArray(data=[TORQUE_LIMIT] * 8))
            time.sleep(0.02)
        assert wait(lambda: "exceeds max_speed_warning 1 m/s" in group.log("simulator"), 5.0), group.log("simulator")
        for _ in range(2):
            future = client.call_async(Trigger.Request())
            assert wait(future.done, 10.0)
            assert future.result().success
        late = probe.record(UInt32, "/fresh/simulator/resets", LATCHED, keep=lambda m: m.data)
        assert wait(lambda: late.last() == 2, 10.0), late.messages
        assert late.messages == [2]  # depth 1: only the latest count
        diag = probe.record(DiagnosticArray, "/fresh/diagnostics",
                            keep=lambda m: diagnostic_values(m, "physics"))
        assert wait(lambda: diag.last() is not None and diag.last().get("resets") == "2", 10.0), diag.last()
    finally:
        probe.close()
        group.stop_all()


def test_no_torque_command_times_out_to_the_brake_then_zero(sim: Sim) -> None:
    """Commands stop: once the last is command_timeout old the simulator brakes, then holds at zero."""
    _apply_good(sim, 4.0)
    _diag_last(sim)
    timeouts = sim.counters()["command_timeouts"]
    time.sleep(0.2)
    sim.set_command(None)
    t_stop = time.time_ns()  # the last command went out at most one timer period (0.02 s) before
    speed0 = sim.odom_speed()
    t_brake, t_zero = sim.wait_braked_then_zero(t_stop)
    print(f"no command: brake {t_brake * 1e3:.0f} ms after the last command (command_timeout 250 ms), "
          f"wheels stand {t_zero:.2f} s after it (from {speed0:.2f} m/s)")
    # timeout 0.25 s, plus one publish period (10 ms), delivery and the probe's own scheduling
    assert COMMAND_TIMEOUT - 0.03 <= t_brake <= COMMAND_TIMEOUT + 0.25, t_brake
    assert sim.wait_counter("command_timeouts", timeouts) > timeouts
    assert wait(lambda: "no torque command for 0.25 s" in sim.log(), 3.0), sim.log()[-1500:]
    assert sim.alive()


def test_burst_of_commands_far_faster_than_physics(sim: Sim) -> None:
    """5000 commands as fast as the probe can publish (>> the 1000 Hz physics rate).

    The simulator takes what reaches it (its queue is keep-last 10), applies the latest,
    keeps its physics and publishing going (no gap in /odom beyond the command timeout)
    and ends on the last command of the burst, then times out to zero.
    """
    sim.reset()
    _diag_last(sim)
    accepted = sim.counters()["commands_accepted"]
    msg = Float64MultiArray()
    t0 = time.monotonic()
    k_odom = len(sim.odom)
    n = 5000
    for k in range(n):
        msg.data = [k * 1e-3] * 8
        sim.pub.publish(msg)
    burst = time.monotonic() - t0
    last = [(n - 1) * 1e-3] * 8
    assert sim.wait_effort(last, timeout=2.0), sim.joints.last()
    sim.wait_braked_then_zero(time.time_ns())
    time.sleep(0.3)
    got = sim.counters()["commands_accepted"] - accepted
    gaps = np.diff(np.array(sim.odom.received_ns[k_odom:])) * 1e-9
    rtf = sim.counters()["real_time_factor"]
    print(f"burst: {n} commands in {burst:.3f} s ({n / burst:.0f}/s), {got:.0f} accepted, "
          f"largest /odom gap {gaps.max() * 1e3:.0f} ms, real-time factor after {rtf:.2f}")
    assert 0 < got <= n
    assert gaps.max() < COMMAND_TIMEOUT
    assert sim.alive()



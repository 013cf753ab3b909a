"""A fleet in one simulator (``asoc_ugv_sim.fleet``, ``SimulatorNode`` with ``vehicles``) and lock-step decimation.

The ROS-free part: the slot's compiled step equals the single-vehicle path it replaced (the
motor clamp of ``CommandGate.limit_step``, ``AsocModel.step``, the wheel odometry), bit for bit;
lock-step waits for every vehicle. The node, in-process: per-vehicle names under each namespace,
one /clock, frames prefixed by the namespace, initial poses, and /tf and /wheel_odom decimated
in lock-step by default.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from conftest import count_publishes
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt32
from tf2_msgs.msg import TFMessage

from asoc_ugv_control.controller_node import ControllerConfig
from asoc_ugv_sim import AsocModel, VehicleParams
from asoc_ugv_sim.cdr_templates import joint_state_template, odometry_template
from asoc_ugv_sim.command_gate import CommandGate
from asoc_ugv_sim.fleet import Fleet, MotorSettings, VehicleSlot, fleet_poses, vehicle_namespaces
from asoc_ugv_sim.model import wrap_angle
from asoc_ugv_sim.params import ParameterError, load_params_section
from asoc_ugv_sim.simulator_node import SimulatorConfig, SimulatorNode
from asoc_ugv_sim.wheel_odometry import WheelOdometry

CONFIG = Path(__file__).resolve().parents[2] / "config" / "asoc_ugv.yaml"
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
MOTOR = MotorSettings(10.0, 75.0, 250.0, 2.0, 1.0)


def test_namespaces_and_poses_are_checked() -> None:
    assert vehicle_namespaces([]) == ("",)
    assert vehicle_namespaces(["robot1", "/robot2", "fleet/r_3/"]) == ("robot1", "robot2", "fleet/r_3")
    for bad in (["robot1", "/robot1"], ["1robot"], ["a b"], [""]):
        with pytest.raises(ParameterError, match=r"^vehicles: "):
            vehicle_namespaces(bad)
    assert fleet_poses([], 2, (1.0, 2.0, 0.5)) == [(1.0, 2.0, 0.5)] * 2
    assert fleet_poses([0, 1, 2, 3, 4, 5], 2, (0.0, 0.0, 0.0)) == [(0.0, 1.0, 2.0), (3.0, 4.0, 5.0)]
    with pytest.raises(ParameterError, match=r"^initial_poses: expected 3 values .* 6 in all, got 4"):
        fleet_poses([0, 1, 2, 3], 2, (0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match=r"^initial_poses: "):
        SimulatorConfig(vehicles=("a", "b"), initial_poses=(0.0, 0.0, 0.0))
    cfg = SimulatorConfig(vehicles=("robot1",), tf_frame_prefix="fleet")
    assert cfg.vehicle_prefix("robot1") == "fleet/robot1/"
    assert SimulatorConfig().vehicle_prefix("") == ""


def test_decimation_defaults_by_time_mode() -> None:
    assert SimulatorConfig().every(0) == 1  # wall: every state, as before
    assert SimulatorConfig(time_mode="sim").every(0) == 1
    assert SimulatorConfig(time_mode="lockstep").every(0) == 4  # 20 ms at 5 ms periods
    assert SimulatorConfig(time_mode="lockstep", lockstep_period=0.001).every(0) == 20
    assert SimulatorConfig(time_mode="lockstep").every(1) == 1
    assert ControllerConfig().reference_every == 1
    assert ControllerConfig(lockstep=True).reference_every == 4
    assert ControllerConfig(lockstep=True, reference_decimation=2).reference_every == 2


@pytest.mark.parametrize("no_load_speed", [75.0, 4.0, math.inf])
def test_slot_step_equals_the_single_vehicle_path_bit_for_bit(no_load_speed: float) -> None:
    # What the simulator did per physics step before the fleet: the gate's clamp at the wheel
    # speeds of the step, one AsocModel.step, the odometry from the increments and swivel angles.
    model = AsocModel(VehicleParams.table2())
    motor = MotorSettings(3.0, no_load_speed, 250.0, 2.0, 1.0)
    slot = VehicleSlot(model, "r", (0.5, -1.0, 0.3), swivel=0.2, motor=motor, dt=1e-3, max_substeps=5)
    x = slot.x0.copy()
    gate = CommandGate(2 * model.n, motor.torque_limit, motor.wheel_speed_limit)
    odo = WheelOdometry(model.params)
    odo.reset(model.split(x)[0])
    rng = np.random.default_rng(4)
    for _ in range(40):
        tau = rng.uniform(-4.0, 4.0, 2 * model.n)
        for _ in range(5):
            limited = gate.limit_step(tau, lambda x=x: model.caster_rates(x)[1]).copy()
            x_prev = x.copy()
            model.step(x, limited, 1e-3)
            pose0, _, alpha0, wheels0 = model.split(x_prev)
            pose, _, alpha, wheels = model.split(x)
            odo.update(wheels - wheels0, alpha0 - pose0[2], alpha - pose[2], 1e-3)
        slot.advance(tau, 5)
        assert np.array_equal(slot.x, x)
        assert np.array_equal(slot.applied, limited)
        assert np.array_equal(slot.odometry.pose, odo.pose)
        assert np.array_equal(slot.odometry.velocity, odo.velocity)


def test_lockstep_waits_for_every_vehicle() -> None:
    model = AsocModel(VehicleParams.table2())
    fleet = Fleet(model, ("a", "b"), [(0.0, 0.0, 0.0), (0.0, 2.0, 0.0)], dt=1e-3, swivel=0.0, motor=MOTOR,
                  substeps=5)
    tau = np.full(2 * model.n, 0.5)
    assert not fleet.lockstep_command(0, tau)
    assert [s.name for s in fleet.waiting()] == ["b"]
    assert not fleet.lockstep_command(0, tau)  # the same vehicle again: still waiting for b
    assert fleet.lockstep_command(1, None)  # b's command rejected: zero torque for it
    fleet.run_period()
    assert fleet.k == 5
    assert [s.name for s in fleet.waiting()] == ["a", "b"]
    a, b = fleet.slots
    assert a.state[1][0] > 0.0  # a drove forward
    assert np.array_equal(b.x, b.x0)  # b stood (zero torque)
    b.reset()
    assert b.resets == 1


def test_templates_equal_rclpy_messages() -> None:
    from rclpy.serialization import deserialize_message

    msg = deserialize_message(odometry_template("r/").fill(5_000_000_123, [1, 2, 0.1, 0.99, 3, 4, 5]), Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == ("r/odom", "r/base_link")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 123)
    assert (msg.pose.pose.position.x, msg.pose.pose.orientation.w, msg.twist.twist.angular.z) == (1.0, 0.99, 5.0)
    joints = deserialize_message(joint_state_template(2).fill(7, np.arange(18.0)), JointState)
    assert list(joints.position) == [0, 1, 2, 3, 4, 5] and list(joints.effort) == [12, 13, 14, 15, 16, 17]




def test_fleet_node_names_lockstep_and_decimation(context: Context) -> None:
    vehicle = load_params_section(CONFIG)["vehicle"]
    overrides = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    overrides += [Parameter("time_mode", value="lockstep"), Parameter("log_period", value=0.0),
                  Parameter("vehicles", value=["robot1", "robot2"]),
                  Parameter("initial_poses", value=[0.0, 0.0, 0.0, 1.0, 2.0, 0.5])]
    sim = SimulatorNode(context=context, parameter_overrides=overrides)
    probe = rclpy.create_node("probe", context=context)
    got: dict[str, list[Any]] = {k: [] for k in ("odom1", "odom2", "tf", "clock", "wheel1", "resets1", "desc2")}
    probe.create_subscription(Odometry, "/robot1/odom", got["odom1"].append, DEEP)
    probe.create_subscription(Odometry, "/robot2/odom", got["odom2"].append, DEEP)
    probe.create_subscription(Odometry, "/robot1/wheel_odom", got["wheel1"].append, DEEP)
    probe.create_subscription(TFMessage, "/tf", got["tf"].append, DEEP)
    probe.create_subscription(Clock, "/clock", got["clock"].append, DEEP)
    probe.create_subscription(UInt32, "/robot1/simulator/resets", got["resets1"].append, LATCHED)
    probe.create_subscription(String, "/robot2/robot_description", got["desc2"].append, LATCHED)
    cmd1 = probe.create_publisher(Float64MultiArray, "/robot1/wheel_torque_controller/commands", 10)
    cmd2 = probe.create_publisher(Float64MultiArray, "/robot2/wheel_torque_controller/commands", 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(probe)

    def spin_until(cond: Any, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            executor.spin_once(timeout_sec=0.02)
            assert time.monotonic() < deadline, {k: len(v) for k, v in got.items()}

    try:
        names = dict(sim.get_topic_names_and_types())
        for topic in ("/robot1/odom", "/robot2/joint_states", "/robot2/wheel_odom", "/robot1/simulator/resets",
                      "/robot2/robot_description", "/clock", "/tf", "/tf_static", "/diagnostics"):
            assert topic in names, sorted(names)
        assert "/odom" not in names
        services = dict(sim.get_service_names_and_types())
        assert {"/robot1/simulator/reset", "/robot2/simulator/reset"} <= set(services)
        assert probe.count_publishers("/clock") == 1
        spin_until(lambda: cmd1.get_subscription_count() and cmd2.get_subscription_count() and got["odom2"]
                   and got["desc2"] and got["resets1"])
        first2 = got["odom2"][0]
        assert first2.header.frame_id == "robot2/odom" and first2.child_frame_id == "robot2/base_link"
        assert (first2.pose.pose.position.x, first2.pose.pose.position.y) == (1.0, 2.0)
        assert "robot2/base_link" in got["desc2"][0].data
        tau = Float64MultiArray(data=[0.5] * 8)
        periods = 12
        for k in range(periods):
            cmd1.publish(tau)
            end = time.monotonic() + 0.05
            while time.monotonic() < end:  # robot1 alone does not step the fleet
                executor.spin_once(timeout_sec=0.01)
            assert sim.fleet.periods == k
            cmd2.publish(tau)
            spin_until(lambda k=k: sim.fleet.periods == k + 1 and len({_stamp(m) for m in got["odom2"]}) > k + 1)
        spin_until(lambda: len({_stamp(m) for m in got["odom1"]}) > periods and len(got["clock"]) > periods
                   and len({_stamp(m.transforms[0]) for m in got["tf"]}) > periods // 4)
        x1, x2 = (sim.fleet.slots[i].state[0] for i in range(2))
        assert x1[0] > 0.0 and x2[0] > 1.0 and x2[1] == pytest.approx(2.0 + math.tan(0.5) * (x2[0] - 1.0))
        # one /clock per state, /tf and /wheel_odom every 4th state (lock-step default), every state on /odom
        states = {_stamp(m) for m in got["odom1"]}
        assert {m.clock.sec * 10**9 + m.clock.nanosec for m in got["clock"]} == states
        tf_stamps = {_stamp(m.transforms[0]) for m in got["tf"]}
        assert tf_stamps == {s for s in states if s % 20_000_000 == 0}
        assert {_stamp(m) for m in got["wheel1"]} == tf_stamps
        frames = {t.child_frame_id.split("/")[0] for m in got["tf"] for t in m.transforms}
        assert frames == {"robot1", "robot2"}
    finally:
        executor.shutdown(timeout_sec=1.0)
        sim.destroy_node()
        probe.destroy_node()


def test_auxiliary_topics_are_not_built_while_nobody_subscribes(context: Context) -> None:
    # /clock, /tf and /wheel_odom are volatile: with no subscription a message is lost anyway, so
    # the simulator does not build it (the lockstep runner's controllers take no /clock); a
    # subscription that comes gets them from then on
    vehicle = load_params_section(CONFIG)["vehicle"]
    overrides = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    overrides += [Parameter("time_mode", value="lockstep"), Parameter("log_period", value=0.0),
                  Parameter("tf_decimation", value=1), Parameter("wheel_odom_decimation", value=1)]
    sim = SimulatorNode(context=context, parameter_overrides=overrides)
    out = sim.outputs[0]
    sent = count_publishes({"clock": sim._pub_clock, "tf": out.tf._pub, "wheel": out.pub_wheel_odom})  # type: ignore[union-attr]
    probe = rclpy.create_node("probe", context=context)
    try:
        tau = Float64MultiArray(data=[0.5] * 8)
        for _ in range(5):
            sim._on_command(0, tau)
        assert sim.fleet.periods == 5 and sent == {"clock": 0, "tf": 0, "wheel": 0}
        got: list[Any] = []
        probe.create_subscription(TFMessage, "/tf", got.append, DEEP)
        probe.create_subscription(Clock, "/clock", got.append, DEEP)
        probe.create_subscription(Odometry, "/wheel_odom", got.append, DEEP)
        deadline = time.monotonic() + 30.0
        while not all(p.get_subscription_count() for p in (sim._pub_clock, out.tf._pub, out.pub_wheel_odom)):  # type: ignore[union-attr]
            assert time.monotonic() < deadline
            time.sleep(0.02)
        for _ in range(5):
            sim._on_command(0, tau)
        assert sent == {"clock": 5, "tf": 5, "wheel": 5}
    finally:
        sim.destroy_node()
        probe.destroy_node()


def _stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _random_state(slot: VehicleSlot, rng: np.random.Generator) -> None:
    """Put ``slot`` in a random state (wide poses, headings and wheel angles) with a random applied torque."""
    model, n = slot.model, slot.model.n
    slot.x[:] = model.initial_state(pose=tuple(rng.normal(scale=20.0, size=3)), velocity=tuple(rng.normal(size=3)),
                                    caster_headings=rng.normal(scale=20.0, size=n))
    slot.x[6 + n:] = rng.normal(scale=50.0, size=2 * n)
    slot.applied = rng.normal(size=2 * n)


def test_joint_values_are_the_models_rates_bit_for_bit() -> None:
    """The fused kernel of /joint_states against caster_rates and the numpy slices it replaced."""
    model = AsocModel(VehicleParams.table2())
    n = model.n
    slot = VehicleSlot(model, "", (0.0, 0.0, 0.0), swivel=0.0, motor=MOTOR, dt=1e-3, max_substeps=5)
    rng = np.random.default_rng(9)
    for _ in range(200):
        _random_state(slot, rng)
        alpha_dot, omega = model.caster_rates(slot.x)
        pose, vel, alpha, wheels = model.split(slot.x)
        expected = np.concatenate([wrap_angle(alpha - pose[2]), wheels, alpha_dot - vel[2], omega, np.zeros(n),
                                   slot.applied])
        assert np.array_equal(slot.joint_values().view(np.int64), expected.view(np.int64))
        got_ad, got_om = slot.rates()
        assert np.array_equal(got_ad, alpha_dot)
        assert np.array_equal(got_om, omega)
        assert not got_om.flags.writeable


def test_state_messages_written_in_place_are_the_python_fills_byte_for_byte() -> None:
    """The compiled writer of /joint_states and /odom against the templates' fill of the Python values."""
    from asoc_ugv_sim.vehicle_output import _odometry_values  # (the Python writer it replaced)

    model = AsocModel(VehicleParams.table2())
    n = model.n
    slot = VehicleSlot(model, "", (0.0, 0.0, 0.0), swivel=0.0, motor=MOTOR, dt=1e-3, max_substeps=5)
    js, odom = joint_state_template(n), odometry_template("r/")  # (one of each: the padding bytes are the template's)
    rng = np.random.default_rng(13)
    for k in range(200):
        _random_state(slot, rng)
        stamp = 1_000_000_007 * k
        slot.write_state_messages(js.fields, odom.fields)
        got = js.stamped(stamp), odom.stamped(stamp)
        (x, y, phi), (vx, vy, w) = slot.state[0], slot.state[1]
        c, s = math.cos(phi), math.sin(phi)
        odom_values = _odometry_values(np.empty(7), (x, y, phi), (c * vx + s * vy, -s * vx + c * vy, w))
        assert got == (js.fill(stamp, slot.joint_values()), odom.fill(stamp, odom_values))
        _, omega = model.caster_rates(slot.x)
        assert np.array_equal(slot.wheel_speeds(), omega)  # (the rates kept for the command check)


def test_wheel_odometry_read_late_is_the_same_as_read_every_period() -> None:
    model = AsocModel(VehicleParams.table2())
    every = VehicleSlot(model, "", (0.0, 0.0, 0.0), swivel=0.0, motor=MOTOR, dt=1e-3, max_substeps=5)
    late = VehicleSlot(model, "", (0.0, 0.0, 0.0), swivel=0.0, motor=MOTOR, dt=1e-3, max_substeps=5)
    rng = np.random.default_rng(5)
    for k in range(30):
        tau = rng.uniform(-3.0, 3.0, 2 * model.n)
        every.advance(tau, 5, 5 * k)
        _ = every.odometry.pose  # read after every period (as the simulator does)
        late.advance(tau, 5, 5 * k)  # never read until the end: each advance takes the last one in first
    assert np.array_equal(late.odometry.pose, every.odometry.pose)
    assert np.array_equal(late.odometry.velocity, every.odometry.velocity)
    assert not np.array_equal(late.odometry.pose, np.zeros(3))

"""The simulator's /tf, /tf_static and robot_description in-process (lock-step, one executor).

The simulator node and a probe node share a context of the test's own; the probe drives the
lock-step loop with torque commands that make the casters swivel and the wheels spin, and
records what the simulator publishes. The real-process check is in test/system/test_tf.py.
"""

from __future__ import annotations

import io
import math
import time
from typing import Any

import numpy as np
import pytest
import rclpy
import yourdfpy
from conftest import CONFIG
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String
from tf2_msgs.msg import TFMessage

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import quaternion_to_yaw
from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import VehicleParams, load_params_section
from asoc_ugv_sim.simulator_node import SimulatorConfig, SimulatorNode
from asoc_ugv_sim.tf_output import SerializedTf, fill_tf, tf_message
from asoc_ugv_sim.transforms import vehicle_transforms

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
N = 4
STEPS = 40  # lock-step periods driven
# Right and left wheel torques of opposite sign on every caster: the casters swivel and the body moves.
TAU = [1.5 if j % 2 == 0 else -0.5 for j in range(2 * N)]


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec




def run(context: Context, **params: Any) -> dict[str, list[Any]]:
    """Drive a lock-step simulator with ``params`` for STEPS periods; return what it published."""
    vehicle = load_params_section(CONFIG)["vehicle"]
    overrides = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    # every state's /tf and /wheel_odom (lock-step decimates them by default: test_fleet.py)
    every = {"tf_decimation": 1, "wheel_odom_decimation": 1}
    overrides += [Parameter(k, value=v) for k, v in {"time_mode": "lockstep", "log_period": 0.0, **every,
                                                     **params}.items()]
    sim = SimulatorNode(context=context, parameter_overrides=overrides)
    probe = rclpy.create_node("probe", context=context)
    got: dict[str, list[Any]] = {"odom": [], "wheel_odom": [], "joints": [], "tf": [], "static": [], "description": []}
    probe.create_subscription(Odometry, "/odom", got["odom"].append, DEEP)
    probe.create_subscription(Odometry, "/wheel_odom", got["wheel_odom"].append, DEEP)
    probe.create_subscription(TFMessage, "/tf", got["tf"].append, DEEP)
    command = probe.create_publisher(Float64MultiArray, interface.COMMAND, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(probe)
    try:
        deadline = time.monotonic() + 60.0
        while command.get_subscription_count() == 0 or probe.count_subscribers("/odom") == 0:
            executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline
        # the latched topics reach a subscriber that comes after they were published
        probe.create_subscription(TFMessage, "/tf_static", got["static"].append, LATCHED)
        probe.create_subscription(String, "/robot_description", got["description"].append, LATCHED)
        sent = 0
        while sent < STEPS or not got["static"] or not got["description"]:
            if sent < STEPS and len({stamp_ns(m) for m in got["odom"]}) > sent:
                command.publish(Float64MultiArray(data=TAU))
                sent += 1
            executor.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, {k: len(v) for k, v in got.items()}
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown(timeout_sec=1.0)
        sim.destroy_node()
        probe.destroy_node()
    return got


def by_child(msg: TFMessage) -> dict[str, Any]:
    return {t.child_frame_id: t for t in msg.transforms}


def test_tf_follows_odom_and_the_joints(context: Context) -> None:
    got = run(context)
    odom = {stamp_ns(m): m for m in got["odom"]}
    tf = {stamp_ns(m.transforms[0]): by_child(m) for m in got["tf"]}
    assert len(odom) == STEPS + 1
    assert set(tf) == set(odom)  # one /tf per state, with the state's stamp
    moved = 0.0
    for stamp, msg in odom.items():
        base = tf[stamp][interface.BASE_FRAME]
        assert base.header.frame_id == interface.ODOM_FRAME
        assert all(stamp_ns(t) == stamp for t in tf[stamp].values())
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        v, r = base.transform.translation, base.transform.rotation
        assert (v.x, v.y, v.z) == (p.x, p.y, 0.0)
        assert wrap_angle(quaternion_to_yaw(r.x, r.y, r.z, r.w) - quaternion_to_yaw(q.x, q.y, q.z, q.w)) == \
            pytest.approx(0.0, abs=1e-12)
        swivel = tf[stamp]["caster0_link"].transform.rotation
        moved = max(moved, abs(2.0 * math.atan2(swivel.z, swivel.w)))
    assert moved > 0.01  # the casters did swivel: the joint transforms were exercised
    (static,) = got["static"]
    assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == [("base_link", "chassis")]
    urdf = yourdfpy.URDF.load(io.StringIO(got["description"][0].data))
    assert urdf.actuated_joint_names == interface.joint_names(N)
    assert set(urdf.link_map) == {"base_link", *tf[max(tf)]} | {"chassis"}


def test_wheel_odometry_and_frame_prefix(context: Context) -> None:
    got = run(context, tf_odometry="wheel", tf_frame_prefix="/robot1")
    wheel = {stamp_ns(m): m for m in got["wheel_odom"]}
    for msg in got["tf"]:
        base = by_child(msg)["robot1/base_link"]
        assert base.header.frame_id == "robot1/odom"
        p = wheel[stamp_ns(base)].pose.pose.position
        assert (base.transform.translation.x, base.transform.translation.y) == (p.x, p.y)
    truth, dead_reckoned = got["odom"][-1].pose.pose.position, wheel[max(wheel)].pose.pose.position
    assert (truth.x, truth.y) != (dead_reckoned.x, dead_reckoned.y)  # really the wheel odometry's pose
    assert got["odom"][-1].header.frame_id == "robot1/odom"
    assert got["odom"][-1].child_frame_id == "robot1/base_link"
    frames = {t.child_frame_id for m in got["tf"] for t in m.transforms}
    frames |= {t.child_frame_id for t in got["static"][0].transforms}
    assert all(f.startswith("robot1/") for f in frames)
    urdf = yourdfpy.URDF.load(io.StringIO(got["description"][0].data))
    assert set(urdf.link_map) == frames | {"robot1/base_link"}


def test_publish_tf_false_leaves_tf_to_others(context: Context) -> None:
    vehicle = load_params_section(CONFIG)["vehicle"]
    overrides = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    sim = SimulatorNode(context=context, parameter_overrides=[*overrides, Parameter("publish_tf", value=False)])
    try:
        names = {name for name, _ in sim.get_topic_names_and_types()}
        assert "/odom" in names
        assert not names & {"/tf", "/tf_static", "/robot_description"}
    finally:
        sim.destroy_node()


def test_frame_prefix_is_normalised() -> None:
    assert SimulatorConfig().frame_prefix == ""
    assert SimulatorConfig(tf_frame_prefix="robot1").frame_prefix == "robot1/"
    assert SimulatorConfig(tf_frame_prefix="/fleet/robot1/").frame_prefix == "fleet/robot1/"
    assert np.isfinite(SimulatorConfig().publish_rate)


@pytest.mark.parametrize("prefix", ["", "fleet/robot_12/"])
def test_serialized_tf_equals_the_message(prefix: str) -> None:
    """The bytes /tf publishes are the TFMessage rclpy would serialize, for any state and stamp."""
    model = AsocModel(VehicleParams(**{**VehicleParams.table2().to_mapping(),
                                       "caster_mount_radius": [0.3, 0.5, 0.4], "caster_mount_angle": [0.1, 2.0, 4.0]}))
    rng = np.random.default_rng(1)
    cdr = SerializedTf(vehicle_transforms(model, model.initial_state(), prefix=prefix))
    for stamp in (0, 1_700_000_000_123_456_789, 999_999_999):
        x = model.initial_state(pose=rng.uniform(-5, 5, 3), caster_headings=rng.uniform(-9, 9, model.n))
        x[6 + model.n :] = rng.uniform(-100, 100, 2 * model.n)
        transforms = vehicle_transforms(model, x, prefix=prefix)
        expected = tf_message(transforms)
        fill_tf(expected, stamp, transforms)
        assert deserialize_message(cdr.fill(stamp, transforms), TFMessage) == expected

"""The nodes' pieces without processes.

Conversions, parameter declaration, send_path's file reading and timing, and the two nodes
composed in one executor.

rclpy is used in-process on a context of each test's own (never the default one).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from conftest import CONFIG, count_publishes
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from asoc_ugv_control.controller_node import ControllerConfig, ControllerNode
from asoc_ugv_control.send_path import PathFileError, load_poses, timed_stamps
from asoc_ugv_control.send_path import main as send_path_main
from asoc_ugv_sim.conversions import (
    PathConversionError,
    ns_to_stamp,
    path_to_poses,
    poses_to_path,
    quaternion_to_yaw,
    yaw_to_quaternion,
)
from asoc_ugv_sim.interface import joint_names
from asoc_ugv_sim.node_params import declare_config, declare_vehicle_params
from asoc_ugv_sim.params import ParameterError, VehicleParams, load_params_section
from asoc_ugv_sim.simulator_node import SimulatorConfig, SimulatorNode

TABLE2 = VehicleParams.table2()




def vehicle_overrides(extra: dict[str, Any] | None = None) -> list[Parameter]:
    vehicle = load_params_section(CONFIG)["vehicle"]
    out = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    return out + [Parameter(k, value=v) for k, v in (extra or {}).items()]


# -- conversions ---------------------------------------------------------------------------------


def test_yaw_quaternion_round_trip_and_normalisation() -> None:
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 41):
        q = yaw_to_quaternion(float(yaw))
        assert math.isclose(sum(v * v for v in q), 1.0)
        assert quaternion_to_yaw(*q) == pytest.approx(yaw, abs=1e-12)
        # a non-normalised quaternion describes the same rotation
        assert quaternion_to_yaw(*(3.7 * v for v in q)) == pytest.approx(yaw, abs=1e-12)
    # yaw about z from a general quaternion: 90 deg about z, then (tiny) tilt
    assert quaternion_to_yaw(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)) == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match="zero norm"):
        quaternion_to_yaw(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="not finite"):
        quaternion_to_yaw(0.0, 0.0, float("nan"), 1.0)


def test_path_round_trip_unwraps_and_names_bad_poses() -> None:
    poses = np.array([(0.0, 0.0, 3.0), (1.0, 0.0, -3.0), (1.0, 1.0, 0.5)])  # 3 -> -3 crosses pi
    stamps = np.array([0.0, 0.25, 0.75])
    msg = poses_to_path(poses, stamps, "odom", 5_000_000_123, PathMsg, PoseStamped)
    assert msg.header.frame_id == "odom" and all(p.header.frame_id == "odom" for p in msg.poses)
    back, st = path_to_poses(msg)
    np.testing.assert_allclose(st, stamps, atol=1e-9)
    np.testing.assert_allclose(back[:, :2], poses[:, :2])
    # unwrapped: -3 becomes -3 + 2 pi = 3.283 (the short way from 3); 0.5 is 2.78 rad from that,
    # less than pi, so it stays
    np.testing.assert_allclose(back[:, 2], [3.0, 2 * math.pi - 3.0, 0.5], atol=1e-12)
    untimed = poses_to_path(poses, None, "odom", 7, PathMsg, PoseStamped)
    assert np.all(path_to_poses(untimed)[1] == 0.0)  # all equal stamps: untimed for Trajectory

    bad = poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)
    bad.poses[2].pose.orientation.z = 0.0
    bad.poses[2].pose.orientation.w = 0.0
    with pytest.raises(PathConversionError, match=r"pose 2: quaternion .* zero norm"):
        path_to_poses(bad)
    bad = poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)
    bad.poses[1].pose.position.y = float("inf")
    with pytest.raises(PathConversionError, match="pose 1: position"):
        path_to_poses(bad)
    empty = PathMsg()
    assert path_to_poses(empty)[0].shape == (0, 3)


# -- parameters ----------------------------------------------------------------------------------


def test_declare_config_reads_validates_and_describes(context: Context) -> None:
    node = rclpy.create_node("p1", context=context, parameter_overrides=vehicle_overrides(
        {"physics_rate": 2000, "time_mode": "lockstep", "lockstep_period": 0.01}))
    try:
        cfg = declare_config(node, SimulatorConfig)
        vehicle = declare_vehicle_params(node)
        assert cfg.physics_rate == 2000.0 and isinstance(cfg.physics_rate, float)  # an integer is accepted
        assert cfg.substeps == 20
        assert vehicle == TABLE2  # config/asoc_ugv.yaml holds Table II
        d = node.describe_parameter("command_timeout")
        assert "[s]" in d.description and d.read_only
        assert d.floating_point_range[0].from_value == 0.001
        assert node.describe_parameter("vehicle.wheel_radius").description.endswith("[m]")
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"physics_rate": 5.0}, r"^physics_rate: must be >= 10, got 5.0 \(RK4 integration rate \[Hz\]\)"),
        ({"physics_rate": "fast"}, r"^physics_rate: must be a floating-point number"),
        ({"time_mode": "turbo"}, r"^time_mode: must be one of wall, sim, lockstep"),
        ({"torque_limit": 0.0}, r"^torque_limit: must be > 0"),
        ({"initial_yaw": 4.0}, r"^initial_yaw: must be <= 3.14159"),
        ({"physics_rate": 500.0}, r"^lockstep_period: must be a whole number of physics steps"),
        ({"publish_rate": 900.0, "physics_rate": 800.0, "lockstep_period": 0.005},
         r"^publish_rate/clock_rate: must not exceed physics_rate"),
    ],
)
def test_bad_simulator_parameters_name_themselves(context: Context, overrides: dict[str, Any], message: str) -> None:
    node = rclpy.create_node("p2", context=context, parameter_overrides=vehicle_overrides(overrides))
    try:
        with pytest.raises(ParameterError, match=message):
            declare_config(node, SimulatorConfig)
    finally:
        node.destroy_node()


def test_vehicle_parameters_required_and_checked(context: Context) -> None:
    node = rclpy.create_node("p3", context=context)
    try:
        with pytest.raises(ParameterError, match=r"^vehicle.chassis_mass: not set .*--params-file"):
            declare_vehicle_params(node)
    finally:
        node.destroy_node()
    over = [p for p in vehicle_overrides() if p.name != "vehicle.caster_mount_angle"]
    over.append(Parameter("vehicle.caster_mount_angle", value=[0.0, 1.0, 2.0]))
    node = rclpy.create_node("p4", context=context, parameter_overrides=over)
    try:
        with pytest.raises(ParameterError, match="caster_mount_angle: must have one entry per caster"):
            declare_vehicle_params(node)
    finally:
        node.destroy_node()


def test_controller_config_defaults_are_the_papers() -> None:
    cfg = ControllerConfig()
    assert (cfg.kp, cfg.kd, cfg.control_rate) == (3.0, 1.0, 200.0)  # Table II gains, 200 Hz
    assert cfg.period == 0.005 == SimulatorConfig().lockstep_period  # lock-step pairs by default


# -- send_path -----------------------------------------------------------------------------------


def test_timed_stamps_from_arc_length() -> None:
    poses = np.array([(0, 0, 0), (3, 0, 0), (3, 4, 0), (3, 4, 0), (3, 4, 1.5)], dtype=float)
    t = timed_stamps(poses, speed=2.0, yaw_rate=0.5)
    # 3 m / 2 m/s = 1.5 s, then 4 m -> 2 s, a repeated pose 1 ms (keeps the stamps strictly
    # increasing), a 1.5 rad turn on the spot at 0.5 rad/s -> 3 s
    np.testing.assert_allclose(t, [0.0, 1.5, 3.5, 3.501, 6.501])
    assert np.all(np.diff(t) > 0)


def test_load_poses_csv_and_yaml(tmp_path: Path) -> None:
    csv_file = tmp_path / "p.csv"
    csv_file.write_text("# a path\nx,y,yaw,t\n0,0,0,10\n1,0,0.5,11\n1,1,1.0,12.5\n")
    poses, stamps = load_poses(csv_file)
    np.testing.assert_allclose(poses, [(0, 0, 0), (1, 0, 0.5), (1, 1, 1.0)])
    np.testing.assert_allclose(stamps, [0.0, 1.0, 2.5])  # relative to the first
    yml = tmp_path / "p.yaml"
    yml.write_text("poses:\n  - {x: 0, y: 0, yaw: 0}\n  - {x: 2, y: 0}\n  - [2, 2, 1.57]\n")
    poses, stamps = load_poses(yml)
    np.testing.assert_allclose(poses, [(0, 0, 0), (2, 0, 0), (2, 2, 1.57)])
    assert stamps is None
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0,0\n1,zero,0\n")
    with pytest.raises(PathFileError, match="pose 1: 'zero' is not a number"):
        load_poses(bad)
    bad.write_text("0,0,0,1\n1,0,0,1\n")
    with pytest.raises(PathFileError, match="pose 1: t must be strictly increasing"):
        load_poses(bad)
    assert send_path_main(["send_path", "--file", str(bad)]) == 2
    assert send_path_main(["send_path", "step", "--speed", "-1"]) == 2


# -- composition: both nodes in one executor -----------------------------------------------------


@pytest.mark.parametrize(("law", "bound"), [("inverse_dynamics", 1e-6), ("kinematic", 0.02)])
def test_simulator_and_controller_compose_in_one_process(context: Context, law: str, bound: float) -> None:
    # The nodes are plain Node subclasses taking Node's keyword arguments, so they can share one
    # executor (a component container, a test). Lock-step: the run is as fast as one process goes.
    # A 1 m line at the nominal 1 m/s with 4 m/s^2 ramps: 1.25 s. Stepped offline, the inverse
    # dynamics law ends on the end pose (1, 0) to 1e-12 m (the plant is its model), the kinematic
    # one 9.6 mm past it (its wheel servo lags the stop ramp).
    sim = SimulatorNode(context=context, parameter_overrides=vehicle_overrides(
        {"time_mode": "lockstep", "log_period": 0.0}))
    ctl = ControllerNode(context=context, parameter_overrides=vehicle_overrides(
        {"lockstep": True, "corner": "blend", "max_accel": 4.0, "controller_type": law}))
    # the state publishers keep history_depth (default 1000) samples for a slow reader
    out = sim.outputs[0]
    publishers = (out.pub_odom, out.pub_wheel_odom, out.pub_joints, sim._pub_clock)
    assert {p.qos_profile.depth for p in publishers} == {1000}
    probe = rclpy.create_node("probe", context=context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    status: list[str] = []
    odom: list[Odometry] = []
    probe.create_subscription(String, "/controller/status", lambda m: status.append(m.data), latched)
    probe.create_subscription(Odometry, "/odom", odom.append, 10)
    path_pub = probe.create_publisher(PathMsg, "/path", latched)
    executor = SingleThreadedExecutor(context=context)
    for node in (sim, ctl, probe):
        executor.add_node(node)
    try:
        path_pub.publish(poses_to_path(np.array([(0, 0, 0), (1, 0, 0)], float), None, "odom", 0, PathMsg, PoseStamped))
        deadline = time.monotonic() + 60.0
        while (not status or status[-1] != "complete") and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert status and status[-1] == "complete", status
        assert sim.sim_time == pytest.approx(1.25, abs=0.05)
        p = odom[-1].pose.pose.position
        assert math.hypot(p.x - 1.0, p.y) < bound
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in (sim, ctl, probe):
            node.destroy_node()


# -- decode_path: serialized Path straight to arrays ----------------------------------------------


def test_decode_path_equals_the_message_conversion_for_any_frame_length_and_size() -> None:
    # The controller takes /path raw and reads the poses with a strided numpy view (fixed
    # record size when every pose's frame id has the same length). It must give exactly
    # what rclpy's deserialization + path_to_poses give: same floats, same stamps.
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import serialize_message

    from asoc_ugv_sim.conversions import path_to_poses, poses_to_path
    from asoc_ugv_sim.path_codec import decode_path

    rng = np.random.default_rng(7)
    # frame ids of 1..8 characters move the 8-byte alignment of the doubles in every way
    for n in (0, 1, 2, 3, 50):
        for frame in ("o", "od", "odo", "odom", "odom1", "odom12", "odom123", "odom1234"):
            poses = np.column_stack((rng.normal(size=(n, 2)) * 10, rng.uniform(-3, 3, n)))
            stamps = np.cumsum(rng.uniform(0.1, 1.0, n)) if n else None
            msg = poses_to_path(poses, stamps, frame, 1_700_000_000_123_456_789, Path, PoseStamped)
            decoded = decode_path(serialize_message(msg), Path)
            expect_poses, expect_stamps = path_to_poses(msg)
            assert decoded.frame_id == frame
            assert np.array_equal(decoded.poses, expect_poses)
            assert np.array_equal(decoded.stamps, expect_stamps)
            assert decoded.first_pose_frame_not_in(("", frame)) is None


def test_decode_path_finds_a_foreign_pose_frame_and_bad_values_by_index() -> None:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import serialize_message

    from asoc_ugv_sim.conversions import poses_to_path
    from asoc_ugv_sim.path_codec import PathConversionError, decode_path

    msg = poses_to_path(np.zeros((5, 3)), None, "odom", 0, Path, PoseStamped)
    for other in ("map1", "base_link"):  # same length (strided view differs) and another length (fallback)
        msg.poses[3].header.frame_id = other
        assert decode_path(serialize_message(msg), Path).first_pose_frame_not_in(("", "odom")) == (3, other)
    msg.poses[3].header.frame_id = "odom"
    msg.poses[2].pose.orientation.w = 0.0  # with x = y = z = 0: zero norm
    with pytest.raises(PathConversionError, match=r"pose 2: quaternion .* has zero norm"):
        decode_path(serialize_message(msg), Path)
    msg.poses[2].pose.orientation.w = 1.0
    msg.poses[4].pose.position.x = float("inf")
    with pytest.raises(PathConversionError, match="pose 4: position"):
        decode_path(serialize_message(msg), Path)
    with pytest.raises(PathConversionError, match="does not decode"):
        decode_path(b"\x00\x01\x00\x00\x01\x02", Path)


# -- controller: paths built off the control thread (timer mode) ---------------------------------


def _feed_state(ctl: ControllerNode, stamp_ns: int, x: float, y: float) -> None:
    """Give the controller one odometry and joint state at rest at (x, y, 0), stamped ``stamp_ns``."""
    odom = Odometry()
    odom.header.frame_id = "odom"
    ns_to_stamp(stamp_ns, odom.header.stamp)
    odom.pose.pose.position.x = x
    odom.pose.pose.position.y = y
    odom.pose.pose.orientation.w = 1.0
    joints = JointState()
    ns_to_stamp(stamp_ns, joints.header.stamp)
    joints.name = joint_names(4)
    joints.position = [0.0] * 12
    joints.velocity = [0.0] * 12
    ctl._on_joints(serialize_message(joints))  # (the controller takes both raw)
    ctl._on_odom(serialize_message(odom))


def test_timer_mode_builds_paths_in_a_worker_and_the_latest_wins(context: Context) -> None:
    ctl = ControllerNode(context=context, parameter_overrides=vehicle_overrides({"history_depth": 250}))
    try:
        # history_depth is the depth of every publisher's history
        for pub in (ctl._pub_cmd, ctl._pub_ref, ctl._pub_err, ctl._pub_diag):
            assert pub.qos_profile.depth == 250
        built_on: list[tuple[str, int]] = []
        make = ctl.tracker.build

        def spy(poses: np.ndarray, stamps: np.ndarray, pose: np.ndarray, *rest: Any) -> Any:
            built_on.append((threading.current_thread().name, poses.shape[0]))
            return make(poses, stamps, pose, *rest)

        ctl.tracker.build = spy  # type: ignore[method-assign]
        t_ns = 5_000_000_000
        _feed_state(ctl, t_ns, 1.0, 2.0)
        paths = []
        for n in (100_000, 3, 7):  # a long line, then two short ones at once: the last one wins
            xs = 1.0 + np.arange(n) * 1e-3
            poses = np.column_stack((xs, np.full(n, 2.0), np.zeros(n)))
            paths.append(serialize_message(poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)))
        gate = threading.Event()
        ctl._builder.executor.submit(gate.wait, 30.0)  # type: ignore[union-attr]  # hold the worker
        for data in paths:
            ctl._on_path(data)  # the /path callback, raw
        gate.set()
        # The callback only hands the message over: no trajectory yet on this thread.
        assert ctl.tracker.trajectory is None
        fut = ctl._builder.future  # type: ignore[union-attr]
        assert fut is not None
        fut.result(timeout=60.0)
        ctl._control(t_ns)  # a control tick installs what is ready
        assert ctl.tracker.trajectory is not None and len(ctl.tracker.trajectory) == 7
        assert ctl.tracker.status == "tracking"
        # Only the last path was built, on the worker thread; the two before it were superseded
        # by the time the worker had decoded them (decoded and counted, not built).
        assert len(built_on) == 1 and built_on[0][0].startswith("path_builder"), built_on
        assert built_on[0][1] == 7
        assert ctl._builder.paths == 3  # type: ignore[union-attr]
    finally:
        ctl.destroy_node()


def test_lockstep_builds_paths_at_the_tick(context: Context) -> None:
    ctl = ControllerNode(context=context, parameter_overrides=vehicle_overrides({"lockstep": True}))
    try:
        assert ctl._builder is None
        poses = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
        ctl._on_path(serialize_message(poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)))
        assert ctl.tracker.pending and ctl.tracker.trajectory is None
        _feed_state(ctl, 0, 0.0, 0.0)  # a state: the lock-step answer builds and starts the path
        assert ctl.tracker.trajectory is not None and not ctl.tracker.pending
        assert ctl.tracker.status == "tracking"
    finally:
        ctl.destroy_node()


@pytest.mark.parametrize("sim_time", [False, True])
def test_lockstep_node_clock_is_the_states_time(context: Context, sim_time: bool) -> None:
    # In lock-step the node clock is the simulation's: set from each state's stamp without
    # use_sim_time (no /clock subscription), from /clock by rclpy with it.
    ctl = ControllerNode(context=context, parameter_overrides=vehicle_overrides(
        {"lockstep": True, "use_sim_time": sim_time}))
    try:
        clock_subs = [s for s in ctl.subscriptions if s.topic_name == "/clock"]
        assert len(clock_subs) == int(sim_time)
        assert (ctl._state_clock is None) == sim_time
        if sim_time:
            return
        assert ctl.get_clock().now().nanoseconds == 0  # ROS time, before the first state (as before a /clock)
        poses = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
        ctl._on_path(serialize_message(poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)))
        for k, stamp in enumerate((5_000_000, 10_000_000, 2_000_000_015)):
            _feed_state(ctl, stamp, 0.0, 0.0)
            assert ctl.get_clock().now().nanoseconds == stamp, k
    finally:
        ctl.destroy_node()
    timer = ControllerNode(context=context, parameter_overrides=vehicle_overrides({}))  # timer mode: the system clock
    try:
        assert timer._state_clock is None
        assert abs(timer.get_clock().now().nanoseconds - time.time_ns()) < 5e9
    finally:
        timer.destroy_node()


def test_reference_and_error_are_not_built_while_nobody_subscribes(context: Context) -> None:
    ctl = ControllerNode(context=context, parameter_overrides=vehicle_overrides(
        {"lockstep": True, "reference_decimation": 1}))
    sent = count_publishes({"ref": ctl._pub_ref, "err": ctl._pub_err})
    probe = rclpy.create_node("probe", context=context)
    try:
        poses = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
        ctl._on_path(serialize_message(poses_to_path(poses, None, "odom", 0, PathMsg, PoseStamped)))
        for k in range(3):
            _feed_state(ctl, 5_000_000 * (k + 1), 0.0, 0.0)
        assert ctl.tracker.status == "tracking" and sent == {"ref": 0, "err": 0}
        probe.create_subscription(Odometry, "/controller/reference", lambda m: None, 10)
        deadline = time.monotonic() + 30.0
        while not ctl._pub_ref.get_subscription_count():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        for k in range(3, 6):
            _feed_state(ctl, 5_000_000 * (k + 1), 0.0, 0.0)
        assert sent == {"ref": 3, "err": 0}
    finally:
        ctl.destroy_node()
        probe.destroy_node()


def test_the_nodes_load_their_per_period_kernels_at_start_up() -> None:
    # numba compiles a kernel at its first call (seconds on a fresh install, where its cache is
    # empty): the nodes call each kernel of a control period while they start, so that a fresh
    # install does not stall the first period of a path (a pause the safety monitor aborts on).
    # A fresh interpreter: the kernels' dispatchers hold the signatures loaded in this process.
    code = """
import rclpy
from rclpy.parameter import Parameter
from asoc_ugv_sim.params import load_params_section
from asoc_ugv_sim.simulator_node import SimulatorNode
from asoc_ugv_control.controller_node import ControllerNode
from asoc_ugv_control import _loop_kernels, _path_kernels
from asoc_ugv_control.state_input import _measure
from asoc_ugv_sim import _kernels, fleet, wheel_odometry
vehicle = load_params_section(CONFIG_FILE)["vehicle"]
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from asoc_ugv_sim.conversions import poses_to_path
rclpy.init()
overrides = [Parameter("vehicle." + k, value=v) for k, v in vehicle.items()]
sim = SimulatorNode(parameter_overrides=[*overrides, Parameter("time_mode", value="lockstep")])
ctl = ControllerNode(parameter_overrides=[*overrides, Parameter("lockstep", value=True)])
kernels = {"law": _loop_kernels.checked_law, "spline": _path_kernels.spline_at, "segments": _path_kernels.polyline_at,
           "messages": _kernels.state_messages, "physics": fleet._advance, "odometry": wheel_odometry._odometry_steps,
           "state": _measure}
print(sorted(name for name, k in kernels.items() if not k.signatures))
loaded = {name: len(k.signatures) for name, k in kernels.items()}
# a few periods of a path, the messages passed by hand: no kernel compiles anything new
out = sim.outputs[0]
sent = {}
for pub, key in ((out.pub_joints, "js"), (out.pub_odom, "odom"), (ctl._pub_cmd, "cmd")):
    pub.publish = lambda data, key=key: sent.__setitem__(key, data)
sim._publish_states()
bodies = []
a = np.linspace(0.0, 1.0, 6)  # an arc timed along it (a spline), then a line (segments)
for poses, stamps in ((np.stack([np.sin(a), 1.0 - np.cos(a), 0.0 * a], 1), a),
                      (np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]), None)):
    ctl._on_path(serialize_message(poses_to_path(poses, stamps, "odom", 0, Path, PoseStamped)))
    for _ in range(5):
        ctl._on_joints(sent["js"]); ctl._on_odom(sent["odom"]); sim._on_command(0, sent["cmd"])
    bodies.append(type(ctl.tracker.trajectory._body).__name__)
print(ctl.tracker.status, bodies, sorted(name for name, k in kernels.items() if len(k.signatures) != loaded[name]))
"""
    code = f"CONFIG_FILE = {str(CONFIG)!r}\n" + code
    env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "0")}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env,
                         check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    loaded, used = run.stdout.strip().splitlines()[-2:]
    assert loaded == "[]", run.stdout  # every kernel loaded at start-up
    assert used == "tracking ['SplineBody', 'Polyline'] []", run.stdout  # and for the types a period passes


def test_simulator_rejects_a_command_that_does_not_decode(context: Context) -> None:
    from asoc_ugv_sim.cdr_templates import float64_array_template

    sim = SimulatorNode(context=context, parameter_overrides=vehicle_overrides(
        {"time_mode": "lockstep", "log_period": 0.0}))
    try:
        good = float64_array_template(8).fill(0, np.full(8, 0.5))
        sim._on_command(0, good[:20])  # truncated: rejected like one of the wrong length, the period runs
        assert sim.fleet.slots[0].gate.rejected_length == 1
        assert sim.fleet.periods == 1
        np.testing.assert_array_equal(sim.fleet.slots[0].applied, np.zeros(8))  # zero torque for that period
        sim._on_command(0, good)  # raw, as from DDS
        sim._on_command(0, Float64MultiArray(data=[0.5] * 8))  # a message object (tools, tests) works too
        assert sim.fleet.slots[0].gate.accepted == 2
        assert sim.fleet.periods == 3
    finally:
        sim.destroy_node()

"""The simulator seen by the ROS ecosystem, over DDS: /tf, /tf_static and /robot_description.

A real simulator process in lock-step is driven by a probe node of the test (torques that make
the casters swivel and the wheels spin). Checked at every published state: /tf's ``odom`` ->
``base_link`` equals /odom at the same stamp, each joint transform equals /joint_states at the
same stamp, and /tf with /tf_static connect ``odom`` to every wheel frame. /robot_description
and /tf_static, subscribed only after the run, still arrive (transient local), and the URDF
parses with yourdfpy into links that are the /tf frames.
"""

from __future__ import annotations

import io
import math
from typing import Any

import yourdfpy
from conftest import CONFIG, Processes, executable
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from reliability_common import LATCHED, probe, wait
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from tf2_msgs.msg import TFMessage

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import quaternion_to_yaw
from asoc_ugv_sim.model import wrap_angle

N = 4
STEPS = 100  # lock-step periods driven (0.5 s of simulated time)
START = 60.0  # [s] bound for the simulator to come up on a loaded machine
DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
TAU = [1.5 if j % 2 == 0 else -0.5 for j in range(2 * N)]  # right/left torques apart: the casters swivel


def stamp(header_owner: Any) -> int:
    return header_owner.header.stamp.sec * 1_000_000_000 + header_owner.header.stamp.nanosec


def angle_of(q: Any, axis: str) -> float:
    """Rotation angle [rad] of a quaternion about its one axis ``"y"`` or ``"z"``."""
    return 2.0 * math.atan2(getattr(q, axis), q.w)


def test_tf_matches_odom_and_joint_states_and_description_arrives_late(processes: Processes) -> None:
    argv = [executable("simulator"), "--ros-args", "--params-file", str(CONFIG),
            "-p", "simulator:time_mode:=lockstep", "-p", "simulator:log_period:=0.0",
            "-p", "simulator:tf_decimation:=1"]  # fmt: skip
    processes.start("simulator", argv)
    with probe("tf_probe") as p:
        odom = p.record(Odometry, interface.ODOM_TOPIC, DEEP)
        joints = p.record(JointState, interface.JOINT_STATES_TOPIC, DEEP)
        tf = p.record(TFMessage, interface.TF_TOPIC, DEEP)
        command = p.publisher(Float64MultiArray, interface.COMMAND_TOPIC)
        assert p.wait_for_subscribers(command, timeout=START), processes.log("simulator")
        assert wait(lambda: len(odom) > 0 and len(tf) > 0, START), processes.log("simulator")
        for k in range(STEPS):
            assert wait(lambda k=k: len({stamp(m) for m in odom.messages}) > k, 30.0), processes.log("simulator")
            command.publish(Float64MultiArray(data=TAU))
        assert wait(lambda: len({stamp(m.transforms[0]) for m in tf.messages}) > STEPS
                    and len({stamp(m) for m in joints.messages}) > STEPS, 30.0)  # fmt: skip
        # late subscribers: published once at start-up, kept for them (transient local)
        static = p.record(TFMessage, interface.TF_STATIC_TOPIC, LATCHED)
        description = p.record(String, interface.ROBOT_DESCRIPTION_TOPIC, LATCHED)
        assert wait(lambda: len(static) > 0 and len(description) > 0, 30.0)
        with p.lock:
            odom_by_stamp = {stamp(m): m for m in odom.messages}
            joints_by_stamp = {stamp(m): m for m in joints.messages}
            tf_by_stamp = {stamp(m.transforms[0]): {t.child_frame_id: t for t in m.transforms} for m in tf.messages}
    assert len(tf_by_stamp) == len(odom_by_stamp) == STEPS + 1

    swivels, wheels = interface.caster_frame_names(N), interface.wheel_frame_names(N)
    swivel_moved = 0.0
    for t_ns, frames in tf_by_stamp.items():
        assert {stamp(t) for t in frames.values()} == {t_ns}
        base = frames[interface.BASE_FRAME]
        assert base.header.frame_id == interface.ODOM_FRAME
        pose = odom_by_stamp[t_ns].pose.pose
        v, q = base.transform.translation, base.transform.rotation
        assert (v.x, v.y, v.z) == (pose.position.x, pose.position.y, pose.position.z)
        o = pose.orientation
        assert abs(wrap_angle(angle_of(q, "z") - quaternion_to_yaw(o.x, o.y, o.z, o.w))) < 1e-12
        js = joints_by_stamp[t_ns]
        assert list(js.name) == interface.joint_names(N)
        position = dict(zip(js.name, js.position, strict=True))
        for frame, joint in zip(swivels, interface.swivel_joint_names(N), strict=True):
            assert abs(wrap_angle(angle_of(frames[frame].transform.rotation, "z") - position[joint])) < 1e-12
            swivel_moved = max(swivel_moved, abs(position[joint]))
        for frame, joint in zip(wheels, interface.wheel_joint_names(N), strict=True):
            assert abs(wrap_angle(angle_of(frames[frame].transform.rotation, "y") - position[joint])) < 1e-9
    assert swivel_moved > 0.01, "the casters did not swivel: the test drove nothing"

    # The tree: /tf and /tf_static connect odom to every wheel frame.
    static_msg = static.messages[0]
    parent = {t.child_frame_id: t.header.frame_id for t in static_msg.transforms}
    parent |= {child: t.header.frame_id for child, t in tf_by_stamp[max(tf_by_stamp)].items()}
    for wheel in wheels:
        chain = [wheel]
        while chain[-1] in parent and len(chain) < 10:
            chain.append(parent[chain[-1]])
        assert chain[-1] == interface.ODOM_FRAME, chain

    urdf = yourdfpy.URDF.load(io.StringIO(description.messages[0].data))
    assert urdf.validate()
    assert urdf.actuated_joint_names == interface.joint_names(N)
    assert set(urdf.link_map) == set(parent)  # every link is a /tf or /tf_static frame, and back

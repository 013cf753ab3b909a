"""Reliability: bad odometry and joint states at the controller.

The controller (200 Hz timer) runs alone for the whole module; the probe in the test
process is the vehicle (``FakeVehicle``: /odom and /joint_states at 100 Hz, at rest,
stamped now). The controller is given a one-pose path at the origin while the vehicle
stands 3.6 cm away (within the start tolerance, so the path is taken as it is): the
reference is constant, so is the torque ``tau_ref`` it commands, and a fault shows as a
departure from ``tau_ref``. A fault that makes the state invalid aborts the path (the
controller then holds the pose the vehicle is at, docs/ros_interface.md), so each test
ends by sending the path again and finding ``tau_ref`` back.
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
from nav_msgs.msg import Path as PathMsg
from reliability_common import LATCHED, FakeVehicle, Probe, joint_names, make_path, wait
from std_msgs.msg import Float64MultiArray, String

N_CASTERS = 4
ODOM_TIMEOUT = 0.25  # [s] the controller's default odom_timeout


def _group(tmp_path_factory: pytest.TempPathFactory, name: str) -> Processes:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return Processes(tmp_path_factory.mktemp(name), env)



SWIVEL = [0.1, -0.2, 0.3, -0.4]  # [rad] distinct, so that a mix-up of joints changes the torque
WHEEL_SPEED = [0.01 * (k + 1) for k in range(2 * N_CASTERS)]  # [rad/s] distinct
VEHICLE = [0.03, 0.02, 0.0]  # [m, m, rad] 3.6 cm from the path's only pose at the origin


@dataclass
class Ctl:
    group: Processes
    probe: Probe
    vehicle: FakeVehicle
    commands: object
    status: object
    path_pub: object
    tau_ref: np.ndarray

    def log(self) -> str:
        return self.group.log("controller")

    def alive(self) -> bool:
        return self.group.get("controller").proc.poll() is None

    def commands_since(self, t: float) -> np.ndarray:
        return np.array(self.commands.since(t))

    def good(self) -> None:
        names = joint_names(N_CASTERS)
        self.vehicle.set(pose=list(VEHICLE), twist=[0.0] * 3, quaternion=None, names=names,
                         position=SWIVEL + [0.0] * (2 * N_CASTERS), velocity=[0.0] * N_CASTERS + WHEEL_SPEED,
                         age=0.0, odom_on=True, joints_on=True)

    def wait_torque(self, tau: np.ndarray, timeout: float = 5.0, rtol: float = 1e-9) -> bool:
        def ok() -> bool:
            last = self.commands.last()
            return last is not None and np.allclose(last, tau, rtol=rtol, atol=1e-12)

        return wait(ok, timeout)

    def restore(self) -> None:
        """Good state again, the path sent again: the controller commands ``tau_ref``."""
        self.good()
        time.sleep(0.1)
        t = time.monotonic()
        self.path_pub.publish(make_path([(0.0, 0.0, 0.0)]))
        assert wait(lambda: "complete" in self.status.since(t) or (self.status.last() == "complete"
                                                                   and self.wait_torque(self.tau_ref, 0.1)), 10.0), \
            (self.status.messages[-3:], self.log()[-1500:])
        assert self.wait_torque(self.tau_ref), (self.commands.last(), self.tau_ref)
        assert self.alive()


def _nominal_state(vehicle: FakeVehicle) -> None:
    vehicle.set(pose=list(VEHICLE), names=joint_names(N_CASTERS), position=SWIVEL + [0.0] * (2 * N_CASTERS),
                velocity=[0.0] * N_CASTERS + WHEEL_SPEED)


@pytest.fixture(scope="module")
def ctl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Ctl]:
    group = _group(tmp_path_factory, "ctl_logs")
    probe = Probe("odometry_probe")
    try:
        group.start("controller", [executable("controller"), "--ros-args", "--params-file", str(CONFIG)])
        vehicle = FakeVehicle(probe)
        _nominal_state(vehicle)
        commands = probe.record(Float64MultiArray, "/wheel_torque_controller/commands", keep=lambda m: list(m.data))
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        path_pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: path_pub.get_subscription_count() > 0 and len(commands) > 10, 60.0), group.dump_logs()
        path_pub.publish(make_path([(0.0, 0.0, 0.0)]))
        assert wait(lambda: status.last() == "complete", 10.0), group.dump_logs()
        time.sleep(0.2)
        tau_ref = np.array(commands.last())
        c = Ctl(group, probe, vehicle, commands, status, path_pub, tau_ref)
        assert np.abs(tau_ref).max() > 1e-3, tau_ref  # the hold on a 3.6 cm error needs torque
        assert c.wait_torque(tau_ref, 2.0)  # and it is constant
        yield c
    finally:
        probe.close()
        group.stop_all()


def test_controller_without_odometry_commands_zero_torque(processes: Processes) -> None:
    """A controller that has a path but never got odometry: zero torque, stale_odometry, a warning."""
    processes.start("controller", [executable("controller"), "--ros-args", "--params-file", str(CONFIG)])
    with Probe("no_odometry_probe") as probe:
        commands = probe.record(Float64MultiArray, "/wheel_torque_controller/commands", keep=lambda m: list(m.data))
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        path_pub = probe.publisher(PathMsg, "/path", LATCHED)
        assert wait(lambda: path_pub.get_subscription_count() > 0, 60.0), processes.dump_logs()
        path_pub.publish(make_path([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]))
        assert wait(lambda: status.last() == "stale_odometry", 10.0), (status.messages, processes.log("controller"))
        t = time.monotonic()
        time.sleep(0.5)
        cmds = np.array(commands.since(t))
        assert len(cmds) > 20 and np.all(cmds == 0.0)
        assert wait(lambda: "zero torque: no odometry or joint states yet" in processes.log("controller"), 10.0), (
            processes.log("controller")[-2000:]
        )


def test_stale_odometry_means_zero_torque_and_stale_status(ctl: Ctl) -> None:
    ctl.restore()
    t = time.monotonic()
    ctl.vehicle.set(age=1.0)  # stamps 1 s old (> odom_timeout 0.25 s)
    assert wait(lambda: ctl.status.last() == "stale_odometry", 5.0), ctl.status.messages[-3:]
    assert ctl.wait_torque(np.zeros(8), 2.0)
    assert wait(lambda: "s old (> odom_timeout 0.25 s)" in ctl.log(), 10.0), ctl.log()[-2000:]
    assert all(np.array_equal(c, ctl.tau_ref) or not np.any(c) for c in ctl.commands_since(t))
    ctl.restore()


@pytest.mark.parametrize("where", ["position", "twist", "quaternion", "joint_position", "joint_velocity"])
def test_non_finite_odometry_or_joint_state_means_zero_torque_with_an_error(ctl: Ctl, where: str) -> None:
    ctl.restore()
    errors = ctl.log().count("zero torque")
    if where == "position":
        ctl.vehicle.set(pose=[math.nan, VEHICLE[1], 0.0])
    elif where == "twist":
        ctl.vehicle.set(twist=[0.0, math.inf, 0.0])
    elif where == "quaternion":
        ctl.vehicle.set(quaternion=(0.0, 0.0, math.nan, 1.0))
    elif where == "joint_position":
        ctl.vehicle.set(position=[0.1, math.nan, 0.3, -0.4] + [0.0] * 8)
    else:
        ctl.vehicle.set(velocity=[0.0] * 4 + [math.inf] + WHEEL_SPEED[1:])
    assert ctl.wait_torque(np.zeros(8), 3.0), ctl.commands.last()
    assert wait(lambda: ctl.log().count("zero torque") > errors, 5.0), ctl.log()[-1500:]
    line = [ln for ln in ctl.log().splitlines() if "zero torque" in ln][-1]
    print(f"{where}: {line}")
    # The message names the input: message, field or joint, and the value.
    expected = {
        "position": "/odom pose.position (x nan, y 0.02) is not finite",
        "twist": "/odom twist (linear.x 0.0, linear.y inf, angular.z 0.0) is not finite",
        "quaternion": "odometry orientation: quaternion (0.0, 0.0, nan, 1.0) is not finite",
        "joint_position": "/joint_states position of caster1_swivel_joint is not finite (nan)",
        "joint_velocity": "/joint_states velocity of caster0_right_wheel_joint is not finite (inf)",
    }[where]
    assert expected in line, line
    assert ctl.status.last() == "stale_odometry"
    assert ctl.alive()
    ctl.restore()


@pytest.mark.parametrize("order", ["reversed", "extra_joints"])
def test_joint_states_are_matched_by_name(ctl: Ctl, order: str) -> None:
    """The same joint values in another order (or among other joints) give the same torque."""
    ctl.restore()
    names = joint_names(N_CASTERS)
    pos = SWIVEL + [0.0] * 8
    vel = [0.0] * 4 + WHEEL_SPEED
    if order == "reversed":
        idx = list(reversed(range(len(names))))
        new = ([names[i] for i in idx], [pos[i] for i in idx], [vel[i] for i in idx])
    else:
        new = (["lidar_joint", *names[:6], "arm_joint", *names[6:]], [9.0, *pos[:6], -9.0, *pos[6:]],
               [9.0, *vel[:6], -9.0, *vel[6:]])
    t = time.monotonic()
    ctl.vehicle.set(names=new[0], position=new[1], velocity=new[2])
    time.sleep(1.0)
    cmds = ctl.commands_since(t + 0.2)  # the new message order has reached the controller
    assert len(cmds) > 10
    np.testing.assert_allclose(cmds, np.tile(ctl.tau_ref, (len(cmds), 1)), rtol=1e-9, atol=1e-12)
    ctl.restore()


def test_missing_joint_is_named_and_means_zero_torque(ctl: Ctl) -> None:
    ctl.restore()
    names = joint_names(N_CASTERS)
    drop = names.index("caster2_left_wheel_joint")
    keep = [i for i in range(len(names)) if i != drop]
    pos = SWIVEL + [0.0] * 8
    vel = [0.0] * 4 + WHEEL_SPEED
    ctl.vehicle.set(names=[names[i] for i in keep], position=[pos[i] for i in keep], velocity=[vel[i] for i in keep])
    assert ctl.wait_torque(np.zeros(8), 3.0)
    assert wait(lambda: "joint_states lacks joint(s) caster2_left_wheel_joint" in ctl.log(), 3.0), ctl.log()[-1500:]
    assert wait(lambda: ctl.status.last() == "stale_odometry", 3.0)
    ctl.restore()

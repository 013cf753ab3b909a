"""Path timing over DDS in lock-step: a stamped circle, a preemption at speed, an over-fast path.

A real simulator and controller in lock-step (the simulator's state stamps are
the controller's clock), driven by an independent client (:class:`Probe`) that
publishes nav_msgs/Path messages and records /odom and the tracking error.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from conftest import CONFIG, Processes, executable
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry, Path
from reliability_common import LATCHED, Probe, diagnostic_values, make_path, probe, wait
from std_msgs.msg import String

from asoc_ugv_sim.conversions import quaternion_to_yaw

PERIOD = 0.005  # [s] lock-step period = 1 / control_rate
R, V = 1.5, 1.2  # [m], [m/s]: centripetal 0.96 m/s^2, within the default max_accel 1 m/s^2
DEEP = 40_000  # samples kept by the recorders (a whole run)
START = 60.0  # [s] bound for the nodes to come up on a loaded machine


def _node(name: str, *params: str) -> list[str]:
    argv = [executable(name), "--ros-args", "--params-file", str(CONFIG)]
    for p in params:
        argv += ["-p", f"{name}:{p}"]
    return argv


def _circle_pose(t: np.ndarray) -> np.ndarray:
    th = V * t / R
    return np.column_stack((R * np.sin(th), R * (1.0 - np.cos(th)), th))


def _odom(msg: Odometry) -> tuple[float, float, float, float]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return t, p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)


def _error(msg: Vector3Stamped) -> tuple[float, float]:
    t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return t, math.hypot(msg.vector.x, msg.vector.y)


def test_stamped_circle_preemption_at_speed_and_over_fast_path(processes: Processes) -> None:
    processes.start("simulator", _node("simulator", "time_mode:=lockstep", f"lockstep_period:={PERIOD}",
                                       "log_period:=0.0"))
    processes.start("controller", _node("controller", "lockstep:=true", f"control_rate:={1.0 / PERIOD}",
                                        "reference_decimation:=1"))
    with probe("timing_probe") as pr:
        _run(processes, pr)


def _run(processes: Processes, pr: Probe) -> None:
    odom = pr.record(Odometry, "/odom", keep=_odom)
    err = pr.record(Vector3Stamped, "/controller/tracking_error", keep=_error)
    status = pr.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
    diag = pr.record(DiagnosticArray, "/diagnostics", keep=lambda m: diagnostic_values(m, "control"))
    pub = pr.publisher(Path, "/path", LATCHED)
    assert wait(lambda: status.messages and status.messages[-1] == "idle" and odom.messages, START), \
        processes.dump_logs()
    assert pr.wait_for_subscribers(pub, 1, START)

    # 1. A circle, poses every 20 ms, relative stamps (first 0: due from the moment it is taken, t = 0
    # in lock-step). The vehicle starts at rest, so the path is late by the start ramp; the controller
    # says by how much, and the reference is the stamps shifted by exactly that.
    t_circle = np.arange(0.0, 1.5 * 2.0 * math.pi * R / V, 0.02)
    pub.publish(make_path(_circle_pose(t_circle), t_circle, stamp0_ns=0))
    log = "controller"
    assert wait(lambda: "late by" in processes.log(log), START), processes.dump_logs()
    lateness = float(re.search(r"late by ([0-9.]+) s", processes.log(log)).group(1))  # type: ignore[union-attr]
    t_switch_goal = 6.0  # [s] of simulated time: preempt there, at speed, mid-circle
    assert wait(lambda: odom.messages and odom.messages[-1][0] >= t_switch_goal, 120.0), processes.dump_logs()

    # 2. Preemption at speed: an untimed line from where the vehicle is, at a right angle to its velocity.
    _, x, y, yaw = odom.messages[-1]
    radial = (x - 0.0, y - R)  # outward from the circle's centre (0, R): perpendicular to the velocity
    n = math.hypot(*radial)
    line = [(x, y, yaw), (x + 8.0 * radial[0] / n, y + 8.0 * radial[1] / n, yaw)]
    pub.publish(make_path(line, None))  # untimed: nominal_speed 1 m/s
    assert wait(lambda: processes.log(log).count("tracking ") >= 2, 60.0), processes.dump_logs()
    assert wait(lambda: status.messages[-1] == "complete", 120.0), processes.dump_logs()

    # 3. An over-fast path: 20 m stamped over 0.2 s (100 m/s) is time-scaled to max_speed, and says so.
    _, x, y, yaw = odom.messages[-1]
    pub.publish(make_path([(x, y, yaw), (x + 20.0, y, yaw)], [0.0, 0.2], stamp0_ns=0))
    assert wait(lambda: "time-scaled x" in processes.log(log), 60.0), processes.dump_logs()
    factor = float(re.search(r"time-scaled x([0-9.]+) to the limits", processes.log(log)).group(1))  # type: ignore[union-attr]
    assert factor >= 20.0  # 100 m/s to max_speed 5 m/s
    # ... and /diagnostics carries the factor of the path being tracked (1 s period, steady clock)
    assert wait(lambda: any(d is not None and abs(float(d["time_scale"]) - factor) < 0.01 for d in diag.messages),
                10.0), diag.messages[-3:]
    _check_circle_and_switch(odom.messages, err.messages, lateness)


def _check_circle_and_switch(odom: list[Any], err: list[Any], lateness: float) -> None:
    a = np.array(odom)
    a = a[np.unique(a[:, 0], return_index=True)[1]]
    e = np.array(err)
    # the preemption: the first time the reference leaves the circle is the switch
    t_switch = _switch_time(a)
    # Circle, after its start ramp (3 T_r / 2 = 3 lateness after t = 0) and before the switch: against the stamps
    # shifted by the reported lateness. Bound 5 mm (the spline's feed-forward is smooth; the ID law with the
    # paper's gains leaves well under a millimetre of lag at 0.96 m/s^2).
    on = (a[:, 0] > 3.0 * lateness + 0.5) & (a[:, 0] < t_switch - 0.05)
    assert on.sum() > 100
    want = _circle_pose(a[on, 0] - lateness)
    rms = float(np.sqrt(np.mean((a[on, 1] - want[:, 0]) ** 2 + (a[on, 2] - want[:, 1]) ** 2)))
    assert rms < 5e-3, f"circle tracked with {rms * 1e3:.2f} mm RMS against its stamps"
    # Through the switch (1 s before to 3 s after): the new reference starts at the vehicle's pose and
    # velocity, so no step of error. Measured about 1 mm (the ID law's lag while the lead-in's acceleration
    # sets in, the old circle's 0.96 m/s^2 dropping to 0); bound 10 mm: 40 times below the 0.4-0.6 m a
    # restart from rest left at this speed, and 5 times below the 5 cm start_tolerance a reference starting
    # at the path's first pose instead of the vehicle could leave.
    near = (e[:, 0] > t_switch - 1.0) & (e[:, 0] < t_switch + 3.0)
    assert near.sum() > 100
    assert float(e[near, 1].max()) < 0.01, f"max error {e[near, 1].max() * 1e3:.1f} mm through the switch"


def _switch_time(a: np.ndarray) -> float:
    """[s] when the vehicle leaves the circle (its distance from the centre departs from R by 5 cm)."""
    r = np.hypot(a[:, 1], a[:, 2] - R)
    moving = a[:, 0] > 1.0
    off = np.nonzero(moving & (np.abs(r - R) > 0.05))[0]
    assert off.size, "the vehicle never left the circle"
    return float(a[off[0], 0]) - 1.0  # the lead-in bends away within about a second of the switch

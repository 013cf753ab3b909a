"""Driven as Nav2 drives a controller: the FollowPath action and velocity commands, over DDS in lock-step.

A real simulator and controller in lock-step; the test's :class:`Probe` is the
action client (as Nav2's bt_navigator) and the teleop (TwistStamped on
``/controller/cmd_vel``), and records ``/odom`` and ``/controller/status``.
"""

from __future__ import annotations

import math
import time
from typing import Any

from action_msgs.msg import GoalStatus
from conftest import CONFIG, Processes, executable
from geometry_msgs.msg import TwistStamped
from nav2_msgs.action import FollowPath
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient
from reliability_common import LATCHED, Probe, make_path, probe, wait
from std_msgs.msg import String

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import quaternion_to_yaw

PERIOD = 0.005  # [s] lock-step period
START = 60.0  # [s] bound for the nodes to come up on a loaded machine
RUN = 180.0  # [s] bound for a goal of a few seconds of simulated time on a loaded machine
MAX_DECEL = 2.0  # [m/s^2] the controller's default


def _node(name: str, *params: str) -> list[str]:
    argv = [executable(name), "--ros-args", "--params-file", str(CONFIG)]
    for p in params:
        argv += ["-p", f"{name}:{p}"]
    return argv


def _odom(msg: Odometry) -> tuple[float, float, float, float, float, float, float]:
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return t, p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w), tw.linear.x, tw.linear.y, tw.angular.z


class _Goal:
    """One FollowPath goal sent by the probe: its feedback, handle and result."""

    def __init__(self, client: ActionClient, path: Any) -> None:
        self.feedback: list[tuple[float, float]] = []
        goal = FollowPath.Goal()
        goal.path = path
        goal.controller_id = "FollowPath"
        self._sent = client.send_goal_async(goal, feedback_callback=self._on_feedback)
        self._result: Any = None
        assert wait(self._sent.done, START)
        self.handle = self._sent.result()
        assert self.handle.accepted
        self._result = self.handle.get_result_async()

    def _on_feedback(self, msg: Any) -> None:
        self.feedback.append((msg.feedback.distance_to_goal, msg.feedback.speed))

    def result(self, timeout: float = RUN) -> Any:
        assert wait(self._result.done, timeout), "no result"
        return self._result.result()


def _here(odom: Any) -> tuple[float, float, float]:
    _, x, y, yaw, *_ = odom.messages[-1]
    return x, y, yaw


def _line(start: tuple[float, float, float], dx: float, dy: float, frame: str = "odom") -> Any:
    x, y, yaw = start
    return make_path([(x, y, yaw), (x + dx, y + dy, yaw)], None, frame=frame)


def test_follow_path_action_and_velocity_commands(processes: Processes) -> None:
    processes.start("simulator", _node("simulator", "time_mode:=lockstep", f"lockstep_period:={PERIOD}",
                                       "log_period:=0.0"))
    processes.start("controller", _node("controller", "lockstep:=true", f"control_rate:={1.0 / PERIOD}",
                                        "cmd_vel_timeout:=3.0"))
    with probe("follow_path_probe") as pr:
        odom = pr.record(Odometry, interface.ODOM_TOPIC, keep=_odom)
        status = pr.record(String, interface.STATUS_TOPIC, LATCHED, keep=lambda m: m.data)
        client = ActionClient(pr.node, FollowPath, interface.FOLLOW_PATH_ACTION)
        assert wait(lambda: bool(status.messages and odom.messages), START), processes.dump_logs()
        assert client.wait_for_server(timeout_sec=START), processes.dump_logs()
        _goals(processes, pr, client, odom)
        _send_path_action(processes, odom)
        _velocity(processes, pr, odom, status)


def _goals(processes: Processes, pr: Probe, client: ActionClient, odom: Any) -> None:
    # 1. success, with feedback at >= 5 Hz of simulated time (10 Hz by design)
    t0 = odom.messages[-1][0]
    g = _Goal(client, _line(_here(odom), 1.0, 0.0))
    res = g.result()
    t1 = odom.messages[-1][0]
    assert res.status == GoalStatus.STATUS_SUCCEEDED, processes.dump_logs()
    assert res.result.error_code == FollowPath.Result.NONE
    assert len(g.feedback) >= 5.0 * (t1 - t0) - 2, (len(g.feedback), t1 - t0)
    assert g.feedback[0][0] > 0.8 and g.feedback[-1][0] < 0.1  # distance to goal: 1 m down to ~0
    assert max(s for _, s in g.feedback) > 0.5  # speed: the vehicle's

    # 2. a path in another frame: INVALID_PATH with the reason
    res = _Goal(client, _line(_here(odom), 1.0, 0.0, frame="map")).result()
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.error_code == FollowPath.Result.INVALID_PATH
    assert "'map'" in res.result.error_msg

    # 3. cancel mid-way: the active stop, then canceled; the vehicle stops within v^2 / (2 max_decel) + margin
    g = _Goal(client, _line(_here(odom), 0.0, 6.0))
    assert wait(lambda: math.hypot(*odom.messages[-1][4:6]) > 0.8, RUN), processes.dump_logs()
    _, x0, y0, _, vx, vy, _ = odom.messages[-1]
    v0 = math.hypot(vx, vy)
    cancel = g.handle.cancel_goal_async()
    res = g.result()
    assert cancel.done()
    assert res.status == GoalStatus.STATUS_CANCELED, processes.dump_logs()
    _, x1, y1, _, vx, vy, _ = odom.messages[-1]
    assert math.hypot(vx, vy) < 0.05
    # v grows a little between the sample and the cancel's arrival (0.1 m of margin for it and the law's lag)
    assert math.hypot(x1 - x0, y1 - y0) < v0 * v0 / (2.0 * MAX_DECEL) + 0.1 + 0.2 * v0

    # 4. a second goal preempts the first: the first ends aborted with NONE (as Nav2), the second succeeds
    first = _Goal(client, _line(_here(odom), 4.0, 0.0))
    assert wait(lambda: math.hypot(*odom.messages[-1][4:6]) > 0.5, RUN), processes.dump_logs()
    x, y, yaw = _here(odom)
    second = _Goal(client, make_path([(x, y, yaw), (x + 0.5, y + 0.5, yaw)], None))
    res = first.result()
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.error_code == FollowPath.Result.NONE and "preempted" in res.result.error_msg
    assert second.result().status == GoalStatus.STATUS_SUCCEEDED, processes.dump_logs()


def _send_path_action(processes: Processes, odom: Any) -> None:
    x, y, _ = _here(odom)
    proc = processes.start("send_path", [executable("send_path"), "line", "--size", "0.5", "--x", f"{x}",
                                         "--y", f"{y}", "--action", "--wait", str(START)])
    assert proc.wait(timeout=RUN) == 0, processes.dump_logs()
    assert "goal succeeded" in processes.log("send_path")


def _velocity(processes: Processes, pr: Probe, odom: Any, status: Any) -> None:
    pub = pr.publisher(TwistStamped, interface.CMD_VEL_TOPIC)
    assert pr.wait_for_subscribers(pub, 1, START)
    cmd = (0.4, 0.3, 0.2)  # [m/s, m/s, rad/s] in base_link
    sending = [True]

    def send() -> None:
        if sending[0]:
            msg = TwistStamped()
            msg.header.frame_id = interface.BASE_FRAME
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = cmd
            pub.publish(msg)

    pr.timer(0.02, send)
    assert wait(lambda: status.messages[-1] == "cmd_vel", START), processes.dump_logs()
    t_start = odom.messages[-1][0]
    assert wait(lambda: odom.messages[-1][0] > t_start + 6.0, RUN), processes.dump_logs()
    recent = [m for m in list(odom.messages) if m[0] > t_start + 3.0]
    assert len(recent) > 100
    for i, want in enumerate(cmd):
        got = sum(m[4 + i] for m in recent) / len(recent)
        assert abs(got - want) <= 0.03 * abs(want) + 2e-3, (i, got, want)
    sending[0] = False
    t_stop = time.monotonic()
    assert wait(lambda: status.messages[-1] == "idle", RUN), processes.dump_logs()
    assert "older than cmd_vel_timeout" in processes.log("controller")
    assert wait(lambda: math.hypot(*odom.messages[-1][4:6]) < 0.01, RUN), processes.dump_logs()
    assert time.monotonic() - t_stop < RUN

"""Shared tools of the reliability tests (``test_reliability_*.py``); this module has no tests.

:class:`Probe` is an rclpy node in the test process, on its own context, spun by a
background thread: it publishes what a test feeds the system under test (paths,
torque commands, fake odometry) and records what the system publishes, with the
middleware's reception time of every message. The DDS domain and localhost
discovery come from ``conftest`` (imported first, before rclpy), so the probe
talks only to the processes of this test run.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import conftest  # first: sets ROS_DOMAIN_ID and localhost discovery before rclpy loads
import numpy as np
import rclpy
import yaml
from conftest import wait_until
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from asoc_ugv_sim import interface

__all__ = [
    "LATCHED",
    "RELIABLE",
    "Probe",
    "Received",
    "diagnostic_values",
    "make_path",
    "write_params",
]

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CONFIG_TEXT = conftest.CONFIG.read_text()


@dataclass
class Received:
    """Messages of one topic with their reception times."""

    messages: list[Any] = field(default_factory=list)
    received_ns: list[int] = field(default_factory=list)  # middleware reception time [ns], system clock
    source_ns: list[int] = field(default_factory=list)  # publication time at the sender [ns], system clock
    local_s: list[float] = field(default_factory=list)  # time.monotonic() in the callback [s]

    def __len__(self) -> int:
        return len(self.messages)

    def last(self) -> Any:
        return self.messages[-1] if self.messages else None

    def since(self, t_monotonic: float) -> list[Any]:
        """Messages whose callback ran at or after ``t_monotonic``."""
        return [m for m, t in zip(self.messages, self.local_s, strict=False) if t >= t_monotonic]

    def received_after(self, t_ns: int) -> list[tuple[int, Any]]:
        """(reception time [ns], message) of the messages the middleware received at or after ``t_ns``.

        Latencies are measured with these times (system clock, taken when the message
        arrived), not with the callback times, which lag when the probe's Python is busy.
        """
        return [(t, m) for m, t in zip(list(self.messages), list(self.received_ns), strict=False) if t >= t_ns]


class Probe:
    """A test-side rclpy node on its own context, spun in a thread; ``close()`` ends it."""

    def __init__(self, name: str = "reliability_probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.topics: dict[str, Received] = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, rclpy.executors.ShutdownException):  # type: ignore[attr-defined]
            pass
        except Exception:  # the context shut down under the executor
            if self.context.ok():
                raise

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- publishing and recording

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def record(
        self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE, keep: Callable[[Any], Any] | None = None
    ) -> Received:
        """Record every message of ``topic`` (``keep(msg)`` instead of the message if given)."""
        rec = Received()
        self.topics[topic] = rec

        def on_message(msg: Any, info: Any) -> None:  # two parameters: rclpy passes the MessageInfo
            now = time.monotonic()
            t_ns = src_ns = 0
            if isinstance(info, dict):
                t_ns = int(info.get("received_timestamp") or 0)
                src_ns = int(info.get("source_timestamp") or 0)
            value = keep(msg) if keep is not None else msg
            with self.lock:
                rec.messages.append(value)
                rec.received_ns.append(t_ns or time.time_ns())
                rec.source_ns.append(src_ns)
                rec.local_s.append(now)

        self.node.create_subscription(msg_type, topic, on_message, qos)
        return rec

    def timer(self, period: float, callback: Callable[[], None]) -> Any:
        return self.node.create_timer(period, callback)

    def wait_for_subscribers(self, pub: Any, count: int = 1, timeout: float = 30.0) -> bool:
        return wait(lambda: pub.get_subscription_count() >= count, timeout)

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 30.0) -> bool:
        return wait(lambda: self.node.count_publishers(topic) >= count, timeout)


def wait(predicate: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    """Poll ``predicate`` until true or ``timeout`` [s] passes (conftest's ``wait_until``, 20 ms polls)."""
    return bool(wait_until(predicate, timeout, period))


@contextmanager
def probe(name: str = "reliability_probe") -> Iterator[Probe]:
    p = Probe(name)
    try:
        yield p
    finally:
        p.close()


def diagnostic_values(msg: Any, name_contains: str) -> dict[str, str] | None:
    """KeyValues of the status whose name contains ``name_contains`` in a DiagnosticArray, or None."""
    for status in msg.status:
        if name_contains in status.name:
            return {kv.key: kv.value for kv in status.values}
    return None


def make_path(
    poses: np.ndarray | list[tuple[float, float, float]],
    stamps_s: list[float] | np.ndarray | None = None,
    frame: str = "odom",
    quaternions: list[tuple[float, float, float, float]] | None = None,
    stamp0_ns: int | None = None,
) -> Any:
    """A nav_msgs/Path from poses (x, y, yaw) [m, m, rad], optional stamps [s], optional explicit quaternions."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    t0 = time.time_ns() if stamp0_ns is None else stamp0_ns
    msg = PathMsg()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0, 1_000_000_000)
    out = []
    for i, (x, y, yaw) in enumerate(poses):
        ps = PoseStamped()
        ps.header.frame_id = frame
        off = 0 if stamps_s is None else round(float(stamps_s[i]) * 1e9)
        ps.header.stamp.sec, ps.header.stamp.nanosec = divmod(t0 + off, 1_000_000_000)
        ps.pose.position.x = float(x)
        ps.pose.position.y = float(y)
        q = quaternions[i] if quaternions is not None else (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
        ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z, ps.pose.orientation.w = map(float, q)
        out.append(ps)
    msg.poses = out
    return msg


def write_params(path: Path, vehicle: dict[str, Any] | None = None, drop: tuple[str, ...] = (),
                 sections: dict[str, dict[str, Any]] | None = None, wildcard: dict[str, Any] | None = None) -> Path:
    """A params file: config/asoc_ugv.yaml with ``vehicle`` entries replaced/added, some dropped, extra sections."""
    doc = yaml.safe_load(CONFIG_TEXT)
    veh = doc["/**"]["ros__parameters"]["vehicle"]
    for name in drop:
        veh.pop(name)
    veh.update(vehicle or {})
    doc["/**"]["ros__parameters"].update(wildcard or {})
    for node, params in (sections or {}).items():
        doc[node] = {"ros__parameters": params}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def yaw_of(q: Any) -> float:
    """Yaw [rad] of a geometry_msgs Quaternion (normalised)."""
    n = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    x, y, z, w = q.x / n, q.y / n, q.z / n, q.w / n
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def joint_names(n: int = 4) -> list[str]:
    """The simulator's joint order (:func:`asoc_ugv_sim.interface.joint_names`), 4 casters by default."""
    return interface.joint_names(n)


class FakeVehicle:
    """Publishes /odom and /joint_states from the probe at ``rate`` [Hz], content set by the test.

    The vehicle is at rest at ``pose`` unless the fields are changed; ``age`` [s] makes the
    stamps that much older than now; ``odom_on`` / ``joints_on`` stop either stream.
    Changes are picked up at the next tick (attributes are read under the probe's lock).
    """

    def __init__(self, probe: Probe, rate: float = 100.0, n: int = 4) -> None:
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState

        self.probe = probe
        self.pose = [0.0, 0.0, 0.0]  # x [m], y [m], yaw [rad]
        self.twist = [0.0, 0.0, 0.0]  # base_link v_x [m/s], v_y [m/s], w [rad/s]
        self.quaternion: tuple[float, float, float, float] | None = None  # overrides the yaw
        self.names = joint_names(n)
        self.position = [0.0] * (3 * n)
        self.velocity = [0.0] * (3 * n)
        self.age = 0.0
        self.odom_on = True
        self.joints_on = True
        self.published = 0
        self.publish_ns: list[int] = []  # time.time_ns() of every tick's publications (a witness of stalls)
        self._odom_cls, self._js_cls = Odometry, JointState
        self._pub_odom = probe.publisher(Odometry, "/odom")
        self._pub_js = probe.publisher(JointState, "/joint_states")
        self.timer = probe.timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        with self.probe.lock:
            stamp_ns = time.time_ns() - round(self.age * 1e9)
            sec, nsec = divmod(stamp_ns, 1_000_000_000)
            if self.odom_on:
                o = self._odom_cls()
                o.header.frame_id, o.child_frame_id = "odom", "base_link"
                o.header.stamp.sec, o.header.stamp.nanosec = sec, nsec
                o.pose.pose.position.x, o.pose.pose.position.y = float(self.pose[0]), float(self.pose[1])
                q = self.quaternion or (0.0, 0.0, math.sin(0.5 * self.pose[2]), math.cos(0.5 * self.pose[2]))
                (
                    o.pose.pose.orientation.x,
                    o.pose.pose.orientation.y,
                    o.pose.pose.orientation.z,
                    o.pose.pose.orientation.w,
                ) = map(float, q)
                o.twist.twist.linear.x, o.twist.twist.linear.y, o.twist.twist.angular.z = map(float, self.twist)
                self._pub_odom.publish(o)
            if self.joints_on:
                j = self._js_cls()
                j.header.stamp.sec, j.header.stamp.nanosec = sec, nsec
                j.name = list(self.names)
                j.position = [float(v) for v in self.position]
                j.velocity = [float(v) for v in self.velocity]
                j.effort = [0.0] * len(self.names)
                self._pub_js.publish(j)
            self.published += 1
            self.publish_ns.append(time.time_ns())

    def set(self, **fields: Any) -> None:
        with self.probe.lock:
            for k, v in fields.items():
                setattr(self, k, v)


def fleet_paths_complete(processes: Any, probe: Probe, status: dict[str, Received], odom: dict[str, Received],
                         paths: dict[str, tuple[list[str], np.ndarray]]) -> None:
    """Send each namespace its path (``send_path`` arguments, poses) and check that every one completes.

    ``status``/``odom``: each namespace's recorded ``controller/status`` strings and ``odom`` (x, y).
    One /clock publisher throughout; each vehicle ends at the end of its own path.
    """
    for ns, (args, _) in paths.items():
        sender = processes.start(f"send_path_{ns}", [conftest.executable("send_path"), *args, "--wait", "30",
                                                     "--ros-args", "-r", f"__ns:=/{ns}"])
        assert sender.wait(timeout=60) == 0, processes.log(f"send_path_{ns}")
    assert wait(lambda: all(s.messages and s.messages[-1] == "complete" for s in status.values()), 120.0), \
        ({ns: s.messages for ns, s in status.items()}, processes.dump_logs())
    assert probe.node.count_publishers("/clock") == 1
    for ns, (_, poses) in paths.items():
        x, y = odom[ns].messages[-1]
        assert math.hypot(x - poses[-1, 0], y - poses[-1, 1]) < 0.05, (ns, (x, y), poses[-1])
        assert "tracking" in status[ns].messages


def step_path(steps: int, y: float = 0.0) -> tuple[list[str], np.ndarray]:
    """(``send_path`` arguments, poses) of a 1 m step path of ``steps`` stairs starting at (0, ``y``)."""
    from asoc_ugv_control.shapes import make_path

    args = ["step", "--size", "1.0", "--steps", str(steps)] + (["--y", str(y)] if y else [])
    return args, make_path("step", size=1.0, steps=steps) + np.array([0.0, y, 0.0])


def odom_xy(m: Any) -> tuple[float, float]:
    """The position (x, y) [m] of an Odometry message."""
    return m.pose.pose.position.x, m.pose.pose.position.y


def fleet_idle(processes: Any, probe: Probe, namespaces: Any, timeout: float) -> tuple[dict[str, Received], ...]:
    """Record each namespace's controller status and odometry (x, y); wait until every controller is idle.

    Returns (status, odom), each a dict namespace -> Received; one /clock publisher by then.
    """
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    status = {ns: probe.record(String, f"/{ns}/controller/status", LATCHED, keep=lambda m: m.data) for ns in namespaces}
    odom = {ns: probe.record(Odometry, f"/{ns}/odom", keep=odom_xy) for ns in namespaces}
    assert wait(lambda: all(s.messages and s.messages[-1] == "idle" for s in status.values()), timeout), \
        processes.dump_logs()
    assert probe.node.count_publishers("/clock") == 1
    return status, odom

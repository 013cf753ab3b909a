"""The controller node's message helpers, ROS types only: outputs, /path copies, publisher checks, diagnostics.

Kept out of :mod:`~asoc_ugv_control.controller_node` so that the node stays a thin
shell: filling the reference and error messages, decoding and checking a path,
taking a velocity command, pairing /path copies
(:class:`PathDeduplicator`), naming a second publisher (:class:`PublisherWatch`),
the counters and message of ``/diagnostics`` (:class:`ControlStats`,
:func:`diagnostics_message`).
"""

from __future__ import annotations

import array
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import QoSPolicyKind, qos_policy_name_from_kind

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import ns_to_stamp
from asoc_ugv_sim.model import wrap_angle
from asoc_ugv_sim.path_codec import DecodedPath, PathConversionError, decode_path

from .path_tracker import Event
from .trajectory import Reference
from .velocity_command import VelocityCommand, VelocityCommandError

__all__ = [
    "ControlStats",
    "PathDeduplicator",
    "PublisherWatch",
    "decode_checked",
    "diagnostics_message",
    "fill_error",
    "fill_reference",
    "incompatible_path_qos",
    "log_events",
    "publish_timed",
    "reference_messages",
    "take_velocity",
]


@dataclass
class ControlStats:
    """Counters of /diagnostics; the timing ones cover one diagnostics period."""

    ticks: int = 0
    stale_ticks: int = 0
    law_errors: int = 0
    compute_time: float = 0.0  # [s] summed over the period
    compute_max: float = 0.0  # [s]
    compute_count: int = 0
    publish_max: float = 0.0  # [s]

    def computed(self, dt: float) -> None:
        """Count one law evaluation of ``dt`` [s]."""
        self.compute_time += dt
        self.compute_count += 1
        self.compute_max = max(self.compute_max, dt)

    def values(self) -> dict[str, float | int]:
        """Return the counters as /diagnostics reports them (times in ms), and start a new period."""
        count = max(1, self.compute_count)
        out = {
            "ticks": self.ticks,
            "stale_ticks": self.stale_ticks,
            "compute_time_mean_ms": 1e3 * self.compute_time / count,
            "compute_time_max_ms": 1e3 * self.compute_max,
            "command_publish_time_max_ms": 1e3 * self.publish_max,
            "law_errors": self.law_errors,
        }
        self.compute_time = self.compute_max = self.publish_max = 0.0
        self.compute_count = 0
        return out


def fill_reference(msg: Odometry, now_ns: int, ref: Reference) -> None:
    """Write ``ref`` into a /controller/reference message (twist in ``base_link_desired``)."""
    pd, vd = ref.position, ref.velocity
    ns_to_stamp(now_ns, msg.header.stamp)
    msg.pose.pose.position.x = float(pd[0])
    msg.pose.pose.position.y = float(pd[1])
    half = 0.5 * float(pd[2])
    msg.pose.pose.orientation.z = math.sin(half)
    msg.pose.pose.orientation.w = math.cos(half)
    c, s = math.cos(pd[2]), math.sin(pd[2])  # desired velocity in base_link_desired
    msg.twist.twist.linear.x = float(c * vd[0] + s * vd[1])
    msg.twist.twist.linear.y = float(-s * vd[0] + c * vd[1])
    msg.twist.twist.angular.z = float(vd[2])


def fill_error(msg: Vector3Stamped, now_ns: int, pose: np.ndarray, ref: Reference) -> None:
    """Write the tracking error ``X - X_d`` (heading wrapped) into a /controller/tracking_error message."""
    pd = ref.position
    ns_to_stamp(now_ns, msg.header.stamp)
    msg.vector.x = float(pose[0] - pd[0])
    msg.vector.y = float(pose[1] - pd[1])
    msg.vector.z = float(wrap_angle(pose[2] - pd[2]))


class PathDeduplicator:
    """Take each /path message once although two subscriptions (latched, volatile) may both deliver it.

    A transient-local publisher matches both subscriptions, so each of its messages
    comes twice, once through each. A message is known by its bytes (length and
    hash: rclpy's MessageInfo, with the publisher's sequence number, is not passed
    to raw subscriptions under the events executor); it is a copy when the *other*
    subscription took the same bytes and that one has not been paired yet. A path
    re-sent with the same bytes is thus still taken once per sending.
    """

    def __init__(self, keep: int = 16) -> None:
        self._unpaired: tuple[deque[tuple[int, int]], deque[tuple[int, int]]] = (deque(maxlen=keep),
                                                                                 deque(maxlen=keep))

    def first(self, source: int, data: bytes) -> bool:
        """Whether ``data`` that came through subscription ``source`` (0 or 1) is new (not a copy)."""
        key = (len(data), hash(data))
        other = self._unpaired[1 - source]
        if key in other:
            other.remove(key)
            return False
        self._unpaired[source].append(key)
        return True


class PublisherWatch:
    """Says once, naming the nodes, when a topic the controller reads has more than one publisher."""

    def __init__(self, node: Node, topics: tuple[str, ...]) -> None:
        self._node = node
        self._names = {topic: node.resolve_topic_name(topic) for topic in topics}
        self._warned: dict[str, tuple[str, ...]] = {}

    def check(self) -> list[str]:
        """Return the warnings of this check (a set of publishers is named once, until it changes)."""
        out = []
        for topic, name in self._names.items():
            infos = self._node.get_publishers_info_by_topic(name)
            nodes = tuple(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
            if len(nodes) <= 1:
                self._warned.pop(topic, None)
            elif self._warned.get(topic) != nodes:
                self._warned[topic] = nodes
                out.append(f"{len(nodes)} publishers on {name}: {', '.join(nodes)}; "
                           "the controller takes whichever message came last")
        return out


def diagnostics_message(name: str, status_text: str, values: dict[str, Any], stamp: Any) -> DiagnosticArray:
    """The controller's /diagnostics: WARN while the status is stale, rejected or aborted, else OK."""
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = "asoc_ugv_control"
    bad = status_text == "stale_odometry" or status_text.startswith(("rejected", "aborted"))
    status.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
    status.message = status_text
    status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [status]
    return msg


def decode_checked(data: bytes, frame: str, check: Callable[[np.ndarray, np.ndarray], str | None]
                   ) -> tuple[DecodedPath | None, str | None]:
    """Decode a raw nav_msgs/Path and check its frames (``frame``) and poses (``check``): (path, why rejected)."""
    try:
        path = decode_path(data, Path)
    except PathConversionError as exc:
        return None, str(exc)
    except Exception as exc:  # noqa: BLE001 - a malformed (latched) message must not end the node
        return None, f"path message does not decode: {type(exc).__name__}: {exc}"
    if path.frame_id != frame:
        return path, f"path frame {path.frame_id!r} is not the odometry frame {frame!r}"
    wrong = path.first_pose_frame_not_in(("", frame))
    if wrong is not None:
        return path, f"pose {wrong[0]}: frame {wrong[1]!r} is not the odometry frame {frame!r}"
    return path, check(path.poses, path.stamps)


def take_velocity(command: VelocityCommand, msg: Twist | TwistStamped, now_ns: int) -> list[str]:
    """Hand a ~/cmd_vel message received at ``now_ns`` [ns] to ``command``; the warnings to log.

    A TwistStamped in another frame than ``base_link`` (or '') and a non-finite command are ignored.
    """
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    if isinstance(msg, TwistStamped) and msg.header.frame_id not in ("", interface.BASE_FRAME):
        return [f"velocity command in frame {msg.header.frame_id!r} ignored: expected {interface.BASE_FRAME!r} or ''"]
    try:
        note = command.set_command(twist.linear.x, twist.linear.y, twist.angular.z, now_ns)
    except VelocityCommandError as exc:
        return [f"{exc}: ignored"]
    return [] if note is None else [f"velocity command: {note}"]


def incompatible_path_qos(latched: bool, kind: QoSPolicyKind) -> str | None:
    """The error for a /path publisher incompatible with the (``latched``) subscription, None: no matter."""
    if latched and kind == QoSPolicyKind.DURABILITY:  # a volatile publisher: the volatile subscription has it
        return None
    return (f"a /path publisher offers an incompatible {qos_policy_name_from_kind(kind)} policy: its paths do not "
            "arrive (publish reliable)")


def reference_messages(frame: str) -> tuple[Odometry, Vector3Stamped]:
    """The reused /controller/reference and /controller/tracking_error messages, their frames set."""
    ref, err = Odometry(), Vector3Stamped()
    ref.header.frame_id = err.header.frame_id = frame
    ref.child_frame_id = interface.REFERENCE_FRAME
    return ref, err


def log_events(log: Any, events: list[Event], throttle: float) -> None:
    """Emit the tracker's log lines (any thread); one call site per severity, as rclpy requires."""
    for ev in events:
        if ev.throttle:  # the per-tick warning "zero torque: <why>"
            log.warning(ev.text, throttle_duration_sec=throttle)
        elif ev.level >= logging.ERROR:
            log.error(ev.text)
        elif ev.level >= logging.WARNING:
            log.warning(ev.text)
        else:
            log.info(ev.text)


PUBLISH_BLOCKED = 0.05  # [s] a torque publish longer than this is reported as blocked in the middleware


def publish_timed(publisher: Any, msg: Any, tau: np.ndarray, stats: ControlStats, log: Any) -> None:
    """Publish the torques ``tau`` (2n,) [N m] in ``msg``, timing the write (``stats.publish_max``).

    A write that blocks longer than :data:`PUBLISH_BLOCKED` (Fast DDS, e.g. while a large
    message is being received) is said in a throttled warning, so that a late command is not
    taken for a slow control law.
    """
    msg.data = array.array("d", np.ascontiguousarray(tau, dtype=np.float64).tobytes())
    t0 = time.perf_counter()
    publisher.publish(msg)
    dt = time.perf_counter() - t0
    stats.publish_max = max(stats.publish_max, dt)
    if dt > PUBLISH_BLOCKED:
        log.warning(f"publishing the torque command blocked {dt * 1e3:.0f} ms in the middleware (DDS write)",
                    throttle_duration_sec=1.0)

"""The controller node's message helpers, ROS types only: outputs, /path copies, publisher checks, diagnostics.

Kept out of :mod:`~asoc_ugv_control.controller_node` so that the node stays a thin
shell: filling the reference and error messages, decoding and checking a path,
taking a velocity command, pairing /path copies
(:class:`PathDeduplicator`), naming a second publisher (:class:`PublisherWatch`),
the counters and message of ``/diagnostics`` (:class:`ControlStats`,
:func:`diagnostics_message`).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import QoSPolicyKind, qos_policy_name_from_kind

from asoc_ugv_sim import interface
from asoc_ugv_sim.cdr_templates import CdrTemplate, odometry_template, vector3_stamped_template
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
    "error_values",
    "incompatible_path_qos",
    "log_events",
    "publish_timed",
    "reference_templates",
    "reference_values",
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


def reference_values(out: np.ndarray, ref: Reference) -> np.ndarray:
    """The values of a /controller/reference template (twist in ``base_link_desired``) in ``out`` (7,)."""
    pd, vd = ref.position, ref.velocity
    yaw = float(pd[2])
    c, s = math.cos(yaw), math.sin(yaw)  # desired velocity in base_link_desired
    out[0] = pd[0]
    out[1] = pd[1]
    out[2] = math.sin(0.5 * yaw)
    out[3] = math.cos(0.5 * yaw)
    out[4] = c * vd[0] + s * vd[1]
    out[5] = -s * vd[0] + c * vd[1]
    out[6] = vd[2]
    return out


def error_values(out: np.ndarray, pose: np.ndarray, ref: Reference) -> np.ndarray:
    """The tracking error ``X - X_d`` (heading wrapped) of a /controller/tracking_error template in ``out`` (3,)."""
    pd = ref.position
    out[0] = pose[0] - pd[0]
    out[1] = pose[1] - pd[1]
    out[2] = wrap_angle(float(pose[2] - pd[2]))
    return out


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


def reference_templates(frame: str) -> tuple[CdrTemplate, CdrTemplate]:
    """The serialized /controller/reference (Odometry) and /controller/tracking_error (Vector3Stamped), in ``frame``."""
    return (odometry_template(frame_id=frame, child_frame_id=interface.REFERENCE_FRAME),
            vector3_stamped_template(frame))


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


def publish_timed(publisher: Any, template: CdrTemplate, tau: np.ndarray, stats: ControlStats, log: Any) -> None:
    """Publish the torques ``tau`` (2n,) [N m] as ``template`` (a Float64MultiArray), timing the write.

    The write's longest time goes to ``stats.publish_max``.

    A write that blocks longer than :data:`PUBLISH_BLOCKED` (Fast DDS, e.g. while a large
    message is being received) is said in a throttled warning, so that a late command is not
    taken for a slow control law.
    """
    data = template.fill(0, tau)  # bytes: rclpy's conversion of the message would cost 4x the write
    t0 = time.perf_counter()
    publisher.publish(data)
    dt = time.perf_counter() - t0
    stats.publish_max = max(stats.publish_max, dt)
    if dt > PUBLISH_BLOCKED:
        log.warning(f"publishing the torque command blocked {dt * 1e3:.0f} ms in the middleware (DDS write)",
                    throttle_duration_sec=1.0)

"""Messages serialized once (CDR) and rewritten in place for each publish: :class:`CdrTemplate`.

rclpy's conversion of a message to C costs more than DDS's write of it (25 us against
14 us for an Odometry here; 33 us against 8 us for the controller's eight torques), and
in lock-step the loop's speed is set by the work per message (docs/benchmarks.md, "Lock-step
with margin"): the simulator's state messages and the controller's commands, reference and
tracking error are templates published as bytes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from . import interface
from .conversions import ns_to_stamp

__all__ = ["CdrTemplate", "clock_template", "float64_array_template", "joint_state_template", "odometry_template",
           "vector3_stamped_template"]

_SEC0, _NSEC0 = 1_234_567_000, 987_654_000  # marker stamps (the i-th: + i), found in the serialized bytes


def _marker(i: int) -> float:
    """The i-th marker value: a double that does not occur in a message by chance."""
    return math.ldexp(1.0 + (i + 1) * 2.0**-20, 1000) * -1.0


class CdrTemplate:
    """A message serialized once (CDR) whose stamps and float64 fields are rewritten in place for each publish.

    The positions are found, not computed: ``mark(msg, values)`` writes marker values into the
    fields to be rewritten and ``stamps(msg)`` returns the stamps (builtin_interfaces/Time) to be
    rewritten; the markers are then looked up in rclpy's own serialization. The result is
    checked once against rclpy (a different layout fails at start-up, not on the wire).

    Parameters
    ----------
    msg : message
        The template: every field that does not change (frame ids, joint names, zeros).
    count : int
        Number of float64 values :meth:`fill` takes.
    mark : callable
        ``mark(msg, values)`` sets the fields from ``values`` (``count`` floats), in the order
        :meth:`fill` takes them.
    stamps : callable
        ``stamps(msg)`` returns the stamps that :meth:`fill` sets (all to the same time).
    """

    def __init__(self, msg: Any, count: int, mark: Callable[[Any, Sequence[float]], None],
                 stamps: Callable[[Any], Sequence[Any]]) -> None:
        self._type = type(msg)
        self._mark, self._stamps = mark, stamps
        mark(msg, [_marker(i) for i in range(count)])
        for i, stamp in enumerate(stamps(msg)):
            stamp.sec, stamp.nanosec = _SEC0 + i, _NSEC0 + i
        self._buf = bytearray(serialize_message(msg))
        data = bytes(self._buf[4:])  # offsets count from the payload, after the 4-byte encapsulation header
        self._f8 = np.frombuffer(self._buf, dtype="<f8", offset=4, count=(len(self._buf) - 4) // 8)
        self._i4 = np.frombuffer(self._buf, dtype="<i4", offset=4, count=(len(self._buf) - 4) // 4)
        self._values = np.array([self._find(data, struct.pack("<d", _marker(i)), 8) for i in range(count)], int)
        self._stamp = np.array([self._find(data, struct.pack("<iI", _SEC0 + i, _NSEC0 + i), 4)
                                for i in range(len(stamps(msg)))], int).reshape(-1, 1) + np.arange(2)
        self._check(msg)

    @staticmethod
    def _find(data: bytes, pattern: bytes, align: int) -> int:
        pos = data.find(pattern)
        if pos < 0 or pos % align or data.find(pattern, pos + 1) >= 0:
            raise RuntimeError(f"unexpected serialization: marker at {pos} (alignment {align}, once)")
        return pos // align

    def _check(self, msg: Any) -> None:
        values = [0.5 + i for i in range(self._values.size)]
        self._mark(msg, values)
        for stamp in self._stamps(msg):
            ns_to_stamp(1_234_567_890_123, stamp)
        if deserialize_message(self.fill(1_234_567_890_123, values), self._type) != msg:
            raise RuntimeError(f"unexpected {self._type.__name__} serialization: the rewritten copy differs")

    def fill(self, stamp_ns: int, values: Sequence[float] | np.ndarray) -> bytes:
        """Return the message stamped ``stamp_ns`` with the float64 fields set to ``values``."""
        self._f8[self._values] = values
        return self.stamped(stamp_ns)

    @property
    def fields(self) -> tuple[np.ndarray, np.ndarray]:
        """``(buffer, at)``: value ``i`` of :meth:`fill` is ``buffer[at[i]]`` (float64), for a writer of its own.

        The buffer is the template's: what is written there goes out with the next :meth:`stamped`.
        """
        return self._f8, self._values

    def stamped(self, stamp_ns: int) -> bytes:
        """Return the message stamped ``stamp_ns`` with the values as they are (written through :attr:`fields`)."""
        self._i4[self._stamp] = divmod(int(stamp_ns), 1_000_000_000)
        return bytes(self._buf)


def odometry_template(prefix: str = "", frame_id: str = interface.ODOM_FRAME,
                      child_frame_id: str = interface.BASE_FRAME) -> CdrTemplate:
    """Odometry in ``frame_id`` -> ``child_frame_id`` (``prefix`` before both); values: X, Y, qz, qw, v_x, v_y, w."""
    msg = Odometry()
    msg.header.frame_id = prefix + frame_id
    msg.child_frame_id = prefix + child_frame_id

    def mark(m: Odometry, v: Sequence[float]) -> None:
        p, q, t = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        p.x, p.y, q.z, q.w, t.linear.x, t.linear.y, t.angular.z = v

    return CdrTemplate(msg, 7, mark, lambda m: [m.header.stamp])


def joint_state_template(n: int) -> CdrTemplate:
    """JointState of the n swivel then 2n wheel joints; values: 3n positions, 3n velocities, 3n efforts."""
    msg = JointState()
    msg.name = interface.joint_names(n)

    def mark(m: JointState, v: Sequence[float]) -> None:
        m.position, m.velocity, m.effort = list(v[: 3 * n]), list(v[3 * n : 6 * n]), list(v[6 * n :])

    return CdrTemplate(msg, 9 * n, mark, lambda m: [m.header.stamp])


def clock_template() -> CdrTemplate:
    """rosgraph_msgs/Clock; no values."""
    return CdrTemplate(Clock(), 0, lambda m, v: None, lambda m: [m.clock])


def float64_array_template(count: int) -> CdrTemplate:
    """std_msgs/Float64MultiArray of ``count`` values (an empty layout); no stamp (``fill``'s stamp is ignored)."""

    def mark(m: Float64MultiArray, v: Sequence[float]) -> None:
        m.data = list(v)

    return CdrTemplate(Float64MultiArray(), count, mark, lambda m: [])


def vector3_stamped_template(frame_id: str) -> CdrTemplate:
    """geometry_msgs/Vector3Stamped in ``frame_id``; values: x, y, z."""
    msg = Vector3Stamped()
    msg.header.frame_id = frame_id

    def mark(m: Vector3Stamped, v: Sequence[float]) -> None:
        m.vector.x, m.vector.y, m.vector.z = v

    return CdrTemplate(msg, 3, mark, lambda m: [m.header.stamp])

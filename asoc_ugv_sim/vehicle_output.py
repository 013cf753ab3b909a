"""What the simulator publishes for one vehicle of its fleet: state topics, /tf, resets, from serialized templates.

:class:`VehicleOutput` owns one vehicle's publishers (``odom``, ``wheel_odom``,
``joint_states``, ``simulator/resets``, and through :class:`~asoc_ugv_sim.tf_output.TfOutput`
``robot_description``, ``/tf_static`` and ``/tf``) under the vehicle's namespace, and fills them
from a :class:`~asoc_ugv_sim.fleet.VehicleSlot`. The state messages are
:class:`CdrTemplate` s: a message serialized once, whose stamps and numbers are rewritten in
place and published as bytes. rclpy's conversion of a message to C costs more than DDS's
write of it (25 us against 14 us for an Odometry here), and in lock-step the loop's speed is
set by the work per message (docs/benchmarks.md, "Lock-step with margin").

``/wheel_odom`` and ``/tf`` go out with every ``wheel_odom_every``-th and ``tf_every``-th state
(the simulator's ``wheel_odom_decimation`` and ``tf_decimation``); ``/odom`` and
``/joint_states`` with every state (the lock-step handshake).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt32

from . import interface
from .conversions import ns_to_stamp
from .fleet import VehicleSlot
from .model import AsocModel, wrap_angle
from .tf_output import TfOutput

__all__ = ["CdrTemplate", "VehicleOutput", "clock_template", "joint_state_template", "odometry_template",
           "vehicle_topic"]

_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
_SEC0, _NSEC0 = 1_234_567_000, 987_654_000  # marker stamps (the i-th: + i), found in the serialized bytes


def vehicle_topic(namespace: str, name: str) -> str:
    """The name of a vehicle's topic or service: ``name`` itself at the root, else ``namespace/name`` (relative)."""
    return f"{namespace}/{name}" if namespace else name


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
        self._i4[self._stamp] = divmod(int(stamp_ns), 1_000_000_000)
        self._f8[self._values] = values
        return bytes(self._buf)


def odometry_template(prefix: str = "") -> CdrTemplate:
    """Odometry in ``odom`` -> ``base_link`` (``prefix`` before both); values: X, Y, qz, qw, v_x, v_y, w."""
    msg = Odometry()
    msg.header.frame_id = prefix + interface.ODOM_FRAME
    msg.child_frame_id = prefix + interface.BASE_FRAME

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


class VehicleOutput:
    """The publishers of one vehicle and its messages (see the module docstring).

    Parameters
    ----------
    node : Node
        The simulator node.
    model : AsocModel
        The vehicle model.
    namespace : str
        The vehicle's namespace ('' at the root: the node's own relative and private names).
    prefix : str
        Frame prefix ('' or ending in '/').
    depth : int
        History depth of the state publishers.
    stamp_ns : int
        Stamp of /tf_static [ns].
    publish_tf : bool
        Publish /tf, /tf_static and robot_description.
    wheel_odom_every, tf_every : int
        Publish /wheel_odom (/tf) with every so many states.
    """

    def __init__(self, node: Node, model: AsocModel, namespace: str, prefix: str, *, depth: int, stamp_ns: int,
                 publish_tf: bool = True, wheel_odom_every: int = 1, tf_every: int = 1) -> None:
        out = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.namespace = namespace
        self.model = model
        self.pub_odom = node.create_publisher(Odometry, vehicle_topic(namespace, interface.ODOM), out)
        self.pub_wheel_odom = node.create_publisher(Odometry, vehicle_topic(namespace, interface.WHEEL_ODOM), out)
        self.pub_joints = node.create_publisher(JointState, vehicle_topic(namespace, interface.JOINT_STATES), out)
        # at the root the private ~/resets (the controller's simulator/resets with the node named simulator)
        resets = interface.RESETS if namespace else "~/" + interface.RESETS.rpartition("/")[2]
        self.pub_resets = node.create_publisher(UInt32, vehicle_topic(namespace, resets), _LATCHED)
        self.pub_resets.publish(UInt32(data=0))
        self.tf = TfOutput(node, model, prefix, depth, stamp_ns, namespace=namespace) if publish_tf else None
        self.wheel_odom_every = wheel_odom_every
        self.tf_every = tf_every
        self._odom = odometry_template(prefix)
        self._wheel_odom = odometry_template(prefix)
        self._joints = joint_state_template(model.n)
        self._odom_values = np.empty(7)
        self._joint_values = np.empty(9 * model.n)

    def publish(self, slot: VehicleSlot, stamp_ns: int, number: int, tf_wheel: bool, k: int | None = None) -> None:
        """Publish the state of ``slot`` stamped ``stamp_ns``: the ``number``-th state (for the decimation).

        ``tf_wheel``: /tf's ``odom`` -> ``base_link`` is the wheel odometry's pose, not the state's.
        ``k``: the state's physics step; the wheel odometry's samples (on simulated time, with
        the sensors' rate and latency) are stamped on the published clock by the offset of now.
        """
        n = self.model.n
        pose, vel, alpha, wheels = slot.state
        phi = float(pose[2])
        cph, sph = math.cos(phi), math.sin(phi)
        vx, vy, w = float(vel[0]), float(vel[1]), float(vel[2])
        # joint states: rates from the model's kinematics at this state, eqs. (1)-(2)
        alpha_dot, omega = self.model.caster_rates(slot.x)
        jv = self._joint_values
        jv[:n] = wrap_angle(alpha - phi)
        jv[n : 3 * n] = wheels
        jv[3 * n : 4 * n] = alpha_dot - w
        jv[4 * n : 6 * n] = omega
        jv[6 * n : 7 * n] = 0.0
        jv[7 * n :] = slot.applied
        self.pub_joints.publish(self._joints.fill(stamp_ns, jv))
        odo = slot.odometry
        timed = bool(odo.output.period_ns or odo.output.latency_ns)  # samples of their own: never decimated
        if timed or number % self.wheel_odom_every == 0:
            sim_ns = slot.step_ns(k) if k is not None else stamp_ns
            for sample in odo.deliver(sim_ns):  # by default: the estimate now
                self.pub_wheel_odom.publish(self._wheel_odom.fill(sample.stamp_ns + stamp_ns - sim_ns, _odometry_values(
                    self._odom_values, sample.pose, sample.velocity)))
        # ground truth, twist in base_link (REP 105)
        self.pub_odom.publish(self._odom.fill(stamp_ns, _odometry_values(
            self._odom_values, (pose[0], pose[1], phi), (cph * vx + sph * vy, -sph * vx + cph * vy, w))))
        if self.tf is not None and number % self.tf_every == 0:
            self.tf.publish(stamp_ns, slot.x, odo.pose if tf_wheel else None)


def _odometry_values(out: np.ndarray, pose: Sequence[float], twist: Sequence[float]) -> np.ndarray:
    """The values of :func:`odometry_template` from a pose (X [m], Y [m], yaw [rad]) and a body twist, in ``out``."""
    half = 0.5 * float(pose[2])
    out[0] = float(pose[0])
    out[1] = float(pose[1])
    out[2] = math.sin(half)
    out[3] = math.cos(half)
    out[4] = float(twist[0])
    out[5] = float(twist[1])
    out[6] = float(twist[2])
    return out

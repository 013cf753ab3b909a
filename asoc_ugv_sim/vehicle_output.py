"""What the simulator publishes for one vehicle of its fleet: state topics, /tf, resets, from serialized templates.

:class:`VehicleOutput` owns one vehicle's publishers (``odom``, ``wheel_odom``,
``joint_states``, ``simulator/resets``, and through :class:`~asoc_ugv_sim.tf_output.TfOutput`
``robot_description``, ``/tf_static`` and ``/tf``) under the vehicle's namespace, and fills them
from a :class:`~asoc_ugv_sim.fleet.VehicleSlot`. The state messages are
:class:`~asoc_ugv_sim.cdr_templates.CdrTemplate` s: a message serialized once, whose stamps and numbers are rewritten in
place and published as bytes. rclpy's conversion of a message to C costs more than DDS's
write of it (25 us against 14 us for an Odometry here), and in lock-step the loop's speed is
set by the work per message (docs/benchmarks.md, "Lock-step with margin").

``/wheel_odom`` and ``/tf`` go out with every ``wheel_odom_every``-th and ``tf_every``-th state
(the simulator's ``wheel_odom_decimation`` and ``tf_decimation``); ``/odom`` and
``/joint_states`` with every state (the lock-step handshake).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt32

from . import interface
from .cdr_templates import joint_state_template, odometry_template
from .fleet import VehicleSlot
from .model import AsocModel
from .tf_output import TfOutput

__all__ = ["VehicleOutput", "vehicle_topic"]

_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def vehicle_topic(namespace: str, name: str) -> str:
    """The name of a vehicle's topic or service: ``name`` itself at the root, else ``namespace/name`` (relative)."""
    return f"{namespace}/{name}" if namespace else name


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

    def prepare(self, slot: VehicleSlot) -> None:
        """Write ``slot``'s state into the state messages: loads their compiled writer at start-up, not at a publish."""
        slot.write_state_messages(self._joints.fields, self._odom.fields)

    def publish(self, slot: VehicleSlot, stamp_ns: int, number: int, tf_wheel: bool, k: int | None = None) -> None:
        """Publish the state of ``slot`` stamped ``stamp_ns``: the ``number``-th state (for the decimation).

        ``tf_wheel``: /tf's ``odom`` -> ``base_link`` is the wheel odometry's pose, not the state's.
        ``k``: the state's physics step; the wheel odometry's samples (on simulated time, with
        the sensors' rate and latency) are stamped on the published clock by the offset of now.
        """
        # joint states (rates from the model's kinematics at this state, eqs. (1)-(2)) and the
        # ground truth (twist in base_link, REP 105): written into the templates in one compiled call
        slot.write_state_messages(self._joints.fields, self._odom.fields)
        joints = self._joints.stamped(stamp_ns)
        odom = self._odom.stamped(stamp_ns)
        # What a lock-step controller waits for goes out first, back to back (it takes the joint
        # states while /odom comes, so it does not sleep in between); the rest while it computes.
        self.pub_joints.publish(joints)
        self.pub_odom.publish(odom)
        odo = slot.odometry
        timed = bool(odo.output.period_ns or odo.output.latency_ns)  # samples of their own: never decimated
        if timed or number % self.wheel_odom_every == 0:
            sim_ns = slot.step_ns(k) if k is not None else stamp_ns
            wanted = self.pub_wheel_odom.get_subscription_count() > 0  # (volatile: nobody, nothing to send)
            for sample in odo.deliver(sim_ns):  # by default: the estimate now
                if wanted:
                    self.pub_wheel_odom.publish(self._wheel_odom.fill(
                        sample.stamp_ns + stamp_ns - sim_ns,
                        _odometry_values(self._odom_values, sample.pose, sample.velocity)))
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

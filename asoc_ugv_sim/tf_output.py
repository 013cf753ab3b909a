"""The simulator's vehicle as the ROS ecosystem sees it: ``robot_description``, ``/tf_static`` and ``/tf``.

The transforms and the URDF are ROS-free (:mod:`asoc_ugv_sim.transforms`,
:mod:`asoc_ugv_sim.urdf`); this module turns them into messages and publishes them for
:class:`~asoc_ugv_sim.simulator_node.SimulatorNode` (docs/ros_interface.md, "TF and the
robot description").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from . import interface
from .conversions import ns_to_stamp
from .model import AsocModel
from .transforms import Transform, static_transforms, transform_values, vehicle_transforms
from .urdf import UrdfError, vehicle_urdf

__all__ = ["SerializedTf", "TfOutput", "fill_tf", "tf_message"]


def tf_message(transforms: Sequence[Transform]) -> TFMessage:
    """Make a TFMessage with one TransformStamped per transform (frames set), to be refilled by :func:`fill_tf`."""
    msg = TFMessage()
    for t in transforms:
        stamped = TransformStamped(child_frame_id=t.child)
        stamped.header.frame_id = t.parent
        msg.transforms.append(stamped)
    return msg


def fill_tf(msg: TFMessage, stamp_ns: int, transforms: Sequence[Transform]) -> None:
    """Stamp every transform of ``msg`` with ``stamp_ns`` and set its translation [m] and rotation (same order)."""
    stamp = ns_to_stamp(stamp_ns, Time())
    for stamped, t in zip(msg.transforms, transforms, strict=True):
        stamped.header.stamp = stamp
        v, q = stamped.transform.translation, stamped.transform.rotation
        v.x, v.y, v.z = t.translation
        q.x, q.y, q.z, q.w = t.rotation


class SerializedTf:
    """A serialized TFMessage (CDR) of fixed frames whose stamps, translations and rotations are rewritten in place.

    rclpy's conversion of a TFMessage of 3n + 1 transforms to C costs about as much CPU as
    the rest of a state's publication (80 us for n = 4 here); writing the numbers into a
    serialized copy and publishing the bytes costs a fifth of that. The layout (XCDR1, little endian: per
    transform the stamp, the two frame strings, then seven doubles aligned to 8) is checked
    once against rclpy's own serialization, so a different layout fails at start-up, not on
    the wire.
    """

    def __init__(self, transforms: Sequence[Transform]) -> None:
        template = tf_message(transforms)
        self._buf = bytearray(serialize_message(template))
        pos = 4  # after the sequence length; offsets count from the payload (after the 4-byte encapsulation)
        stamps, values = [], []
        for t in transforms:
            stamps.append(pos // 4)
            pos += 8
            for name in (t.parent, t.child):
                pos = -(-pos // 4) * 4 + 4 + len(name.encode()) + 1
            pos = -(-pos // 8) * 8
            values.append(pos // 8)
            pos += 7 * 8
        if pos != len(self._buf) - 4:
            raise RuntimeError(f"unexpected TFMessage serialization: {len(self._buf) - 4} bytes, layout gives {pos}")
        self._i4 = np.frombuffer(self._buf, dtype="<i4", offset=4)
        self._f8 = np.frombuffer(self._buf, dtype="<f8", offset=4, count=(len(self._buf) - 4) // 8)
        self._stamp_index = np.add.outer(np.array(stamps), np.arange(2))
        self._value_index = np.add.outer(np.array(values), np.arange(7))
        self._values = np.empty((len(transforms), 7))
        # (compared as messages: the CDR padding bytes are not defined)
        fill_tf(template, 1_234_567_890_123, transforms)
        if deserialize_message(self.fill(1_234_567_890_123, transforms), TFMessage) != template:
            raise RuntimeError("unexpected TFMessage serialization: the rewritten copy differs from rclpy's")

    def fill(self, stamp_ns: int, transforms: Sequence[Transform]) -> bytes:
        """Return the message (same frames as at construction) stamped ``stamp_ns`` with these transforms."""
        values = self._values
        for k, t in enumerate(transforms):
            values[k, :3] = t.translation
            values[k, 3:] = t.rotation
        return self.fill_values(stamp_ns, values)

    def fill_values(self, stamp_ns: int, values: np.ndarray) -> bytes:
        """Return the message stamped ``stamp_ns`` with ``values`` (transforms, 7): translation, rotation of each."""
        self._i4[self._stamp_index] = divmod(int(stamp_ns), 1_000_000_000)
        self._f8[self._value_index] = values
        return bytes(self._buf)


class TfOutput:
    """The vehicle seen by the ROS ecosystem: ``robot_description``, ``/tf_static`` (once) and ``/tf`` (each state).

    ``robot_description`` and ``/tf_static`` are reliable, transient local, depth 1, as
    robot_state_publisher and tf2_ros's static broadcaster offer them: a late subscriber
    (RViz) still gets them. ``/tf`` keeps ``depth`` samples like the other state topics.
    ``namespace`` (a vehicle of a fleet) goes before ``robot_description``; /tf and /tf_static
    are absolute, shared by the fleet.
    """

    def __init__(self, node: Node, model: AsocModel, prefix: str, depth: int, stamp_ns: int, *,
                 namespace: str = "") -> None:
        self._model = model
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        description = f"{namespace}/{interface.ROBOT_DESCRIPTION}" if namespace else interface.ROBOT_DESCRIPTION
        self._pub_description = node.create_publisher(String, description, latched)
        try:
            self._pub_description.publish(String(data=vehicle_urdf(model.params, prefix=prefix)))
        except UrdfError as exc:  # the model runs with any inertias; a URDF needs the wheels' share below J_C
            node.get_logger().warning(f"no {interface.ROBOT_DESCRIPTION}: {exc}")
        static = static_transforms(model.params, prefix)
        self._pub_static = node.create_publisher(TFMessage, interface.TF_STATIC_TOPIC, latched)
        static_msg = tf_message(static)
        fill_tf(static_msg, stamp_ns, static)
        self._pub_static.publish(static_msg)
        self._pub = node.create_publisher(
            TFMessage, interface.TF_TOPIC, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        )
        self._cdr = SerializedTf(vehicle_transforms(model, model.initial_state(), prefix=prefix))
        self._values = np.empty((3 * model.n + 1, 7))

    def publish(self, stamp_ns: int, x: np.ndarray, base_pose: np.ndarray | None) -> None:
        """Publish /tf at state ``x``; ``base_pose`` (X, Y, phi) replaces the state's pose in ``odom`` unless None.

        Not even built while nobody subscribes (/tf is volatile: a message nobody takes is lost anyway).
        """
        if not self._pub.get_subscription_count():
            return
        values = transform_values(self._model, x, self._values, base_pose=base_pose)
        self._pub.publish(self._cdr.fill_values(stamp_ns, values))


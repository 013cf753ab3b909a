"""The interface packages no ROS wheel has (tf2_msgs, nav2_msgs) import and are the real types.

scripts/setup.sh builds ``interfaces/`` into the venv where the real packages cannot be
imported; on a real Jazzy install these are the system's packages. Either way the types must
carry the type hashes real Jazzy tools advertise (RIHS01, the hash of the definition), so that
RViz, Foxglove and Nav2 see them as theirs, and a TFMessage must survive rclpy's serialization.
"""

from __future__ import annotations

import ctypes
import xml.etree.ElementTree as ET
from pathlib import Path

import rclpy
from geometry_msgs.msg import TransformStamped
from nav2_msgs.action import FollowPath
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.type_support import check_for_type_support
from tf2_msgs.msg import TFMessage

# Computed by Jazzy's rosidl from the definitions (equal to what real Jazzy tools advertise).
TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
FOLLOW_PATH_HASH = "RIHS01_9d95513552fb578cfb933d7e0160273911269cbdf4b348f1acb87d8a903b13cf"

REPO = Path(__file__).resolve().parents[2]


class _TypeHash(ctypes.Structure):
    """rosidl_type_hash_t (rosidl_runtime_c/type_hash.h)."""

    _fields_ = (("version", ctypes.c_uint8), ("value", ctypes.c_uint8 * 32))


_GET_HASH = ctypes.CFUNCTYPE(ctypes.POINTER(_TypeHash), ctypes.c_void_p)


class _ActionTypeSupport(ctypes.Structure):
    """The head of rosidl_action_type_support_t: five type support pointers, then get_type_hash_func."""

    _fields_ = (("type_supports", ctypes.c_void_p * 5), ("get_type_hash_func", _GET_HASH))


def _action_type_hash(action: type) -> str:
    """Read the hash compiled into an action's C type support (what rcl_action and ``ros2 interface`` use)."""
    check_for_type_support(action)
    capsule = action._TYPE_SUPPORT
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = (ctypes.py_object,)
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = (ctypes.py_object, ctypes.c_char_p)
    pointer = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))
    support = _ActionTypeSupport.from_address(pointer)
    digest = support.get_type_hash_func(pointer).contents
    return f"RIHS{digest.version:02d}_{bytes(digest.value).hex()}"


def test_tf_message_hash_is_the_one_advertised_on_dds() -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("interfaces_probe", context=context, start_parameter_services=False)
        node.create_publisher(TFMessage, "/interfaces_probe_tf", 1)
        (info,) = node.get_publishers_info_by_topic("/interfaces_probe_tf")
        assert info.topic_type == "tf2_msgs/msg/TFMessage"
        assert str(info.topic_type_hash) == TF_MESSAGE_HASH
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_follow_path_hash() -> None:
    assert _action_type_hash(FollowPath) == FOLLOW_PATH_HASH
    # The parts Nav2's bt_navigator fills in and reads.
    assert set(FollowPath.Goal.get_fields_and_field_types()) == {
        "path", "controller_id", "goal_checker_id", "progress_checker_id",
    }  # fmt: skip
    assert FollowPath.Result.INVALID_PATH == 103
    assert set(FollowPath.Feedback.get_fields_and_field_types()) == {"distance_to_goal", "speed"}


def test_tf_message_round_trips_through_serialization() -> None:
    transform = TransformStamped()
    transform.header.frame_id = "odom"
    transform.header.stamp.sec, transform.header.stamp.nanosec = 12, 345_000_000
    transform.child_frame_id = "base_link"
    transform.transform.translation.x = 1.5
    transform.transform.rotation.z, transform.transform.rotation.w = 0.6, 0.8
    msg = TFMessage(transforms=[transform, TransformStamped(child_frame_id="caster0_swivel")])
    data = serialize_message(msg)
    assert isinstance(data, bytes)
    assert deserialize_message(data, TFMessage) == msg


def test_interface_packages_name_their_origin_and_license() -> None:
    for package, license_ in (("tf2_msgs", "BSD-3-Clause"), ("nav2_msgs", "Apache-2.0")):
        root = ET.parse(REPO / "interfaces" / package / "package.xml").getroot()  # noqa: S314 (our own file)
        assert root.findtext("name") == package
        assert root.findtext("license") == license_
        assert "copied verbatim from the jazzy branch" in " ".join(root.findtext("description").split())
        assert root.findtext("member_of_group") == "rosidl_interface_packages"

"""Names of the ROS interface, in one place: topics, services, actions, joints and frames.

Nodes, tools, the analysis and the tests import these instead of spelling the
names again. Topic names are relative (``odom``) where the nodes create them,
so that ``__ns:=/robot1`` moves a whole vehicle; the ``*_TOPIC`` constants with a
leading slash are the names a bag or a tool sees for a vehicle at the root.
"""

from __future__ import annotations

__all__ = [
    "BASE_FRAME",
    "CHASSIS_FRAME",
    "CLOCK_TOPIC",
    "CMD_VEL",
    "CMD_VEL_TOPIC",
    "COMMAND",
    "COMMAND_TOPIC",
    "DIAGNOSTICS",
    "DIAGNOSTICS_TOPIC",
    "FOLLOW_PATH",
    "FOLLOW_PATH_ACTION",
    "JOINT_STATES",
    "JOINT_STATES_TOPIC",
    "ODOM",
    "ODOM_FRAME",
    "ODOM_TOPIC",
    "PATH",
    "PATH_TOPIC",
    "PLAN",
    "PLAN_TOPIC",
    "REFERENCE_FRAME",
    "REFERENCE_TOPIC",
    "RESETS",
    "RESETS_TOPIC",
    "RESET_TOPIC",
    "ROBOT_DESCRIPTION",
    "ROBOT_DESCRIPTION_TOPIC",
    "STATUS_TOPIC",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TRACKING_ERROR_TOPIC",
    "WHEEL_ODOM",
    "WHEEL_ODOM_TOPIC",
    "WHEEL_SIDES",
    "caster_frame_names",
    "joint_names",
    "swivel_joint_names",
    "wheel_frame_names",
    "wheel_joint_names",
]

# Relative names, as the nodes create them (a namespace moves them).
ODOM = "odom"  # nav_msgs/Odometry, ground truth
WHEEL_ODOM = "wheel_odom"  # nav_msgs/Odometry, dead reckoning from the wheels
JOINT_STATES = "joint_states"  # sensor_msgs/JointState
COMMAND = "wheel_torque_controller/commands"  # std_msgs/Float64MultiArray, 2n wheel torques [N m]
PATH = "path"  # nav_msgs/Path, transient local
PLAN = "~/plan"  # nav_msgs/Path, the controller's accepted path (like Nav2's plan), transient local depth 1
DIAGNOSTICS = "diagnostics"  # diagnostic_msgs/DiagnosticArray
RESETS = "simulator/resets"  # std_msgs/UInt32, latched: the simulator's private ~/resets, as the controller names it
ROBOT_DESCRIPTION = "robot_description"  # std_msgs/String, the URDF, transient local (as robot_state_publisher)
FOLLOW_PATH = "follow_path"  # nav2_msgs/action/FollowPath, the controller's action server (Nav2's controller server)
CMD_VEL = "~/cmd_vel"  # geometry_msgs/TwistStamped (or Twist: cmd_vel_stamped false), body velocity commands

# Absolute names of a vehicle at the root (what a bag of the main job holds).
ODOM_TOPIC = "/" + ODOM
WHEEL_ODOM_TOPIC = "/" + WHEEL_ODOM
JOINT_STATES_TOPIC = "/" + JOINT_STATES
COMMAND_TOPIC = "/" + COMMAND
PATH_TOPIC = "/" + PATH
DIAGNOSTICS_TOPIC = "/" + DIAGNOSTICS
ROBOT_DESCRIPTION_TOPIC = "/" + ROBOT_DESCRIPTION
CLOCK_TOPIC = "/clock"  # rosgraph_msgs/Clock, always absolute
REFERENCE_TOPIC = "/controller/reference"  # the controller's private ~/reference
TRACKING_ERROR_TOPIC = "/controller/tracking_error"  # ~/tracking_error
STATUS_TOPIC = "/controller/status"  # ~/status
PLAN_TOPIC = "/controller/plan"  # ~/plan
RESET_TOPIC = "/simulator/reset"  # the simulator's private ~/reset service
RESETS_TOPIC = "/" + RESETS  # the simulator's ~/resets: resets since its start
FOLLOW_PATH_ACTION = "/" + FOLLOW_PATH  # the controller's action at the root
CMD_VEL_TOPIC = "/controller/cmd_vel"  # the controller's private ~/cmd_vel
# tf2_msgs/TFMessage, always absolute (as tf2_ros): the vehicles of a fleet share them, told apart by frame prefixes.
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"  # transient local

# Frames (REP 105).
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
REFERENCE_FRAME = "base_link_desired"  # child frame of /controller/reference
CHASSIS_FRAME = "chassis"  # the body above base_link, at the wheel axle height (URDF, /tf_static)

WHEEL_SIDES = ("right", "left")  # order of a caster's two wheels in every 2n vector


def swivel_joint_names(n: int) -> list[str]:
    """The n swivel joints, caster 0 first."""
    return [f"caster{i}_swivel_joint" for i in range(n)]


def wheel_joint_names(n: int) -> list[str]:
    """The 2n wheel joints: right then left wheel of caster 0, then caster 1, ... (the torque order)."""
    return [f"caster{i}_{side}_wheel_joint" for i in range(n) for side in WHEEL_SIDES]


def joint_names(n: int) -> list[str]:
    """Every joint of ``/joint_states``, in the order the simulator publishes them: swivels, then wheels."""
    return swivel_joint_names(n) + wheel_joint_names(n)


def caster_frame_names(n: int) -> list[str]:
    """Name the n caster links (URDF) and frames (/tf), each the child of its swivel joint, caster 0 first."""
    return [f"caster{i}_link" for i in range(n)]


def wheel_frame_names(n: int) -> list[str]:
    """Name the 2n wheel links (URDF) and frames (/tf), in the order of :func:`wheel_joint_names`."""
    return [name.removesuffix("_joint") + "_link" for name in wheel_joint_names(n)]

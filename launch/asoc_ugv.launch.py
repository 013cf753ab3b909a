"""Start the simulator and the controller with the package's params file.

    ros2 launch asoc_ugv asoc_ugv.launch.py [time_mode:=wall|sim|lockstep]
        [controller_type:=inverse_dynamics|kinematic] [params_file:=/path/to/asoc_ugv.yaml]

Then send a path: ``ros2 run asoc_ugv send_path step --speed 1.0``.
In ``sim`` and ``lockstep`` the controller runs with ``use_sim_time``; in
``lockstep`` it answers one command per simulator state (``lockstep:=true``).
"""

from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """The simulator and the controller; params file, time mode and controller type are launch arguments."""
    params_file = LaunchConfiguration("params_file")
    time_mode = LaunchConfiguration("time_mode")
    controller_type = LaunchConfiguration("controller_type")
    lockstep = ParameterValue(PythonExpression(["'", time_mode, "' == 'lockstep'"]), value_type=bool)
    sim_time = ParameterValue(PythonExpression(["'", time_mode, "' != 'wall'"]), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare("asoc_ugv"), "config", "asoc_ugv.yaml"]),
            description="ROS 2 params file with the vehicle block (and node sections)",
        ),
        DeclareLaunchArgument("time_mode", default_value="wall", choices=["wall", "sim", "lockstep"],
                              description="simulator time mode"),
        DeclareLaunchArgument("controller_type", default_value="inverse_dynamics",
                              choices=["inverse_dynamics", "kinematic"], description="control law"),
        Node(
            package="asoc_ugv",
            executable="simulator",
            name="simulator",
            output="screen",
            parameters=[params_file, {"time_mode": time_mode}],
        ),
        Node(
            package="asoc_ugv",
            executable="controller",
            name="controller",
            output="screen",
            parameters=[params_file, {"controller_type": controller_type, "lockstep": lockstep,
                                      "use_sim_time": sim_time}],
        ),
    ])

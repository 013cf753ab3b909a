<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>asoc_ugv</name>
  <version>0.1.0</version>
  <description>
    Simulation and control of omnidirectional ground vehicles built from Active
    Split Offset Casters (Khan and Spenko): the vehicle model (paper and exact),
    inverse-dynamics and kinematic controllers, ROS 2 nodes, MCAP recording,
    replay and analysis.
  </description>
  <maintainer email="maintainers@asoc-ugv.dev">asoc_ugv maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- /tf, /tf_static; nav2_msgs for FollowPath. No PyPI wheel has them: scripts/setup.sh builds
       interfaces/ where the real packages cannot be imported; a real Jazzy install has them. -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>nav2_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/asoc_ugv.launch.py, for a real Jazzy install (not installable from PyPI here) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- numba (newer than the rosdep key's), rosbags, mcap, lz4, zstandard have no usable rosdep keys:
       pip install -r requirements-ros-install.txt (README). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>python3-lxml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

# nav2_msgs, only the FollowPath action (what Nav2's bt_navigator calls on a controller server),
# built from its verbatim definition where no real nav2_msgs is installed (ROS 2 from its PyPI wheels).
cmake_minimum_required(VERSION 3.16)
project(nav2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(action_msgs REQUIRED)

# The PyPI wheels' exported targets carry include directories of the machine they were built
# on (its Python and numpy headers), which CMake refuses when they do not exist here. Drop the
# missing ones (generator expressions stay); rosidl's Python generator adds this machine's
# Python and numpy headers itself.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_kept)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "action/FollowPath.action"
  DEPENDENCIES builtin_interfaces std_msgs nav_msgs action_msgs
)

ament_package()

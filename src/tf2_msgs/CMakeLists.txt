# tf2_msgs for a workspace without it: the ROS 2 Jazzy wheels on PyPI ship no tf2_msgs, and
# batwing_sim's wing_tf_node publishes tf2_msgs/msg/TFMessage on /tf. The definitions are those
# of ros2/geometry2 (jazzy) tf2_msgs/msg, so the RIHS01 type hashes agree with the real package.
# Where the real tf2_msgs is installed (a Jazzy install, /opt/ros/jazzy), this package builds and
# installs nothing, and the real one is used.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)

find_package(tf2_msgs QUIET CONFIG)
if(tf2_msgs_FOUND AND NOT tf2_msgs_DIR MATCHES "^${CMAKE_INSTALL_PREFIX}/")
  message(STATUS "tf2_msgs found at ${tf2_msgs_DIR}: using it, building nothing here")
  return()
endif()

find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# tf2_msgs/TFMessage only, for a development venv of ROS 2 wheels (tf2_msgs is not on the package index).
# The Makefile builds it into .venv when no tf2_msgs is importable; on a cell PC the real tf2_msgs (apt, the
# package.xml dependency) is used and this is never built.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)

include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/pypi_rosidl_include_fix.cmake")

ament_export_dependencies(rosidl_default_runtime)
ament_package()

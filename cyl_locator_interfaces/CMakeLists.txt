cmake_minimum_required(VERSION 3.16)
project(cyl_locator_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/FaceMeasurement.msg"
  "srv/Measure.srv"
  "srv/Pick.srv"
  "srv/Recover.srv"
  DEPENDENCIES std_msgs geometry_msgs)

include("${CMAKE_CURRENT_LIST_DIR}/../cmake/pypi_rosidl_include_fix.cmake")

ament_export_dependencies(rosidl_default_runtime)
ament_package()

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

# ROS 2 from PyPI wheels: their exported *__rosidl_generator_py targets carry the include paths of the
# machine that built them (/opt/python/...). Point those that do not exist here at this interpreter's
# and numpy's headers. An apt install of Jazzy has existing paths and is left untouched.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(_target MATCHES "__rosidl_generator_py$")
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_fixed "")
    foreach(_dir IN LISTS _dirs)
      if(EXISTS "${_dir}")
        list(APPEND _fixed "${_dir}")
      else()
        list(APPEND _fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      endif()
    endforeach()
    list(REMOVE_DUPLICATES _fixed)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

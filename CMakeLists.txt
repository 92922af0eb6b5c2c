# cyl_locator for colcon (the cell PC): the typed interfaces, the Python package, its executables, config and
# launch files. colcon finds only this top-level package in the repository, so this package builds the
# interface package cyl_locator_interfaces (a CMake project and ament package of its own) beside itself;
# both install into this package's prefix. setup.py is kept for the pip-installed development venv.
cmake_minimum_required(VERSION 3.19)  # file(CHMOD)
project(cyl_locator)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter)

add_subdirectory(cyl_locator_interfaces)

ament_python_install_package(${PROJECT_NAME})

# the console scripts of setup.py, as executables under lib/cyl_locator (where `ros2 run` looks)
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
    "import ast, sys; t = ast.parse(open(sys.argv[1]).read()); print(';'.join(next(ast.literal_eval(k.value) for c in ast.walk(t) if isinstance(c, ast.Call) for k in c.keywords if k.arg == 'entry_points')['console_scripts']).replace(' ', ''))"
    "${CMAKE_CURRENT_SOURCE_DIR}/setup.py"
  OUTPUT_VARIABLE _scripts OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
foreach(_entry IN LISTS _scripts)
  string(REGEX MATCH "^([^=]+)=([^:]+):(.+)$" _ "${_entry}")
  set(_script "${CMAKE_CURRENT_BINARY_DIR}/scripts/${CMAKE_MATCH_1}")
  # guarded: multiprocessing's spawn runs the program again as __mp_main__ in each child (the robot link's worker)
  file(WRITE "${_script}" "#!${Python3_EXECUTABLE}\nimport sys\n\nfrom ${CMAKE_MATCH_2} import ${CMAKE_MATCH_3}\n\nif __name__ == \"__main__\":\n    sys.exit(${CMAKE_MATCH_3}())\n")
  # executable where it is written: --symlink-install links lib/cyl_locator/<name> to this very file
  file(CHMOD "${_script}" PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ
       WORLD_EXECUTE)
  install(PROGRAMS "${_script}" DESTINATION lib/${PROJECT_NAME})
endforeach()

install(DIRECTORY config launch DESTINATION share/${PROJECT_NAME} FILES_MATCHING PATTERN "*.yaml" PATTERN "*.xml"
        PATTERN "*.launch.py")

if(BUILD_TESTING)  # colcon test: the pytest suite (lint included, test/test_lint.py)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(pytest test TIMEOUT 3600 WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}")
endif()

ament_package()

"""The package builds with colcon as on the cell PC (its typed interfaces with it), and its installed executables
start. ROS here is the venv (the PyPI wheels): it is the prefix colcon builds against."""

import os
import shutil
import subprocess
import sys
from importlib.metadata import distribution
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__", "*.egg-info",
                              ".pytest_cache", ".ruff_cache", "demo_output", "bench")


def console_scripts() -> list[str]:
    return sorted(ep.name for ep in distribution("cyl_locator").entry_points if ep.group == "console_scripts")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(REPO, ws / "src" / "cyl_locator", ignore=SKIP)
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "AMENT_PREFIX_PATH": sys.prefix,
           "CMAKE_PREFIX_PATH": sys.prefix}
    listed = subprocess.run([BIN / "colcon", "list", "--base-paths", "src"], cwd=ws, env=env, capture_output=True,
                            text=True, timeout=120)
    assert listed.stdout.split()[:3] == ["cyl_locator", "src/cyl_locator", "(ros.ament_cmake)"], listed.stdout
    assert len(listed.stdout.strip().splitlines()) == 1  # colcon sees one package; it builds the interfaces too
    result = subprocess.run([BIN / "colcon", "build", "--base-paths", "src", "--cmake-args",
                             f"-DPython3_EXECUTABLE={sys.executable}"],
                            cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws


def sourced(workspace: Path, *command: object, **kw: object) -> subprocess.CompletedProcess:
    """Run ``command`` after ``source install/setup.bash``, as on the cell PC."""
    return subprocess.run(["bash", "-c", 'source install/setup.bash && exec "$@"', "sourced", *map(str, command)],
                          cwd=workspace, capture_output=True, text=True, **kw)


def test_colcon_installs_the_ament_package(workspace):
    share = workspace / "install" / "cyl_locator" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "cyl_locator").is_file()
    assert (share / "cyl_locator" / "package.xml").is_file()
    for name in ("stereo.yaml", "parts.yaml", "sim.yaml", "camera_driver.yaml", "locator.yaml", "recognizer.yaml",
                 "fastdds_large_images.xml", "fastdds_localhost.xml"):
        assert (share / "cyl_locator" / "config" / name).is_file()
    for name in ("camera_driver", "locator", "recognizer", "grasp"):  # the simulated cell's overrides
        assert (share / "cyl_locator" / "config" / "sim" / f"{name}.yaml").is_file()
    for name in ("cyl_locator.launch.py", "sim_cell.launch.py"):
        assert (share / "cyl_locator" / "launch" / name).is_file()
    index = share / "ament_index" / "resource_index"
    assert (index / "packages" / "cyl_locator_interfaces").is_file()
    assert (index / "rosidl_interfaces" / "cyl_locator_interfaces").read_text().split() == [
        "msg/FaceMeasurement.idl", "msg/FaceMeasurement.msg", "srv/Measure.idl", "srv/Measure.srv", "srv/Pick.idl",
        "srv/Pick.srv", "srv/Recover.idl", "srv/Recover.srv"]
    lib = workspace / "install" / "cyl_locator" / "lib"
    assert (lib / "libcyl_locator_interfaces__rosidl_typesupport_c.so").is_file()


def test_installed_executables_start(workspace):
    prefix = workspace / "install" / "cyl_locator"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    scripts = console_scripts()
    assert "cyl-sim" in scripts
    for name in scripts:
        exe = prefix / "lib" / "cyl_locator" / name
        assert exe.is_file(), f"{name} not installed under lib/cyl_locator"
        assert os.access(exe, os.X_OK), f"{name} is not executable"  # ros2 run lists only executables
        result = sourced(workspace, exe, "--help", timeout=120)
        assert result.returncode == 0 and "usage" in result.stdout.lower(), result.stderr
        if name in ("camera_driver", "locator", "recognizer"):  # nodes list their parameters
            assert f"ros2 run cyl_locator {name}" in result.stdout and 'calibration_file = ""' in result.stdout
    # the installed copy finds its configuration in share/, not in the source tree
    probe = ("import cyl_locator, cyl_locator.paths as p, cyl_locator_interfaces as i; print(cyl_locator.__file__); "
             "print(p.config_dir()); print(i.__file__)")
    out = sourced(workspace, sys.executable, "-c", probe, timeout=60, check=True).stdout.split()
    assert out[0].startswith(str(site)) and out[2].startswith(str(site))
    assert Path(out[1]) == prefix / "share" / "cyl_locator" / "config"


def test_an_installed_program_run_as_a_spawned_childs_main_starts_nothing(workspace):
    """multiprocessing's spawn runs the program file again as ``__mp_main__`` in each child process (the grasp
    node's and the camera driver's robot link): it must define its entry point there, not start the node again."""
    exe = workspace / "install" / "cyl_locator" / "lib" / "cyl_locator" / "grasp"
    code = f"import runpy; runpy.run_path({str(exe)!r}, run_name='__mp_main__'); print('defined, not started')"
    result = sourced(workspace, sys.executable, "-c", code, timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == "defined, not started", result.stdout + result.stderr


def test_executables_of_a_symlink_install_run(workspace):
    """--symlink-install, as a developer builds on a cell PC: the programs are links to what CMake wrote."""
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "AMENT_PREFIX_PATH": sys.prefix,
           "CMAKE_PREFIX_PATH": sys.prefix}
    result = subprocess.run([BIN / "colcon", "build", "--symlink-install", "--base-paths", "src", "--build-base",
                             "build_links", "--install-base", "install_links", "--cmake-args",
                             f"-DPython3_EXECUTABLE={sys.executable}"],
                            cwd=workspace, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    exe = workspace / "install_links" / "cyl_locator" / "lib" / "cyl_locator" / "locator"
    assert exe.is_symlink() and os.access(exe, os.X_OK), f"{exe} -> {exe.resolve()} is not executable"
    run = subprocess.run(["bash", "-c", 'source install_links/setup.bash && exec "$@"', "sourced", str(exe), "--help"],
                         cwd=workspace, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "ros2 run cyl_locator locator" in run.stdout, run.stderr


def test_colcon_test_runs_the_suite(workspace):
    ctest = subprocess.run([BIN / "ctest", "-N"], cwd=workspace / "build" / "cyl_locator", capture_output=True,
                           text=True, timeout=60)
    assert "Test #1: pytest" in ctest.stdout and "Total Tests: 1" in ctest.stdout, ctest.stdout


def test_the_installed_typed_service_answers(workspace):
    """A Measure service and client from the installed interfaces (sourced), over DDS on loopback."""
    code = """
import threading
import rclpy
from rclpy.executors import MultiThreadedExecutor
from cyl_locator_interfaces.srv import Measure
rclpy.init()
node = rclpy.create_node("typed_probe")
def answer(request, response):
    response.success, response.measurement.radius, response.measurement.flags = True, 0.0315, ["probe"]
    return response
node.create_service(Measure, "measure_face", answer)
client = node.create_client(Measure, "measure_face")
executor = MultiThreadedExecutor()
executor.add_node(node)
threading.Thread(target=executor.spin, daemon=True).start()
assert client.wait_for_service(timeout_sec=10.0)
reply = client.call(Measure.Request(), timeout_sec=10.0)
print(reply.success, reply.measurement.radius, reply.measurement.flags[0])
executor.shutdown()
rclpy.shutdown()
"""
    result = sourced(workspace, sys.executable, "-c", code, timeout=60)
    assert result.stdout.split() == ["True", "0.0315", "probe"], result.stderr


DOWNSTREAM_CMAKE = """cmake_minimum_required(VERSION 3.16)
project(cell_app)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(cyl_locator_interfaces REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME} "msg/PickRecord.msg" DEPENDENCIES cyl_locator_interfaces)
include("%s")  # only for the PyPI wheels' ROS of this venv (its exported include paths); an apt cell PC needs none
ament_export_dependencies(rosidl_default_runtime)
ament_package()
"""
DOWNSTREAM_PACKAGE = """<?xml version="1.0"?>
<package format="3">
  <name>cell_app</name>
  <version>0.0.1</version>
  <description>A cell's own package whose message carries a cyl_locator measurement.</description>
  <maintainer email="cell@example.invalid">cell</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>cyl_locator</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
"""


def test_a_downstream_package_builds_on_the_interfaces_in_the_same_workspace(workspace):
    """As doc/nodes.md says: <depend>cyl_locator</depend>, then find_package(cyl_locator_interfaces)."""
    app = workspace / "src" / "cell_app"
    (app / "msg").mkdir(parents=True)
    (app / "msg" / "PickRecord.msg").write_text("cyl_locator_interfaces/FaceMeasurement measurement\nstring note\n")
    (app / "CMakeLists.txt").write_text(DOWNSTREAM_CMAKE % (REPO / "cmake" / "pypi_rosidl_include_fix.cmake"))
    (app / "package.xml").write_text(DOWNSTREAM_PACKAGE)
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "AMENT_PREFIX_PATH": sys.prefix,
           "CMAKE_PREFIX_PATH": sys.prefix}
    try:
        order = subprocess.run([BIN / "colcon", "list", "--base-paths", "src", "--topological-order", "--names-only"],
                               cwd=workspace, env=env, capture_output=True, text=True, timeout=120)
        assert order.stdout.split() == ["cyl_locator", "cell_app"], order.stdout + order.stderr
        # on the workspace's cyl_locator, built by the fixture (colcon puts its prefix on cell_app's paths)
        result = subprocess.run([BIN / "colcon", "build", "--base-paths", "src", "--packages-select", "cell_app",
                                 "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}"],
                                cwd=workspace, env=env, capture_output=True, text=True, timeout=900)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        probe = ("from cell_app.msg import PickRecord; m = PickRecord(note='x'); m.measurement.radius = 0.03; "
                 "print(type(m.measurement).__module__, m.measurement.radius)")
        out = sourced(workspace, sys.executable, "-c", probe, timeout=60)
        assert out.stdout.split() == ["cyl_locator_interfaces.msg._face_measurement", "0.03"], out.stderr
    finally:  # the workspace's other tests see cyl_locator alone
        for path in (app, workspace / "build" / "cell_app", workspace / "install" / "cell_app"):
            shutil.rmtree(path, ignore_errors=True)

"""Cell PC: camera driver + locator (+ recognizer) in one namespace, parameters from config/ (or yours).

ros2 launch cyl_locator cyl_locator.launch.py namespace:=stereo \
        driver_params:=/path/camera_driver.yaml locator_params:=/path/locator.yaml \
        recognizer:=true recognizer_params:=/path/recognizer.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PARAMETER_FILES = ("driver_params", "locator_params", "recognizer_params")


def check_parameter_files(context: object, recognizer: IfCondition) -> list:
    """Refuse to start anything when a parameter file of a node to be started does not exist.

    launch_ros only warns about a missing file and starts the node on its defaults, which for the camera
    driver is the simulated camera: on a cell PC a mistyped path must be an error instead.
    """
    for name in PARAMETER_FILES:
        if name == "recognizer_params" and not recognizer.evaluate(context):
            continue
        path = LaunchConfiguration(name).perform(context)
        if not os.path.isfile(path):
            raise RuntimeError(f"{name}:={path}: no such parameter file")
    return []


def generate_launch_description() -> LaunchDescription:
    """The nodes under ``namespace``, each with its parameter file; the recognizer unless recognizer:=false."""
    config = os.path.join(get_package_share_directory("cyl_locator"), "config")
    namespace = LaunchConfiguration("namespace")
    recognizer = IfCondition(LaunchConfiguration("recognizer"))  # true/false/1/0, any case
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="stereo", description="namespace of the nodes"),
        DeclareLaunchArgument("driver_params", default_value=os.path.join(config, "camera_driver.yaml"),
                              description="camera_driver parameter file"),
        DeclareLaunchArgument("locator_params", default_value=os.path.join(config, "locator.yaml"),
                              description="locator parameter file"),
        DeclareLaunchArgument("recognizer", default_value="true", description="start the coarse recognizer"),
        DeclareLaunchArgument("recognizer_params", default_value=os.path.join(config, "recognizer.yaml"),
                              description="recognizer parameter file"),
        OpaqueFunction(function=check_parameter_files, args=[recognizer]),
        Node(package="cyl_locator", executable="camera_driver", name="camera_driver", namespace=namespace,
             parameters=[LaunchConfiguration("driver_params")], output="screen"),
        Node(package="cyl_locator", executable="locator", name="locator", namespace=namespace,
             parameters=[LaunchConfiguration("locator_params")], output="screen"),
        Node(package="cyl_locator", executable="recognizer", name="recognizer", namespace=namespace,
             parameters=[LaunchConfiguration("recognizer_params")], output="screen",
             condition=recognizer),
    ])

"""The cell PC: camera_driver on the cell's cameras, locator, recognizer and grasp node, parameters from config/.

ros2 launch cyl_locator cyl_locator.launch.py calibration_file:=/cell/stereo.yaml handeye_file:=/cell/handeye.yaml
ros2 launch cyl_locator cyl_locator.launch.py ... motion_enabled:=true   # the cell is ready for the arm to move
ros2 launch cyl_locator cyl_locator.launch.py ... camera_driver:=false calibration_source:=topics  # another driver

Nothing starts when a node would refuse to (no calibration file, a parameter file missing) or would run on
the simulated cell's values (source: sim, use_design_calibration): the whole launch is refused with every
reason. The grasp node never moves the arm unless motion_enabled:=true. The simulated cell: sim_cell.launch.py.
"""

from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration

from cyl_locator.launch_actions import launch_actions
from cyl_locator.launch_plan import cell_plan, default_arguments
from launch import LaunchDescription


def launch_setup(context: object) -> list:
    """The nodes of the arguments as given (LaunchRefusedError, nothing started, when refused)."""
    return launch_actions(cell_plan({name: LaunchConfiguration(name).perform(context) for name in default_arguments()}))


def generate_launch_description() -> LaunchDescription:
    """The arguments (``ros2 launch ... --show-args``), then the checked plan's nodes."""
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=description)
                                for name, (default, description) in default_arguments().items()),
                              OpaqueFunction(function=launch_setup)])

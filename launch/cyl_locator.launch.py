"""The cell PC: camera_driver on the cell's cameras, locator, recognizer and grasp node, parameters from config/.

ros2 launch cyl_locator cyl_locator.launch.py calibration_file:=/cell/stereo.yaml handeye_file:=/cell/handeye.yaml
ros2 launch cyl_locator cyl_locator.launch.py ... motion_enabled:=true   # the cell is ready for the arm to move
ros2 launch cyl_locator cyl_locator.launch.py ... camera_driver:=false calibration_source:=topics  # another driver

Nothing starts when a node would refuse to (no calibration file, a parameter file missing) or would run on
the simulated cell's values (source: sim, use_design_calibration): the whole launch is refused with every
reason. The grasp node never moves the arm unless motion_enabled:=true. The simulated cell: sim_cell.launch.py.
"""

from cyl_locator.launch_actions import launch_description
from cyl_locator.launch_plan import cell_plan, default_arguments
from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """The arguments, then the checked plan's nodes (refused as a whole, nothing started)."""
    return launch_description(default_arguments(), cell_plan)

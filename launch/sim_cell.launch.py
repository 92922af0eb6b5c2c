"""The whole simulated cell: cyl-ursim, cyl-laser-sim, camera_driver (source: sim), locator, recognizer, grasp.

ros2 launch cyl_locator sim_cell.launch.py
ros2 service call /grasp/pick_part cyl_locator_interfaces/srv/Pick      # picks the part (about 30 s)

Each node gets config/<node>.yaml, then the simulated cell's config/sim/<node>.yaml, then the addresses and
files that tie the processes together (under work_dir). The arm runs on the simulator's design calibration,
warned by every node at start; a real cell: cyl_locator.launch.py.
"""

from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration

from cyl_locator.launch_actions import launch_actions
from cyl_locator.sim.cell_processes import sim_cell_arguments, sim_cell_plan
from launch import LaunchDescription


def launch_setup(context: object) -> list:
    """The simulators and nodes of the arguments as given."""
    return launch_actions(sim_cell_plan({name: LaunchConfiguration(name).perform(context)
                                         for name in sim_cell_arguments()}))


def generate_launch_description() -> LaunchDescription:
    """The arguments (``ros2 launch ... --show-args``), then the cell's processes."""
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=description)
                                for name, (default, description) in sim_cell_arguments().items()),
                              OpaqueFunction(function=launch_setup)])

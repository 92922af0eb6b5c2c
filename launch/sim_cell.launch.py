"""The whole simulated cell: cyl-ursim, cyl-laser-sim, camera_driver (source: sim), locator, recognizer, grasp.

ros2 launch cyl_locator sim_cell.launch.py
ros2 service call /grasp/pick_part cyl_locator_interfaces/srv/Pick      # picks the part (about 30 s)

Each node gets config/<node>.yaml, then the simulated cell's config/sim/<node>.yaml, then the addresses and
files that tie the processes together (under work_dir). The arm runs on the simulator's design calibration,
warned by every node at start; a real cell: cyl_locator.launch.py.
"""

from cyl_locator.launch_actions import launch_description
from cyl_locator.sim.cell_processes import sim_cell_arguments, sim_cell_plan
from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """The arguments, then the simulated cell's processes."""
    return launch_description(sim_cell_arguments(), sim_cell_plan)

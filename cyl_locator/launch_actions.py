"""Launch descriptions of a plan of :class:`~cyl_locator.launch_plan.Process`: imported by the launch files only.

A node becomes a launch_ros ``Node`` (its parameter files, then its own parameters), a simulator an
``ExecuteProcess`` of the package's executable whose end shuts the launch down (the cell without it is no cell).
"""

from collections.abc import Callable, Mapping

from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import ExecutableInPackage

from cyl_locator.launch_plan import Process
from launch import LaunchDescription

PACKAGE = "cyl_locator"


def launch_actions(processes: list[Process]) -> list:
    """One launch action per process, in order, their output on the screen."""
    actions = []
    for process in processes:
        if process.namespace is None:
            actions.append(ExecuteProcess(cmd=[ExecutableInPackage(process.executable, PACKAGE), *process.arguments],
                                          name=process.name, output="screen",
                                          on_exit=Shutdown(reason=f"{process.name} ended")))
        else:
            # launch_ros reads a string as YAML (a part "yes" would be true, a path with " #" cut): typed as strings
            values = {k: ParameterValue(v, value_type=str) if isinstance(v, str) else v
                      for k, v in process.parameters.items()}
            parameters = [*map(str, process.parameter_files), *([values] if values else [])]
            enclave = {"ros_arguments": ["--enclave", process.enclave]} if process.enclave else {}
            actions.append(Node(package=PACKAGE, executable=process.executable, name=process.name,
                                namespace=process.namespace, parameters=parameters, output="screen", **enclave))
    return actions


def launch_description(arguments: Mapping[str, tuple[str, str]],
                       plan: Callable[[dict[str, str]], list[Process]]) -> LaunchDescription:
    """The ``arguments`` (name -> default, description), then ``plan``'s actions for the arguments as given.

    ``ros2 launch ... --show-args`` lists the arguments; a LaunchRefusedError of ``plan`` stops the launch
    before anything starts.
    """
    def setup(context: object) -> list:
        return launch_actions(plan({name: LaunchConfiguration(name).perform(context) for name in arguments}))

    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=description)
                                for name, (default, description) in arguments.items()),
                              OpaqueFunction(function=setup)])

"""The simulated cell's processes, for :class:`~cyl_locator.sim.cell.Cell` and ``launch/sim_cell.launch.py``.

One description for both: cyl-demo and the tests start the same processes, with the same parameters, as
``ros2 launch cyl_locator sim_cell.launch.py``. Two simulators (cyl-ursim, cyl-laser-sim) and the nodes:
each node gets the shipped parameter file (``config/<node>.yaml``), then the simulated cell's overrides
(``config/sim/<node>.yaml``), then the settings that tie the processes together (the robot's address,
the world and laser files in ``work``).
"""

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cyl_locator.launch_plan import LaunchRefusedError, Process, flag
from cyl_locator.parameter_files import parameter_values
from cyl_locator.paths import config_file

NAMESPACE = "/stereo"  # the camera driver, locator and recognizer; the grasp node's services name them so


def sim_parameters(node: str) -> dict[str, Any]:
    """The simulated cell's overrides of ``node``'s parameters (config/sim/<node>.yaml)."""
    return parameter_values(sim_parameter_file(node))


def sim_parameter_file(node: str) -> Path:
    """config/sim/<node>.yaml."""
    return config_file(f"sim/{node}.yaml")


def _node(node: str, *, namespace: str = NAMESPACE, **parameters: Any) -> Process:
    return Process(node, node, namespace=namespace, parameters=parameters,
                   parameter_files=(config_file(f"{node}.yaml"), sim_parameter_file(node)))


def sim_cell(work: Path, robot_host: str = "127.0.0.1", part: str = "bobbin", recognizer: bool = True,
             pickers: bool = True, truth: Path | None = None, stereo: Path | None = None,
             handeye: Path | None = None, max_runtime_s: float = 3600.0,
             part_pose: list[float] | None = None) -> list[Process]:
    """The simulators, the camera driver and (with ``pickers``) the locator, recognizer and grasp node.

    ``part_pose``: the face of a ``part`` on the table at start (base pose vector; None: none until placed).
    ``truth``: a simulated cell's hidden truth (cyl-ursim --cell-truth), the arm and cameras its true ones;
    ``stereo`` and ``handeye``: the calibration files the nodes get (empty: the design values, warned).
    """
    world, laser_link, laser_state = work / "world.json", work / "ttyLASER", work / "laser.json"
    grasp = sim_parameters("grasp")
    sensor = f"{grasp['grip_sensor']}:{grasp['grip_sensor_input']}"
    runtime = ("--max-runtime", str(max_runtime_s))
    # the arm as the cell's operator left it at the teach pendant: powered on, brakes released
    processes = [
        Process("ursim", "cyl-ursim", ("--host", robot_host, "--world-file", str(world), "--robot-mode",
                                       "running", "--unlock-delay", "1", "--grip-sensor", sensor, *runtime,
                                       *(("--cell-truth", str(truth)) if truth else ()),
                                       *(("--part", part, "--part-pose", *map(str, part_pose)) if part_pose else ()))),
        Process("laser", "cyl-laser-sim", ("--link", str(laser_link), "--state-file", str(laser_state),
                                           *runtime)),
    ]
    calibration = {"calibration_file": str(stereo)} if stereo else {}
    processes.append(_node("camera_driver", **calibration, **{
        "sim.robot_host": robot_host, "sim.world_file": str(world),
        "sim.laser_state_file": str(laser_state), "sim.part": part,
        **({"sim.cell_truth": str(truth)} if truth else {})}))
    if not pickers:
        return processes
    processes.append(_node("locator", **calibration))
    if recognizer:
        processes.append(_node("recognizer", **calibration))
    processes.append(_node("grasp", namespace="/", robot_host=robot_host, laser_port=str(laser_link),
                           recognizer_service="stereo/recognizer/recognize" if recognizer else "",
                           **calibration, **({"handeye_file": str(handeye)} if handeye else {})))
    return processes


def sim_cell_arguments() -> dict[str, tuple[str, str]]:
    """sim_cell.launch.py's arguments: name -> (default, description)."""
    return {"work_dir": ("/tmp/cyl_sim_cell", "where the simulators' world and laser files are written"),
            "robot_host": ("127.0.0.1", "loopback address cyl-ursim listens on (the UR ports: one cell per address)"),
            "part": ("bobbin", "the part on the table (config/parts.yaml)"),
            "part_pose": ("[-0.447, -0.252, 0.12, 0.0, 0.0, 0.4]", "its face in base at start (pose vector: m, rad; "
                          "a bobbin standing on the table, 3 mm and 2 mm off where the grasp node expects it)"),
            "recognizer": ("true", "run the recognizer: the grasp node searches coarse to fine"),
            "max_runtime_s": ("3600", "the simulators stop after this long, and the launch with them (s)")}


def sim_cell_plan(args: Mapping[str, str]) -> list[Process]:
    """:func:`sim_cell` for the launch arguments ``args`` (every name of :func:`sim_cell_arguments`).

    Makes ``work_dir``; LaunchRefusedError on a bad argument.
    """
    recognizer = flag("recognizer", args["recognizer"])
    try:
        pose = [float(v) for v in re.split(r"[\s,]+", args["part_pose"].strip().strip("[]").strip())]
        runtime = float(args["max_runtime_s"])
    except ValueError:
        pose, runtime = [], float("nan")
    if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
        raise LaunchRefusedError(f"part_pose:={args['part_pose']}: give [x, y, z, rx, ry, rz] (m, rad)")
    if not (math.isfinite(runtime) and runtime > 0):
        raise LaunchRefusedError(f"max_runtime_s:={args['max_runtime_s']}: give a time in seconds above 0")
    work = Path(args["work_dir"])
    try:
        work.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as err:
        raise LaunchRefusedError(f"work_dir:={work}: {err}") from None
    return sim_cell(work, robot_host=args["robot_host"], part=args["part"], recognizer=recognizer,
                    max_runtime_s=runtime, part_pose=pose)

"""What the launch files start, as plain data (no launch import): the processes, their parameters, the checks.

``launch/cyl_locator.launch.py`` starts :func:`cell_plan`'s nodes, ``launch/sim_cell.launch.py`` the
simulated cell's (:mod:`cyl_locator.sim.cell_processes`); :mod:`cyl_locator.launch_actions` turns both
into launch actions. The cell's plan is refused as a whole (:class:`LaunchRefusedError`, nothing started)
when a node would refuse to start: no calibration file, a parameter file that is missing, the simulator.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cyl_locator.parameter_files import parameter_values
from cyl_locator.parameter_spec import value_text
from cyl_locator.paths import config_file

NODES = ("camera_driver", "locator", "recognizer", "grasp")
PARAMS_ARGUMENT = {"camera_driver": "driver_params", "locator": "locator_params", "recognizer": "recognizer_params",
                   "grasp": "grasp_params"}  # the cell launch's argument naming each node's parameter file
STEREO_FILES = ("calibration_file", "camera_info_left")  # either gives a node its rig (camera_info with _right)


class LaunchRefusedError(RuntimeError):
    """The launch would start nodes that refuse to run, or run on what a cell must not: nothing is started."""


@dataclass(frozen=True)
class Process:
    """One process: a simulator (``namespace`` None, its ``arguments``) or a ROS node of the package."""

    name: str
    executable: str  # a console script of the package (lib/cyl_locator/<name> in a colcon install)
    arguments: tuple[str, ...] = ()
    namespace: str | None = None
    parameter_files: tuple[Path, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)  # after the files, by dotted name
    enclave: str = ""  # the node's SROS2 enclave (doc/security.md); empty: none

    def command_line(self) -> list[str]:
        """The arguments after the executable, as ``ros2 run`` takes them for a node."""
        if self.namespace is None:
            return list(self.arguments)
        files = [arg for path in self.parameter_files for arg in ("--params-file", str(path))]
        values = [arg for name, value in self.parameters.items() for arg in ("-p", f"{name}:={value_text(value)}")]
        enclave = ["--enclave", self.enclave] if self.enclave else []
        return ["--ros-args", *enclave, "-r", f"__ns:={self.namespace}", *files, *values]


def flag(name: str, text: str) -> bool:
    """A launch argument read as launch's conditions read it: true/false or 1/0, in any case."""
    if text.lower() in ("true", "1"):
        return True
    if text.lower() in ("false", "0"):
        return False
    raise LaunchRefusedError(f"{name}:={text}: give true or false")


def default_arguments() -> dict[str, tuple[str, str]]:
    """The cell launch's arguments: name -> (default, description)."""
    return {
        "namespace": ("stereo", "namespace of the camera driver, locator and recognizer"),
        "calibration_file": ("", "the rig's stereo.yaml (cyl-calibrate stereo); empty: the parameter files' own"),
        "handeye_file": ("", "the hand-eye (cyl-calibrate handeye) for the grasp node; empty: grasp_params' own"),
        "calibration_source": ("", "file or topics (the rig from camera_info next to the images, as another "
                               "stereo driver publishes it); empty: the parameter files' own"),
        "camera_driver": ("true", "start the package's camera driver (false: another stereo driver publishes "
                          "<namespace>/left|right/image_raw)"),
        "recognizer": ("true", "start the coarse recognizer"),
        "grasp": ("true", "start the grasp node"),
        "motion_enabled": ("false", "let the grasp node move the arm (true once the cell is ready)"),
        "enclaves": ("false", "run each node in its SROS2 enclave /cyl_locator/<node> (doc/security.md)"),
        **{PARAMS_ARGUMENT[node]: (str(config_file(f"{node}.yaml")), f"{node} parameter file") for node in NODES},
    }


def cell_plan(args: Mapping[str, str]) -> list[Process]:
    """The cell's nodes for launch arguments ``args`` (every name of :func:`default_arguments`).

    LaunchRefusedError naming every problem: a parameter file missing or unreadable, a node without its
    calibration (stereo rig, hand-eye), a calibration file missing, the design values of the simulated cell
    (``use_design_calibration``) or the simulated camera (``source: sim``) asked for on a cell.
    """
    started = [node for node, wanted in (("camera_driver", flag("camera_driver", args["camera_driver"])),
                                         ("locator", True), ("recognizer", flag("recognizer", args["recognizer"])),
                                         ("grasp", flag("grasp", args["grasp"]))) if wanted]
    motion = flag("motion_enabled", args["motion_enabled"])
    enclaves = flag("enclaves", args["enclaves"])
    if args["calibration_source"] not in ("", "file", "topics"):
        raise LaunchRefusedError(f"calibration_source:={args['calibration_source']}: give file or topics")
    stereo_ns = "/" + args["namespace"].strip("/")
    problems, plan = [], []
    for node in started:
        path, namespace = Path(args[PARAMS_ARGUMENT[node]]), "/" if node == "grasp" else stereo_ns
        try:
            values = parameter_values(path, f"{namespace.rstrip('/')}/{node}")
        except (OSError, ValueError) as err:  # YamlError, or a path no file can have
            problems.append(f"{PARAMS_ARGUMENT[node]}:={path}: {getattr(err, 'strerror', None) or err}")
            continue
        overrides: dict[str, Any] = {}
        if node in ("locator", "recognizer") and args["calibration_source"]:
            overrides["calibration_source"] = args["calibration_source"]
        if args["calibration_file"] and {**values, **overrides}.get("calibration_source") != "topics":
            overrides["calibration_file"] = args["calibration_file"]
        if node == "grasp":  # the services it calls, in the stereo nodes' namespace
            prefix = stereo_ns.strip("/") + "/" if stereo_ns != "/" else ""
            overrides.update(motion_enabled=motion, locator_service=f"{prefix}locator/measure",
                             recognizer_service=f"{prefix}recognizer/recognize" if "recognizer" in started else "")
            if args["handeye_file"]:
                overrides["handeye_file"] = args["handeye_file"]
        problems += _calibration_problems(node, path, {**values, **overrides})
        plan.append(Process(node, node, namespace=namespace, parameter_files=(path,), parameters=overrides,
                            enclave=f"/cyl_locator/{node}" if enclaves else ""))
    if problems:
        raise LaunchRefusedError("nothing started: " + "; ".join(problems))
    return plan


def _calibration_problems(node: str, params_file: Path, values: dict[str, Any]) -> list[str]:
    """What keeps ``node`` (its parameters ``values`` from ``params_file`` and the arguments) off a real cell."""
    problems = []
    if values.get("use_design_calibration"):
        problems.append(f"{node}: use_design_calibration is true in {params_file}: the design values are the "
                        "simulated cell's (ros2 launch cyl_locator sim_cell.launch.py)")
    if node == "camera_driver" and values.get("source") == "sim":
        problems.append(f"camera_driver: source: sim in {params_file} is the simulated camera "
                        "(ros2 launch cyl_locator sim_cell.launch.py)")
    needs_rig = not (node in ("locator", "recognizer") and values.get("calibration_source") == "topics")
    files = [("calibration_file", values.get("calibration_file")), ("camera_info_left", values.get("camera_info_left")),
             ("camera_info_right", values.get("camera_info_right"))]
    if node == "grasp":
        files.append(("handeye_file", values.get("handeye_file")))
        if not values.get("handeye_file"):
            problems.append("grasp: no hand-eye: give handeye_file:=<cyl-calibrate handeye's file>")
    if bool(values.get("camera_info_left")) != bool(values.get("camera_info_right")):
        problems.append(f"{node}: camera_info_left and camera_info_right go together")
    if values.get("calibration_file") and values.get("camera_info_left"):
        problems.append(f"{node}: calibration_file and the camera_info pair both given (in {params_file} or the "
                        "arguments): give one")
    if needs_rig and not any(values.get(key) for key in STEREO_FILES):
        problems.append(f"{node}: no stereo calibration: give calibration_file:=<cyl-calibrate stereo's file>"
                        + (" or calibration_source:=topics" if node in ("locator", "recognizer") else ""))
    problems += [f"{node}: {key} {path}: no such file" for key, path in files
                 if path and not (isinstance(path, str) and Path(path).is_file())]
    return problems

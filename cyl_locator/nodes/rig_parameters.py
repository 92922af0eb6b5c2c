"""The calibration parameters the nodes share, the rig they load, and the rule for design values.

Without a calibration file a node does not start: the package's design values (config/stereo.yaml,
config/handeye.yaml) are true only in the simulated cell. They are used only against the simulated
camera (``source: sim``) or when ``use_design_calibration`` says so, with a warning at every start.
"""

from collections.abc import Callable
from pathlib import Path
from typing import Any

from cyl_locator.calibration import StereoRig, load_rig
from cyl_locator.parameter_spec import Param
from cyl_locator.paths import config_file


class CalibrationRefusedError(ValueError):
    """A node's calibration file is missing, or does not fit the node's parameters (the node does not start)."""


DESIGN_CALIBRATION = Param(
    "use_design_calibration", False, "with an empty calibration (or hand-eye) file, use the package's design "
    "values of the simulated cell (config/stereo.yaml, config/handeye.yaml) instead of refusing to start; "
    "for the simulated cell only, warned at every start", read_only=True)

CALIBRATION_PARAMS = (
    Param("calibration_file", "", "stereo calibration in the project's stereo.yaml format (cyl-calibrate "
          "stereo); empty: camera_info_left/right, else the node refuses to start (see use_design_calibration)",
          read_only=True),
    Param("camera_info_left", "", "left ROS camera_info YAML (with camera_info_right instead of calibration_file)",
          read_only=True),
    Param("camera_info_right", "", "right ROS camera_info YAML", read_only=True),
    DESIGN_CALIBRATION,
)


CALIBRATION_SOURCE = Param(
    "calibration_source", "file", "where the stereo node's rig comes from: file (calibration_file, or the "
    "camera_info_left/right files) or topics (left/camera_info and right/camera_info next to the images, as any "
    "ROS stereo driver publishes them; rebuilt whenever they change)", choices=("file", "topics"), read_only=True)


def file_or_design(values: dict[str, Any], key: str, design: str, warn: Callable[[str], None],
                   simulated: bool = False) -> str | Path:
    """The file ``values[key]`` names or, when it is empty, the design file ``design`` where that is allowed.

    Allowed against the simulated camera (``simulated``) or with ``use_design_calibration`` (then warned);
    otherwise a CalibrationRefusedError says what to give.
    """
    if values[key]:
        return values[key]
    if not (simulated or values["use_design_calibration"]):
        made_by = "cyl-calibrate handeye" if "handeye" in key else "cyl-calibrate stereo, or camera_info_left/right"
        raise CalibrationRefusedError(
            f"no calibration: {key} is empty. Give this cell's file ({made_by}); the package's design values "
            "are true only in the simulated cell (use_design_calibration: true runs on them anyway)")
    if not simulated:
        warn(f"use_design_calibration: {key} is empty, so the design values of the simulated cell "
             f"(config/{design}) are used; poses are not those of a real cell")
    return config_file(design)


def load_rig_from(values: dict[str, Any], warn: Callable[[str], None], simulated: bool = False) -> StereoRig:
    """The rig the calibration parameters name (CalibrationRefusedError when missing; CalibrationError, OSError)."""
    left, right = values["camera_info_left"], values["camera_info_right"]
    if bool(left) != bool(right):
        raise ValueError("camera_info_left and camera_info_right must be given together")
    if left and values["calibration_file"]:
        raise ValueError("give either calibration_file or the camera_info_left/right pair, not both")
    if left:
        return load_rig(left, right)
    return load_rig(file_or_design(values, "calibration_file", "stereo.yaml", warn, simulated))

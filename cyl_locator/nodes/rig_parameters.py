"""The calibration parameters both stereo nodes share, and the rig they load."""

from typing import Any

from cyl_locator.calibration import StereoRig, load_rig
from cyl_locator.parameter_spec import Param
from cyl_locator.paths import config_file

CALIBRATION_PARAMS = (
    Param("calibration_file", "", "stereo calibration in the project's stereo.yaml format; empty: the package's "
          "simulated rig (config/stereo.yaml) unless camera_info_left/right are given", read_only=True),
    Param("camera_info_left", "", "left ROS camera_info YAML (with camera_info_right instead of calibration_file)",
          read_only=True),
    Param("camera_info_right", "", "right ROS camera_info YAML", read_only=True),
)


CALIBRATION_SOURCE = Param(
    "calibration_source", "file", "where the stereo node's rig comes from: file (calibration_file, or the "
    "camera_info_left/right files) or topics (left/camera_info and right/camera_info next to the images, as any "
    "ROS stereo driver publishes them; rebuilt whenever they change)", choices=("file", "topics"), read_only=True)


def load_rig_from(values: dict[str, Any]) -> StereoRig:
    """The rig the calibration parameters name (CalibrationError / OSError when unusable)."""
    left, right = values["camera_info_left"], values["camera_info_right"]
    if bool(left) != bool(right):
        raise ValueError("camera_info_left and camera_info_right must be given together")
    if left and values["calibration_file"]:
        raise ValueError("give either calibration_file or the camera_info_left/right pair, not both")
    if left:
        return load_rig(left, right)
    return load_rig(values["calibration_file"] or config_file("stereo.yaml"))

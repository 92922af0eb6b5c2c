"""Camera and stereo-rig models and their calibration files (no ROS import)."""

from cyl_locator.calibration.errors import CalibrationError
from cyl_locator.calibration.files import (
    load_camera_info_pair,
    load_rig,
    load_stereo_yaml,
    save_camera_info_pair,
    save_stereo_yaml,
)
from cyl_locator.calibration.rig import CameraModel, StereoRig

__all__ = [
    "CalibrationError",
    "CameraModel",
    "StereoRig",
    "load_camera_info_pair",
    "load_rig",
    "load_stereo_yaml",
    "save_camera_info_pair",
    "save_stereo_yaml",
]

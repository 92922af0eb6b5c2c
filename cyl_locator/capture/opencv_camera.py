"""Two V4L2/UVC cameras (or one side-by-side stereo device) through OpenCV's VideoCapture.

A device is an index (``0`` for /dev/video0) or a path or URL OpenCV can open. Both devices are
grabbed first and decoded after, so the two exposures are as close in time as the hardware allows.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from cyl_locator.capture.pair_source import Shot
from cyl_locator.parameter_spec import Param

OPENCV_PARAMS = (
    Param("opencv.left_device", "0", "opencv source: left device index or path", read_only=True),
    Param("opencv.right_device", "1", "opencv source: right device index or path", read_only=True),
    Param("opencv.side_by_side", False, "opencv source: one device delivering left|right halves", read_only=True),
    Param("opencv.width", 0, "opencv source: frame width (px, 0 = device default)", low=0, high=8192,
          read_only=True),
    Param("opencv.height", 0, "opencv source: frame height (px, 0 = device default)", low=0, high=8192,
          read_only=True),
    Param("opencv.exposure", -1.0, "opencv source: CAP_PROP_EXPOSURE (device units, < 0 = default)",
          low=-1.0, high=1e6, read_only=True),
    Param("opencv.gain", -1.0, "opencv source: CAP_PROP_GAIN (device units, < 0 = default)", low=-1.0,
          high=1e6, read_only=True),
)


class DeviceError(OSError):
    """A camera that cannot be opened, configured or read; the message names the device."""


@dataclass(frozen=True)
class DeviceSettings:
    """Devices and capture settings; 0 or negative width/height/exposure/gain leave the driver default."""

    left: str = "0"
    right: str = "1"
    side_by_side: bool = False
    width: int = 0
    height: int = 0
    exposure: float = -1.0
    gain: float = -1.0


def _device(spec: str) -> int | str:
    return int(spec) if spec.strip().isdigit() else spec


CV_LOG_FATAL = 1  # cv::utils::logging::LOG_LEVEL_FATAL


class OpenCVStereo:
    """Opens the devices on construction (DeviceError when one is missing); ``grab`` returns one pair."""

    def __init__(self, settings: DeviceSettings) -> None:
        self.settings = settings
        specs = [settings.left] if settings.side_by_side else [settings.left, settings.right]
        self._caps: list[cv2.VideoCapture] = []
        for spec in specs:
            level = cv2.setLogLevel(CV_LOG_FATAL)  # a missing device is our one error, not OpenCV's three lines
            try:
                cap = cv2.VideoCapture(_device(spec))
            finally:
                cv2.setLogLevel(level)
            if not cap.isOpened():
                self.close()
                raise DeviceError(f"cannot open video device {spec!r} (missing, busy or no permission: check "
                                  "`v4l2-ctl --list-devices` and that the user is in the 'video' group)")
            for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, settings.width), (cv2.CAP_PROP_FRAME_HEIGHT,
                                settings.height), (cv2.CAP_PROP_EXPOSURE, settings.exposure),
                                (cv2.CAP_PROP_GAIN, settings.gain)):
                if value > 0:
                    cap.set(prop, value)
            self._caps.append(cap)

    def grab(self) -> tuple[np.ndarray, np.ndarray]:
        """One stereo pair (left, right); DeviceError when a device stops delivering frames."""
        if not self._caps:
            raise DeviceError("the cameras are closed")
        specs = [self.settings.left] if self.settings.side_by_side else [self.settings.left, self.settings.right]
        for cap, spec in zip(self._caps, specs, strict=True):
            if not cap.grab():
                raise DeviceError(f"video device {spec!r} delivered no frame (unplugged or stalled?)")
        frames = []
        for cap, spec in zip(self._caps, specs, strict=True):
            ok, frame = cap.retrieve()
            if not ok or frame is None:
                raise DeviceError(f"video device {spec!r}: frame could not be decoded")
            frames.append(frame)
        if self.settings.side_by_side:
            frame = frames[0]
            if frame.shape[1] % 2:
                raise DeviceError(f"side-by-side frame of odd width {frame.shape[1]} cannot be split in halves")
            half = frame.shape[1] // 2
            return frame[:, :half].copy(), frame[:, half:].copy()
        return frames[0], frames[1]

    def close(self) -> None:
        """Release the devices."""
        for cap in self._caps:
            cap.release()
        self._caps = []


class OpenCVSource:
    """The camera driver's ``opencv`` source: the ``opencv.*`` devices, each pair stamped once grabbed."""

    has_ground_truth = False
    paced = False

    def __init__(self, values: dict[str, Any]) -> None:
        self._cams = OpenCVStereo(DeviceSettings(
            left=values["opencv.left_device"], right=values["opencv.right_device"],
            side_by_side=values["opencv.side_by_side"], width=values["opencv.width"],
            height=values["opencv.height"], exposure=values["opencv.exposure"], gain=values["opencv.gain"]))

    def capture(self, now: Callable[[], Any]) -> Shot:
        """One pair (DeviceError when a device fails)."""
        left, right = self._cams.grab()
        return Shot(left, right, now())

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Nothing changes at run time (the device parameters are read-only)."""
        return None

    def close(self) -> None:
        """Release the devices."""
        self._cams.close()

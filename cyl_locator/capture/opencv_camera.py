"""Two V4L2/UVC cameras (or one side-by-side stereo device) through OpenCV's VideoCapture.

A device is an index (``0`` for /dev/video0) or a path or URL OpenCV can open. A capture first drops the
frames a V4L2 camera queued before it (V4L2 keeps several buffers: without this, a pair taken on demand may
show the scene of a second ago, the arm still moving), then grabs both devices and decodes after, so the
two exposures are as close in time as the hardware allows; the skew between them is measured.
"""

import time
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


MAX_QUEUED = 8  # frames a device may hold queued (V4L2 drivers keep 4 by default), dropped before a capture
QUEUED_GRAB_S = 0.002  # a grab that returns sooner delivered a frame already queued (a fresh one waits for it)
PLAUSIBLE_STAMP_S = 10.0  # a device's frame time this close to the monotonic clock is its capture time (V4L2)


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
    """Opens the devices on construction (DeviceError when one is missing); ``grab`` returns one pair.

    ``open_device`` opens one device (OpenCV's VideoCapture; tests give a stand-in for a V4L2 camera).
    """

    def __init__(self, settings: DeviceSettings, open_device: Callable[[int | str], Any] | None = None) -> None:
        self.settings = settings
        self.skew_s = 0.0  # between the last pair's two grabs (s; 0 for one side-by-side device)
        specs = [settings.left] if settings.side_by_side else [settings.left, settings.right]
        self._caps: list[cv2.VideoCapture] = []
        for spec in specs:
            level = cv2.setLogLevel(CV_LOG_FATAL)  # a missing device is our one error, not OpenCV's three lines
            try:
                cap = (open_device or cv2.VideoCapture)(_device(spec))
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
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # fewer queued frames where the backend allows it
            self._caps.append(cap)

    def grab(self, on_grabbed: Callable[[], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One stereo pair (left, right) exposed after the call; DeviceError when a device stops delivering.

        ``on_grabbed`` runs once both frames are grabbed, before they are decoded (to stamp the capture).
        """
        if not self._caps:
            raise DeviceError("the cameras are closed")
        specs = [self.settings.left] if self.settings.side_by_side else [self.settings.left, self.settings.right]
        for cap, spec in zip(self._caps, specs, strict=True):
            self._drop_queued(cap, spec)
        times = []
        for cap, spec in zip(self._caps, specs, strict=True):
            if not cap.grab():
                raise DeviceError(f"video device {spec!r} delivered no frame (unplugged or stalled?)")
            times.append(time.monotonic())
        self.skew_s = self._skew(times)
        if on_grabbed is not None:
            on_grabbed()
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

    @staticmethod
    def _drop_queued(cap: Any, spec: str) -> None:
        """Grab and drop what a camera (V4L2) queued, until a grab waited for a new frame (at most MAX_QUEUED).

        A video file or stream of another backend is left as it is: its frames come without waiting.
        """
        if cap.getBackendName() != "V4L2":
            return
        for _ in range(MAX_QUEUED):
            start = time.monotonic()
            if not cap.grab():
                raise DeviceError(f"video device {spec!r} delivered no frame (unplugged or stalled?)")
            if time.monotonic() - start >= QUEUED_GRAB_S:
                return

    def _skew(self, grabbed: list[float]) -> float:
        """Seconds between the two grabbed frames.

        By the devices' frame times where they give them (V4L2: the buffer's monotonic time), else by when
        each grab returned.
        """
        if len(grabbed) < 2:
            return 0.0
        stamps = [cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 for cap in self._caps]
        if all(abs(t - g) < PLAUSIBLE_STAMP_S for t, g in zip(stamps, grabbed, strict=True)):
            return abs(stamps[0] - stamps[1])
        return abs(grabbed[0] - grabbed[1])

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
        """One pair, stamped once both devices grabbed it (DeviceError when a device fails)."""
        stamp = []
        left, right = self._cams.grab(on_grabbed=lambda: stamp.append(now()))
        return Shot(left, right, stamp[0], skew_s=self._cams.skew_s)

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Nothing changes at run time (the device parameters are read-only)."""
        return None

    def close(self) -> None:
        """Release the devices."""
        self._cams.close()

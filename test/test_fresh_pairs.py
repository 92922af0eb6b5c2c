"""Fresh pairs by capture, not by clock: the locator measures the pair its capture produced, whatever the clocks.

The camera driver here is the test's own (a Trigger service and two image publishers), so that it can
stamp pairs from a clock far from the locator's (a camera PC off by an hour, a bag's recorded stamps) and
send a pair from before the capture on top. V4L2 cameras cannot exist here: the queue a V4L2 driver keeps
is modelled by a stand-in device (``QueuedCamera``) behind OpenCV's VideoCapture interface.
"""

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from ros_processes import Client, spawn, stop
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from cyl_locator.capture import opencv_camera
from cyl_locator.capture.opencv_camera import DeviceSettings, OpenCVStereo
from cyl_locator.image_io import read_image
from cyl_locator.nodes.camera_driver import CameraDriver
from cyl_locator.nodes.image_encoding import array_to_image
from cyl_locator.nodes.messages import capture_answer, captured_stamp, stamp_ns, stamp_time

FIELD = Path(__file__).parent / "data" / "field" / "field_a"
HOUR_AGO_NS = time.time_ns() - 3600 * 1_000_000_000  # the camera PC's clock, an hour behind the locator's


def test_the_capture_answer_names_the_stamp():
    assert captured_stamp("captured pair stamped 1798082845.071229613") == 1798082845_071229613
    assert captured_stamp("captured pair stamped 12.000000005") == 12_000_000_005
    assert capture_answer(12_000_000_005) == "captured pair stamped 12.000000005"  # the driver's side
    assert captured_stamp("ok") is None  # another driver's Trigger: the first pair arriving after the answer


@pytest.mark.parametrize(("mode", "order"), [("on_demand", "stale pair first"), ("on_demand", "stale pair after"),
                                             ("continuous", "stale pair after")])
def test_the_pair_of_the_capture_is_measured_never_one_from_before(tmp_path, mode, order):
    """A good pair stamped an hour ago is the capture's; a laser-less pair stamped before it must not be used.

    In continuous mode the locator measures every pair, the capture's often before the driver's answer came.
    """
    good = [read_image(FIELD / "good_004" / f"{side}.png") for side in ("left", "right")]
    dark = [np.zeros_like(image) for image in good]  # no laser: measured, it would fail
    locator = spawn("locator", "/fp", f"mode:={mode}", "max_frame_age_s:=0.0", "measure_timeout_s:=20.0",
                    f"calibration_file:={FIELD / 'stereo.yaml'}", log=tmp_path / "locator.log")
    client = Client("fresh_pairs_client")
    pubs = {side: client.node.create_publisher(Image, f"/fp/{side}/image_raw", 5) for side in ("left", "right")}
    captures = []

    def publish(images: list[np.ndarray], ns: int) -> None:
        for side, image in zip(("left", "right"), images, strict=True):
            header = Header(stamp=stamp_time(ns), frame_id=f"{side}_camera_optical_frame")
            pubs[side].publish(array_to_image(image, header=header))

    def capture(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        stamp = HOUR_AGO_NS + len(captures) * 200_000_000
        captures.append(stamp)
        if order == "stale pair first":  # queued before the capture, it arrives first
            publish(dark, stamp - 100_000_000)
        publish(good, stamp)  # before the answer, as the camera driver publishes
        if order == "stale pair after":  # an older pair that was late on the way
            publish(dark, stamp - 100_000_000)
        response.success, response.message = True, capture_answer(stamp)
        return response

    client.node.create_service(Trigger, "/fp/camera_driver/capture", capture)
    try:
        for _ in range(2):
            reply = json.loads(client.call(Trigger, "/fp/locator/measure", Trigger.Request(), timeout=60.0).message)
            assert reply["ok"], reply
            stamp = reply["stamp"]["sec"] * 1_000_000_000 + reply["stamp"]["nanosec"]
            assert stamp == captures[-1]  # the capture's, from an hour ago
    finally:
        client.close()
        stop(locator)


class QueuedCamera:
    """A V4L2 camera as OpenCV sees it: frames every ``period`` s from ``start``, the last ``buffers`` queued.

    ``grab`` returns a queued frame at once and otherwise waits for the next exposure; ``retrieve`` gives
    an image whose value is the frame's number; CAP_PROP_POS_MSEC is the frame's monotonic time (ms).
    """

    def __init__(self, start: float, period: float = 0.02, buffers: int = 4) -> None:
        self.start, self.period, self.buffers = start, period, buffers
        self.next = 0  # the next frame number to deliver
        self.frame = -1

    def _exposed(self, number: int) -> float:
        return self.start + number * self.period

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop: int, value: float) -> bool:
        return False

    def getBackendName(self) -> str:  # noqa: N802 (OpenCV's name)
        return "V4L2"

    def grab(self) -> bool:
        latest = int((time.monotonic() - self.start) // self.period)  # exposed by now
        self.next = max(self.next, latest - self.buffers + 1)  # older ones were overwritten
        if self.next > latest:
            time.sleep(max(0.0, self._exposed(self.next) - time.monotonic()))
        self.frame, self.next = self.next, self.next + 1
        return True

    def retrieve(self) -> tuple[bool, np.ndarray]:
        return True, np.full((4, 6), self.frame % 256, np.uint8)

    def get(self, prop: int) -> float:
        return 1000.0 * self._exposed(self.frame) if prop == cv2.CAP_PROP_POS_MSEC else 0.0

    def release(self) -> None:
        pass


def test_an_opencv_capture_drops_the_queued_frames_and_measures_the_skew():
    start = time.monotonic()
    cameras = iter([QueuedCamera(start), QueuedCamera(start + 0.007)])  # the right one exposes 7 ms later
    cams = OpenCVStereo(DeviceSettings(), open_device=lambda _: next(cameras))
    time.sleep(0.3)  # 15 frames exposed, the last 4 queued
    asked = time.monotonic()
    left, right = cams.grab()
    exposed = [start + left[0, 0] * 0.02, start + 0.007 + right[0, 0] * 0.02]
    assert min(exposed) >= asked - 1e-3, (exposed, asked)  # nothing queued before the capture
    assert cams.skew_s == pytest.approx(abs(exposed[0] - exposed[1]), abs=1e-9)
    frames_apart = int(right[0, 0]) - int(left[0, 0])  # 0; more when the grabs were far apart (a busy machine)
    assert cams.skew_s == pytest.approx(abs(0.007 + 0.02 * frames_apart), abs=1e-9)


def test_the_driver_refuses_a_pair_exposed_too_far_apart(monkeypatch):
    start = time.monotonic()
    cameras = iter([QueuedCamera(start, period=0.04), QueuedCamera(start + 0.015, period=0.04)])
    monkeypatch.setattr(opencv_camera.cv2, "VideoCapture", lambda _: next(cameras))
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        driver = CameraDriver(context=context, parameter_overrides=[
            Parameter("source", value="opencv"), Parameter("trigger", value="on_demand"),
            Parameter("use_design_calibration", value=True), Parameter("max_pair_skew_s", value=0.005)])
        with pytest.raises(OSError, match=r"exposed 15\.0 ms apart \(max_pair_skew_s 5 ms\): pair refused"):
            driver.capture()
        assert driver.set_parameters([Parameter("max_pair_skew_s", value=0.02)])[0].successful
        first, second = driver.capture(), driver.capture()
        assert stamp_ns(second) > stamp_ns(first)
        driver.close()
        driver.destroy_node()
    finally:
        rclpy.shutdown(context=context)

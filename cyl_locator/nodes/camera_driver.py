"""camera_driver: publishes synchronised stereo images and camera infos from the simulator, files, OpenCV or a bag.

Topics (relative, meant for a namespace such as ``/stereo``): ``left/image_raw``, ``right/image_raw``
(sensor_msgs/Image), ``left/camera_info``, ``right/camera_info``; one stamp for all four of a capture;
with ``publish_compressed`` also ``<side>/image_raw/compressed`` (PNG); frames
``<frame_prefix>left_camera_optical_frame`` / ``...right...``, the right one in the left on ``/tf_static``
(``publish_tf``). In ``sim`` mode also
``~/ground_truth`` (geometry_msgs/PoseStamped, the true face pose, same stamp). Service ``~/capture``
(std_srvs/Trigger) captures and publishes one pair (any trigger mode); its answer, ``captured pair stamped
SEC.NANOSEC``, names the pair by its stamp, unique per capture, which the measuring nodes wait for.
"""

import threading
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from cyl_locator.capture.sources import SOURCES, open_source, source_parameters
from cyl_locator.nodes.callbacks import skip_if_running
from cyl_locator.nodes.image_encoding import array_to_compressed, array_to_image
from cyl_locator.nodes.messages import (
    camera_info,
    camera_info_message,
    capture_answer,
    face_pose,
    stamp_ns,
    stamp_time,
)
from cyl_locator.nodes.parameters import declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, load_rig_from
from cyl_locator.nodes.runner import run
from cyl_locator.nodes.tf_frames import publish_static, right_in_left, transform_stamped
from cyl_locator.parameter_spec import Param

TRIGGERS = ("free_run", "on_demand")
PACED_PERIOD_S = 0.001  # free run of a paced source: the next capture starts as soon as the last one ended
PLAY_GRACE_S = 0.5  # a recording plays this long after both image topics are subscribed (the subscribers' side of
#                    discovery may finish after the publisher's: a pair published before is lost to them)


def parameter_table() -> tuple[Param, ...]:
    """The driver's parameters (defaults as in config/camera_driver.yaml)."""
    return (
        Param("source", "opencv", "where pairs come from (sim: the simulated cell, config/sim/camera_driver.yaml)",
              choices=SOURCES, read_only=True),
        Param("trigger", "free_run", "free_run: capture at rate_hz; on_demand: only on ~/capture", choices=TRIGGERS),
        Param("rate_hz", 5.0, "capture rate in free_run (Hz)", low=0.1, high=60.0),
        Param("max_pair_skew_s", 0.02, "a pair whose two images were exposed further apart is refused (s; as the "
              "source measures it: the opencv source's frame times; hardware-triggered cameras: ~0; free-running "
              "ones: up to a frame period)", low=0.0, high=10.0),
        *CALIBRATION_PARAMS,
        Param("frame_prefix", "", "prefix of the optical frame ids (e.g. 'cell1_')", read_only=True),
        Param("publish_tf", True, "publish the rig on /tf_static: the right optical frame in the left one, from "
              "the calibration (false: another node publishes it)", read_only=True),
        Param("publish_compressed", False, "also publish <side>/image_raw/compressed (sensor_msgs/CompressedImage, "
              "PNG: lossless, 16 bits kept; image_transport's compressed transport, encoded only while subscribed)",
              read_only=True),
        *source_parameters(),
    )


class CameraDriver(Node):
    """Publishes one synchronised pair per capture (timer or service)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("camera_driver", **kwargs)
        self.p = declare(self, parameter_table(), self._on_change)
        log_parameters(self, self.p)
        self.rig = load_rig_from(self.p, self.get_logger().warning, simulated=self.p["source"] == "sim")
        prefix = self.p["frame_prefix"]
        self.frames = {side: f"{prefix}{side}_camera_optical_frame" for side in ("left", "right")}
        self._infos = {side: camera_info(self.rig, side, Header()) for side in ("left", "right")}  # rectification once
        self._source = open_source(self.p["source"], self.p, self.rig,
                                   lambda text: self.get_logger().warning(text, throttle_duration_sec=5.0))
        self._capture_lock = threading.Lock()
        self.captured = 0
        self._last_stamp_ns = -1  # every capture gets its own stamp, which names it (also under a paused sim clock)
        self._subscribed_since: float | None = None  # monotonic time both image topics were first seen subscribed
        self.pub = {side: self.create_publisher(Image, f"{side}/image_raw", 5) for side in ("left", "right")}
        self.info_pub = {side: self.create_publisher(CameraInfo, f"{side}/camera_info", 5)
                         for side in ("left", "right")}
        self.png_pub = {side: self.create_publisher(CompressedImage, f"{side}/image_raw/compressed", 5)
                        for side in ("left", "right")} if self.p["publish_compressed"] else {}
        self.truth_pub = self.create_publisher(PoseStamped, "~/ground_truth", 5) \
            if self._source.has_ground_truth else None
        self._tf_static = publish_static(self, [transform_stamped(
            right_in_left(self.rig), self.frames["left"], self.frames["right"], self.get_clock().now().to_msg())]) \
            if self.p["publish_tf"] else None
        # captures queue on _capture_lock; a free-run tick due while a capture runs is skipped (nodes/callbacks.py)
        self.create_service(Trigger, "~/capture", self._on_capture, callback_group=ReentrantCallbackGroup())
        self._timer_group = ReentrantCallbackGroup()
        self._on_tick = skip_if_running(self._on_timer)
        self._timer = None
        self._set_timer(self.p["trigger"], self.p["rate_hz"])
        self.get_logger().info(f"camera_driver ready: source={self.p['source']}, trigger={self.p['trigger']}, "
                               f"rig {self.rig.source}")

    def _on_change(self, changed: dict) -> str | None:
        new = {**self.p, **changed}
        reason = self._source.configure(new, set(changed))
        if reason:
            return reason
        if {"trigger", "rate_hz", "bag_rate", "bag_loop"} & set(changed):  # a played bag looped: free run again
            self._set_timer(new["trigger"], new["rate_hz"])
        return None

    def _set_timer(self, trigger: str, rate_hz: float) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if trigger == "free_run":  # a paced source (a bag at its recorded timing) waits in capture() itself
            period = PACED_PERIOD_S if self._source.paced else 1.0 / rate_hz
            self._timer = self.create_timer(period, self._on_tick, callback_group=self._timer_group)

    def _on_timer(self) -> None:
        if self._source.paced and not self.captured and not self._subscribers_ready():
            time.sleep(0.05)  # no pair of a recording is lost to discovery
            return
        try:
            stamp = self.capture()
        except OSError as err:  # DeviceError included
            self.get_logger().error(f"capture failed: {err}", throttle_duration_sec=5.0)
            return
        if stamp is None and self._source.paced and self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
            self.get_logger().info(f"played every pair of {self.p['bag_path']} ({self.captured}); free run stopped")

    def _subscribers_ready(self) -> bool:
        """Both image topics have been subscribed for PLAY_GRACE_S."""
        if not all(p.get_subscription_count() for p in self.pub.values()):
            self._subscribed_since = None
            return False
        self._subscribed_since = self._subscribed_since or time.monotonic()
        return time.monotonic() - self._subscribed_since >= PLAY_GRACE_S

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            stamp = self.capture()
        except OSError as err:  # DeviceError included
            response.success, response.message = False, f"capture failed: {err}"
            return response
        if stamp is None:
            response.success, response.message = False, "no more pairs: the source played every pair once"
        else:
            response.success, response.message = True, capture_answer(stamp_ns(stamp))
        return response

    def capture(self) -> Time | None:
        """Capture and publish one pair; returns its stamp, or None when the files source is exhausted."""
        with self._capture_lock:
            shot = self._source.capture(lambda: self.get_clock().now().to_msg())
            if shot is None:
                return None
            if shot.skew_s > self.p["max_pair_skew_s"]:
                raise OSError(f"left and right images exposed {1000 * shot.skew_s:.1f} ms apart (max_pair_skew_s "
                              f"{1000 * self.p['max_pair_skew_s']:g} ms): pair refused")
            if shot.recorded_ns is not None:
                shot.stamp = stamp_time(shot.recorded_ns)
            elif stamp_ns(shot.stamp) <= self._last_stamp_ns:
                shot.stamp = stamp_time(self._last_stamp_ns + 1)
            self._last_stamp_ns = stamp_ns(shot.stamp)
            for k, (side, image) in enumerate((("left", shot.left), ("right", shot.right))):
                header = Header(stamp=shot.stamp, frame_id=self.frames[side])
                info = self._infos[side] if shot.infos is None else camera_info_message(shot.infos[k])
                info.header = header
                self.info_pub[side].publish(info)
                self.pub[side].publish(array_to_image(image, header=header))
                if side in self.png_pub and self.png_pub[side].get_subscription_count():
                    self.png_pub[side].publish(array_to_compressed(image, "png", header=header))
            if shot.truth is not None:
                header = Header(stamp=shot.stamp, frame_id=self.frames["left"])
                self.truth_pub.publish(face_pose(shot.truth[0], shot.truth[1], header))
            self.captured += 1
            return shot.stamp

    def close(self) -> None:
        """Release the source's devices and links."""
        self._source.close()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``camera_driver``."""
    return run(CameraDriver, "camera_driver", __doc__, parameter_table(), args)

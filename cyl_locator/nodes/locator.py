"""locator: pairs the stereo images, measures the end face and publishes the pose.

Subscribes ``left/image_raw`` and ``right/image_raw`` (sensor-data QoS by default); publishes ``~/pose``
(geometry_msgs/PoseStamped in the left optical frame: origin at the face centre, z along the outward
normal, x = the camera x axis projected onto the face), ``~/result`` (std_msgs/String, the JSON of every
measurement, failures included) and the same typed as ``~/measurement`` (cyl_locator_interfaces/
FaceMeasurement), ``~/debug_image`` and ``~/debug_image/compressed`` (the overlay, scaled, JPEG; each
when subscribed), ``~/markers`` (RViz) and ``/diagnostics``.
Service ``~/measure`` (std_srvs/Trigger, the JSON in ``message``) measures on a pair captured after the
request; ``~/measure_face`` (cyl_locator_interfaces/Measure) does the same, typed.
The pipeline runs on a worker thread, so services and subscriptions stay responsive. Each accepted
measurement (score 0.5 or more) adds its two face lines to the light planes refined online; once they are
ready they serve where neither the calibration nor the pair itself gives a plane, their state is in ``/diagnostics``
(``light_planes_online_*``), and a changed calibration drops them.
"""

import json
import math
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from cyl_locator_interfaces.msg import FaceMeasurement
from cyl_locator_interfaces.srv import Measure
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from cyl_locator.calibration import StereoRig
from cyl_locator.locate.config import LASER_CHANNELS, LocatorConfig, load_part_models
from cyl_locator.locate.light_planes import OnlineLightPlanes
from cyl_locator.locate.overlay import draw
from cyl_locator.locate.pipeline import LocateResult, locate, warm_up
from cyl_locator.nodes.image_encoding import array_to_compressed, array_to_image
from cyl_locator.nodes.measuring_node import MeasuringNode, mode_parameter, stamped
from cyl_locator.nodes.messages import face_markers, face_pose, stamp_ns
from cyl_locator.nodes.pair_worker import pairing_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, CALIBRATION_SOURCE
from cyl_locator.nodes.runner import run
from cyl_locator.nodes.typed import face_measurement
from cyl_locator.parameter_spec import Param

HISTORY = 50  # measurements the diagnostics statistics run over
ONLINE_MIN_SCORE = 0.5  # a measurement scored this well adds its face lines to the online light planes


def parameter_table() -> tuple[Param, ...]:
    """The locator's parameters (defaults as in config/locator.yaml)."""
    return (
        *CALIBRATION_PARAMS,
        CALIBRATION_SOURCE,
        mode_parameter("continuous", "measure every pair and publish every good pose", "measure only for ~/measure"),
        Param("measure_timeout_s", 5.0, "~/measure gives up after this long without a fresh result (s)",
              low=0.1, high=120.0),
        *pairing_parameters(),
        Param("part", "", "part-table entry expected (empty: the entry nearest the measured radius, or none)"),
        Param("parts_file", "", "part table (empty: the package's config/parts.yaml)", read_only=True),
        Param("laser_channel", "gray", "what the stripes are measured on in colour images: gray their luminance; "
              "red, green or blue the laser's own channel (a coloured laser on a colour camera, other light "
              "in the others); mono images as they are", choices=LASER_CHANNELS),
        Param("min_score", 0.0, "results with a lower quality score are reported as failures", low=0.0, high=1.0),
        Param("publish_debug_image", True, "publish ~/debug_image and ~/debug_image/compressed (JPEG; each "
              "only while someone subscribes)"),
        Param("debug_image_scale", 0.5, "size of the debug image against the two full images side by side "
              "(1.0: full size, 7.4 MB a 1280x960 pair; 0.5: a quarter of that)", low=0.05, high=1.0),
        Param("debug_image_qos", "reliable", "QoS of the debug images: reliable, or sensor_data (best effort, "
              "for a viewer on a slow link)", choices=("reliable", "sensor_data"), read_only=True),
        Param("skew_gap_warn_m", 1.0e-4, "diagnostics warn when the running median of the stripe lines' skew "
              "gap exceeds this (m): the stereo extrinsics may have drifted", low=0.0, high=0.01),
        Param("diagnostics_period_s", 1.0, "period of /diagnostics (s)", low=0.1, high=60.0),
    )


@dataclass
class History:
    """The recent measurements /diagnostics reports on."""

    outcomes: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    latency_ms: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    skew_gap_m: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    done_s: deque = field(default_factory=lambda: deque(maxlen=HISTORY))


class Locator(MeasuringNode):
    """The locator node; ``close`` stops the worker thread."""

    WHAT = "cross-laser locator"

    def __init__(self, **kwargs: object) -> None:
        super().__init__("locator", parameter_table(), "measure_timeout_s", **kwargs)
        # before any service is offered: no measurement waits for the kernels to compile
        self.get_logger().info(f"locator kernels compiled or loaded in {warm_up():.1f} s")
        self.cfg = LocatorConfig(parts=load_part_models(self.p["parts_file"] or None))
        problem = self._part_problem(self.p["part"])
        if problem:
            raise ValueError(problem)
        self.history = History()
        self.online = OnlineLightPlanes()  # the light planes refined from accepted measurements
        self._online_lock = threading.Lock()
        self.pose_pub = self.create_publisher(PoseStamped, "~/pose", 10)
        self.result_pub = self.create_publisher(String, "~/result", 10)
        debug_qos = qos_profile_sensor_data if self.p["debug_image_qos"] == "sensor_data" else 2
        self.debug_pub = self.create_publisher(Image, "~/debug_image", debug_qos)
        self.debug_jpeg_pub = self.create_publisher(CompressedImage, "~/debug_image/compressed", debug_qos)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 2)
        self.measurement_pub = self.create_publisher(FaceMeasurement, "~/measurement", 10)
        self.serve(Measure, "~/measure_face", self._measure_reply)
        self.start("~/measure")
        self.get_logger().info(f"locator ready: mode={self.p['mode']}, "
                               f"rig {self.rig.source if self.rig else 'from left/camera_info, right/camera_info'}")

    def _part_problem(self, part: str) -> str | None:
        """Why ``part`` is refused (not in the part table), or None."""
        if part and part not in self.cfg.parts:
            return f"part {part!r} is not in the part table ({', '.join(self.cfg.parts)})"
        return None

    def check_change(self, changed: dict) -> str | None:
        """A run-time ``part`` is checked against the part table as at start-up."""
        return (self._part_problem(changed["part"]) if "part" in changed else None) or super().check_change(changed)

    def process(self, header: Header, images: list[np.ndarray] | None, error: str) -> dict:
        """Locate on one pair, publish the result (and the pose when good); the result JSON."""
        if images is None:
            result = LocateResult(ok=False, error=error)
        else:
            with self._online_lock:
                online = self.online.planes()
            cfg = replace(self.cfg, laser_channel=self.p["laser_channel"])
            result = locate(self.rig, images[0], images[1], cfg, part=self.p["part"] or None, light_planes=online)
        reply = result.to_json()
        problem = self._doubt(result) if result.ok else ""
        if problem:
            reply = {"ok": False, "error": problem, "quality": reply["quality"], "time_ms": reply["time_ms"]}
        reply.update(stamped(header))
        self._record(reply, result, (time.time_ns() - stamp_ns(header.stamp)) / 1e6)
        if reply["ok"]:
            self.pose_pub.publish(face_pose(result.position, result.normal, header))
            if self.marker_pub.get_subscription_count():  # for RViz: built only when someone looks
                self.marker_pub.publish(face_markers(result.position, result.normal, result.radius, header))
        self.result_pub.publish(String(data=json.dumps(reply)))
        self.measurement_pub.publish(face_measurement(reply, header))
        if reply["ok"] and result.quality["score"] >= ONLINE_MIN_SCORE:  # once this pair's answer is out
            with self._online_lock:
                self.online.add(result.debug["laser"].segments)
                self.online.planes()  # fitted now, ready for the next pair
        if images is not None and self.p["publish_debug_image"]:
            self._publish_debug_image(images, result, header)
        return reply

    def _publish_debug_image(self, images: list[np.ndarray], result: LocateResult, header: Header) -> None:
        """The overlay at ``debug_image_scale``, raw and as JPEG, to whichever has subscribers."""
        raw, jpeg = self.debug_pub.get_subscription_count(), self.debug_jpeg_pub.get_subscription_count()
        if not raw and not jpeg:
            return
        overlay = draw(self.rig, images[0], images[1], result)
        scale = self.p["debug_image_scale"]
        if scale < 1.0:
            overlay = cv2.resize(overlay, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if raw:
            self.debug_pub.publish(array_to_image(overlay, header=header))
        if jpeg:
            self.debug_jpeg_pub.publish(array_to_compressed(overlay, "jpeg", header=header))

    def use_rig(self, rig: StereoRig) -> None:
        """A changed calibration: the light planes refined under the old one are dropped."""
        super().use_rig(rig)
        with self._online_lock:
            self.online.reset()

    @staticmethod
    def _measure_reply(response: Measure.Response, reply: dict | None, reason: str) -> None:
        """~/measure_face: the measurement typed."""
        if reply is None:
            response.success, response.reason = False, reason
            return
        response.success, response.reason = bool(reply["ok"]), reply.get("error", "")
        response.measurement = face_measurement(reply, Header(stamp=Time(**reply["stamp"]),
                                                              frame_id=reply["frame_id"]))

    def _doubt(self, result: LocateResult) -> str:
        """Why a pipeline result is not trusted after all (non-finite numbers, low score), or ''."""
        values = [*result.position, *result.normal, result.radius]
        if not all(math.isfinite(v) for v in values):
            return "doubtful result: the pose has non-finite values"
        if result.quality.get("score", 1.0) < self.p["min_score"]:
            return f"doubtful result: quality score {result.quality['score']:.2f} below min_score {self.p['min_score']}"
        return ""

    def _record(self, reply: dict, result: LocateResult, latency_ms: float) -> None:
        self.record(reply)
        h = self.history
        h.outcomes.append(bool(reply["ok"]))
        h.latency_ms.append(latency_ms)
        h.done_s.append(time.monotonic())
        gap = result.quality.get("skew_gap_m")
        if gap is not None:
            h.skew_gap_m.append(float(gap))

    def status(self) -> tuple[int, str, dict]:
        """Rate, success ratio, latency, the skew gap's running median (calibration drift) and drops."""
        h = self.history
        now = time.monotonic()
        recent = [t for t in h.done_s if now - t < 10.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
        ratio = sum(h.outcomes) / len(h.outcomes) if h.outcomes else float("nan")
        gap = statistics.median(h.skew_gap_m) if h.skew_gap_m else float("nan")
        pairs = self.pairs
        values = {
            "images_left": pairs.received["left"], "images_right": pairs.received["right"],
            "pairs": pairs.pairer.paired,
            "processed": self.processed, "rate_hz": round(rate, 2), "success_ratio": round(ratio, 3),
            "latency_ms_median": round(statistics.median(h.latency_ms), 1) if h.latency_ms else float("nan"),
            "skew_gap_m_median": gap, "dropped_stale": pairs.pairer.dropped["stale"],
            "dropped_unpaired": pairs.pairer.dropped["unpaired"], "dropped_busy": pairs.busy_drops,
            "undecodable": self.undecodable, "internal_errors": self.internal_errors, "last_error": self.last_error,
        }
        with self._online_lock:
            online = self.online.state()
        values.update({"light_planes_online_lines": online["lines"], "light_planes_online_ready": online["ready"],
                       "light_planes_online_residual_m": online["residual_m"],
                       "light_planes_online_rejected": online["rejected"]})
        if self.internal_errors:
            return (DiagnosticStatus.WARN, f"{self.internal_errors} pairs failed on an internal error (see the log): "
                    f"{self.last_error}", values)
        if gap > self.p["skew_gap_warn_m"]:
            return (DiagnosticStatus.WARN, f"stripe lines {1000 * gap:.3f} mm apart (median): check the stereo "
                    "calibration", values)
        if self.p["mode"] == "continuous" and (not pairs.last_image_s or now - pairs.last_image_s > 5.0):
            return DiagnosticStatus.WARN, "no images for 5 s", values
        if h.outcomes and ratio < 0.5:
            return DiagnosticStatus.WARN, f"most measurements fail: {self.last_error}", values
        return DiagnosticStatus.OK, "ok", values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``locator``."""
    return run(Locator, "locator", __doc__, parameter_table(), args)

"""locator: pairs the stereo images, measures the end face and publishes the pose.

Subscribes ``left/image_raw`` and ``right/image_raw`` (sensor-data QoS by default); publishes ``~/pose``
(geometry_msgs/PoseStamped in the left optical frame: origin at the face centre, z along the outward
normal, x = the camera x axis projected onto the face), ``~/result`` (std_msgs/String, the JSON of every
measurement, failures included), ``~/debug_image`` (overlay, when subscribed), ``~/markers`` (RViz) and
``/diagnostics``. Service ``~/measure`` (std_srvs/Trigger) measures on a pair captured after the request.
The pipeline runs on a worker thread, so services and subscriptions stay responsive.
"""

import json
import math
import statistics
import time
from collections import deque
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cyl_locator.capture.stereo_sync import Frame
from cyl_locator.locate.config import LocatorConfig, load_part_models
from cyl_locator.locate.overlay import draw
from cyl_locator.locate.pipeline import LocateResult, locate
from cyl_locator.nodes.image_encoding import EncodingError, array_to_image, to_bgr_or_mono
from cyl_locator.nodes.messages import face_markers, face_pose
from cyl_locator.nodes.pair_worker import PairWorker, pairing_parameters
from cyl_locator.nodes.parameters import declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, load_rig_from
from cyl_locator.nodes.runner import run
from cyl_locator.parameter_spec import Param

MODES = ("continuous", "on_demand")
HISTORY = 50  # measurements the diagnostics statistics run over


def parameter_table() -> tuple[Param, ...]:
    """The locator's parameters (defaults as in config/locator.yaml)."""
    return (
        *CALIBRATION_PARAMS,
        Param("mode", "continuous", "continuous: measure every pair and publish every good pose; on_demand: "
              "measure only for ~/measure", choices=MODES),
        Param("measure_timeout_s", 5.0, "~/measure gives up after this long without a fresh result (s)",
              low=0.1, high=120.0),
        *pairing_parameters(),
        Param("part", "", "part-table entry expected (empty: the entry nearest the measured radius, or none)"),
        Param("parts_file", "", "part table (empty: the package's config/parts.yaml)", read_only=True),
        Param("min_score", 0.0, "results with a lower quality score are reported as failures", low=0.0, high=1.0),
        Param("publish_debug_image", True, "publish ~/debug_image (only drawn while someone subscribes)"),
        Param("skew_gap_warn_m", 1.0e-4, "diagnostics warn when the running median of the stripe lines' skew "
              "gap exceeds this (m): the stereo extrinsics may have drifted", low=0.0, high=0.01),
        Param("diagnostics_period_s", 1.0, "period of /diagnostics (s)", low=0.1, high=60.0),
    )


@dataclass
class Stats:
    """Counters and recent history for /diagnostics."""

    processed: int = 0
    undecodable: int = 0
    last_error: str = ""
    outcomes: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    latency_ms: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    skew_gap_m: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    done_s: deque = field(default_factory=lambda: deque(maxlen=HISTORY))


class Locator(Node):
    """The locator node; ``close`` stops the worker thread."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("locator", **kwargs)
        self.p = declare(self, parameter_table())
        log_parameters(self, self.p)
        self.rig = load_rig_from(self.p)
        parts = load_part_models(self.p["parts_file"] or None)
        self.cfg = LocatorConfig(parts=parts)
        if self.p["part"] and self.p["part"] not in parts:
            raise ValueError(f"part {self.p['part']!r} is not in the part table ({', '.join(parts)})")
        self.stats = Stats()
        self.pose_pub = self.create_publisher(PoseStamped, "~/pose", 10)
        self.result_pub = self.create_publisher(String, "~/result", 10)
        self.debug_pub = self.create_publisher(Image, "~/debug_image", 2)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 2)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/measure", self._on_measure, callback_group=ReentrantCallbackGroup())
        self.create_timer(self.p["diagnostics_period_s"], self._publish_diagnostics,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.pairs = PairWorker(self, self.p, self._process, lambda: self.p["mode"] == "continuous", "locator")
        self.get_logger().info(f"locator ready: mode={self.p['mode']}, rig {self.rig.source}")

    # ---- measurement -------------------------------------------------------------------------------------
    def _process(self, left: Frame, right: Frame) -> dict:
        header = Header(stamp=left.data.header.stamp, frame_id=left.data.header.frame_id)
        try:
            images = [to_bgr_or_mono(f.data) for f in (left, right)]
        except EncodingError as err:
            self.stats.undecodable += 1
            result = LocateResult(ok=False, error=f"image not decodable: {err}")
            images = None
        else:
            result = locate(self.rig, images[0], images[1], self.cfg, part=self.p["part"] or None)
        reply = result.to_json()
        if result.ok:
            problem = self._doubt(result)
            if problem:
                reply = {"ok": False, "error": problem, "quality": reply["quality"], "time_ms": reply["time_ms"]}
        reply["frame_id"] = header.frame_id
        reply["stamp"] = {"sec": header.stamp.sec, "nanosec": header.stamp.nanosec}
        latency_ms = (time.time_ns() - left.stamp_ns) / 1e6
        self._record(reply, result, latency_ms)
        if reply["ok"]:
            self.pose_pub.publish(face_pose(result.position, result.normal, header))
            self.marker_pub.publish(face_markers(result.position, result.normal, result.radius, header))
        self.result_pub.publish(String(data=json.dumps(reply)))
        if images is not None and self.p["publish_debug_image"] and self.debug_pub.get_subscription_count():
            self.debug_pub.publish(array_to_image(draw(self.rig, images[0], images[1], result), header=header))
        return reply

    def _doubt(self, result: LocateResult) -> str:
        """Why a pipeline result is not trusted after all (non-finite numbers, low score), or ''."""
        values = [*result.position, *result.normal, result.radius]
        if not all(math.isfinite(v) for v in values):
            return "doubtful result: the pose has non-finite values"
        if result.quality.get("score", 1.0) < self.p["min_score"]:
            return f"doubtful result: quality score {result.quality['score']:.2f} below min_score {self.p['min_score']}"
        return ""

    def _record(self, reply: dict, result: LocateResult, latency_ms: float) -> None:
        s = self.stats
        s.processed += 1
        s.outcomes.append(bool(reply["ok"]))
        s.latency_ms.append(latency_ms)
        s.done_s.append(time.monotonic())
        if not reply["ok"]:
            s.last_error = reply["error"]
        gap = result.quality.get("skew_gap_m")
        if gap is not None:
            s.skew_gap_m.append(float(gap))

    def _on_measure(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        reply, reason = self.pairs.wait_for_result(self.p["measure_timeout_s"], self.p["mode"] == "on_demand")
        if reason:
            response.success = False
            response.message = json.dumps({"ok": False, "error": reason})
        else:
            response.success = bool(reply["ok"])
            response.message = json.dumps(reply)
        return response

    # ---- diagnostics -------------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        s = self.stats
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: cross-laser locator",
                                  hardware_id=self.rig.source)
        now = time.monotonic()
        recent = [t for t in s.done_s if now - t < 10.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
        ratio = sum(s.outcomes) / len(s.outcomes) if s.outcomes else float("nan")
        gap = statistics.median(s.skew_gap_m) if s.skew_gap_m else float("nan")
        pairs = self.pairs
        values = {
            "images_left": pairs.received["left"], "images_right": pairs.received["right"],
            "pairs": pairs.pairer.paired,
            "processed": s.processed, "rate_hz": round(rate, 2), "success_ratio": round(ratio, 3),
            "latency_ms_median": round(statistics.median(s.latency_ms), 1) if s.latency_ms else float("nan"),
            "skew_gap_m_median": gap, "dropped_stale": pairs.pairer.dropped["stale"],
            "dropped_unpaired": pairs.pairer.dropped["unpaired"], "dropped_busy": pairs.busy_drops,
            "undecodable": s.undecodable, "last_error": s.last_error,
        }
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        if gap > self.p["skew_gap_warn_m"]:
            status.level = DiagnosticStatus.WARN
            status.message = (f"stripe lines {1000 * gap:.3f} mm apart (median): check the stereo calibration")
        elif self.p["mode"] == "continuous" and (not pairs.last_image_s or now - pairs.last_image_s > 5.0):
            status.level = DiagnosticStatus.WARN
            status.message = "no images for 5 s"
        elif s.outcomes and ratio < 0.5:
            status.level = DiagnosticStatus.WARN
            status.message = f"most measurements fail: {s.last_error}"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "ok"
        self.diag_pub.publish(DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()),
                                              status=[status]))

    def close(self) -> None:
        """Stop the worker thread."""
        self.pairs.close()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``locator``."""
    return run(Locator, "locator", __doc__, parameter_table(), args)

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
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cyl_locator.capture.stereo_sync import Frame, StereoPairer
from cyl_locator.locate.config import LocatorConfig, load_part_models
from cyl_locator.locate.overlay import draw
from cyl_locator.locate.pipeline import LocateResult, locate
from cyl_locator.nodes.image_encoding import EncodingError, array_to_image, to_bgr_or_mono
from cyl_locator.nodes.messages import face_markers, face_pose, stamp_ns
from cyl_locator.nodes.parameters import Param, declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, load_rig_from
from cyl_locator.nodes.runner import run

MODES = ("continuous", "on_demand")
QOS_CHOICES = ("sensor_data", "reliable")
HISTORY = 50  # measurements the diagnostics statistics run over
PENDING_PAIRS = 2  # pairs waiting for the worker; older ones are dropped (and counted) when it lags
CAPTURE_RETRY_S = 2.0  # on demand: capture again when the requested pair was not measured within this time


def parameter_table() -> tuple[Param, ...]:
    """The locator's parameters (defaults as in config/locator.yaml)."""
    return (
        *CALIBRATION_PARAMS,
        Param("mode", "continuous", "continuous: measure every pair and publish every good pose; on_demand: "
              "measure only for ~/measure", choices=MODES),
        Param("measure_timeout_s", 5.0, "~/measure gives up after this long without a fresh result (s)",
              low=0.1, high=120.0),
        Param("capture_service", "camera_driver/capture", "in on_demand mode ~/measure calls this Trigger "
              "service for a fresh pair (relative to the namespace; empty: do not call)"),
        Param("approximate_sync", False, "pair images whose stamps differ by up to the tolerance (else: identical)",
              read_only=True),
        Param("approximate_sync_tolerance_seconds", 0.01, "largest stamp difference of an approximate pair (s)",
              low=0.0, high=1.0, read_only=True),
        Param("queue_size", 5, "images per side waiting for a partner", low=1, high=100, read_only=True),
        Param("max_frame_age_s", 2.0, "images older than this on arrival are stale and dropped (s; clocks of "
              "driver and locator must agree)", low=0.01, high=3600.0),
        Param("image_qos", "sensor_data", "QoS of the image subscriptions", choices=QOS_CHOICES, read_only=True),
        Param("part", "", "part-table entry to assume (empty: recognised by its radius)"),
        Param("parts_file", "", "part table (empty: the package's config/parts.yaml)", read_only=True),
        Param("min_score", 0.0, "results with a lower quality score are reported as failures", low=0.0, high=1.0),
        Param("publish_debug_image", True, "publish ~/debug_image (only drawn while someone subscribes)"),
        Param("skew_gap_warn_m", 1.0e-4, "diagnostics warn when the running median of the stripe lines' skew "
              "gap exceeds this (m): the stereo extrinsics may have drifted", low=0.0, high=0.01),
        Param("diagnostics_period_s", 1.0, "period of /diagnostics (s)", low=0.1, high=60.0),
    )


@dataclass
class Waiter:
    """A ~/measure call waiting for a result on a pair stamped at or after ``after_ns``."""

    after_ns: int
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None


@dataclass
class Stats:
    """Counters and recent history for /diagnostics."""

    received: dict = field(default_factory=lambda: {"left": 0, "right": 0})
    processed: int = 0
    busy_drops: int = 0
    undecodable: int = 0
    last_error: str = ""
    last_image_s: float = 0.0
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
        tolerance = self.p["approximate_sync_tolerance_seconds"] if self.p["approximate_sync"] else 0.0
        self.pairer = StereoPairer(tolerance_ns=round(tolerance * 1e9), queue_size=self.p["queue_size"],
                                   max_age_ns=round(self.p["max_frame_age_s"] * 1e9))
        self.stats = Stats()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: deque[tuple[Frame, Frame]] = deque()
        self._waiters: list[Waiter] = []
        self._running = True

        qos = qos_profile_sensor_data if self.p["image_qos"] == "sensor_data" else QoSProfile(depth=5)
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
        images = MutuallyExclusiveCallbackGroup()
        for side in ("left", "right"):
            self.create_subscription(Image, f"{side}/image_raw", lambda msg, s=side: self._on_image(s, msg), qos,
                                     callback_group=images, event_callbacks=events)
        self.pose_pub = self.create_publisher(PoseStamped, "~/pose", 10)
        self.result_pub = self.create_publisher(String, "~/result", 10)
        self.debug_pub = self.create_publisher(Image, "~/debug_image", 2)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 2)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/measure", self._on_measure, callback_group=ReentrantCallbackGroup())
        self._client_group = MutuallyExclusiveCallbackGroup()
        self.capture_client = (self.create_client(Trigger, self.p["capture_service"],
                                                  callback_group=self._client_group)
                               if self.p["capture_service"] else None)
        self.create_timer(self.p["diagnostics_period_s"], self._publish_diagnostics,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self._worker = threading.Thread(target=self._work, name="locator-worker", daemon=True)
        self._worker.start()
        self.get_logger().info(f"locator ready: mode={self.p['mode']}, rig {self.rig.source}")

    # ---- input -------------------------------------------------------------------------------------------
    def _on_incompatible_qos(self, event: object) -> None:
        self.get_logger().warning(f"image subscription has QoS incompatible with the publisher ({event}); "
                                  "set image_qos to match the camera driver")

    def _on_image(self, side: str, msg: Image) -> None:
        now = time.time_ns()
        self.stats.received[side] += 1
        self.stats.last_image_s = time.monotonic()
        pair = self.pairer.add(side, Frame(stamp_ns(msg.header.stamp), now, msg))
        if pair is None:
            return
        with self._lock:
            wanted = self.p["mode"] == "continuous" or any(w.after_ns <= pair[0].stamp_ns for w in self._waiters)
            if not wanted:
                return
            if len(self._pending) == PENDING_PAIRS:
                self._pending.popleft()
                self.stats.busy_drops += 1
            self._pending.append(pair)
            self._wake.notify()

    # ---- measurement -------------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._lock:
                while self._running and not self._pending:
                    self._wake.wait(timeout=0.5)
                if not self._running:
                    return
                pair = self._pending.popleft()
            self._process(*pair)

    def _process(self, left: Frame, right: Frame) -> None:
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
        with self._lock:
            for waiter in [w for w in self._waiters if w.after_ns <= left.stamp_ns]:
                waiter.reply = reply
                waiter.done.set()
                self._waiters.remove(waiter)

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
        waiter = Waiter(after_ns=time.time_ns())
        with self._lock:
            self._waiters.append(waiter)
        deadline = time.monotonic() + self.p["measure_timeout_s"]
        reason = ""
        if self.p["mode"] == "on_demand" and self.capture_client is not None:
            # a pair may be lost on the way (best-effort images): ask again until one is measured
            while not reason and not waiter.done.is_set() and time.monotonic() < deadline:
                reason = self._request_capture(deadline)
                if not reason:
                    waiter.done.wait(timeout=max(0.0, min(CAPTURE_RETRY_S, deadline - time.monotonic())))
        if not reason and not waiter.done.wait(timeout=max(0.0, deadline - time.monotonic())):
            reason = self._no_result_reason()
        with self._lock:
            if waiter in self._waiters:
                self._waiters.remove(waiter)
        if reason:
            response.success = False
            response.message = json.dumps({"ok": False, "error": reason})
        else:
            response.success = bool(waiter.reply["ok"])
            response.message = json.dumps(waiter.reply)
        return response

    def _request_capture(self, deadline: float) -> str:
        """Ask the driver for a fresh pair; '' when it captured one, else why not."""
        if not self.capture_client.wait_for_service(timeout_sec=max(0.0, min(2.0, deadline - time.monotonic()))):
            return f"camera driver's capture service {self.capture_client.srv_name} is not available"
        done = threading.Event()
        future = self.capture_client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout=max(0.0, deadline - time.monotonic())):
            return f"camera driver did not answer {self.capture_client.srv_name} in time"
        answer = future.result()
        return "" if answer.success else f"camera driver could not capture: {answer.message}"

    def _no_result_reason(self) -> str:
        timeout = self.p["measure_timeout_s"]
        waiting = self.pairer.waiting()
        if not any(self.stats.received.values()):
            return f"no images received within {timeout} s (is the camera driver running in this namespace?)"
        if self.pairer.dropped["stale"] and not self.pairer.paired:
            return f"only stale images received (older than max_frame_age_s={self.p['max_frame_age_s']} s)"
        if any(waiting.values()) and self.pairer.last_mismatch_ns is not None:
            return (f"no synchronised pair within {timeout} s: left and right stamps differ by "
                    f"{self.pairer.last_mismatch_ns / 1e6:.1f} ms ({dict(self.pairer.dropped)} dropped)")
        return f"no fresh stereo pair measured within {timeout} s"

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
        values = {
            "images_left": s.received["left"], "images_right": s.received["right"], "pairs": self.pairer.paired,
            "processed": s.processed, "rate_hz": round(rate, 2), "success_ratio": round(ratio, 3),
            "latency_ms_median": round(statistics.median(s.latency_ms), 1) if s.latency_ms else float("nan"),
            "skew_gap_m_median": gap, "dropped_stale": self.pairer.dropped["stale"],
            "dropped_unpaired": self.pairer.dropped["unpaired"], "dropped_busy": s.busy_drops,
            "undecodable": s.undecodable, "last_error": s.last_error,
        }
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        if gap > self.p["skew_gap_warn_m"]:
            status.level = DiagnosticStatus.WARN
            status.message = (f"stripe lines {1000 * gap:.3f} mm apart (median): check the stereo calibration")
        elif self.p["mode"] == "continuous" and (not s.last_image_s or now - s.last_image_s > 5.0):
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
        with self._lock:
            self._running = False
            self._wake.notify_all()
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``locator``."""
    return run(Locator, "locator", __doc__, parameter_table(), args)

"""recognizer: the coarse mode — which part is in view and roughly where, from the stereo pair (laser off).

Subscribes ``left/image_raw`` and ``right/image_raw`` (like the locator; paired the same way) and, with
``use_point_cloud``, ``points`` (sensor_msgs/PointCloud2 in the left optical frame, e.g. from an RGB-D
camera: then the 3-D branch runs on it). Publishes ``~/pose`` (geometry_msgs/PoseStamped of the nearest
recognised part: origin at its face centre, z along the outward face normal), ``~/detections``
(std_msgs/String, JSON of every recognition: every part with class, fused pose and each branch's result),
``~/markers`` (RViz) and ``/diagnostics``. Service ``~/recognize`` (std_srvs/Trigger) recognises on a pair
(or cloud) captured after the request; success when at least one part was recognised.
"""

import json
import time
from typing import ClassVar

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, PoseStamped, Vector3
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from cyl_locator.calibration import StereoRig
from cyl_locator.locate.failure import LocateFailure
from cyl_locator.locate.pipeline import gray8
from cyl_locator.nodes.measuring_node import MeasuringNode, mode_parameter, stamped
from cyl_locator.nodes.messages import cloud_points, face_pose, stamp_ns
from cyl_locator.nodes.pair_worker import Waiters, pairing_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, CALIBRATION_SOURCE
from cyl_locator.nodes.runner import run
from cyl_locator.parameter_spec import Param
from cyl_locator.parts import load_parts
from cyl_locator.recognition.part_views import DepthCamera, part_recognizer, part_templates
from cyl_locator.recognition.pipeline import Estimate, Recognition, from_match
from cyl_locator.recognition.recognize import Settings, recognize
from cyl_locator.recognition.templates import TemplateDatabase


def parameter_table() -> tuple[Param, ...]:
    """The recognizer's parameters (defaults as in config/recognizer.yaml)."""
    return (
        *CALIBRATION_PARAMS,
        CALIBRATION_SOURCE,
        mode_parameter("on_demand", "every pair (about 0.3 s each)", "recognise only for ~/recognize"),
        Param("recognize_timeout_s", 20.0, "~/recognize gives up after this long without a fresh result (s)",
              low=0.5, high=300.0),
        *pairing_parameters(),
        Param("parts_file", "", "part table the templates are built from (empty: the package's "
              "config/parts.yaml)", read_only=True),
        Param("templates_file", "", "template database (.npz from `cyl-cloud templates`; empty: built from the "
              "part table at start-up, ~10 s)", read_only=True),
        Param("use_point_cloud", False, "run the 3-D branch on the 'points' PointCloud2 instead of the stereo "
              "pair (no 2-D branch, no fusion)", read_only=True),
        Param("min_fitness", 0.85, "smallest ICP fitness of a recognised part (share of its points explained)",
              low=0.0, high=1.0, read_only=True),
        Param("depth_min", 0.3, "nearest depth of the dense stereo search (m)", low=0.05, high=10.0,
              read_only=True),
        Param("depth_max", 1.1, "farthest depth of the dense stereo search (m)", low=0.1, high=20.0,
              read_only=True),
        Param("diagnostics_period_s", 1.0, "period of /diagnostics (s)", low=0.1, high=60.0),
    )


def _vector(e: Estimate) -> dict:
    return {"position": [float(v) for v in e.centre], "normal": [float(v) for v in e.normal]}


class Recognizer(MeasuringNode):
    """The recognizer node; ``close`` stops the worker thread."""

    WHAT = "coarse recognizer"
    EMPTY: ClassVar[dict] = {"objects": []}

    def __init__(self, **kwargs: object) -> None:
        super().__init__("recognizer", parameter_table(), "recognize_timeout_s", **kwargs)
        if self.p["depth_min"] >= self.p["depth_max"]:
            raise ValueError("depth_min must be smaller than depth_max")
        self.parts = load_parts(self.p["parts_file"] or None)
        self.database = (TemplateDatabase.load(self.p["templates_file"]) if self.p["templates_file"]
                         else part_templates(self.parts, DepthCamera()))
        self.settings = Settings(min_fitness=self.p["min_fitness"])
        self.core = None  # the stereo recogniser of the current rig
        if self.rig is not None:
            self.use_rig(self.rig)
        self.last_time_ms = 0.0
        self.pose_pub = self.create_publisher(PoseStamped, "~/pose", 10)
        self.detections_pub = self.create_publisher(String, "~/detections", 10)
        self.marker_pub = self.create_publisher(MarkerArray, "~/markers", 2)
        self._cloud_waiters = Waiters()
        if self.p["use_point_cloud"]:
            self.create_subscription(PointCloud2, "points", self._on_cloud, 2,
                                     callback_group=MutuallyExclusiveCallbackGroup())
        self.start("~/recognize", pairs=not self.p["use_point_cloud"])
        self.get_logger().info(f"recognizer ready: {len(self.database.templates)} templates of "
                               f"{', '.join(self.database.names)}, mode={self.p['mode']}")

    def use_rig(self, rig: StereoRig) -> None:
        """The stereo recogniser for this rig (the templates are kept)."""
        super().use_rig(rig)
        self.core = part_recognizer(rig, self.parts, self.database, self.settings,
                                    (self.p["depth_min"], self.p["depth_max"]))

    def process(self, header: Header, images: list[np.ndarray] | None, error: str) -> dict:
        """Recognise on one pair (both branches, fused) and publish; the detections JSON."""
        if images is None:
            return self._publish(header, None, error)
        try:
            result = self.core.recognize(gray8(images[0], "left"), gray8(images[1], "right"))
        except (LocateFailure, ValueError, np.linalg.LinAlgError) as err:
            return self._publish(header, None, f"recognition failed: {err}")
        return self._publish(header, result, "")

    def wait_for_reply(self, timeout_s: float) -> tuple[dict | None, str]:
        """The result of a fresh pair, or with ``use_point_cloud`` of a cloud that arrived after this call."""
        if self.pairs is not None:
            return super().wait_for_reply(timeout_s)
        waiter = self._cloud_waiters.add()
        if waiter.done.wait(timeout_s):
            return waiter.reply, ""
        self._cloud_waiters.remove(waiter)
        return None, f"no point cloud on {self.resolve_topic_name('points')} within {timeout_s} s"

    def _on_cloud(self, msg: PointCloud2) -> None:
        stamp, arrived = stamp_ns(msg.header.stamp), time.monotonic_ns()
        if self.p["mode"] != "continuous" and not self._cloud_waiters.wanted(stamp, arrived):
            return
        header = Header(stamp=msg.header.stamp, frame_id=msg.header.frame_id)
        start = time.perf_counter()
        try:
            points = cloud_points(msg)
            seg, matches = recognize(points, self.database, self.settings)
        except ValueError as err:
            reply = self._publish(header, None, f"point cloud not usable: {err}")
        else:
            objects = [from_match(m) for m in matches]
            reply = self._publish(header, Recognition(objects, len(seg.clusters), len(points),
                                                      {"3d": 1000 * (time.perf_counter() - start)}), "")
        self._cloud_waiters.deliver(stamp, arrived, reply)

    def _publish(self, header: Header, result: Recognition | None, error: str) -> dict:
        """Publish one recognition (or its failure) and return its JSON."""
        reply = {"ok": False, "error": error, **stamped(header), "objects": []}
        if result is not None:
            objects = sorted(result.objects, key=lambda o: float(np.linalg.norm(o.fused.centre)))
            reply.update(ok=bool(objects), error="" if objects else "no part recognised "
                         f"({result.clusters} objects in view, none like a template)",
                         clusters=result.clusters, time_ms={k: round(v, 1) for k, v in result.timings_ms.items()})
            for o in objects:
                entry = {"part": o.name, **_vector(o.fused), "branches": {"3d": _vector(o.branch_3d)},
                         "fitness": o.fitness, "rmse": o.rmse, "signature_distance": o.signature_distance,
                         "coverage": o.coverage, "silhouette_rms": o.silhouette_rms, "face_rms": o.face_rms}
                if o.branch_2d is not None:
                    entry["branches"]["2d"] = {**_vector(o.branch_2d), "part": o.name_2d}
                reply["objects"].append(entry)
            if objects:
                self.pose_pub.publish(face_pose(objects[0].fused.centre, objects[0].fused.normal, header))
                self.marker_pub.publish(self._markers(objects, header))
            self.last_time_ms = sum(result.timings_ms.values())
        self.record(reply)
        self.detections_pub.publish(String(data=json.dumps(reply)))
        return reply

    def _markers(self, objects: list, header: Header) -> MarkerArray:
        """Each part as a cylinder of its size (its body behind the face) with its name above it."""
        markers = []
        for k, o in enumerate(objects):
            part = self.parts[o.name]
            body = Marker(header=header, ns="parts", id=2 * k, type=Marker.CYLINDER, action=Marker.ADD)
            body.pose = face_pose(o.fused.centre - o.fused.normal * part.length / 2, o.fused.normal, header).pose
            body.scale = Vector3(x=2 * part.radius, y=2 * part.radius, z=part.length)
            body.color = ColorRGBA(r=0.9, g=0.6, b=0.1, a=0.5)
            label = Marker(header=header, ns="labels", id=2 * k + 1, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
            tip = o.fused.centre + o.fused.normal * 0.03
            label.pose.position = Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))
            label.scale.z = 0.02
            label.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
            label.text = o.name
            markers += [body, label]
        return MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL), *markers])

    def status(self) -> tuple[int, str, dict]:
        """Counts, the last recognition's time and error; a warning while every recognition failed."""
        values = {"processed": self.processed, "failures": self.failures, "last_time_ms": round(self.last_time_ms),
                  "templates": len(self.database.templates), "undecodable": self.undecodable,
                  "last_error": self.last_error}
        if self.processed and self.failures == self.processed:
            return DiagnosticStatus.WARN, f"no recognition succeeded: {self.last_error}", values
        return DiagnosticStatus.OK, "ok", values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recognizer``."""
    return run(Recognizer, "recognizer", __doc__, parameter_table(), args)

"""What the locator and the recognizer share: a node that measures on stereo pairs, on request or continuously.

The base declares the node's parameters and loads the rig (or, with ``calibration_source: topics``,
builds it from the camera_info topics and hands a changed one to ``use_rig``); once the subclass is set up
(:meth:`MeasuringNode.start`) it offers the Trigger service, starts /diagnostics (the subclass's
``status``) and pairs the images, running ``process`` on each pair on a worker thread with the images
decoded. The service answers with the result of a pair captured after the request (the JSON in
``message``, ``success`` = the result's ``ok``); :meth:`MeasuringNode.serve` offers other service types
on the same results. :func:`publish_status` is the diagnostics skeleton every node uses.
"""

import json
import traceback
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from cyl_locator.calibration import CalibrationError, StereoRig
from cyl_locator.capture.image_messages import EncodingError, is_lossy, to_bgr_or_mono
from cyl_locator.capture.stereo_sync import Frame
from cyl_locator.nodes.callbacks import skip_if_running
from cyl_locator.nodes.camera_info_topics import CameraInfoRig
from cyl_locator.nodes.messages import stamp_ns, stamp_text
from cyl_locator.nodes.pair_worker import PairWorker, image_qos
from cyl_locator.nodes.parameters import declare, log_parameters
from cyl_locator.nodes.rig_parameters import load_rig_from
from cyl_locator.parameter_spec import Param

MODES = ("continuous", "on_demand")


def mode_parameter(default: str, continuous: str, on_demand: str) -> Param:
    """The ``mode`` parameter: what each mode does in this node, the default first."""
    does = {"continuous": continuous, "on_demand": on_demand}
    order = sorted(MODES, key=lambda m: m != default)
    return Param("mode", default, "; ".join(f"{m}: {does[m]}" for m in order), choices=tuple(order))


def stamped(header: Header) -> dict:
    """The frame and stamp of a result, as its JSON carries them."""
    return {"frame_id": header.frame_id, "stamp": {"sec": header.stamp.sec, "nanosec": header.stamp.nanosec}}


def publish_status(node: Node, publisher: Publisher, what: str, hardware_id: str, level: int, message: str,
                   values: dict[str, Any]) -> None:
    """One DiagnosticStatus named ``<node's full name>: <what>``, stamped now."""
    status = DiagnosticStatus(name=f"{node.get_fully_qualified_name()}: {what}", hardware_id=hardware_id,
                              level=level, message=message,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    publisher.publish(DiagnosticArray(header=Header(stamp=node.get_clock().now().to_msg()), status=[status]))


class MeasuringNode(Node):
    """Subclasses set WHAT (the diagnostics name), ``process``, ``status`` and, for failures, EMPTY."""

    WHAT = ""
    EMPTY: ClassVar[dict[str, Any]] = {}  # keys of a reply that found nothing (e.g. an empty object list)

    def __init__(self, name: str, table: tuple[Param, ...], timeout_parameter: str, **kwargs: object) -> None:
        super().__init__(name, **kwargs)
        self._diagnostics_timer = None
        self.p = declare(self, table, self.check_change)
        log_parameters(self, self.p)
        from_topics = self.p["calibration_source"] == "topics"
        self.rig: StereoRig | None = None if from_topics else load_rig_from(
            self.p, self.get_logger().warning)
        self.camera_infos = CameraInfoRig(self, image_qos(self.p)) if from_topics else None
        self.processed, self.failures, self.undecodable, self.lossy, self.last_error = 0, 0, 0, 0, ""
        self.internal_errors = 0  # pairs whose processing raised (a defect): each failed, the worker went on
        self.pairs: PairWorker | None = None
        self._timeout_parameter = timeout_parameter
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def start(self, service: str, pairs: bool = True) -> None:
        """Offer the Trigger ``service``, start /diagnostics and, with ``pairs``, the image pairing.

        Called once the node can answer, so that a discovered service is a ready one.
        """
        self.serve(Trigger, service, self._trigger_reply)
        self._diagnostics_timer = self.create_timer(self.p["diagnostics_period_s"],
                                                    skip_if_running(self._publish_diagnostics),
                                                    callback_group=ReentrantCallbackGroup())
        if pairs:
            self.pairs = PairWorker(self, self.p, self._on_pair, lambda: self.p["mode"] == "continuous",
                                    self.get_name())

    def check_change(self, changed: dict[str, Any]) -> str | None:
        """Refuse a run-time change start-up would refuse (the reason), else apply what is not read per use.

        Subclasses check their own parameters first, then call this.
        """
        if "diagnostics_period_s" in changed and self._diagnostics_timer is not None:
            self._diagnostics_timer.timer_period_ns = round(changed["diagnostics_period_s"] * 1e9)
        return None

    def serve(self, srv_type: type, name: str, fill: Callable[[Any, dict | None, str], None]) -> None:
        """A service answering with the result of data captured after the request.

        ``fill(response, reply, reason)`` writes the reply (or, when None, why there is none) into the response.
        """
        def on_request(request: Any, response: Any) -> Any:
            reply, reason = self.wait_for_reply(self.p[self._timeout_parameter])
            fill(response, reply, reason)
            return response
        self.create_service(srv_type, name, on_request, callback_group=ReentrantCallbackGroup())

    def process(self, header: Header, images: list[np.ndarray] | None, error: str) -> dict:
        """Measure on one pair (left, right; None with the decoding ``error``) and publish; the reply JSON."""
        raise NotImplementedError

    def status(self) -> tuple[int, str, dict[str, Any]]:
        """The diagnostics level, message and values now."""
        raise NotImplementedError

    def wait_for_reply(self, timeout_s: float) -> tuple[dict | None, str]:
        """(reply, '') of a pair captured after this call, or (None, why not)."""
        return self.pairs.wait_for_result(timeout_s, self.p["mode"] == "on_demand")

    def record(self, reply: dict) -> None:
        """Count a reply (failures with their reason)."""
        self.processed += 1
        if not reply["ok"]:
            self.failures += 1
            self.last_error = reply["error"]

    def use_rig(self, rig: StereoRig) -> None:
        """A new rig from the camera_info topics (the first, or a changed calibration): rebuild what needs it."""
        self.rig = rig

    def _on_pair(self, left: Frame, right: Frame) -> dict:
        header = Header(stamp=left.data.header.stamp, frame_id=left.data.header.frame_id)
        images, error = None, ""
        if self.camera_infos is not None:
            rig, error = self.camera_infos.rig_for(left.stamp_ns)
            if rig is not None and rig is not self.rig:
                self.use_rig(rig)
        if is_lossy(left.data) or is_lossy(right.data):
            self.lossy += 1
        if not error:
            try:
                images = [to_bgr_or_mono(f.data) for f in (left, right)]
            except EncodingError as err:
                self.undecodable += 1
                error = f"image not decodable: {err}"
        if images is not None:
            try:  # a calibration that disagrees with the images is an error, not a wrong pose
                for side, image in zip(("left", "right"), images, strict=True):
                    self.rig.check_image_size(side, image.shape, image=f"the {side} image")
            except CalibrationError as err:
                images, error = None, str(err)
        try:
            return self.process(header, images, error)
        except Exception as err:  # a defect must not end the worker: this pair fails, saying why; the next is measured
            self.internal_errors += 1
            self.get_logger().error(f"processing the pair of {stamp_text(stamp_ns(header.stamp))} failed:\n"
                                    f"{traceback.format_exc()}")
            return self.process(header, None, f"internal error while processing the pair: {type(err).__name__}: {err}")

    def calibration_status(self) -> dict[str, Any]:
        """Where the rig comes from, for /diagnostics."""
        if self.camera_infos is None:
            return {"calibration": self.rig.source}
        pair = self.camera_infos.pair
        return {"calibration": f"topics: {pair.rig.source if pair.rig else pair.error or 'none yet'}",
                "calibration_changes": pair.changes}

    def _trigger_reply(self, response: Trigger.Response, reply: dict | None, reason: str) -> None:
        if reply is None:
            response.success, response.message = False, json.dumps({"ok": False, "error": reason, **self.EMPTY})
        else:
            response.success, response.message = bool(reply["ok"]), json.dumps(reply)

    def _publish_diagnostics(self) -> None:
        level, message, values = self.status()
        if self.camera_infos is not None and self.camera_infos.pair.error:
            level, message = DiagnosticStatus.ERROR, self.camera_infos.pair.error
        elif self.lossy and level == DiagnosticStatus.OK:
            level, message = DiagnosticStatus.WARN, ("JPEG-compressed images: lossy compression degrades the laser "
                                                     "stripes' sub-pixel centres; use PNG or raw images")
        values = {**self.calibration_status(), "image_transport": self.p["image_transport"], "lossy_pairs": self.lossy,
                  **values}
        publish_status(self, self.diag_pub, self.WHAT, values["calibration"], level, message, values)

    def close(self) -> None:
        """Stop the worker thread."""
        if self.pairs is not None:
            self.pairs.close()

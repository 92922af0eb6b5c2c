"""A defect inside one measurement fails that pair with the reason and the locator goes on (a node in-process)."""

import json

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from conftest import raising_once
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from std_msgs.msg import Header

from cyl_locator.capture.stereo_sync import Frame
from cyl_locator.nodes import locator as locator_node
from cyl_locator.nodes.image_encoding import array_to_image
from cyl_locator.sim.render import expose_pair
from cyl_locator.sim.truth import ground_truth


def test_an_exception_inside_locate_fails_that_pair_and_the_next_is_measured(monkeypatch, sim_config, renderer,
                                                                              clean_scene):
    left, right = expose_pair(renderer.render(clean_scene), clean_scene)
    monkeypatch.setattr(locator_node, "locate",
                        raising_once(locator_node.locate, np.linalg.LinAlgError("Singular matrix")))
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = locator_node.Locator(context=context, parameter_overrides=[
            Parameter("use_design_calibration", value=True), Parameter("mode", value="on_demand")])
        try:
            header = Header(stamp=Time(sec=12, nanosec=5), frame_id="left_camera_optical_frame")
            frames = [Frame(12_000_000_005, 0, array_to_image(image, header=header)) for image in (left, right)]
            failed = node._on_pair(*frames)
            assert not failed["ok"] and "internal error" in failed["error"] and "LinAlgError" in failed["error"]
            assert failed["stamp"] == {"sec": 12, "nanosec": 5}  # a failure a service can answer with
            measured = node._on_pair(*frames)
            assert measured["ok"], measured["error"]
            truth = ground_truth(clean_scene, sim_config.rig)
            assert np.linalg.norm(np.array(measured["position"]) - truth["centre"]) < 0.5e-3
            level, message, values = node.status()
            assert values["internal_errors"] == 1 and values["processed"] == 2
            assert level == DiagnosticStatus.WARN and "internal error" in message, message
            json.dumps(values)  # diagnostics values stay serialisable
        finally:
            node.close()
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)

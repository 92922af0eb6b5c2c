"""The locator with its calibration from the camera_info topics, fed by a stand-in for a vendor's driver.

The stand-in is this test's own node: it publishes only standard sensor_msgs/Image (mono8) and
sensor_msgs/CameraInfo on left/ and right/, one stamp for all four, the calibration in the ROS stereo
calibrator's form (K, D, R, P; the right P carries -fx·B), and knows no project parameter. The locator
runs with ``calibration_source:=topics`` and nothing else about the rig.
"""

import json
import time
from dataclasses import replace

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ros_processes import Client, spawn, stop
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header, String

from cyl_locator.calibration import StereoRig
from cyl_locator.sim.render import expose_pair
from cyl_locator.sim.scenarios import random_scene
from cyl_locator.sim.truth import ground_truth

NS = "/vendor"


def image(pixels: np.ndarray, header: Header) -> Image:
    return Image(header=header, height=pixels.shape[0], width=pixels.shape[1], encoding="mono8", is_bigendian=0,
                 step=pixels.shape[1], data=pixels.tobytes())


def infos(rig: StereoRig, header: Header) -> dict[str, CameraInfo]:
    out = {side: CameraInfo(header=header, **rig.to_camera_info(side)) for side in ("left", "right")}
    fx = out["right"].p[0]
    assert abs(out["right"].p[3] + fx * rig.baseline) < 1e-6 * fx  # the calibrator's convention: -fx·B
    return out


@pytest.fixture(scope="module")
def scene(sim_config, renderer):
    s = random_scene(sim_config, np.random.default_rng(5), seed=91, part="unwinding_disk")
    left, right = expose_pair(renderer.render(s), s)
    return left, right, ground_truth(s, sim_config.rig)


@pytest.fixture(scope="module")
def vendor(tmp_path_factory):
    logs = tmp_path_factory.mktemp("vendor")
    locator = spawn("locator", NS, "calibration_source:=topics", "mode:=continuous", "diagnostics_period_s:=0.2",
                    log=logs / "locator.log")
    client = Client("vendor_driver")
    pubs = {f"{side}/{kind}": client.node.create_publisher(msg, f"{NS}/{side}/{kind}", 5)
            for side in ("left", "right") for kind, msg in (("image_raw", Image), ("camera_info", CameraInfo))}
    results = client.subscribe(String, f"{NS}/locator/result")
    diagnostics = client.subscribe(DiagnosticArray, "/diagnostics")
    yield client, pubs, results, diagnostics, logs
    client.close()
    stop(locator)


def publish_until_result(vendor: tuple, left: np.ndarray, right: np.ndarray, rig: StereoRig | None,
                         timeout: float = 60.0) -> dict:
    """Publish the pair (with camera infos for ``rig``) at 5 Hz until the locator reports on one of them."""
    client, pubs, results, _, _ = vendor
    deadline = time.monotonic() + timeout
    sent = set()
    while time.monotonic() < deadline:
        now = time.time_ns()
        header = Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9), frame_id="left_camera_optical_frame")
        sent.add((header.stamp.sec, header.stamp.nanosec))
        if rig is not None:
            for side, info in infos(rig, header).items():
                pubs[f"{side}/camera_info"].publish(info)
        pubs["left/image_raw"].publish(image(left, header))
        pubs["right/image_raw"].publish(image(right, header))
        settle = time.monotonic() + 0.2
        client.spin_until(lambda settle=settle: time.monotonic() > settle, 1.0, "a publishing period")
        for msg in results:
            reply = json.loads(msg.data)
            if (reply["stamp"]["sec"], reply["stamp"]["nanosec"]) in sent:
                results.clear()
                return reply
    raise TimeoutError("no locator result on the stand-in driver's pairs")


def last_status(vendor: tuple) -> dict:
    client, _, _, diagnostics, _ = vendor
    diagnostics.clear()
    client.spin_until(lambda: any("locator" in s.name for d in diagnostics for s in d.status), 5.0, "diagnostics")
    status = next(s for d in reversed(diagnostics) for s in d.status if f"{NS}/locator" in s.name)
    return {"level": status.level, "message": status.message, **{kv.key: kv.value for kv in status.values}}


def test_without_camera_info_the_reason_names_the_topics(vendor, scene):
    reply = publish_until_result(vendor, scene[0], scene[1], None)
    assert not reply["ok"] and f"no camera_info received on {NS}/left/camera_info and {NS}/right/camera_info" \
        in reply["error"], reply


def test_the_pose_from_the_camera_info_calibration_is_the_truth(vendor, scene, sim_config):
    left, right, truth = scene
    reply = publish_until_result(vendor, left, right, sim_config.rig)
    assert reply["ok"], reply
    assert np.linalg.norm(np.array(reply["position"]) - truth["centre"]) < 2e-4
    status = last_status(vendor)
    assert status["calibration"] == f"topics: {NS}/left/camera_info + {NS}/right/camera_info", status


def test_a_calibration_change_mid_stream_is_used_logged_and_diagnosed(vendor, scene, sim_config):
    left, right, _ = scene
    before = publish_until_result(vendor, left, right, sim_config.rig)
    wider = replace(sim_config.rig, T=sim_config.rig.T * 1.02)  # a 2 % longer baseline: depths scale by 1.02
    after = publish_until_result(vendor, left, right, wider)
    assert before["ok"] and after["ok"], (before, after)
    assert after["position"][2] == pytest.approx(1.02 * before["position"][2], rel=2e-3)
    status = last_status(vendor)
    assert int(status["calibration_changes"]) >= 1, status
    assert "calibration changed" in (vendor[4] / "locator.log").read_text()
    publish_until_result(vendor, left, right, sim_config.rig)  # back to the true calibration


def test_a_camera_info_of_another_image_size_is_an_error_with_its_reason(vendor, scene, sim_config):
    left, right, _ = scene
    rig = sim_config.rig
    half = replace(rig, left=replace(rig.left, K=rig.left.K * [[0.5], [0.5], [1.0]], width=rig.left.width // 2,
                                     height=rig.left.height // 2),
                   right=replace(rig.right, K=rig.right.K * [[0.5], [0.5], [1.0]], width=rig.right.width // 2,
                                 height=rig.right.height // 2))
    reply = publish_until_result(vendor, left, right, half)
    assert not reply["ok"], reply
    assert f"calibrated for {half.left.width}x{half.left.height} but the left image is 1280x960" in reply["error"]
    assert publish_until_result(vendor, left, right, rig)["ok"]

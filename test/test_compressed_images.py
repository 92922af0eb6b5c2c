"""The locator on image_transport's compressed images (PNG lossless, 8 and 16 bit; JPEG lossy and warned about).

A stand-in driver (vendor_driver.py) publishes sensor_msgs/CompressedImage on <side>/image_raw/compressed;
the locator runs with ``image_transport:=compressed`` and the package's rig (the simulator's). Last, our own
camera_driver's PNG images (``publish_compressed``) from a files source.
"""

import json

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import qos_profile_sensor_data
from ros_processes import Client, spawn, stop
from sensor_msgs.msg import CompressedImage
from std_srvs.srv import Trigger
from vendor_driver import VendorDriver

from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.render import expose_pair
from cyl_locator.sim.scenarios import random_scene
from cyl_locator.sim.truth import ground_truth


@pytest.fixture(scope="module")
def scene(sim_config, renderer):
    s = random_scene(sim_config, np.random.default_rng(6), seed=92, part="bobbin")
    left, right = expose_pair(renderer.render(s), s)
    return left, right, ground_truth(s, sim_config.rig)


@pytest.fixture(scope="module", params=["png", "jpeg"])
def driver(request, tmp_path_factory):
    ns = f"/{request.param}"
    locator = spawn("locator", ns, "image_transport:=compressed", "mode:=continuous", "diagnostics_period_s:=0.2",
                    log=tmp_path_factory.mktemp(request.param) / "locator.log")
    client = Client(f"{request.param}_driver")
    yield VendorDriver(client, ns, f"{ns}/locator/result", fmt=request.param), ns
    client.close()
    stop(locator)


def test_png_gives_the_raw_images_answer_and_jpeg_a_warned_close_one(driver, scene, sim_config):
    vendor, ns = driver
    left, right, truth = scene
    reply = vendor.publish_until_result(left, right, None)
    assert reply["ok"], reply
    status = vendor.status(f"{ns}/locator")
    if vendor.fmt == "png":  # lossless: exactly what the pipeline gives on the raw pixels
        raw = locate(sim_config.rig, left, right, LocatorConfig())
        assert np.abs(np.array(reply["position"]) - raw.position).max() < 1e-9
        assert status["level"] == DiagnosticStatus.OK and status["lossy_pairs"] == "0", status
    else:
        assert np.linalg.norm(np.array(reply["position"]) - truth["centre"]) < 1e-3  # lossy, still close
        assert status["level"] == DiagnosticStatus.WARN and "JPEG" in status["message"], status


@pytest.mark.parametrize("driver", ["png"], indirect=True)  # 16-bit images travel as PNG only
def test_sixteen_bit_png_keeps_its_depth(driver, scene, sim_config):
    vendor, _ = driver
    rng = np.random.default_rng(0)  # low bytes that an 8-bit path would lose, moving the sub-pixel stripe centres
    left, right = (a.astype(np.uint16) * 256 + rng.integers(0, 256, a.shape, dtype=np.uint16) for a in scene[:2])
    reply = vendor.publish_until_result(left, right, None)
    raw = locate(sim_config.rig, left, right, LocatorConfig())
    assert reply["ok"] and np.abs(np.array(reply["position"]) - raw.position).max() < 1e-9, reply


def test_the_camera_drivers_png_images_give_the_raw_images_answer(scene, sim_config, tmp_path):
    left, right, _ = scene
    folder = tmp_path / "pairs" / "scene_000"
    folder.mkdir(parents=True)
    for side, image in (("left", left), ("right", right)):
        cv2.imwrite(str(folder / f"{side}.png"), image)
    driver = spawn("camera_driver", "/pngd", "source:=files", f"files_dir:={tmp_path / 'pairs'}", "trigger:=on_demand",
                   "publish_compressed:=true", log=tmp_path / "driver.log")
    locator = spawn("locator", "/pngd", "image_transport:=compressed", "mode:=on_demand", log=tmp_path / "locator.log")
    client = Client("png_driver_client")
    try:
        compressed = []
        subscription = client.node.create_subscription(CompressedImage, "/pngd/right/image_raw/compressed",
                                                       compressed.append, qos_profile_sensor_data)
        client.spin_until(subscription.get_publisher_count, 30.0, "the driver's compressed images")
        response = client.call(Trigger, "/pngd/locator/measure", Trigger.Request(), timeout=40.0)
        reply = json.loads(response.message)
        raw = locate(sim_config.rig, left, right, LocatorConfig())
        assert response.success and np.abs(np.array(reply["position"]) - raw.position).max() < 1e-9, reply
        client.spin_until(lambda: compressed, 10.0, "the right image on image_raw/compressed")
        assert compressed[0].format == "mono8; png compressed "
        assert np.array_equal(cv2.imdecode(np.frombuffer(compressed[0].data, np.uint8), cv2.IMREAD_UNCHANGED), right)
    finally:
        client.close()
        stop(locator)
        stop(driver)

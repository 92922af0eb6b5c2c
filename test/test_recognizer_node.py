"""recognizer as a separate process over real DDS: pairs from a camera_driver replaying rendered tabletop
scenes, a PointCloud2 from this process, and the failure reasons."""

import json
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from ros_processes import Client, spawn, stop
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cyl_locator.nodes.messages import points_message, rotation_of
from cyl_locator.parts import load_parts
from cyl_locator.recognition.part_views import DepthCamera
from cyl_locator.sim.tabletop import depth_cloud, random_scene
from cyl_locator.sim.tabletop_render import render_tabletop

CONFIG = Path(__file__).resolve().parents[1] / "config"
PARTS = load_parts()


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    path = tmp_path_factory.mktemp("db") / "templates.npz"
    proc = subprocess.run([Path(sys.executable).parent / "cyl-cloud", "templates", "--out", path],
                          capture_output=True, text=True, timeout=120)
    summary = json.loads(proc.stdout)
    assert proc.returncode == 0 and summary["templates"] == 39 and summary["parts"] == sorted(PARTS)
    return path


@pytest.fixture(scope="module")
def scene(sim_config, tmp_path_factory):
    """One rendered tabletop pair in a files-source folder, with its truth."""
    rng = np.random.default_rng(4)
    tabletop, names = random_scene(PARTS, rng, spread=0.14)
    left, right = render_tabletop(sim_config.rig, tabletop, rng)
    folder = tmp_path_factory.mktemp("pairs")
    (folder / "scene").mkdir()
    cv2.imwrite(str(folder / "scene" / "left.png"), left)
    cv2.imwrite(str(folder / "scene" / "right.png"), right)
    return folder, tabletop, names, rng


def recognize(client: Client, node: str) -> tuple[bool, dict]:
    response = client.call(Trigger, f"{node}/recognize", Trigger.Request(), timeout=60.0)
    return response.success, json.loads(response.message)


def check_objects(reply: dict, tabletop, names: list[str], tolerance_m: float) -> None:
    assert len(reply["objects"]) == len(tabletop.parts)
    for obj in reply["objects"]:
        d = [np.linalg.norm(p.pose.centre - np.array(obj["position"])) for p in tabletop.parts]
        k = int(np.argmin(d))
        assert obj["part"] == names[k] and d[k] < tolerance_m
        assert np.degrees(np.arccos(np.clip(np.dot(obj["normal"], tabletop.parts[k].pose.normal), -1, 1))) < 1.0


def test_recognize_on_a_fresh_pair_from_the_camera_driver(tmp_path, database, scene):
    folder, tabletop, names, _ = scene
    driver = spawn("camera_driver", "/r1", "source:=files", f"files_dir:={folder}", "trigger:=on_demand",
                   log=tmp_path / "driver.log", params_file=CONFIG / "camera_driver.yaml")
    # the rig from the driver's camera_info topics (the file path is the cell tests' and the launch test's)
    node = spawn("recognizer", "/r1", f"templates_file:={database}", "calibration_source:=topics",
                 log=tmp_path / "recognizer.log", params_file=CONFIG / "recognizer.yaml")
    client = Client("test_recognizer_client")
    try:
        poses = client.subscribe(PoseStamped, "/r1/recognizer/pose")
        detections = client.subscribe(String, "/r1/recognizer/detections")
        markers = client.subscribe(MarkerArray, "/r1/recognizer/markers")
        ok, reply = recognize(client, "/r1/recognizer")
        assert ok, reply
        assert reply["frame_id"] == "left_camera_optical_frame" and set(reply["time_ms"]) >= {"stereo", "3d"}
        check_objects(reply, tabletop, names, 0.0025)  # fused: measured 0.3-0.6 mm on this scene
        assert all({"3d", "2d"} <= set(o["branches"]) for o in reply["objects"])
        client.spin_until(lambda: poses and detections and markers, 10.0, "pose, detections and markers")
        nearest = min(reply["objects"], key=lambda o: np.linalg.norm(o["position"]))
        pose = poses[-1].pose
        assert np.allclose([pose.position.x, pose.position.y, pose.position.z], nearest["position"])
        assert np.allclose(rotation_of(pose.orientation)[:, 2], nearest["normal"], atol=1e-6)
        assert json.loads(detections[-1].data)["objects"] == reply["objects"]
        assert len(markers[-1].markers) == 1 + 2 * len(tabletop.parts)  # DELETEALL, then a body and a label each
    finally:
        client.close()
        stop(node)
        stop(driver)


def test_recognize_on_a_point_cloud(tmp_path, database, scene):
    _, tabletop, names, rng = scene
    points, _ = depth_cloud(tabletop, DepthCamera(), rng)
    node = spawn("recognizer", "/r2", f"templates_file:={database}", "use_point_cloud:=true",
                 log=tmp_path / "recognizer.log", params_file=CONFIG / "recognizer.yaml")
    client = Client("test_recognizer_cloud_client")
    publisher = client.node.create_publisher(PointCloud2, "/r2/points", 2)
    stop_publishing = threading.Event()

    def publish() -> None:  # a camera streaming at 2 Hz
        while not stop_publishing.wait(0.5):
            header = Header(stamp=client.node.get_clock().now().to_msg(), frame_id="left_camera_optical_frame")
            publisher.publish(points_message(points, header))

    streamer = threading.Thread(target=publish, daemon=True)
    streamer.start()
    try:
        ok, reply = recognize(client, "/r2/recognizer")
        assert ok, reply
        check_objects(reply, tabletop, names, 0.001)  # depth camera: measured 0.03-0.1 mm
        assert all(set(o["branches"]) == {"3d"} for o in reply["objects"])
    finally:
        stop_publishing.set()
        streamer.join(timeout=5.0)
        client.close()
        stop(node)


def test_without_images_the_reason_is_given(tmp_path, database):
    node = spawn("recognizer", "/r3", f"templates_file:={database}", "capture_service:=''", "recognize_timeout_s:=2.0",
                 log=tmp_path / "recognizer.log", params_file=CONFIG / "recognizer.yaml")
    client = Client("test_recognizer_idle_client")
    try:
        ok, reply = recognize(client, "/r3/recognizer")
        assert not ok and reply["objects"] == [] and "no images received within 2.0 s" in reply["error"]
    finally:
        client.close()
        stop(node)

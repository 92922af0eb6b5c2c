"""camera_driver and locator as separate processes over real DDS, driven by a client in this process."""

import importlib
import json
import re
import signal
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from cyl_locator_interfaces.msg import FaceMeasurement
from cyl_locator_interfaces.srv import Measure
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.duration import Duration
from rclpy.qos import qos_profile_sensor_data
from ros_processes import Client, spawn, stop
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from cyl_locator.capture.image_messages import image_to_array
from cyl_locator.nodes.image_encoding import array_to_image
from cyl_locator.nodes.messages import rotation_of, stamp_ns
from cyl_locator.nodes.runner import usage
from cyl_locator.paths import config_file
from cyl_locator.robot.laser import LaserSwitch, SerialSettings
from cyl_locator.sim.laser_controller import LaserControllerSim

CONFIG = Path(__file__).resolve().parents[1] / "config"
CONTRACT_KEYS = {"ok", "frame_id", "position", "normal", "radius", "edge_points", "quality", "time_ms", "stamp"}


def measure(client: Client, ns: str, timeout: float = 40.0) -> tuple[bool, dict, int]:
    """Call <ns>/locator/measure; (success, parsed message, request time in ns)."""
    sent = time.time_ns()
    response = client.call(Trigger, f"{ns}/locator/measure", Trigger.Request(), timeout=timeout)
    return response.success, json.loads(response.message), sent


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """Driver (sim, free run at 4 Hz) and locator (continuous) in /t1, and a client."""
    logs = tmp_path_factory.mktemp("logs")
    driver = spawn("camera_driver", "/t1", "source:=sim", "rate_hz:=4.0", "sim.part:=cloth_roll",
                   log=logs / "driver.log", params_file=CONFIG / "camera_driver.yaml")
    locator = spawn("locator", "/t1", "measure_timeout_s:=20.0", log=logs / "locator.log",
                    params_file=CONFIG / "locator.yaml")
    client = Client("test_client")
    truth = client.subscribe(PoseStamped, "/t1/camera_driver/ground_truth")
    poses = client.subscribe(PoseStamped, "/t1/locator/pose")
    state = {"driver": driver, "locator": locator, "client": client, "truth": truth, "poses": poses, "logs": logs}
    yield state
    client.close()
    for proc in (state["driver"], locator):
        stop(proc)


def truth_at(cell: dict, stamp: dict) -> PoseStamped:
    ns = stamp["sec"] * 1_000_000_000 + stamp["nanosec"]
    cell["client"].spin_until(lambda: any(stamp_ns(t.header.stamp) == ns for t in cell["truth"]), 10.0,
                              "the ground truth of the measured pair")
    return next(t for t in cell["truth"] if stamp_ns(t.header.stamp) == ns)


def test_measure_returns_the_true_pose_from_a_fresh_pair(cell):
    ok, reply, sent = measure(cell["client"], "/t1")
    assert ok, reply
    assert set(reply) >= CONTRACT_KEYS and reply["frame_id"] == "left_camera_optical_frame"
    assert reply["stamp"]["sec"] * 1_000_000_000 + reply["stamp"]["nanosec"] >= sent  # captured after the call
    truth = truth_at(cell, reply["stamp"])
    centre = np.array([truth.pose.position.x, truth.pose.position.y, truth.pose.position.z])
    assert np.linalg.norm(np.array(reply["position"]) - centre) < 2e-4
    true_normal = rotation_of(truth.pose.orientation)[:, 2]
    assert np.degrees(np.arccos(min(1.0, np.dot(reply["normal"], true_normal)))) < 0.5
    assert reply["part"] == "cloth_roll" and abs(reply["radius"] - 0.055) < 3e-4  # measured, not looked up


def test_the_typed_measurement_carries_what_the_json_does(cell):
    client = cell["client"]
    measurements = client.subscribe(FaceMeasurement, "/t1/locator/measurement")
    response = client.call(Measure, "/t1/locator/measure_face", Measure.Request(), timeout=30.0)
    assert response.success and response.reason == "", response.reason
    m = response.measurement
    truth = truth_at(cell, {"sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec})
    centre = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
    assert np.linalg.norm(centre - [truth.pose.position.x, truth.pose.position.y, truth.pose.position.z]) < 2e-4
    assert np.allclose(rotation_of(m.pose.orientation)[:, 2], [m.normal.x, m.normal.y, m.normal.z], atol=1e-9)
    assert m.ok and m.part == "cloth_roll" and abs(m.radius - 0.055) < 3e-4 and m.method.startswith("laser")
    assert 0.5 <= m.score <= 1.0 and 0 < m.skew_gap < 1e-4 and m.header.frame_id == "left_camera_optical_frame"
    client.spin_until(lambda: any(x.header.stamp == m.header.stamp for x in measurements), 10.0,
                      "the same measurement on ~/measurement")


def test_pose_topic_carries_the_face_frame(cell):
    client = cell["client"]
    client.spin_until(lambda: len(cell["poses"]) >= 1, 20.0, "a pose on /t1/locator/pose")
    pose = cell["poses"][-1]
    assert pose.header.frame_id == "left_camera_optical_frame"
    rot = rotation_of(pose.pose.orientation)
    truth = truth_at(cell, {"sec": pose.header.stamp.sec, "nanosec": pose.header.stamp.nanosec})
    assert np.dot(rot[:, 2], rotation_of(truth.pose.orientation)[:, 2]) > np.cos(np.radians(0.5))
    assert rot[:, 2][2] < 0  # the outward normal points back toward the cameras
    n = rot[:, 2]
    x_expected = np.array([1.0, 0.0, 0.0]) - n * n[0]  # the camera x axis projected onto the face
    assert np.allclose(rot[:, 0], x_expected / np.linalg.norm(x_expected), atol=1e-9)


def test_debug_image_and_markers_show_the_fit(cell):
    client = cell["client"]
    overlays = client.subscribe(Image, "/t1/locator/debug_image")
    jpegs = client.subscribe(CompressedImage, "/t1/locator/debug_image/compressed")
    markers = client.subscribe(MarkerArray, "/t1/locator/markers")

    def same_pair() -> tuple | None:
        return next(((o, j) for o in overlays for j in jpegs if o.header.stamp == j.header.stamp), None)

    client.spin_until(lambda: same_pair() and markers, 20.0, "debug images of one pair and markers from /t1/locator")
    overlay, jpeg = same_pair()
    assert (overlay.encoding, overlay.width, overlay.height) == ("bgr8", 1280, 480)  # debug_image_scale 0.5
    assert jpeg.format == "bgr8; jpeg compressed bgr8" and len(jpeg.data) < len(overlay.data) / 5
    decoded = cv2.imdecode(np.frombuffer(jpeg.data, np.uint8), cv2.IMREAD_COLOR)
    assert np.abs(decoded.astype(float) - image_to_array(overlay)).mean() < 3.0  # the same overlay, lossy
    disk, arrow = markers[-1].markers
    assert disk.type == Marker.CYLINDER and abs(disk.scale.x - 2 * 0.055) < 6e-4
    assert arrow.type == Marker.ARROW and disk.header.frame_id == "left_camera_optical_frame"


def test_left_right_and_camera_infos_share_one_stamp(cell):
    client = cell["client"]
    boxes = {f"{side}/{kind}": client.subscribe(t, f"/t1/{side}/{kind}", qos_profile_sensor_data)
             for side in ("left", "right") for kind, t in (("image_raw", Image), ("camera_info", CameraInfo))}

    def common() -> set:
        return set.intersection(*({stamp_ns(m.header.stamp) for m in box} for box in boxes.values()))

    client.spin_until(common, 20.0, "one capture on all four topics")
    assert {m.header.frame_id for m in boxes["left/image_raw"]} == {"left_camera_optical_frame"}
    assert {m.header.frame_id for m in boxes["right/camera_info"]} == {"right_camera_optical_frame"}
    info = boxes["right/camera_info"][0]
    assert (info.width, info.height) == (1280, 960) and info.p[3] < 0  # right projection carries -fx * baseline


def test_laser_off_is_a_failure_with_the_reason(cell):
    client = cell["client"]
    assert client.set_parameters("/t1/camera_driver", sim__laser_on=False)[0].successful
    try:
        ok, reply, _ = measure(client, "/t1")
        typed = client.call(Measure, "/t1/locator/measure_face", Measure.Request(), timeout=30.0)
    finally:
        assert client.set_parameters("/t1/camera_driver", sim__laser_on=True)[0].successful
    assert not ok and "no laser found" in reply["error"]
    m = typed.measurement  # no face: NaN where a pose and a normal would be, not an identity pose
    assert not typed.success and not m.ok and "no laser found" in m.error
    pose = [m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x, m.pose.orientation.y,
            m.pose.orientation.z, m.pose.orientation.w, m.normal.x, m.normal.y, m.normal.z, m.radius, m.score]
    assert np.isnan(pose).all(), pose


def test_no_part_under_the_laser_is_a_failure_with_the_reason(cell):
    client = cell["client"]
    results = client.set_parameters("/t1/camera_driver", sim__position=[0.0, 0.25, 0.5])  # below the view
    assert results[0].successful
    try:
        ok, reply, _ = measure(client, "/t1")
    finally:
        client.set_parameters("/t1/camera_driver", sim__position=[0.055, 0.0, 0.35])
    assert not ok
    assert "no part under the laser" in reply["error"] or "no laser found" in reply["error"], reply["error"]


def test_every_parameter_answers_get_even_the_unset_ones(cell):
    """ros2 param dump asks for all at once: one unset parameter used to make the whole answer empty."""
    client = cell["client"]
    names = client.call(ListParameters, "/t1/camera_driver/list_parameters", ListParameters.Request()).result.names
    values = client.call(GetParameters, "/t1/camera_driver/get_parameters", GetParameters.Request(names=names)).values
    assert len(values) == len(names) and {"sim.position", "sim.normal"} <= set(names)
    normal = values[names.index("sim.normal")]  # unset in this cell: an empty double array
    assert normal.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(normal.double_array_value) == []


def test_an_empty_array_of_any_type_unsets_an_optional_parameter(cell):
    """What `ros2 param set ... "[]"` and `ros2 param load` of a dump send: an empty *bool* array."""
    client = cell["client"]
    assert client.set_parameters("/t1/camera_driver", sim__normal=[0.0, 0.0, -1.0])[0].successful
    empty = ParameterMsg(name="sim.normal", value=ParameterValue(type=ParameterType.PARAMETER_BOOL_ARRAY))
    result = client.call(SetParameters, "/t1/camera_driver/set_parameters", SetParameters.Request(parameters=[empty]))
    assert result.results[0].successful, result.results[0].reason
    value = client.call(GetParameters, "/t1/camera_driver/get_parameters",
                        GetParameters.Request(names=["sim.normal"])).values[0]
    assert value.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(value.double_array_value) == []
    text = ParameterMsg(name="sim.normal", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="x"))
    result = client.call(SetParameters, "/t1/camera_driver/set_parameters", SetParameters.Request(parameters=[text]))
    assert not result.results[0].successful  # anything else of the wrong type is still refused


def test_a_bad_runtime_parameter_is_refused_with_the_reason(cell):
    result = cell["client"].set_parameters("/t1/camera_driver", sim__normal=[0.0, 0.0, 0.0])[0]
    assert not result.successful and "non-zero" in result.reason
    result = cell["client"].set_parameters("/t1/locator", mode="sometimes")[0]
    assert not result.successful and "continuous" in result.reason
    result = cell["client"].set_parameters("/t1/locator", part="no_such_part")[0]  # checked as at start-up
    assert not result.successful and "not in the part table" in result.reason
    result = cell["client"].set_parameters("/t1/locator", capture_service="other/capture")[0]  # read once
    assert not result.successful and "read-only" in result.reason, result.reason
    assert measure(cell["client"], "/t1")[0]  # nothing of them was taken


def test_the_diagnostics_period_changes_at_once(cell):
    client = cell["client"]
    diags = client.subscribe(DiagnosticArray, "/diagnostics")

    def wait(seconds: float) -> None:
        began = time.monotonic()
        client.spin_until(lambda: time.monotonic() - began > seconds, seconds + 1.0, f"{seconds} s")

    assert client.set_parameters("/t1/locator", diagnostics_period_s=0.2)[0].successful
    try:
        wait(0.5)
        start = len(diags)
        wait(4.0)
        count = sum("locator" in s.name for d in diags[start:] for s in d.status)
    finally:
        assert client.set_parameters("/t1/locator", diagnostics_period_s=1.0)[0].successful
    assert count >= 9, count  # 20 in 4 s at 0.2 s; at the old 1 s period at most 5


def test_a_runtime_parameter_change_takes_effect(cell):
    client = cell["client"]
    assert client.set_parameters("/t1/locator", min_score=1.0)[0].successful
    try:
        ok, reply, _ = measure(client, "/t1")
    finally:
        assert client.set_parameters("/t1/locator", min_score=0.0)[0].successful
    assert not ok and reply["error"].startswith("doubtful result: quality score")


def test_diagnostics_report_rate_success_and_skew_gap(cell):
    client = cell["client"]
    diags = client.subscribe(DiagnosticArray, "/diagnostics")

    def locator_status():
        for d in diags:
            for s in d.status:
                if "locator" in s.name:
                    values = {kv.key: kv.value for kv in s.values}
                    if int(values["processed"]) > 0 and values["skew_gap_m_median"] != "nan":
                        return s, values
        return None

    client.spin_until(locator_status, 20.0, "a locator status on /diagnostics")
    status, values = locator_status()
    assert float(values["skew_gap_m_median"]) < 1e-4  # a good calibration: no drift warning
    # the laser-off and no-part tests before may have left mostly failures in the history
    assert status.level == DiagnosticStatus.OK or status.message.startswith("most measurements fail")
    assert {"rate_hz", "success_ratio", "latency_ms_median", "last_error", "dropped_unpaired"} <= set(values)
    # each accepted measurement's two face lines refine the light planes; one pose spans no depth: not used
    lines = json.loads(values["light_planes_online_lines"])
    assert len(lines) == 2 and lines[0] == lines[1] and values["light_planes_online_ready"] == "0", values


def test_locator_survives_a_driver_restart(cell):
    stop(cell["driver"])
    cell["driver"] = spawn("camera_driver", "/t1", "source:=sim", "rate_hz:=4.0", "sim.part:=cloth_roll",
                           log=cell["logs"] / "driver2.log")
    ok, reply, _ = measure(cell["client"], "/t1")
    assert ok, reply


def test_on_demand_measure_asks_the_driver_for_a_pair(tmp_path):
    """A request made before the driver is up waits for its capture service (within measure_timeout_s)."""
    locator = spawn("locator", "/t3", "mode:=on_demand", "measure_timeout_s:=30.0", log=tmp_path / "locator.log")
    client = Client("on_demand_client")
    driver = None
    try:
        images = client.subscribe(Image, "/t3/left/image_raw", qos_profile_sensor_data)
        service = client.node.create_client(Trigger, "/t3/locator/measure")
        client.spin_until(service.service_is_ready, 30.0, "/t3/locator/measure")
        sent = time.time_ns()
        call = service.call_async(Trigger.Request())
        settle = time.monotonic() + 3.0
        client.spin_until(lambda: time.monotonic() > settle, 5.0, "the locator waiting for the driver")
        assert not call.done(), call.result()
        driver = spawn("camera_driver", "/t3", "source:=sim", "trigger:=on_demand", "sim.part:=bobbin",
                       log=tmp_path / "driver.log")
        client.spin_until(call.done, 60.0, "the answer of /t3/locator/measure")
        reply = json.loads(call.result().message)
        assert call.result().success, reply
        assert reply["part"] == "bobbin"
        client.spin_until(lambda: images, 5.0, "the requested pair on /t3/left/image_raw")
        assert [stamp_ns(m.header.stamp) >= sent for m in images] == [True]
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            client.executor.spin_once(timeout_sec=0.1)
        assert len(images) == 1  # nothing is captured without a request
        for proc in (driver, locator):  # SIGTERM (as systemd or ros2 launch send it) ends both cleanly
            proc.terminate()
        assert [proc.wait(timeout=15) for proc in (driver, locator)] == [0, 0]
    finally:
        client.close()
        if driver is not None:
            stop(driver)
        stop(locator)


def test_unsynchronised_stamps_give_a_failure_with_the_reason(tmp_path):
    locator = spawn("locator", "/t4", "measure_timeout_s:=3.0", log=tmp_path / "locator.log")
    client = Client("unsync_client")
    try:
        pubs = {side: client.node.create_publisher(Image, f"/t4/{side}/image_raw", 5) for side in ("left", "right")}
        image = np.zeros((960, 1280), np.uint8)
        future = client.node.create_client(Trigger, "/t4/locator/measure")
        client.spin_until(future.service_is_ready, 30.0, "/t4/locator/measure")
        call = future.call_async(Trigger.Request())
        deadline = time.monotonic() + 20.0
        while not call.done() and time.monotonic() < deadline:
            now = client.node.get_clock().now()
            for side, offset_ns in (("left", 0), ("right", 20_000_000)):  # right stamped 20 ms later
                stamp = (now + Duration(nanoseconds=offset_ns)).to_msg()
                header = Header(stamp=stamp, frame_id=f"{side}_camera_optical_frame")
                pubs[side].publish(array_to_image(image, header=header))
            next_pair = time.monotonic() + 0.2  # 200 ms apart: the nearest partner is always 20 ms off
            while time.monotonic() < next_pair:
                client.executor.spin_once(timeout_sec=0.05)
        assert call.done(), "no answer from ~/measure within 20 s"
        response = call.result()
        assert not response.success
        assert "stamps differ by 20.0 ms" in json.loads(response.message)["error"]
    finally:
        client.close()
        stop(locator)


@pytest.mark.parametrize(("executable", "params", "words"), [
    ("locator", ["mode:=sometimes"], "mode must be one of continuous, on_demand"),
    ("locator", ["calibration_file:=/nonexistent/stereo.yaml"], "/nonexistent/stereo.yaml"),
    ("camera_driver", ["source:=files"], "needs files_dir"),
    ("camera_driver", ["source:=opencv", "opencv.left_device:=/dev/video-missing-9"], "cannot open video device"),
])
def test_start_up_errors_exit_with_a_clear_message(tmp_path, executable, params, words):
    log = tmp_path / "node.log"
    proc = spawn(executable, "/t5", *params, log=log)
    try:
        status = proc.wait(timeout=30)
    finally:
        stop(proc)
    assert status == 2
    assert words in log.read_text()


def _start_up(tmp_path: Path, executable: str, *params: str, params_file: Path | None = None) -> tuple[int | None, str]:
    """(exit status, or None while it still runs after its ready line; the log) of a node started alone."""
    log = tmp_path / f"{executable}.log"
    proc = spawn(executable, "/t5b", *params, log=log, params_file=params_file)
    try:
        deadline = time.monotonic() + 30.0
        while proc.poll() is None and " ready" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.1)
        return proc.poll(), log.read_text()
    finally:
        stop(proc)


@pytest.mark.parametrize(("executable", "params", "empty"), [
    ("locator", [], "calibration_file"),
    ("recognizer", [], "calibration_file"),
    ("grasp", ["calibration_file:=" + str(config_file("stereo.yaml"))], "handeye_file"),
    ("grasp", ["handeye_file:=" + str(config_file("handeye.yaml"))], "calibration_file"),
    ("camera_driver", ["source:=opencv"], "calibration_file"),
])
def test_no_calibration_file_is_fatal_outside_the_simulator(tmp_path, executable, params, empty):
    """Without a calibration (or hand-eye) file a node does not fall back to the simulated cell's values."""
    status, log = _start_up(tmp_path, executable, *params, "use_design_calibration:=false",
                            params_file=config_file(f"{executable}.yaml"))
    fatal = [line for line in log.splitlines() if line.startswith("[FATAL]")]
    assert status == 2 and len(fatal) == 1, log
    assert f"no calibration: {empty} is empty" in fatal[0] and "Traceback" not in log


@pytest.mark.parametrize(("executable", "params"), [
    ("locator", []), ("grasp", []),
    ("camera_driver", ["source:=files", "files_dir:=" + str(Path(__file__).parent / "data" / "field" / "field_a")]),
])
def test_design_values_are_used_only_when_asked_and_then_warned(tmp_path, executable, params):
    status, log = _start_up(tmp_path, executable, *params, "use_design_calibration:=true")
    assert status is None and " ready" in log, log
    assert "use_design_calibration: calibration_file is empty, so the design values" in log
    status, log = _start_up(tmp_path, "camera_driver", "source:=sim", "use_design_calibration:=false")  # needs none
    assert status is None and " ready" in log and "design values" not in log, log


def test_a_hand_eye_file_for_another_tcp_is_refused(tmp_path):
    status, log = _start_up(tmp_path, "grasp", "tcp:=[0.0, 0.0, 0.2, 0.0, 0.0, 0.0]")  # the design file: 0.15 m
    fatal = [line for line in log.splitlines() if line.startswith("[FATAL]")]
    assert status == 2 and len(fatal) == 1, log
    assert "handeye.yaml: it was calibrated with the TCP [0.0, 0.0, 0.15, 0.0, 0.0, 0.0] but the tcp parameter is " \
           "[0.0, 0.0, 0.2, 0.0, 0.0, 0.0]" in fatal[0]


def test_a_mistyped_parameter_is_warned_with_the_nearest_name(tmp_path):
    params = tmp_path / "locator.yaml"
    params.write_text("/**:\n  ros__parameters:\n    measure_timout_s: 3.0\n    zzz_unknown: 1\n")
    status, log = _start_up(tmp_path, "locator", params_file=params)
    assert status is None, log
    assert "unknown parameter 'measure_timout_s' ignored (the node has no such parameter; did you mean " \
           "'measure_timeout_s'?)" in log
    assert "unknown parameter 'zzz_unknown' ignored (the node has no such parameter)" in log


def test_files_source_replays_pairs_unchanged_then_stops(tmp_path):
    for k in range(2):
        folder = tmp_path / "pairs" / f"scene_{k:03d}"
        folder.mkdir(parents=True)
        cv2.imwrite(str(folder / "left.png"), np.full((6, 8), 10 + k, np.uint8))
        cv2.imwrite(str(folder / "right.png"), np.full((6, 8, 3), 20 + k, np.uint8))
    driver = spawn("camera_driver", "/t6", "source:=files", f"files_dir:={tmp_path / 'pairs'}", "files_loop:=false",
                   "trigger:=on_demand", "frame_prefix:=cell7_", log=tmp_path / "driver.log")
    client = Client("files_client")
    try:
        right = client.subscribe(Image, "/t6/right/image_raw")
        replies = [client.call(Trigger, "/t6/camera_driver/capture", Trigger.Request()) for _ in range(3)]
        assert [r.success for r in replies] == [True, True, False]
        assert "played every pair once" in replies[2].message
        client.spin_until(lambda: len(right) == 2, 10.0, "both replayed right images")
        assert [(m.encoding, m.header.frame_id) for m in right] == [("bgr8", "cell7_right_camera_optical_frame")] * 2
        assert [image_to_array(m)[0, 0, 0] for m in right] == [20, 21]
    finally:
        client.close()
        stop(driver)


def test_simulated_stripes_follow_the_serial_laser_switch(tmp_path):
    controller = LaserControllerSim(link=tmp_path / "ttyLASER", state_file=tmp_path / "laser.json")
    laser = LaserSwitch(SerialSettings(port=controller.port))
    driver = spawn("camera_driver", "/t7", "source:=sim", "trigger:=on_demand",
                   f"sim.laser_state_file:={controller.state_file}",
                   log=tmp_path / "driver.log")
    locator = spawn("locator", "/t7", "mode:=on_demand", "measure_timeout_s:=30.0", log=tmp_path / "locator.log")
    client = Client("laser_client")
    try:
        laser.set(False)
        ok, reply, _ = measure(client, "/t7", timeout=60.0)
        assert not ok and "no laser found" in reply["error"]
        laser.set(True)
        ok, reply, _ = measure(client, "/t7")
        assert ok, reply
    finally:
        client.close()
        stop(driver)
        stop(locator)
        laser.close()
        controller.close()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_grasp_node_switches_the_laser_off_when_it_exits(tmp_path, signum):
    controller = LaserControllerSim(link=tmp_path / "ttyLASER")
    log = tmp_path / "grasp.log"
    grasp = spawn("grasp", "/t8", f"laser_port:={controller.port}", "robot_host:=127.0.0.254", log=log)
    try:
        deadline = time.monotonic() + 30.0
        while " ready" not in log.read_text() and grasp.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert grasp.poll() is None, log.read_text()
        controller.on = True  # as a cycle in progress left it
        grasp.send_signal(signum)
        assert grasp.wait(timeout=30) == 0
        assert not controller.on, log.read_text()
    finally:
        stop(grasp)
        controller.close()


@pytest.mark.parametrize("node", ["camera_driver", "locator", "recognizer", "grasp"])
def test_help_spells_values_and_text_as_ros_tools_do(node):
    module = importlib.import_module(f"cyl_locator.nodes.{node}")
    text = usage(node, module.__doc__, module.parameter_table())
    assert "``" not in text and ":func:" not in text and "= ''" not in text, text
    assert not re.search(r" = (True|False|None)\b", text), text
    assert re.search(r" = (true|false)\b", text) and re.search(r' = "', text)

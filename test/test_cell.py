"""The simulated cell end to end: real ur_rtde against cyl-ursim, real pyserial against cyl-laser-sim, real rclpy.

Each pick renders the scene once from the new arm pose (~3 s), so these tests take about two minutes.
"""

import json
import os
import threading
import time

import numpy as np
import pytest
from cyl_locator_interfaces.srv import Pick, Recover
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_processes import Client
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_ursim import dashboard_replies
from tf2_msgs.msg import TFMessage

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.nodes.messages import stamp_ns
from cyl_locator.nodes.tf_frames import DYNAMIC_QOS, right_in_left
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import from_quaternion_xyzw
from cyl_locator.sim.cell import Cell

TRUE_FACE = [-0.447, -0.252, 0.12, 0.0, 0.0, 0.4]  # a bobbin standing on the table, 3 mm / 2 mm off nominal

pytestmark = pytest.mark.usefixtures("fresh_cell")  # conftest: each test from the cell as it came up


def matrix(rotation: object, translation: object) -> np.ndarray:
    """4x4 of a quaternion (x, y, z, w fields) and a translation (x, y, z fields)."""
    out = np.eye(4)
    out[:3, :3] = from_quaternion_xyzw([rotation.x, rotation.y, rotation.z, rotation.w])
    out[:3, 3] = [translation.x, translation.y, translation.z]
    return out


def call(client: Client, service: str, timeout: float = 120.0) -> tuple[bool, dict]:
    response = client.call(Trigger, f"/grasp/{service}", Trigger.Request(), timeout=timeout)
    return response.success, json.loads(response.message)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    c = Cell(tmp_path_factory.mktemp("cell"), domain_id=int(os.environ["ROS_DOMAIN_ID"]), robot_host="127.0.0.7")
    client = Client("cell_client")
    yield c, client
    client.close()
    c.close()



def test_the_state_is_sent_at_start_and_latched_for_a_late_subscriber(cell):
    _, client = cell  # the module's first test: no cycle has run since the node started
    late = []
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    subscription = client.node.create_subscription(String, "/grasp/state", late.append, latched)
    try:
        client.spin_until(lambda: late, 10.0, "the last state on /grasp/state")
    finally:
        client.node.destroy_subscription(subscription)
    assert [m.data for m in late] == ["idle"]


def test_a_full_pick_cycle_grasps_and_places_the_part(cell):
    c, client = cell
    assert c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)["ok"]
    ok, reply = call(client, "pick")
    assert ok, reply
    measured = np.array(reply["face_pose_base"])
    assert np.linalg.norm(measured[:3] - TRUE_FACE[:3]) < 2e-4  # face centre in base within 0.2 mm
    world = c.robot(cmd="state")
    assert world["last_grasp"]["success"] and world["last_grasp"]["lateral_error_m"] < 5e-4
    assert not world["holding"] and abs(world["face_pose"][0] - (-0.25)) < 0.002  # released at the place pose
    assert reply["grasp_confirmed"] is True  # the simulated cell's grip sensor (tool digital input 0) saw the part
    assert all(c.alive().values())


def test_the_typed_pick_service_runs_the_same_cycle(cell):
    c, client = cell
    assert c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)["ok"]
    response = client.call(Pick, "/grasp/pick_part", Pick.Request(), timeout=120.0)
    assert response.success and (response.step, response.reason) == ("", ""), response.reason
    face = response.face_pose.position
    assert np.linalg.norm(np.array([face.x, face.y, face.z]) - TRUE_FACE[:3]) < 2e-4
    assert response.part == "bobbin" and not response.coarse and not response.dry_run and response.cycle_time > 1.0
    assert response.grasp_confirmed
    assert c.robot(cmd="state")["last_grasp"]["success"]


@pytest.mark.parametrize(("fault", "step", "words"), [
    ("outside_range", "validate", "outside the detection range: 18.1 mm from the expected position (limit 10 mm)"),
    ("no_part", "measure", "measurement refused"),
    ("laser_no_reply", "laser on", "no answer from the laser"),
    ("outside_workspace", "validate", "grasp: the TCP would leave the workspace box"),
    ("low_score", "validate", "(measured twice); not picked"),
])
def test_doubtful_cycles_stop_safely_with_the_reason(cell, fault, step, words):
    c, client = cell
    face = list(TRUE_FACE)
    if fault == "outside_range":  # 15 mm off, measurable, but the job allows 10 mm
        face[0] += 0.015
        assert client.set_parameters("/grasp", max_offset_m=0.01)[0].successful
    c.robot(cmd="set_part", name="bobbin", face_pose=None if fault == "no_part" else face)
    if fault == "laser_no_reply":
        c.laser_fault("no_reply")
    if fault == "outside_workspace":  # a floor above the grasp height
        assert client.set_parameters("/grasp", workspace_min=[-0.8, -0.8, 0.115])[0].successful
    if fault == "low_score":  # a job that trusts only near-perfect measurements
        assert client.set_parameters("/grasp", min_score=0.99)[0].successful
    ok, reply = call(client, "pick")
    tcp_before = c.robot(cmd="state")["tcp_pose"]
    assert not ok and reply["step"] == step and words in reply["error"], reply
    world = c.robot(cmd="state")
    assert not world["gripper_closed"] and world["tcp_pose"] == tcp_before  # nothing moved after the refusal
    assert all(c.alive().values())


def test_with_motion_disabled_a_pick_is_refused_before_anything_is_commanded(cell):
    c, client = cell
    states = client.subscribe(String, "/grasp/state")
    assert client.set_parameters("/grasp", motion_enabled=False)[0].successful
    tcp_before = c.robot(cmd="state")["tcp_pose"]
    for service in ("pick", "measure_in_base", "recover"):
        ok, reply = call(client, service)
        assert not ok and reply["refused"] and "motion is disabled" in reply["error"], reply
    settle = time.monotonic() + 1.0
    client.spin_until(lambda: time.monotonic() > settle, 2.0, "late state messages")
    assert not any(m.data.startswith("fault") for m in states), [m.data for m in states]  # a refusal, no fault
    assert c.robot(cmd="state")["tcp_pose"] == tcp_before


def test_protective_stop_mid_move_aborts_then_recover_and_pick(cell):
    c, client = cell
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    # move the arm away so the cycle starts with a long move to the view pose
    ok, _ = call(client, "measure_in_base")
    assert ok
    response = {}

    def stop_soon() -> None:
        time.sleep(1.5)
        response.update(c.robot(cmd="fault", name="protective_stop"))

    threading.Thread(target=stop_soon, daemon=True).start()
    ok, reply = call(client, "pick")
    assert not ok and "protective" in reply["error"], reply
    ok, reply = call(client, "pick")  # a new request is refused until recovery
    assert not ok and reply["step"] == "robot" and "~/recover" in reply["error"]
    time.sleep(1.1)  # the unlock delay of the simulated controller
    ok, reply = call(client, "recover")
    assert ok, reply
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    ok, reply = call(client, "pick")
    assert ok, reply
    assert all(c.alive().values())


def test_a_dropped_robot_connection_is_rebuilt(cell):
    c, client = cell
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    assert c.robot(cmd="fault", name="drop_connections")["ok"]
    results = []
    for _ in range(2):  # the first request may fail on the dead link (and rebuilds it); then it works
        ok, reply = call(client, "pick")
        results.append((ok, reply.get("step"), reply.get("error", "")))
        if ok:
            break
        c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    assert results[-1][0], results
    assert all(c.alive().values())


def test_a_powered_off_robot_is_refused_until_a_person_powers_it_on(cell):
    c, client = cell
    assert dashboard_replies(c.robot_host, c.robot_ports["dashboard"], "power off") == ["Powering off"]
    off = c.robot(cmd="state")["robot_mode"]
    ok, reply = call(client, "pick")  # at once: the node's state stream may not show the power-off yet
    assert not ok and reply.get("refused") and "the robot is not running" in reply["error"], reply
    response = client.call(Pick, "/grasp/pick_part", Pick.Request(), timeout=60.0)
    assert not response.success and response.refused and "the robot is not running" in response.reason
    response = client.call(Recover, "/grasp/recover_arm", Recover.Request(power_on=True), timeout=60.0)
    assert not response.success and response.refused and "remote power-on is not allowed" in response.reason
    assert c.robot(cmd="state")["robot_mode"] == off  # nothing was switched on
    assert dashboard_replies(c.robot_host, c.robot_ports["dashboard"], "power on", "brake release") == [
        "Powering on", "Brake releasing"]  # the operator at the teach pendant
    response = client.call(Recover, "/grasp/recover_arm", Recover.Request(power_on=False), timeout=60.0)
    assert response.success and (response.robot_mode, response.safety_mode) == (7, 1), response.reason


def pick_cell_values(diagnostics: list) -> dict[str, str]:
    """The grasp node's latest pick cell diagnostics ({} before the first)."""
    statuses = [s for m in diagnostics for s in m.status if s.name == "/grasp: pick cell"]
    return {v.key: v.value for v in statuses[-1].values} if statuses else {}


def test_a_part_moved_off_the_gripper_axis_is_a_missed_grasp_the_arm_retreats_from(cell):
    c, client = cell
    diagnostics = client.subscribe(DiagnosticArray, "/diagnostics")
    client.spin_until(lambda: pick_cell_values(diagnostics), 15.0, "the grasp node's diagnostics")
    before = pick_cell_values(diagnostics)
    assert before["grip_sensor"] == "tool digital input 0, high when holding"
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    bumped = list(TRUE_FACE)
    bumped[0] += 0.01  # measured, then bumped 10 mm aside while the arm approaches: the jaws close beside it

    def bump(msg: String) -> None:
        if msg.data == "pre_grasp":
            c.robot(cmd="set_part", name="bobbin", face_pose=bumped)

    bumper = client.node.create_subscription(String, "/grasp/state", bump, 10)
    try:
        ok, reply = call(client, "pick")
    finally:
        client.node.destroy_subscription(bumper)
    assert not ok and reply["step"] == "confirm grasp" and reply["grasp_confirmed"] is False, reply
    assert reply["error"] == ("the grip sensor (tool digital input 0) did not report a part within 0.5 s: "
                              "missed grasp")
    world = c.robot(cmd="state")
    assert not world["last_grasp"]["success"] and not world["gripper_closed"] and not world["holding"]
    retreat = np.array(TRUE_FACE[:3]) + np.array([0.0, 0.0, 0.08])  # the pre-grasp pose, approach_m above the face
    assert np.linalg.norm(np.array(world["tcp_pose"][:3]) - retreat) < 0.002, world["tcp_pose"]
    assert np.allclose(world["face_pose"][:3], bumped[:3])  # the part was left where it stood
    client.spin_until(lambda: int(pick_cell_values(diagnostics)["missed_grasps"]) == int(before["missed_grasps"]) + 1,
                      15.0, "the missed grasp counted in /diagnostics")
    assert all(c.alive().values())


def test_a_part_slipping_out_during_the_lift_stops_the_arm_and_is_counted(cell):
    c, client = cell
    diagnostics = client.subscribe(DiagnosticArray, "/diagnostics")
    client.spin_until(lambda: pick_cell_values(diagnostics), 15.0, "the grasp node's diagnostics")
    slipped = int(pick_cell_values(diagnostics)["slipped_parts"])
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    assert c.robot(cmd="fault", name="slip", when="lift")["ok"]
    ok, reply = call(client, "pick")
    assert not ok and (reply["step"], reply["error"]) == ("lift", "the part slipped out of the gripper during the "
                                                                  "lift"), reply
    world = c.robot(cmd="state")
    assert world["gripper_closed"] and not world["holding"]  # left closed where the lift ended
    assert abs(world["face_pose"][2] - TRUE_FACE[2]) < 1e-6  # the part fell back onto the table
    client.spin_until(lambda: int(pick_cell_values(diagnostics)["slipped_parts"]) == slipped + 1, 15.0,
                      "the slip counted in /diagnostics")
    c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)
    ok, reply = call(client, "pick")  # the next pick opens the gripper before it moves
    assert ok and reply["grasp_confirmed"], reply


def test_tf_composes_base_tool_camera_to_the_face_the_grasp_node_measured(cell):
    """As a TF listener: /tf_static latched (subscribed late), /tf stamped on the ROS clock, frames by name."""
    c, client = cell
    static, arm, faces, poses = [], [], [], []
    listener_static = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)  # tf2_ros' StaticListenerQoS
    subscriptions = [client.node.create_subscription(TFMessage, "/tf_static", static.append, listener_static),
                     client.node.create_subscription(TFMessage, "/tf", arm.append, DYNAMIC_QOS),
                     client.node.create_subscription(PoseStamped, "/grasp/face_in_base", faces.append, 10),
                     client.node.create_subscription(PoseStamped, "/stereo/locator/pose", poses.append, 10)]

    def measured() -> tuple | None:  # the face in base and the locator's pose of the same pair
        return next(((f, p) for f in faces for p in poses if f.header.stamp == p.header.stamp), None)

    try:
        client.spin_until(lambda: all(s.get_publisher_count() for s in subscriptions), 10.0, "the publishers")
        assert c.robot(cmd="set_part", name="bobbin", face_pose=TRUE_FACE)["ok"]
        ok, reply = call(client, "measure_in_base")
        assert ok, reply
        try:
            client.spin_until(lambda: measured() and len(static) >= 2, 20.0, "the face in base and its pose")
        except TimeoutError as err:
            raise AssertionError(f"{err}: {len(faces)} faces in base, {len(poses)} poses, {len(static)} static "
                                 f"TF messages, {len(arm)} /tf; stamps {[f.header.stamp for f in faces]} and "
                                 f"{[q.header.stamp for q in poses]}") from None
    finally:
        for subscription in subscriptions:
            client.node.destroy_subscription(subscription)
    statics = {(t.header.frame_id, t.child_frame_id): t.transform for m in static for t in m.transforms}
    assert set(statics) == {("tool0", "left_camera_optical_frame"),
                            ("left_camera_optical_frame", "right_camera_optical_frame")}, set(statics)
    rig = statics["left_camera_optical_frame", "right_camera_optical_frame"]
    design = right_in_left(load_stereo_yaml(config_file("stereo.yaml")))  # the rig the simulated cell runs on
    assert np.allclose(matrix(rig.rotation, rig.translation), design, atol=1e-9)
    samples = [t for m in arm for t in m.transforms]
    assert samples and {(t.header.frame_id, t.child_frame_id) for t in samples} == {("base", "tool0")}
    stamps = [stamp_ns(t.header.stamp) for t in samples]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time_ns()) < 2e9  # the ROS clock, not the robot's
    face, pose = measured()
    at = stamp_ns(face.header.stamp)  # the measured pair's capture
    nearest = min(samples, key=lambda t: abs(stamp_ns(t.header.stamp) - at))
    assert abs(stamp_ns(nearest.header.stamp) - at) < 5e8 and face.header.frame_id == "base"
    handeye = statics["tool0", "left_camera_optical_frame"]
    composed = (matrix(nearest.transform.rotation, nearest.transform.translation)
                @ matrix(handeye.rotation, handeye.translation)
                @ matrix(pose.pose.orientation, pose.pose.position))
    in_base = matrix(face.pose.orientation, face.pose.position)
    assert np.linalg.norm(composed[:3, 3] - in_base[:3, 3]) < 1e-6, composed[:3, 3] - in_base[:3, 3]
    assert np.linalg.norm(composed[:3, 2] - in_base[:3, 2]) < 1e-6


def test_tf_stamps_no_old_pose_anew_while_the_arm_state_stream_is_frozen(cell):
    """A frozen or dead link keeps giving ur_rtde's last state: /tf does not publish it stamped as new, and
    comes back when the stream does (last in the module: the freeze may reset the cell's links)."""
    c, client = cell
    freeze_s, latency_ns = 3.0, 300_000_000
    received: list[tuple[int, int]] = []  # (ROS time received, stamp) ns

    def on_tf(message: TFMessage) -> None:
        received.append((time.time_ns(), stamp_ns(message.transforms[0].header.stamp)))

    subscription = client.node.create_subscription(TFMessage, "/tf", on_tf, DYNAMIC_QOS)
    try:
        client.spin_until(lambda: len(received) >= 10, 30.0, "/tf")
        frozen_ns = time.time_ns()
        assert c.robot(cmd="fault", name="freeze_stream", seconds=freeze_s)["ok"]
        thawed_ns = frozen_ns + round(freeze_s * 1e9)
        client.spin_until(lambda: received[-1][0] > thawed_ns and received[-1][1] > thawed_ns, 60.0,
                          "/tf after the freeze")
    finally:
        client.node.destroy_subscription(subscription)
    during = [(at, stamp) for at, stamp in received if frozen_ns + latency_ns < at < thawed_ns]
    assert all(stamp < frozen_ns + latency_ns for _, stamp in during), during  # only states sampled before it

"""grasp: measures the part with the locator and picks it with a UR arm (ur_rtde), the laser on a serial line.

Services: ``~/pick`` (std_srvs/Trigger, one full cycle), ``~/measure_in_base`` (measure only),
``~/recover`` (after a fault: unlock the protective stop, restart the control script; an explicit step).
Coarse to fine: when the locator finds no part at the view pose, or one outside the detection range, the
recognizer (``recognizer_service``) looks from the overview pose and the rig moves over what it found.
Topics: ``~/object_pose`` (geometry_msgs/PoseStamped, frame ``base``: the UR controller's base),
``~/state`` (std_msgs/String, the current step), ``/diagnostics``. Frames: ``base`` -> ``tool0`` (flange)
-> TCP (``tcp`` parameter) -> left camera optical frame (hand-eye file). Metres, radians; UR pose vectors
are [x, y, z, rx, ry, rz].
"""

import contextlib
import dataclasses
import json
import math
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.nodes.messages import face_pose
from cyl_locator.nodes.parameters import declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, load_rig_from
from cyl_locator.nodes.runner import run
from cyl_locator.parameter_spec import Param, Unset, finite_vector
from cyl_locator.paths import config_file
from cyl_locator.robot.laser import LaserError, LaserProtocol, LaserSwitch, SerialSettings
from cyl_locator.robot.pick import (
    PickRefused,
    PickSettings,
    check_detection_range,
    check_motion,
    check_range,
    face_in_base,
    overview_direction,
    plan,
    target_frame,
    tcp_seeing,
)
from cyl_locator.robot.poses import face_transform, from_pose_vector, to_pose_vector
from cyl_locator.robot.ur_client import URClient, URError
from cyl_locator.robot.ur_kinematics import Arm

ROBOT_RUNNING = 7
LASER_STATES = {None: "unknown", True: "on", False: "off"}
POLL_S = 0.02
GRIPPER_CONFIRM_S = 2.0  # the robot must report the changed output within this time


class CycleError(RuntimeError):
    """A pick cycle step that failed; ``step`` names it."""

    def __init__(self, step: str, reason: str) -> None:
        super().__init__(f"{step}: {reason}")
        self.step, self.reason = step, reason


class MeasurementRefused(CycleError):  # noqa: N818 (an outcome, like PickRefused)
    """The locator answered but found no measurable part: a coarse search may still find it."""


class CoarseMiss(CycleError):  # noqa: N818 (an outcome)
    """The recognizer found no part in the search range from one overview pose: another one may."""



def _angles(value: object) -> str | None:
    v = list(value)
    return None if 1 <= len(v) <= 8 and all(math.isfinite(x) for x in v) else f"needs 1 to 8 finite angles, got {v}"


def parameter_table() -> tuple[Param, ...]:
    """The grasp node's parameters (defaults as in config/grasp.yaml)."""
    return (
        Param("robot_host", "127.0.0.1", "UR controller address (RTDE 30004, dashboard 29999)", read_only=True),
        Param("handeye_file", "", "hand-eye calibration (tcp_T_camera); empty: config/handeye.yaml", read_only=True),
        *CALIBRATION_PARAMS,
        Param("working_distance", 0.35, "face distance from the rig at the view pose (m)", low=0.2, high=0.6),
        Param("tcp", [0.0, 0.0, 0.15, 0.0, 0.0, 0.0], "TCP on the flange (pose vector, m/rad); set on the robot",
              check=finite_vector(6), read_only=True),
        Param("view_pose", Unset.DOUBLE_ARRAY, "TCP pose to measure from (base); unset: derived from the "
              "expected face pose so that the face is at the rig's working point", check=finite_vector(6)),
        Param("expected_face_position", [-0.45, -0.25, 0.12], "where the part's end-face centre should be (base, m)",
              check=finite_vector(3)),
        Param("expected_face_normal", [0.0, 0.0, 1.0], "its outward normal (base)", check=finite_vector(3)),
        Param("max_offset_m", 0.035, "detection range: measured face centre from the expected one (m)",
              low=0.001, high=0.2),
        Param("max_tilt_deg", 10.0, "detection range: measured normal from the expected one (deg)", low=0.1, high=45.0),
        Param("min_score", 0.5, "a measurement with a lower quality score is not picked (below 0.5 the locator's "
              "pose may be more than 1 mm off)", low=0.0, high=1.0),
        Param("approach_m", 0.08, "pre-grasp distance above the face along its normal (m)", low=0.01, high=0.3),
        Param("grasp_depth_m", 0.01, "TCP depth below the face at the grasp (m)", low=0.0, high=0.05),
        Param("lift_m", 0.10, "lift along the normal after closing (m)", low=0.0, high=0.3),
        Param("place_pose", [-0.25, -0.45, 0.25, math.pi, 0.0, 0.0], "TCP pose where the part is released (base)",
              check=finite_vector(6)),
        Param("speed", 0.25, "TCP speed of linear moves (m/s)", low=0.001, high=1.0),
        Param("acceleration", 1.2, "TCP acceleration of linear moves (m/s^2)", low=0.01, high=5.0),
        Param("workspace_min", [-0.8, -0.8, 0.01], "workspace box the TCP never leaves, lower corner (base, m; "
              "the default floor is 10 mm above the table)", check=finite_vector(3)),
        Param("workspace_max", [0.8, 0.8, 0.9], "workspace box, upper corner (base, m)", check=finite_vector(3)),
        Param("gripper_output", 0, "standard digital output closing the gripper", low=0, high=7),
        Param("gripper_wait_s", 0.3, "time for the gripper to close or open (s)", low=0.0, high=5.0),
        Param("settle_s", 0.3, "wait after the arm stopped before measuring (s)", low=0.0, high=5.0),
        Param("laser_port", "", "serial port of the laser switch (empty: no laser control)", read_only=True),
        Param("laser_baudrate", 9600, "laser serial baud rate", low=300, high=921600, read_only=True),
        Param("laser_mode", "ascii", "laser switching: ascii protocol, or the rts / dtr line",
              choices=("ascii", "rts", "dtr"), read_only=True),
        Param("laser_timeout_s", 0.5, "laser answer timeout (s)", low=0.05, high=10.0, read_only=True),
        Param("laser_parity", "none", "laser serial parity", choices=("none", "even", "odd"), read_only=True),
        Param("laser_on_command", "LASER ON", "ASCII command switching the laser on", read_only=True),
        Param("laser_off_command", "LASER OFF", "ASCII command switching it off", read_only=True),
        Param("laser_query_command", "LASER?", "ASCII command asking for the state", read_only=True),
        Param("laser_ack", "OK", "answer acknowledging on/off", read_only=True),
        Param("laser_state_on", "ON", "answer to the query while on", read_only=True),
        Param("laser_state_off", "OFF", "answer to the query while off", read_only=True),
        Param("laser_line_ending", "\\r\\n", "line ending of commands, with escapes (\\r, \\n)", read_only=True),
        Param("locator_service", "stereo/locator/measure", "the locator's measure service"),
        Param("measure_timeout_s", 20.0, "how long a measurement may take (s)", low=1.0, high=300.0),
        Param("recognizer_service", "stereo/recognizer/recognize", "the coarse recognizer's service, used when the "
              "part cannot be measured at the view pose (not found, or out of the detection range); empty: no "
              "coarse search", read_only=True),
        Param("recognize_timeout_s", 30.0, "how long a coarse recognition may take (s)", low=1.0, high=300.0),
        Param("overview_pose", Unset.DOUBLE_ARRAY, "TCP pose of the coarse search (base); unset: the "
              "expected face seen from overview_distance, tilted by overview_tilt_deg toward the robot",
              check=finite_vector(6)),
        Param("overview_distance", 0.5, "face distance from the rig at the derived overview pose (m)",
              low=0.3, high=1.0),
        Param("overview_tilt_deg", 35.0, "tilt of the derived overview from the expected normal: the recognizer "
              "needs to see the part's side (deg)", low=0.0, high=60.0),
        Param("overview_azimuths_deg", [0.0, 90.0], "derived overviews, tried in turn until one finds the part: "
              "azimuths of the tilt about the expected normal, 0 toward the robot, 90 a quarter turn "
              "counter-clockwise seen from above (deg)", check=_angles),
        Param("search_radius_m", 0.15, "coarse search range: a part farther from the expected position is not "
              "picked (m)", low=0.001, high=1.0),
        Param("search_tilt_deg", 30.0, "coarse search range: largest normal tilt from the expected one (deg)",
              low=0.1, high=90.0),
        Param("move_timeout_margin_s", 5.0, "a move may take this much longer than planned before it is stopped",
              low=0.5, high=60.0),
        Param("dry_run", False, "compute, validate and publish everything, but never move the arm"),
    )


class Grasp(Node):
    """The grasp node."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("grasp", **kwargs)
        self.p = declare(self, parameter_table())
        log_parameters(self, self.p)
        self.tcp_T_camera, self.handeye_meta = load_handeye(self.p["handeye_file"] or config_file("handeye.yaml"))
        self.rig = load_rig_from(self.p)
        self.arm = Arm(tool0_T_tcp=from_pose_vector(self.p["tcp"]))
        self.robot = URClient(self.p["robot_host"], timeout=5.0)
        self.laser = None
        if self.p["laser_port"]:
            protocol = LaserProtocol(on=self.p["laser_on_command"], off=self.p["laser_off_command"],
                                     query=self.p["laser_query_command"], ack=self.p["laser_ack"],
                                     state_on=self.p["laser_state_on"], state_off=self.p["laser_state_off"],
                                     line_ending=self.p["laser_line_ending"].encode().decode("unicode_escape"))
            self.laser = LaserSwitch(SerialSettings(port=self.p["laser_port"], baudrate=self.p["laser_baudrate"],
                                                    parity=self.p["laser_parity"], timeout=self.p["laser_timeout_s"],
                                                    mode=self.p["laser_mode"]), protocol)
        self.state_text = "idle"
        self.last_cycle_s = float("nan")
        self.last_error = ""
        self._busy = threading.Lock()
        self.pose_pub = self.create_publisher(PoseStamped, "~/object_pose", 10)
        self.state_pub = self.create_publisher(String, "~/state", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        group = MutuallyExclusiveCallbackGroup()  # one cycle at a time
        self.create_service(Trigger, "~/pick", lambda rq, rs: self._serve(rs, self.pick), callback_group=group)
        self.create_service(Trigger, "~/measure_in_base", lambda rq, rs: self._serve(rs, self.measure_in_base),
                            callback_group=group)
        self.create_service(Trigger, "~/recover", lambda rq, rs: self._serve(rs, self.recover), callback_group=group)
        self.measure_client = self.create_client(Trigger, self.p["locator_service"],
                                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.recognize_client = self.create_client(Trigger, self.p["recognizer_service"],
                                                   callback_group=MutuallyExclusiveCallbackGroup()) \
            if self.p["recognizer_service"] else None
        self.create_timer(1.0, self._diagnostics, callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"grasp ready: robot {self.p['robot_host']}, hand-eye {self.handeye_meta or 'file'}, "
                               f"laser {self.p['laser_port'] or 'none'}, dry_run={self.p['dry_run']}")

    # ---- service plumbing -------------------------------------------------------------------------------
    def _serve(self, response: Trigger.Response, action) -> Trigger.Response:
        if not self._busy.acquire(blocking=False):
            response.success, response.message = False, json.dumps({"ok": False, "error": "a cycle is running"})
            return response
        try:
            response.message = json.dumps(action())
            response.success = True
        except CycleError as err:
            self._abort(err)
            response.success = False
            response.message = json.dumps({"ok": False, "step": err.step, "error": err.reason})
        finally:
            self._busy.release()
        return response

    def _step(self, text: str) -> None:
        self.state_text = text
        self.state_pub.publish(String(data=text))
        self.get_logger().info(f"step: {text}")

    def _abort(self, err: CycleError) -> None:
        """Stop safely: stopL, laser off, gripper left as it is; the next move needs a new request."""
        self.last_error = str(err)
        self.get_logger().error(f"cycle aborted at {err}")
        if self.robot.connected:
            try:
                if self.robot.state().program_running:
                    self.robot.control("stopL", 2.0)
            except URError as stop_err:
                self.get_logger().error(f"stopL after the fault failed: {stop_err}")
        self.robot.kill()  # after any fault the next request builds every ur_rtde interface anew
        if self.laser is not None:
            try:
                self.laser.set(False)
            except LaserError as laser_err:
                self.get_logger().error(f"laser could not be switched off: {laser_err}")
        self._step(f"fault at {err.step}: {err.reason}")

    # ---- robot ------------------------------------------------------------------------------------------
    def _ready_robot(self) -> None:
        """Connect (rebuilding after faults), power on, release brakes, start control; state checked."""
        step = "robot"
        try:
            if self.robot.connected and not self.robot.state().link_ok:
                self.robot.kill()  # a link ur_rtde is reconnecting by itself: rebuild instead
            if not self.robot.connected:
                self.robot.connect(control=False)
            state = self.robot.state()
            if state.emergency_stopped:
                raise CycleError(step, "emergency stop: release it on the robot, then power on")
            if state.protective_stopped:
                raise CycleError(step, "protective stop: inspect the cell, then call ~/recover")
            if state.robot_mode != ROBOT_RUNNING:
                self.robot.dashboard("closeSafetyPopup")
                self.robot.dashboard("powerOn")
                self.robot.dashboard("brakeRelease")
                deadline = time.monotonic() + 15.0
                while self.robot.state().robot_mode != ROBOT_RUNNING:
                    if time.monotonic() > deadline:
                        raise CycleError(step, "robot did not reach RUNNING within 15 s after power on")
                    time.sleep(0.1)
            if not self.robot.state().program_running:
                self.robot.start_control()
                self.robot.control("setTcp", list(self.p["tcp"]))
        except URError as err:
            self.robot.kill()
            raise CycleError(step, str(err)) from None

    def _move(self, step: str, target: np.ndarray) -> None:
        """A linear move to base_T_tcp ``target``, supervised; CycleError on any doubt."""
        if self.p["dry_run"]:
            return
        try:
            start = np.array(self.robot.state().tcp_pose)
            goal = to_pose_vector(target)
            if not self.robot.control("moveL", goal.tolist(), self.p["speed"], self.p["acceleration"], True):
                raise CycleError(step, "the robot refused the move (program stopped or protective stop)")
            length = float(np.linalg.norm(goal[:3] - start[:3]))
            deadline = time.monotonic() + length / self.p["speed"] + 1.0 + self.p["move_timeout_margin_s"]
            time.sleep(POLL_S)
            while True:
                state = self.robot.state()
                if state.protective_stopped or state.emergency_stopped:
                    raise CycleError(step, "protective or emergency stop during the move")
                if not state.program_running:
                    raise CycleError(step, "the robot program stopped during the move")
                if self.robot.control("getAsyncOperationProgress") < 0:
                    break
                if time.monotonic() > deadline:
                    raise CycleError(step, "the move did not finish in time")
                time.sleep(POLL_S)
            reached = from_pose_vector(self.robot.state().tcp_pose)
            if np.linalg.norm(reached[:3, 3] - target[:3, 3]) > 0.001:
                raise CycleError(step, f"the arm stopped {1000 * np.linalg.norm(reached[:3, 3] - target[:3, 3]):.1f} "
                                 "mm from the target")
        except URError as err:
            raise CycleError(step, str(err)) from None

    def _gripper(self, close: bool) -> None:
        step = "close gripper" if close else "open gripper"
        if self.p["dry_run"]:
            return
        try:
            self.robot.io("setStandardDigitalOut", self.p["gripper_output"], close)
            time.sleep(self.p["gripper_wait_s"])  # the jaws' travel
            deadline = time.monotonic() + GRIPPER_CONFIRM_S
            while self.robot.state().digital_out[self.p["gripper_output"]] != close:
                if time.monotonic() > deadline:
                    raise CycleError(step, f"the gripper output did not change within {GRIPPER_CONFIRM_S} s")
                time.sleep(POLL_S)
        except URError as err:
            raise CycleError(step, str(err)) from None

    def _laser(self, on: bool) -> None:
        if self.laser is None:
            return
        try:
            self.laser.set(on)
        except LaserError as err:
            raise CycleError("laser on" if on else "laser off", str(err)) from None

    # ---- geometry ---------------------------------------------------------------------------------------
    def _settings(self) -> PickSettings:
        return PickSettings(expected_position=np.array(self.p["expected_face_position"]),
                            expected_normal=np.array(self.p["expected_face_normal"]),
                            max_offset=self.p["max_offset_m"], max_tilt_deg=self.p["max_tilt_deg"],
                            approach=self.p["approach_m"], grasp_depth=self.p["grasp_depth_m"], lift=self.p["lift_m"],
                            workspace_min=tuple(self.p["workspace_min"]), workspace_max=tuple(self.p["workspace_max"]))

    def view_pose(self) -> np.ndarray:
        """base_T_tcp to measure from: the parameter, or the expected face at the rig's working point."""
        if self.p["view_pose"] is not None:
            return from_pose_vector(self.p["view_pose"])
        target = target_frame(self.p["expected_face_position"], self.p["expected_face_normal"])
        return tcp_seeing(self.rig, self.tcp_T_camera, target, self.p["working_distance"])

    def overview_poses(self) -> list[np.ndarray]:
        """base_T_tcp of the coarse search, tried in turn.

        The parameter, or the expected face seen from above and aside: tilted toward the robot, turned by
        each of ``overview_azimuths_deg``.
        """
        if self.p["overview_pose"] is not None:
            return [from_pose_vector(self.p["overview_pose"])]
        position, normal = self.p["expected_face_position"], self.p["expected_face_normal"]
        return [tcp_seeing(self.rig, self.tcp_T_camera,
                           target_frame(position, overview_direction(position, normal, self.p["overview_tilt_deg"],
                                                                     azimuth)), self.p["overview_distance"])
                for azimuth in self.p["overview_azimuths_deg"]]

    def _call(self, client, step: str, timeout: float) -> tuple[dict, np.ndarray]:
        """A Trigger call made while the arm stands still: (answer JSON, base_T_tcp at the call).

        CycleError when the service is missing, slow or the arm moved; the answer may still say ``ok: false``.
        """
        if not client.wait_for_service(timeout_sec=5.0):
            raise CycleError(step, f"service {client.srv_name} not available")
        try:
            before = from_pose_vector(self.robot.state().tcp_pose)
        except URError as err:
            raise CycleError(step, str(err)) from None
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise CycleError(step, f"no answer from {client.srv_name} within {timeout} s")
        answer = future.result()
        result = json.loads(answer.message) if answer.message.startswith("{") else {"error": answer.message}
        if not answer.success:
            result["ok"] = False
        try:
            after = from_pose_vector(self.robot.state().tcp_pose)
        except URError as err:
            raise CycleError(step, str(err)) from None
        if np.linalg.norm(after[:3, 3] - before[:3, 3]) > 2e-4:
            raise CycleError(step, f"the arm moved during the {step}")
        return result, before

    def _measure(self) -> tuple[np.ndarray, dict]:
        """base_T_face from a fresh measurement at the current (still) TCP pose."""
        result, base_T_tcp = self._call(self.measure_client, "measure", self.p["measure_timeout_s"])
        if not result.get("ok"):
            raise MeasurementRefused("measure", f"measurement refused: {result.get('error', 'no reason given')}")
        camera_T_face = face_transform(np.array(result["position"]), np.array(result["normal"]))
        base_T_face = face_in_base(base_T_tcp, self.tcp_T_camera, camera_T_face)
        self.pose_pub.publish(face_pose(base_T_face[:3, 3], base_T_face[:3, 2],
                                        Header(stamp=self.get_clock().now().to_msg(), frame_id="base")))
        return base_T_face, result

    def _recognize(self, why: str) -> tuple[np.ndarray, dict]:
        """base_T_face of the recognised part nearest the expected position, inside the search range.

        CoarseMiss when nothing usable was recognised (another overview may find it); CycleError on faults.
        """
        step = "recognize"
        try:
            result, base_T_tcp = self._call(self.recognize_client, step, self.p["recognize_timeout_s"])
        except CycleError as err:
            raise CycleError(step, f"{why}; coarse search failed: {err.reason}") from None
        if not result.get("ok"):
            raise CoarseMiss(step, f"coarse search found nothing: {result.get('error', 'no reason given')}")
        found = []
        for obj in result.get("objects", []):
            position, normal = np.array(obj["position"], dtype=float), np.array(obj["normal"], dtype=float)
            if np.all(np.isfinite(position)) and np.all(np.isfinite(normal)) and np.linalg.norm(normal) > 0.5:
                found.append((face_in_base(base_T_tcp, self.tcp_T_camera, face_transform(position, normal)), obj))
        if not found:
            raise CoarseMiss(step, "coarse search: no usable pose in the recognizer's answer")
        expected = np.array(self.p["expected_face_position"])
        base_T_face, obj = min(found, key=lambda f: float(np.linalg.norm(f[0][:3, 3] - expected)))
        try:
            self._check_search_range(base_T_face)
        except PickRefused as err:
            raise CoarseMiss(step, f"the nearest recognised {obj.get('part', 'part')} is {err}") from None
        return base_T_face, {"part": obj.get("part"), "face_pose_base": to_pose_vector(base_T_face).tolist(),
                             "fitness": obj.get("fitness")}

    def _coarse_search(self, why: str) -> tuple[np.ndarray, dict]:
        """Recognise from each overview pose in turn until a part in the search range is found."""
        misses = []
        for k, overview in enumerate(self.overview_poses()):
            name = "overview pose" if k == 0 else f"overview pose {k + 1}"
            try:
                self._check((name, overview))
            except CycleError as err:  # this overview cannot be reached from here: the next one may be
                misses.append(err.reason)
                self.get_logger().warning(f"{misses[-1]}")
                continue
            self._step(f"move to {name}")
            self._move(f"move to {name}", overview)
            self._step("recognize")
            try:
                return self._recognize(why)
            except CoarseMiss as miss:
                misses.append(f"{name}: {miss.reason}")
                self.get_logger().warning(f"{misses[-1]}")
        raise CycleError("recognize", f"{why}; " + "; ".join(misses))

    def _locate(self) -> tuple[np.ndarray, dict, np.ndarray, PickSettings, dict | None]:
        """Measure at the view pose; when the part is not measurable there, coarse to fine.

        Returns (base_T_face, locator result, the view it was measured from, the settings it is validated
        against, the coarse search's result or None). Coarse to fine: recognise from the overview poses, move
        the rig over the recognised part, measure again (and once more centred on that measurement when it
        lies outside the detection range around the coarse pose); the measurement must lie in the detection
        range around the pose it was measured over and in the search range around the expected one.
        """
        settings = self._settings()
        view = self.view_pose()
        self._check(("view pose", view))
        self._step("move to view pose")
        self._move("move to view pose", view)
        try:
            base_T_face, result = self._laser_measure()
        except MeasurementRefused as err:
            if self.recognize_client is None:
                raise
            why = err.reason
        else:
            try:
                check_detection_range(base_T_face, settings)
                return base_T_face, result, view, settings, None
            except PickRefused as err:
                if self.recognize_client is None:  # reported as measured; a pick refuses it when planning
                    return base_T_face, result, view, settings, None
                why = str(err)
        self.get_logger().warning(f"{why}: coarse search from the overview pose")
        coarse, coarse_info = self._coarse_search(why)
        base_T_face, result, view, settings = self._measure_over(coarse, settings, "move over the part")
        try:
            check_detection_range(base_T_face, settings)
        except PickRefused as err:  # a coarse pose off by more than the range: centre on the measurement, once
            self.get_logger().warning(f"{err}: measuring again centred on the measured part")
            base_T_face, result, view, settings = self._measure_over(base_T_face, settings, "re-centre")
        return base_T_face, result, view, settings, coarse_info

    def _measure_over(self, guess: np.ndarray, settings: PickSettings,
                      step: str) -> tuple[np.ndarray, dict, np.ndarray, PickSettings]:
        """Move the rig over a face guess (base_T_face) and measure: (face, result, view, settings around the guess).

        The guess and the measurement must lie in the search range.
        """
        try:
            self._check_search_range(guess)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        view = tcp_seeing(self.rig, self.tcp_T_camera, target_frame(guess[:3, 3], guess[:3, 2]),
                          self.p["working_distance"])
        self._check((step, view))
        self._step(step)
        self._move(step, view)
        base_T_face, result = self._laser_measure()
        try:
            self._check_search_range(base_T_face)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        settings = dataclasses.replace(settings, expected_position=guess[:3, 3], expected_normal=guess[:3, 2])
        return base_T_face, result, view, settings

    def _check_search_range(self, base_T_face: np.ndarray) -> None:
        """PickRefused when a face is farther from the expected pose than the coarse search may look."""
        check_range(base_T_face, np.array(self.p["expected_face_position"]), np.array(self.p["expected_face_normal"]),
                    self.p["search_radius_m"], self.p["search_tilt_deg"], "search range")

    # ---- actions ----------------------------------------------------------------------------------------
    def measure_in_base(self) -> dict:
        """Move to the view pose, measure with the laser on, report the face pose in base."""
        start = time.monotonic()
        self._ready_robot()
        base_T_face, result, _, _, coarse = self._locate()
        self._step("idle")
        return {"ok": True, "face_pose_base": to_pose_vector(base_T_face).tolist(), "camera_result": result,
                "coarse": coarse, "time_s": time.monotonic() - start}

    def _check(self, *route: tuple[str, np.ndarray]) -> None:
        """Every straight segment of ``route`` (named TCP poses, from the current pose) inside the limits."""
        try:
            q = np.array(self.robot.state().q)
            check_motion(self.arm, list(route), q, self._settings())
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        except URError as err:
            raise CycleError("validate", str(err)) from None

    def _laser_measure(self) -> tuple[np.ndarray, dict]:
        self._step("laser on")
        self._laser(True)
        try:
            time.sleep(self.p["settle_s"])
            self._step("measure")
            return self._measure()
        finally:
            self._laser(False)

    def pick(self) -> dict:
        """One full cycle: view, measure, validate, pre-grasp, grasp, close, lift, place, release, back."""
        start = time.monotonic()
        self._ready_robot()
        base_T_face, result, view, settings, coarse = self._locate()
        self._step("validate")
        doubt = self._doubt(result)
        if doubt:  # once more, centred on what was measured; picked only if that one is trusted
            try:
                self._check_search_range(base_T_face)
            except PickRefused:
                raise CycleError("validate", f"{doubt}; not picked") from None
            self.get_logger().warning(f"{doubt}: measuring once more, centred on it")
            base_T_face, result, view, _ = self._measure_over(base_T_face, settings, "re-measure")
            self._step("validate")
            doubt = self._doubt(result)
            if doubt:
                raise CycleError("validate", f"{doubt} (measured twice); not picked")
        try:
            waypoints = plan(base_T_face, view, settings)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        place = from_pose_vector(self.p["place_pose"])
        above = place.copy()
        above[:3, 3] += np.array([0.0, 0.0, self.p["lift_m"]])
        route = [("pre_grasp", waypoints["pre_grasp"]), ("grasp", waypoints["grasp"]), ("lift", waypoints["lift"]),
                 ("above place", above), ("place", place), ("leave place", above), ("back to view", view)]
        self._check(*route)
        for name, target in route[:2]:
            self._step(name)
            self._move(name, target)
        self._step("close gripper")
        self._gripper(True)
        for name, target in route[2:5]:
            self._step(name)
            self._move(name, target)
        self._step("open gripper")
        self._gripper(False)
        for name, target in route[5:]:
            self._step(name)
            self._move(name, target)
        self.last_cycle_s = time.monotonic() - start
        self._step("idle")
        return {"ok": True, "part": result.get("part"), "face_pose_base": to_pose_vector(base_T_face).tolist(),
                "commanded": {name: to_pose_vector(t).tolist() for name, t in route},
                "camera_result": {k: result[k] for k in ("position", "normal", "radius", "stamp") if k in result},
                "coarse": coarse, "cycle_s": self.last_cycle_s, "dry_run": self.p["dry_run"]}

    def _doubt(self, result: dict) -> str:
        """Why a measurement is too doubtful to pick ('' when its quality score reaches min_score)."""
        quality = result.get("quality") or {}
        score = quality.get("score")
        scored = isinstance(score, (int, float))
        if scored and score >= self.p["min_score"]:
            return ""
        flags = ", ".join(quality.get("flags") or []) or "none"
        shown = f"{score:.2f}" if scored else "missing"
        return f"doubtful measurement: quality score {shown} below min_score {self.p['min_score']} (flags: {flags})"

    def recover(self) -> dict:
        """Explicit recovery after a fault: unlock a protective stop and restart the control script."""
        try:
            if not self.robot.connected:
                self.robot.connect(control=False)
            if self.robot.state().protective_stopped:
                self.robot.dashboard("unlockProtectiveStop")
                self.robot.dashboard("closeSafetyPopup")
            self.robot.kill()  # a fresh link: ur_rtde's own reconnect is not trusted after faults
        except URError as err:
            raise CycleError("recover", str(err)) from None
        self._ready_robot()
        self._step("idle")
        return {"ok": True, "state": self.robot.state().__dict__}

    # ---- diagnostics ------------------------------------------------------------------------------------
    def _diagnostics(self) -> None:
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: pick cell",
                                  hardware_id=self.p["robot_host"])
        values = {"state": self.state_text, "last_cycle_s": f"{self.last_cycle_s:.2f}", "last_error": self.last_error,
                  "robot_link": "up" if self.robot.connected else "down",
                  "laser": "none" if self.laser is None else LASER_STATES[self.laser.state]}
        if self.robot.connected:
            try:
                state = self.robot.state()
                values.update(robot_mode=state.robot_mode, safety_mode=state.safety_mode,
                              program_running=state.program_running)
            except URError as err:
                values["robot_link"] = f"error: {err}"
        status.level = DiagnosticStatus.WARN if self.state_text.startswith("fault") else DiagnosticStatus.OK
        status.message = self.state_text
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.diag_pub.publish(DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))

    def close(self) -> None:
        """Laser off, robot link closed."""
        if self.laser is not None:
            with contextlib.suppress(LaserError):
                self.laser.set(False)
            self.laser.close()
        self.robot.close()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``grasp``."""
    return run(Grasp, "grasp", __doc__, parameter_table(), args)

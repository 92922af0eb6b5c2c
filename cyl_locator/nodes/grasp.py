"""grasp: measures the part with the locator and picks it with a UR arm (ur_rtde), the laser on a serial line.

Services: ``~/pick`` (std_srvs/Trigger, one full cycle; the JSON result in ``message``), ``~/pick_part``
(cyl_locator_interfaces/Pick, the same cycle, typed), ``~/measure_in_base`` (measure only), ``~/recover``
(a person's restart after a fault: unlock the protective stop, restart the control script) and
``~/recover_arm`` (cyl_locator_interfaces/Recover, the same, typed; with ``power_on`` it also powers the
arm on and releases its brakes, only with ``allow_remote_power_on``). Nothing else powers the arm on,
releases its brakes or unlocks a stop: a pick on a stopped robot is refused. Every motion runs under the
controller's RTDE watchdog (``watchdog_hz``): if this node stops kicking it, the arm stops. With a grip
sensor (``grip_sensor``) a missed grasp opens the gripper and retreats, a slip during the lift stops the
arm; every pick answer says ``grasp_confirmed``.
Coarse to fine: when the locator finds no part at the view pose, or one outside the detection range, the
recognizer (``recognizer_service``) looks from the overview pose and the rig moves over what it found.
Topics: ``~/object_pose`` (geometry_msgs/PoseStamped, frame ``base``: the UR controller's base),
``~/state`` (std_msgs/String, the current step; transient local: a late transient-local subscriber gets
the last), ``~/face_in_base`` (PoseStamped in ``base``, stamped with the measured pair), ``/diagnostics``.
Frames: ``base`` -> ``tool0`` (flange) -> TCP (``tcp`` parameter) -> left camera optical frame (hand-eye
file); on TF ``base`` -> ``tool0`` (``/tf``, from RTDE, the controller's stamps on the ROS clock) and
``tool0`` -> the left camera (``/tf_static``), names from ``base_frame``, ``tool_frame``, ``camera_frame``.
Metres, radians; UR pose vectors are [x, y, z, rx, ry, rz].
"""

import contextlib
import json
import math
import threading
import time

import numpy as np
from builtin_interfaces.msg import Time
from cyl_locator_interfaces.srv import Pick, Recover
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from cyl_locator.calibration.handeye_file import load_handeye, tcp_mismatch
from cyl_locator.nodes.callbacks import skip_if_running
from cyl_locator.nodes.measuring_node import publish_status
from cyl_locator.nodes.messages import face_pose, stamp_time
from cyl_locator.nodes.parameters import declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, CalibrationRefusedError, file_or_design, load_rig_from
from cyl_locator.nodes.runner import run
from cyl_locator.nodes.tf_frames import DYNAMIC_QOS, publish_static, transform_stamped
from cyl_locator.nodes.typed import pick_response, recover_response
from cyl_locator.parameter_spec import Param, Unset, finite_vector, value_text
from cyl_locator.robot.arm_supervisor import ArmSupervisor, CycleError, MotionRefused
from cyl_locator.robot.controller_clock import ControllerClock
from cyl_locator.robot.grip_sensor import GRIP_SENSORS
from cyl_locator.robot.laser import LaserError, LaserProtocol, LaserSwitch, SerialSettings
from cyl_locator.robot.pick_cycle import (
    CycleEvents,
    CycleSettings,
    GraspMissed,
    PartSlipped,
    PickCycle,
    ServiceError,
)
from cyl_locator.robot.poses import from_pose_vector
from cyl_locator.robot.ur_client import URClient, URError
from cyl_locator.robot.ur_kinematics import Arm

LASER_STATES = {None: "unknown", True: "on", False: "off"}
SERVICE_WAIT_S = 5.0  # for a service to appear before a call
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)  # ~/state: the last one kept


def _angles(value: object) -> str | None:
    v = list(value)
    return None if 1 <= len(v) <= 8 and all(math.isfinite(x) for x in v) else f"needs 1 to 8 finite angles, got {v}"


def parameter_table() -> tuple[Param, ...]:
    """The grasp node's parameters (defaults as in config/grasp.yaml)."""
    return (
        Param("robot_host", "127.0.0.1", "UR controller address (RTDE 30004, dashboard 29999)", read_only=True),
        Param("watchdog_hz", 10.0, "the controller stops the arm when this node's watchdog kicks come less often "
              "than this (Hz; a crash, a freeze or a lost link stop it within 1/watchdog_hz)", low=1.0, high=125.0,
              read_only=True),
        Param("allow_remote_power_on", False, "whether ~/recover_arm with power_on may power the arm on and release "
              "its brakes (otherwise only the teach pendant does)", read_only=True),
        Param("rtde_upper_range_registers", False, "use RTDE registers 24-47 (ur_rtde's upper range): needed when "
              "a fieldbus adapter (EtherNet/IP, PROFINET, MODBUS) holds registers 0-23", read_only=True),
        Param("handeye_file", "", "hand-eye calibration (tcp_T_camera, cyl-calibrate handeye); its TCP must be the tcp "
              "parameter; empty: refused at start (see use_design_calibration)", read_only=True),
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
        Param("grip_sensor", "none", "the robot input telling that the gripper holds a part, read after closing "
              "(a miss opens the gripper and retreats) and after the lift (a slip stops the arm); none: no "
              "sensor, a grasp is never confirmed (grasp_confirmed false)", choices=GRIP_SENSORS),
        Param("grip_sensor_input", 0, "the grip sensor's input number (standard digital 0-7; tool digital, "
              "standard or tool analog 0-1)", low=0, high=7),
        Param("grip_sensor_holding_level", True, "what a digital grip sensor reads while holding a part "
              "(true: high)"),
        Param("grip_sensor_threshold", 4.0, "an analog grip sensor's threshold, in the input's unit (V or mA, as "
              "the input is configured on the robot)", low=-30.0, high=30.0),
        Param("grip_sensor_holding_above", True, "an analog grip sensor holds a part above the threshold (false: "
              "below it)"),
        Param("settle_s", 0.3, "wait after the arm stopped before measuring (s)", low=0.0, high=5.0),
        Param("laser_port", "", "serial port of the laser switch (empty: no laser control)", read_only=True),
        Param("laser_baudrate", 9600, "laser serial baud rate", low=300, high=921600, read_only=True),
        Param("laser_mode", "ascii", "laser switching: ascii protocol, or the rts / dtr line",
              choices=("ascii", "rts", "dtr"), read_only=True),
        Param("laser_timeout_s", 0.5, "laser answer timeout (s)", low=0.05, high=10.0, read_only=True),
        Param("laser_max_on_s", 60.0, "the laser is switched off once it has been on this long (s): a measurement "
              "that hangs does not leave it on", low=1.0, high=3600.0),
        Param("laser_parity", "none", "laser serial parity", choices=("none", "even", "odd"), read_only=True),
        Param("laser_on_command", "LASER ON", "ASCII command switching the laser on", read_only=True),
        Param("laser_off_command", "LASER OFF", "ASCII command switching it off", read_only=True),
        Param("laser_query_command", "LASER?", "ASCII command asking for the state", read_only=True),
        Param("laser_ack", "OK", "answer acknowledging on/off", read_only=True),
        Param("laser_state_on", "ON", "answer to the query while on", read_only=True),
        Param("laser_state_off", "OFF", "answer to the query while off", read_only=True),
        Param("laser_line_ending", "\\r\\n", "line ending of commands, with escapes (\\r, \\n)", read_only=True),
        Param("locator_service", "stereo/locator/measure", "the locator's measure service", read_only=True),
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
        Param("move_timeout_margin_s", 5.0, "a move may take this much longer than planned before it is stopped "
              "(s of the controller's clock, RTDE timestamp)", low=0.5, high=60.0),
        Param("base_frame", "base", "TF frame of the robot's base (the UR controller's base, as UR's ROS driver "
              "names it)", read_only=True),
        Param("tool_frame", "tool0", "TF frame of the flange (the parent of the hand-eye)", read_only=True),
        Param("camera_frame", "left_camera_optical_frame", "TF frame of the left camera (the hand-eye's child; "
              "the locator's frame_id)", read_only=True),
        Param("tf_rate_hz", 50.0, "rate of base -> tool_frame on /tf from the robot's RTDE state (Hz; 0: none)",
              low=0.0, high=500.0, read_only=True),
        Param("dry_run", False, "compute, validate and publish everything, but never move the arm"),
        Param("motion_enabled", False, "whether this node may move the arm at all (~/pick, ~/measure_in_base, "
              "~/recover are refused while false; a dry run moves nothing and is allowed); also needed: the "
              "controller in remote control and normal safety"),
    )


class Grasp(Node):
    """The grasp node: parameters, services and diagnostics around a :class:`PickCycle`."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("grasp", **kwargs)
        self.p = declare(self, parameter_table())
        log_parameters(self, self.p)
        warn = self.get_logger().warning
        handeye_path = file_or_design(self.p, "handeye_file", "handeye.yaml", warn)
        tcp_T_camera, handeye_meta = load_handeye(handeye_path)
        mismatch = tcp_mismatch(handeye_meta, self.p["tcp"])
        if mismatch:
            raise CalibrationRefusedError(f"hand-eye file {handeye_path}: {mismatch}")
        if "tcp" not in handeye_meta:
            warn(f"hand-eye file {handeye_path} does not record the TCP it was calibrated with: it is taken to be "
                 f"the tcp parameter {list(self.p['tcp'])} (cyl-calibrate handeye records it)")
        self.robot = URClient(self.p["robot_host"], timeout=5.0, watchdog_hz=self.p["watchdog_hz"],
                              upper_range_registers=self.p["rtde_upper_range_registers"])
        self.laser = None
        if self.p["laser_port"]:
            protocol = LaserProtocol(on=self.p["laser_on_command"], off=self.p["laser_off_command"],
                                     query=self.p["laser_query_command"], ack=self.p["laser_ack"],
                                     state_on=self.p["laser_state_on"], state_off=self.p["laser_state_off"],
                                     line_ending=self.p["laser_line_ending"].encode().decode("unicode_escape"))
            self.laser = LaserSwitch(SerialSettings(port=self.p["laser_port"], baudrate=self.p["laser_baudrate"],
                                                    parity=self.p["laser_parity"], timeout=self.p["laser_timeout_s"],
                                                    mode=self.p["laser_mode"]), protocol)
        self.state_text, self.last_cycle_s, self.last_error = "idle", float("nan"), ""
        self.missed_grasps = self.slipped_parts = 0
        self._busy = threading.Lock()
        self.pose_pub = self.create_publisher(PoseStamped, "~/object_pose", 10)
        self.face_pub = self.create_publisher(PoseStamped, "~/face_in_base", 10)
        self.state_pub = self.create_publisher(String, "~/state", LATCHED)  # a late subscriber gets the last
        self.state_pub.publish(String(data=self.state_text))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        measure = self._service(self.p["locator_service"])
        recognize = self._service(self.p["recognizer_service"]) if self.p["recognizer_service"] else None
        log = self.get_logger()
        arm = Arm(tool0_T_tcp=from_pose_vector(self.p["tcp"]))
        supervisor = ArmSupervisor(self.robot, arm, allow_power_on=self.p["allow_remote_power_on"])
        handeye_tf = transform_stamped(arm.tool0_T_tcp @ tcp_T_camera, self.p["tool_frame"], self.p["camera_frame"],
                                       self.get_clock().now().to_msg())
        self._tf_static = publish_static(self, [handeye_tf])
        self._arm_tf = ArmTransforms(self, arm, self.p) if self.p["tf_rate_hz"] > 0 else None
        self.cycle = PickCycle(supervisor,
                               load_rig_from(self.p, warn), tcp_T_camera, self.laser, measure, recognize,
                               CycleEvents(step=self._step, warning=log.warning, error=log.error, face=self._face))
        group = ReentrantCallbackGroup()  # one cycle at a time all the same: _run refuses while one runs
        for name, answer in (("~/pick", self._pick_answer), ("~/measure_in_base",
                                                                  lambda: self._run(self.cycle.measure_in_base)),
                             ("~/recover", lambda: self._run(self.cycle.recover))):
            self.create_service(Trigger, name, lambda rq, rs, answer=answer: self._serve(rs, answer()),
                                callback_group=group)
        self.create_service(Pick, "~/pick_part", lambda rq, rs: pick_response(self._pick_answer(), rs),
                            callback_group=group)
        self.create_service(Recover, "~/recover_arm", lambda rq, rs: recover_response(
            self._run(lambda s: self.cycle.recover(s, power_on=rq.power_on)), rs), callback_group=group)
        self.create_timer(1.0, skip_if_running(self._diagnostics), callback_group=ReentrantCallbackGroup())
        if self.laser is not None:
            self.create_timer(0.5, skip_if_running(self._laser_watch), callback_group=ReentrantCallbackGroup())
        handeye = "".join(f", {k}: {value_text(v)}" for k, v in handeye_meta.items())
        self.get_logger().info(f"grasp ready: robot {self.p['robot_host']}, hand-eye {handeye_path}{handeye}, "
                               f"laser {self.p['laser_port'] or 'none'}, grip sensor {self._grip_sensor_text()}, "
                               f"dry_run={value_text(self.p['dry_run'])}, "
                               f"motion_enabled={value_text(self.p['motion_enabled'])}")

    def _service(self, name: str) -> "TriggerService":
        """A Trigger service as the cycle calls it."""
        return TriggerService(self.create_client(Trigger, name, callback_group=MutuallyExclusiveCallbackGroup()))

    def _pick_answer(self) -> dict:
        """A pick's answer: the cycle's, or why it failed (``grasp_confirmed`` false)."""
        return {"grasp_confirmed": False, **self._run(self._pick)}

    def _pick(self, s: CycleSettings) -> dict:
        """One pick cycle, its missed grasps and slips counted."""
        try:
            return self.cycle.pick(s)
        except GraspMissed:
            self.missed_grasps += 1
            raise
        except PartSlipped:
            self.slipped_parts += 1
            raise

    def _run(self, action) -> dict:
        """One action with the cell to itself: its result, or the failed step and why (after a safe stop)."""
        if not self._busy.acquire(blocking=False):
            return {"ok": False, "error": "a cycle is running", "refused": True}
        try:
            result = action(CycleSettings.from_values(self.p))
            self.last_cycle_s = result.get("cycle_s", self.last_cycle_s)
            return result
        except MotionRefused as err:  # nothing was commanded: no stop, no fault state
            self.last_error = str(err)
            self.get_logger().warning(f"refused: {err}")
            return {"ok": False, "step": err.step, "error": err.reason, "refused": True}
        except CycleError as err:
            self.last_error = str(err)
            self.cycle.abort(err, dry_run=self.p["dry_run"])
            return {"ok": False, "step": err.step, "error": err.reason}
        finally:
            self._busy.release()

    @staticmethod
    def _serve(response: Trigger.Response, result: dict) -> Trigger.Response:
        response.success, response.message = bool(result["ok"]), json.dumps(result)
        return response

    def _step(self, text: str) -> None:
        self.state_text = text
        self.state_pub.publish(String(data=text))
        self.get_logger().info(f"step: {text}")

    def _face(self, base_T_face: np.ndarray, measurement: dict) -> None:
        """A face measured in base: on ~/object_pose (stamped now) and ~/face_in_base (the pair's stamp)."""
        position, normal = base_T_face[:3, 3], base_T_face[:3, 2]
        base = self.p["base_frame"]
        self.pose_pub.publish(face_pose(position, normal, Header(stamp=self.get_clock().now().to_msg(), frame_id=base)))
        stamp = measurement.get("stamp")
        if stamp:
            self.face_pub.publish(face_pose(position, normal, Header(
                stamp=Time(sec=int(stamp["sec"]), nanosec=int(stamp["nanosec"])), frame_id=base)))

    def _laser_watch(self) -> None:
        try:
            if self.laser.off_if_on_longer_than(self.p["laser_max_on_s"]):
                self.get_logger().error(f"laser switched off: on longer than laser_max_on_s "
                                        f"({self.p['laser_max_on_s']:g} s)")
        except LaserError as err:
            self.get_logger().error(f"laser on longer than laser_max_on_s, and it could not be switched off: {err}")

    def _diagnostics(self) -> None:
        values = {"state": self.state_text, "last_cycle_s": f"{self.last_cycle_s:.2f}", "last_error": self.last_error,
                  "robot_link": "up" if self.robot.connected else "down",
                  "laser": "none" if self.laser is None else LASER_STATES[self.laser.state],
                  "grip_sensor": self._grip_sensor_text(), "missed_grasps": self.missed_grasps,
                  "slipped_parts": self.slipped_parts}
        if self.robot.connected:
            try:
                state = self.robot.state()
                values.update(robot_mode=state.robot_mode, safety_mode=state.safety_mode,
                              program_running=state.program_running)
            except URError as err:
                values["robot_link"] = f"error: {err}"
        level = DiagnosticStatus.WARN if self.state_text.startswith("fault") else DiagnosticStatus.OK
        publish_status(self, self.diag_pub, "pick cell", self.p["robot_host"], level, self.state_text, values)

    def _grip_sensor_text(self) -> str:
        """The grip sensor setting as people read it, or why it is not valid."""
        try:
            return CycleSettings.from_values(self.p).sensor().describe()
        except MotionRefused as err:
            return f"invalid: {err.reason}"

    def close(self) -> None:
        """Laser off, robot link closed."""
        if self.laser is not None:
            with contextlib.suppress(LaserError):
                self.laser.set(False)
            self.laser.close()
        if self._arm_tf is not None:
            self._arm_tf.close()
        self.robot.close()


class ArmTransforms:
    """base -> tool_frame on /tf at ``tf_rate_hz`` from an RTDE reader of its own, stamped by the controller.

    Its own receive-only link: a slow or lost reader never holds up, or drops, the link the cycle moves the arm
    on. A lost reader is reconnected every RECONNECT_S. The last state read again is not published (see
    ControllerClock: a link that has died keeps giving ur_rtde's last state); when no other state has come for
    STALE_S the link is taken for lost.
    """

    RECONNECT_S = 2.0
    STALE_S = 2.0

    def __init__(self, node: Node, arm: Arm, p: dict) -> None:
        self.node, self.p = node, p
        self.reader = URClient(p["robot_host"], timeout=1.0, upper_range_registers=p["rtde_upper_range_registers"])
        self.clock = ControllerClock()
        self.tcp_T_tool0 = np.linalg.inv(arm.tool0_T_tcp)
        self._next_connect = 0.0
        self.publisher = node.create_publisher(TFMessage, "/tf", DYNAMIC_QOS)
        node.create_timer(1.0 / p["tf_rate_hz"], skip_if_running(self._tick), callback_group=ReentrantCallbackGroup())

    def _tick(self) -> None:
        try:
            if not self.reader.connected:
                if time.monotonic() < self._next_connect:
                    return
                self._next_connect = time.monotonic() + self.RECONNECT_S
                # only what /tf needs, at its rate: the controller is not asked for 500 Hz of every field
                self.reader.connect(receive_only=True, frequency=min(max(self.p["tf_rate_hz"], 1.0), 500.0),
                                    fields=("timestamp", "actual_TCP_pose"))
            pose, controller_s = self.reader.tcp_pose_stamped()
            now_ns = self.node.get_clock().now().nanoseconds
            stamp_ns = self.clock.stamp_ns(controller_s, now_ns)
            if stamp_ns is None:
                if self.clock.silent_ns(now_ns) > self.STALE_S * 1e9:
                    raise URError(f"the controller's time has not advanced for {self.STALE_S:g} s (a lost link); "
                                  "reconnecting")
                return
        except URError as err:
            self.reader.kill()
            self.node.get_logger().warning(f"/tf: no arm pose from {self.p['robot_host']}: {err}",
                                           throttle_duration_sec=10.0)
            return
        base_T_tool0 = from_pose_vector(pose) @ self.tcp_T_tool0
        self.publisher.publish(TFMessage(transforms=[transform_stamped(base_T_tool0, self.p["base_frame"],
                                                                       self.p["tool_frame"], stamp_time(stamp_ns))]))

    def close(self) -> None:
        """The reader's link closed."""
        self.reader.close()


class TriggerService:
    """A Trigger service answering JSON in ``message``, as the pick cycle calls it (see pick_cycle.Service)."""

    def __init__(self, client: Client) -> None:
        self.client = client

    def wait(self) -> None:
        """ServiceError unless the service appears within SERVICE_WAIT_S."""
        if not self.client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            raise ServiceError(f"service {self.client.srv_name} not available")

    def call(self, timeout: float) -> dict:
        """Its JSON message (or the message as ``error``), ``ok`` false unless it succeeded."""
        done = threading.Event()
        future = self.client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise ServiceError(f"no answer from {self.client.srv_name} within {timeout} s")
        answer = future.result()
        try:
            result = json.loads(answer.message)
        except ValueError:
            result = None
        result = result if isinstance(result, dict) else {"error": answer.message}
        if not answer.success:
            result["ok"] = False
        return result


def main(args: list[str] | None = None) -> int:
    """Entry point of ``grasp``."""
    return run(Grasp, "grasp", __doc__, parameter_table(), args)

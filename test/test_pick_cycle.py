"""The pick cycle alone, with in-process stand-ins for the arm, the laser and the two services (milliseconds).

The stand-in arm moves at once along the same kinematic model the cycle plans with; the stand-in locator
sees a face the test placed in base, through the hand-eye, only when it lies near the rig's working point
(the laser's reach), and the stand-in recognizer sees it from anywhere, a few millimetres off. The real
ur_rtde client, DDS and the rendered cell are in test_cell.py and test_cell_coarse.py.
"""

import re
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.arm_supervisor import AT_REST_M, ArmSupervisor, CycleError, MotionRefused
from cyl_locator.robot.laser import LaserError
from cyl_locator.robot.pick_cycle import CycleEvents, CycleSettings, GraspMissed, PickCycle, ServiceError
from cyl_locator.robot.poses import face_transform, from_pose_vector, inverse, to_pose_vector
from cyl_locator.robot.ur_client import RobotState, URError
from cyl_locator.robot.ur_kinematics import Arm

RIG = load_rig(config_file("stereo.yaml"))
TCP_T_CAMERA, _ = load_handeye(config_file("handeye.yaml"))
HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
LASER_REACH_M = 0.03  # the stand-in locator measures a face this close to the rig's working point


def defaults(**changes) -> CycleSettings:
    values = yaml.safe_load(config_file("grasp.yaml").read_text())["/**"]["ros__parameters"]
    values.update(view_pose=None, overview_pose=None, gripper_wait_s=0.0, settle_s=0.0, motion_enabled=True)
    values.update(changes)
    return CycleSettings.from_values(values)


class StandInRobot:
    """A UR link whose moves end at once (on the same kinematics), with faults on request."""

    def __init__(self, arm: Arm) -> None:
        self.arm, self.q = arm, HOME.copy()
        self.connected = False
        self.program_running = False
        self.protective_stop_at: str | None = None  # a move to this pose (by order) stops the arm
        self.protective_stopped = False
        self.emergency_stopped = False
        self.robot_mode = 7  # running; 3 power off, 5 idle (powered, brakes on)
        self.drift_during_call = False
        self.remote_control = True
        self.dashboard_mode = ""  # what the dashboard says when the state stream has not caught up ('' agrees)
        self.controller_time = time.monotonic  # the controller's clock (s)
        self.digital_out = [False] * 8
        self.part_under_jaws = True  # closing the gripper (output 0) grips a part
        self.slips_on_lift = False  # a held part falls out during the next move
        self.holding = False
        self.sensor_reads = 0
        self.moves: list[np.ndarray] = []
        self.calls: list[str] = []

    def connect(self, control: bool = True, receive_only: bool = False) -> None:
        self.connected = True

    def start_control(self) -> None:
        self.calls.append("start_control")
        self.program_running = True

    def kill(self) -> None:
        self.calls.append("kill")
        self.connected, self.program_running = False, False

    def state(self) -> RobotState:
        if not self.connected:
            raise URError("state: not connected")
        safety = 7 if self.emergency_stopped else 3 if self.protective_stopped else 1
        return RobotState(tcp_pose=to_pose_vector(self.arm.tcp(self.q)).tolist(), q=self.q.tolist(),
                          robot_mode=self.robot_mode, safety_mode=safety, protective_stopped=self.protective_stopped,
                          emergency_stopped=self.emergency_stopped, runtime_state=2, digital_out=list(self.digital_out),
                          digital_in_bits=self.holding << 16 | self.holding << 3,  # tool input 0, standard 3
                          standard_analog_in=[5.0 if self.holding else 2.5, 0.0],
                          program_running=self.program_running, link_ok=True,
                          timestamp=self.controller_time())

    def tool_analog_in(self) -> list[float]:
        self.sensor_reads += 1
        return [5.0 if self.holding else 2.5, 0.0]

    def dashboard(self, method: str, *args) -> object:
        self.calls.append(method)
        if method == "isInRemoteControl":
            return self.remote_control
        if method == "robotmode":  # the dashboard answers at once, the state stream may lag behind it
            return f"Robotmode: {self.dashboard_mode or ('RUNNING' if self.robot_mode == 7 else 'POWER_OFF')}"
        if method == "unlockProtectiveStop":
            self.protective_stopped = False
        if method == "brakeRelease" and not self.emergency_stopped:
            self.robot_mode = 7
        return "ok"

    def io(self, method: str, output: int, value: bool) -> bool:
        self.digital_out[output] = value
        if output == 0:
            self.holding = value and self.part_under_jaws
        self.calls.append(f"{method}({output}, {value})")
        return True

    def control(self, method: str, *args):
        self.calls.append(method)
        if method == "moveL":
            target = from_pose_vector(args[0])
            if self.protective_stop_at is not None and len(self.moves) == int(self.protective_stop_at):
                self.protective_stopped = True
                return True
            self.q = self.arm.solve(target, self.q)
            self.moves.append(target)
            self.holding = self.holding and not self.slips_on_lift
            return True
        if method == "getAsyncOperationProgress":
            return -1
        return True


class StandInLaser:
    def __init__(self, fail: bool = False) -> None:
        self.state, self.fail, self.switched = None, fail, []

    def set(self, on: bool) -> None:
        if self.fail and on:
            raise LaserError("no answer from the laser within 0.5 s")
        self.state = on
        self.switched.append(on)


class Scene:
    """The part's face in base and what the two services answer about it."""

    def __init__(self, robot: StandInRobot, laser: StandInLaser, base_T_face: np.ndarray) -> None:
        self.robot, self.laser, self.base_T_face = robot, laser, base_T_face
        self.scores = [0.9]  # the quality score of each measurement in turn (the last one repeats)
        self.measured = 0
        self.recognizer_offset = np.array([0.006, -0.004, 0.0])  # the coarse pose is this far off (base, m)
        self.recognized = 0
        self.service_missing = False

    def in_camera(self, base_T_face: np.ndarray) -> np.ndarray:
        base_T_tcp = from_pose_vector(self.robot.state().tcp_pose)
        return inverse(base_T_tcp @ TCP_T_CAMERA) @ base_T_face

    def measure(self, timeout: float) -> dict:
        if self.robot.drift_during_call:
            self.robot.q = self.robot.q + 0.001
        if not self.laser.state:
            return {"ok": False, "error": "no laser stripes found"}
        face = self.in_camera(self.base_T_face)
        working_point = 0.5 * (RIG.camera_centre("left") + RIG.camera_centre("right")) + 0.35 * RIG.viewing_axis()
        if np.linalg.norm(face[:3, 3] - working_point) > LASER_REACH_M:
            return {"ok": False, "error": "no cross found: the stripes miss the part"}
        score = self.scores[min(self.measured, len(self.scores) - 1)]
        self.measured += 1
        return {"ok": True, "position": face[:3, 3].tolist(), "normal": face[:3, 2].tolist(), "radius": 0.03,
                "quality": {"score": score, "flags": [] if score >= 0.5 else ["few_edge_points"]}}

    def recognize(self, timeout: float) -> dict:
        self.recognized += 1
        seen = self.base_T_face.copy()
        seen[:3, 3] += self.recognizer_offset
        face = self.in_camera(seen)
        return {"ok": True, "objects": [{"part": "bobbin", "position": face[:3, 3].tolist(),
                                         "normal": face[:3, 2].tolist(), "fitness": 0.95}]}


class StandInService:
    def __init__(self, answer, scene: Scene, name: str) -> None:
        self.call, self.scene, self.name = answer, scene, name

    def wait(self) -> None:
        if self.scene.service_missing:
            raise ServiceError(f"service {self.name} not available")


@pytest.fixture
def cell():
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, laser = StandInRobot(arm), StandInLaser()
    scene = Scene(robot, laser, face_transform([-0.447, -0.252, 0.12], [0.0, 0.0, 1.0]))
    steps, warnings = [], []
    measure = StandInService(scene.measure, scene, "/stereo/locator/measure")
    recognize = StandInService(scene.recognize, scene, "/stereo/recognizer/recognize")
    cycle = PickCycle(ArmSupervisor(robot, arm, sleep=lambda s: None), RIG, TCP_T_CAMERA, laser, measure, recognize,
                      CycleEvents(step=steps.append, warning=warnings.append), sleep=lambda s: None)
    return cycle, robot, laser, scene, steps, warnings


def grasp_error(robot: StandInRobot, scene: Scene, reply: dict) -> float:
    grasp = from_pose_vector(reply["commanded"]["grasp"])
    depth = defaults().grasp_depth_m
    return float(np.linalg.norm(grasp[:3, 3] - (scene.base_T_face[:3, 3] - depth * scene.base_T_face[:3, 2])))


def test_a_pick_grasps_the_measured_face_and_places_it(cell):
    cycle, robot, laser, scene, steps, _ = cell
    reply = cycle.pick(defaults())
    assert reply["ok"] and reply["coarse"] is None
    assert np.allclose(reply["face_pose_base"][:3], scene.base_T_face[:3, 3], atol=1e-9)
    assert grasp_error(robot, scene, reply) < 1e-9
    assert steps == ["move to view pose", "laser on", "measure", "validate", "pre_grasp", "grasp", "close gripper",
                     "lift", "above place", "place", "open gripper", "leave place", "back to view", "idle"]
    assert len(robot.moves) == 8 and np.allclose(robot.moves[-1], robot.moves[0])  # back where it measured
    assert robot.calls.index("setStandardDigitalOut(0, True)") < robot.calls.index("setStandardDigitalOut(0, False)")
    assert laser.switched == [True, False]


def test_a_part_out_of_the_lasers_reach_is_found_coarse_then_measured(cell):
    cycle, robot, _, scene, steps, warnings = cell
    scene.base_T_face = face_transform([-0.50, -0.21, 0.12], [0.0, 0.0, 1.0])  # 64 mm off the expected position
    reply = cycle.pick(defaults())
    assert reply["ok"] and reply["coarse"]["part"] == "bobbin" and scene.recognized == 1
    assert np.allclose(reply["face_pose_base"][:3], scene.base_T_face[:3, 3], atol=1e-9)
    assert grasp_error(robot, scene, reply) < 1e-9
    assert steps[:7] == ["move to view pose", "laser on", "measure", "move to overview pose", "recognize",
                         "move over the part", "laser on"]
    assert "no cross found" in warnings[0]


def test_an_unreachable_overview_is_skipped_for_the_next(cell):
    cycle, _, _, scene, steps, warnings = cell
    scene.base_T_face = face_transform([-0.50, -0.21, 0.12], [0.0, 0.0, 1.0])
    box = {"workspace_max": [-0.3, 0.8, 0.9], "place_pose": [-0.4, -0.45, 0.25, np.pi, 0.0, 0.0]}  # the first: x -0.26
    reply = cycle.pick(defaults(**box))
    assert reply["ok"]
    assert "move to overview pose 2" in steps and "move to overview pose" not in steps
    assert any(w.startswith("overview pose: the TCP would leave the workspace box") for w in warnings)


def test_no_part_in_the_search_range_stops_before_moving_toward_it(cell):
    cycle, robot, _, scene, _, _ = cell
    scene.base_T_face = face_transform([-0.30, -0.25, 0.12], [0.0, 0.0, 1.0])  # 150 mm off
    with pytest.raises(CycleError) as err:
        cycle.pick(defaults(search_radius_m=0.1))
    assert err.value.step == "recognize" and "outside the search range" in err.value.reason
    assert len(robot.moves) == 3  # view pose and the two overviews, never over the part


@pytest.mark.parametrize(("scores", "picked"), [([0.4, 0.9], True), ([0.4, 0.3], False)])
def test_a_doubtful_measurement_is_measured_once_more_and_picked_only_if_trusted(cell, scores, picked):
    cycle, robot, _, scene, steps, _ = cell
    scene.scores = scores
    if picked:
        assert cycle.pick(defaults())["ok"] and steps.count("measure") == 2 and "re-measure" in steps
    else:
        with pytest.raises(CycleError, match=r"quality score 0.30 below min_score 0.5 .*\(measured twice\)"):
            cycle.pick(defaults())
        assert "setStandardDigitalOut(0, True)" not in robot.calls


def test_a_protective_stop_mid_move_aborts_safely_then_recover_and_pick(cell):
    cycle, robot, laser, _, steps, _ = cell
    robot.protective_stop_at = "2"  # the third move: the grasp
    with pytest.raises(CycleError) as err:
        cycle.pick(defaults())
    assert (err.value.step, err.value.reason) == ("grasp", "protective or emergency stop during the move")
    cycle.abort(err.value)
    assert robot.calls[-2:] == ["stopL", "kill"] and laser.state is False
    assert steps[-1] == "fault at grasp: protective or emergency stop during the move"
    robot.protective_stop_at = None
    with pytest.raises(CycleError, match="protective stop: inspect the cell, then call ~/recover"):
        cycle.pick(defaults())
    assert cycle.recover(defaults())["ok"] and "unlockProtectiveStop" in robot.calls
    assert cycle.pick(defaults())["ok"]


@pytest.mark.parametrize(("fault", "step", "words"), [
    ("drift", "measure", "the arm moved during the measure"),
    ("service", "measure", "service /stereo/locator/measure not available"),
    ("laser", "laser on", "no answer from the laser"),
])
def test_faults_around_a_measurement_name_the_step(cell, fault, step, words):
    cycle, robot, laser, scene, _, _ = cell
    robot.drift_during_call = fault == "drift"
    scene.service_missing = fault == "service"
    laser.fail = fault == "laser"
    with pytest.raises(CycleError) as err:
        cycle.measure_in_base(defaults())
    assert err.value.step == step and words in err.value.reason
    assert len(robot.moves) == 1  # only to the view pose


def test_a_dry_run_validates_and_reports_without_moving(cell):
    cycle, robot, _, scene, _, _ = cell
    robot.connect()
    robot.q = robot.arm.solve(cycle.view_pose(defaults()), HOME)  # a dry run measures from where the arm is
    reply = cycle.pick(defaults(dry_run=True))
    assert reply["ok"] and reply["dry_run"] and robot.moves == [] and "moveL" not in robot.calls
    assert grasp_error(robot, scene, reply) < 1e-9


# what changes a robot's power, brakes, stops, program, TCP, outputs or position
TOUCHING = ("powerOn", "brakeRelease", "unlockProtectiveStop", "closeSafetyPopup", "start_control", "setTcp", "moveL",
            "stopL", "setStandardDigitalOut")


def touched(robot: StandInRobot) -> list[str]:
    return [c for c in robot.calls if c.startswith(TOUCHING)]


def test_a_dry_run_touches_nothing_on_a_powered_off_robot(cell):
    cycle, robot, _, _, _, _ = cell
    robot.robot_mode = 3  # powered off
    robot.connect()
    robot.q = robot.arm.solve(cycle.view_pose(defaults()), HOME)
    assert cycle.pick(defaults(dry_run=True))["ok"]
    cycle.abort(CycleError("validate", "a later dry run failed"), dry_run=True)
    with pytest.raises(MotionRefused, match="a dry run touches nothing"):
        cycle.recover(defaults(dry_run=True), power_on=True)
    assert touched(robot) == [] and robot.robot_mode == 3


@pytest.mark.parametrize(("fault", "words"), [
    ("power_off", "the robot is not running (robot mode 3, 7 is running): power it on and release the brakes on "
                  "the teach pendant, or call ~/recover_arm with power_on"),
    ("idle", "the robot is not running (robot mode 5"),
    ("emergency_stop", "emergency stop: release it on the robot"),
    ("protective_stop", "protective stop: inspect the cell, then call ~/recover"),
])
def test_a_pick_after_a_stop_or_power_off_is_refused_and_the_robot_left_as_it_is(cell, fault, words):
    cycle, robot, _, _, _, _ = cell
    robot.robot_mode = {"power_off": 3, "idle": 5}.get(fault, 7)
    robot.emergency_stopped = fault == "emergency_stop"
    robot.protective_stopped = fault == "protective_stop"
    for action in (cycle.pick, cycle.measure_in_base):
        with pytest.raises(MotionRefused, match=re.escape(words)):
            action(defaults())
    assert touched(robot) == [] and robot.robot_mode == {"power_off": 3, "idle": 5}.get(fault, 7)


def test_a_pick_right_after_a_power_off_is_refused_before_the_state_stream_shows_it(cell):
    cycle, robot, _, _, _, _ = cell
    robot.dashboard_mode = "POWER_OFF"  # the state stream still says running
    with pytest.raises(MotionRefused, match=re.escape("the robot is not running (the dashboard says "
                                                      "'Robotmode: POWER_OFF'): power it on")):
        cycle.pick(defaults())
    assert touched(robot) == [] and robot.moves == []


def test_power_on_only_through_recover_when_allowed_and_never_out_of_an_emergency_stop(cell):
    cycle, robot, _, _, _, _ = cell
    robot.robot_mode = 3
    with pytest.raises(MotionRefused, match="the robot is not running"):
        cycle.recover(defaults())  # without power_on: unlocks stops only
    with pytest.raises(MotionRefused, match=re.escape("remote power-on is not allowed (allow_remote_power_on: false)")):
        cycle.recover(defaults(), power_on=True)
    assert touched(robot) == [] and robot.robot_mode == 3
    cycle.arm.allow_power_on = True
    robot.emergency_stopped = True
    with pytest.raises(MotionRefused, match="emergency stop: it is never cleared remotely"):
        cycle.recover(defaults(), power_on=True)
    assert touched(robot) == []
    robot.emergency_stopped = False
    assert cycle.recover(defaults(), power_on=True)["ok"]
    assert touched(robot)[:3] == ["closeSafetyPopup", "powerOn", "brakeRelease"] and robot.robot_mode == 7
    assert cycle.pick(defaults())["ok"]


@pytest.mark.parametrize(("changes", "remote", "words"), [
    ({"motion_enabled": False}, True, "motion is disabled (motion_enabled: false)"),
    ({}, False, "in local control: switch the teach pendant to remote control"),
])
def test_the_arm_is_moved_only_when_enabled_and_in_remote_control(cell, changes, remote, words):
    cycle, robot, _, _, _, _ = cell
    robot.remote_control = remote
    for action in (cycle.pick, cycle.measure_in_base, cycle.recover):
        with pytest.raises(MotionRefused, match=re.escape(words)):
            action(defaults(**changes))
    assert robot.moves == [] and "moveL" not in robot.calls


def moving(robot: StandInRobot, now: list[float]) -> tuple[ArmSupervisor, np.ndarray]:
    """``robot`` connected and under control, its supervisor on the clock ``now`` (s; sleeping advances it), and
    a move's target 1 cm along base x from the TCP."""
    robot.connect()
    robot.start_control()
    supervisor = ArmSupervisor(robot, robot.arm, sleep=lambda s: now.__setitem__(0, now[0] + s), clock=lambda: now[0])
    target = from_pose_vector(robot.state().tcp_pose)
    target[0, 3] += 0.01
    return supervisor, target


class LaggingRobot(StandInRobot):
    """Its state link reports the pose from before a move for ``lag`` reads after the move, and it stops ``short``
    metres before the target along base x."""

    def __init__(self, arm: Arm, lag: int, short: float) -> None:
        super().__init__(arm)
        self.lag, self.short, self._stale, self._behind = lag, short, 0, None

    def control(self, method: str, *args):
        if method == "moveL":
            self._behind, self._stale = self.state(), self.lag
            target = from_pose_vector(args[0])
            target[0, 3] -= self.short
            args = (to_pose_vector(target).tolist(), *args[1:])
        return super().control(method, *args)

    def state(self) -> RobotState:
        if self._stale:
            self._stale -= 1
            return self._behind
        return super().state()


@pytest.mark.parametrize(("lag", "short", "missed_mm"), [(0, 0.0, None), (5, 0.0, None), (1000, 0.0, 10.0),
                                                         (0, 0.002, 2.0)])
def test_a_move_is_done_when_the_state_reports_the_target_within_half_a_second(lag, short, missed_mm):
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, now = LaggingRobot(arm, lag, short), [0.0]
    robot.controller_time = lambda: now[0]
    supervisor, target = moving(robot, now)
    motion = defaults().motion()
    if missed_mm is None:
        supervisor.move("approach", target, motion)
    else:
        words = f"approach: the arm stopped {missed_mm:.1f} mm from the target"
        with pytest.raises(CycleError, match=re.escape(words)):
            supervisor.move("approach", target, motion)
        assert now[0] > 0.5  # it waited for the state to catch up


class SettlingRobot(StandInRobot):
    """Its state link shows the arm still moving for ``reads`` reads after the move reports done: ``offset(k)``
    metres along base x from where it ends, at read k, on a controller clock ``now``."""

    def __init__(self, arm: Arm, now: list[float], reads: int, offset) -> None:
        super().__init__(arm)
        self.controller_time = lambda: now[0]
        self.reads, self.offset, self.read = reads, offset, None

    def control(self, method: str, *args):
        if method == "moveL":
            self.read = 0
        return super().control(method, *args)

    def state(self) -> RobotState:
        state = super().state()
        if self.read is not None and self.read < self.reads:
            moving = from_pose_vector(state.tcp_pose)
            moving[0, 3] += self.offset(self.read)
            self.read += 1
            return replace(state, tcp_pose=to_pose_vector(moving).tolist())
        return state


@pytest.mark.parametrize(("reads", "offset", "at_rest"), [
    (0, None, True),
    (8, lambda k: -0.001 * 0.5 ** k, True),  # the last millimetre of the braking
    (10**6, lambda k: 0.0005 * (-1) ** k, False)])  # a half-millimetre swing that never stops
def test_a_move_is_done_when_the_arm_is_at_rest_not_only_near_the_target(reads, offset, at_rest):
    """A measurement right after a move must see the arm still: the pick cycle refuses one that moved 0.2 mm."""
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    now = [0.0]
    robot = SettlingRobot(arm, now, reads, offset)
    supervisor, target = moving(robot, now)
    if not at_rest:
        with pytest.raises(CycleError, match="approach: the arm did not come to rest at the target"):
            supervisor.move("approach", target, defaults().motion())
        assert now[0] > 0.5
        return
    supervisor.move("approach", target, defaults().motion())
    if reads:  # what is left to move after the last read the move saw: far below the cycle's 0.2 mm
        assert abs(offset(robot.read - 1)) < 2 * AT_REST_M < 0.2e-3 / 4


class SlowRobot(StandInRobot):
    """A move that takes ``move_s`` of our clock, on a controller whose clock runs at ``rate`` of ours."""

    def __init__(self, arm: Arm, now: list[float], move_s: float, rate: float) -> None:
        super().__init__(arm)
        self.now, self.move_s, self.ends = now, move_s, None
        self.controller_time = lambda: rate * now[0]

    def control(self, method: str, *args):
        if method == "moveL":
            self.ends = self.now[0] + self.move_s
        if method == "getAsyncOperationProgress" and self.ends is not None and self.now[0] < self.ends:
            return 1
        return super().control(method, *args)


@pytest.mark.parametrize(("move_s", "rate", "done"), [(10.0, 1.0, False), (10.0, 0.25, True), (30.0, 0.0, False),
                                                     (20.0, 0.25, True), (60.0, 0.25, False)])
def test_a_move_is_timed_by_the_controllers_clock_with_a_backstop_on_ours(move_s, rate, done):
    """1 cm at 0.05 m/s with the shipped 5 s margin: 6.2 s planned; a starved simulator's clock at a quarter."""
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    now = [0.0]
    robot = SlowRobot(arm, now, move_s, rate)
    supervisor, target = moving(robot, now)
    motion = replace(defaults().motion(), speed=0.05)
    if done:
        supervisor.move("approach", target, motion)
    else:
        with pytest.raises(CycleError, match=r"approach: the move did not finish in time \(6\.2 s planned"):
            supervisor.move("approach", target, motion)


class LateStopRobot(StandInRobot):
    """A protective stop during a move that the state link shows ``lag`` reads after the move (never: -1)."""

    def __init__(self, arm: Arm, lag: int) -> None:
        super().__init__(arm)
        self.lag, self._reads = lag, None

    def state(self) -> RobotState:
        if self._reads is not None:
            self._reads += 1
            self.protective_stopped = self.lag >= 0 and self._reads > self.lag
        return super().state()


class StoppingRobot(LateStopRobot):
    """The stop ends a move's program at once."""

    def control(self, method: str, *args):
        if method == "moveL":
            self.program_running, self._reads = False, 0
            return True
        return super().control(method, *args)


@pytest.mark.parametrize(("lag", "reason"), [(0, "protective or emergency stop during the move"),
                                             (5, "protective or emergency stop during the move"),
                                             (-1, "the robot program stopped during the move")])
def test_a_stopped_program_is_reported_as_the_protective_stop_the_state_shows_later(lag, reason):
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, now = StoppingRobot(arm, lag), [0.0]
    supervisor, target = moving(robot, now)
    with pytest.raises(CycleError) as err:
        supervisor.move("approach", target, defaults().motion())
    assert err.value.reason == reason


class HaltedRobot(LateStopRobot):
    """The stop halts each move half-way and ends it on the control link; the program runs on as far as the
    state link tells."""

    def control(self, method: str, *args):
        if method == "moveL":
            target = from_pose_vector(args[0])
            target[:3, 3] = 0.5 * (target[:3, 3] + self.arm.tcp(self.q)[:3, 3])
            self._reads = 0
            args = (to_pose_vector(target).tolist(), *args[1:])
        return super().control(method, *args)


@pytest.mark.parametrize(("lag", "reason"), [(0, "protective or emergency stop during the move"),
                                             (10, "protective or emergency stop during the move"),
                                             (-1, "the arm stopped 5.0 mm from the target")])
def test_a_move_a_protective_stop_ended_short_is_reported_as_that_stop(lag, reason):
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, now = HaltedRobot(arm, lag), [0.0]
    robot.controller_time = lambda: now[0]
    supervisor, target = moving(robot, now)
    with pytest.raises(CycleError) as err:
        supervisor.move("approach", target, defaults().motion())
    assert err.value.reason == reason


@pytest.mark.parametrize("stuck", [False, True])
def test_a_gripper_output_must_be_reported_changed(stuck):
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, now = StandInRobot(arm), [0.0]
    robot.connect()
    if stuck:  # the controller takes the request but the output never changes
        robot.io = lambda method, output, value: True
    supervisor = ArmSupervisor(robot, arm, sleep=lambda s: now.__setitem__(0, now[0] + s), clock=lambda: now[0])
    if stuck:
        with pytest.raises(CycleError) as err:
            supervisor.gripper(True, 0, 0.0)
        assert str(err.value) == "close gripper: the gripper output did not change within 2.0 s"
        assert now[0] > 2.0
    else:
        supervisor.gripper(True, 0, 0.0)
        assert robot.digital_out[0]


SENSORS = {"tool_digital_input": {"grip_sensor": "tool_digital_input"},
           "standard_digital_input": {"grip_sensor": "standard_digital_input", "grip_sensor_input": 3},
           "standard_analog_input": {"grip_sensor": "standard_analog_input", "grip_sensor_threshold": 4.0},
           "tool_analog_input": {"grip_sensor": "tool_analog_input", "grip_sensor_threshold": 4.0}}


def test_without_a_grip_sensor_the_grasp_is_never_confirmed(cell):
    cycle, _, _, _, steps, _ = cell
    reply = cycle.pick(defaults())
    assert reply["ok"] and reply["grasp_confirmed"] is False and "confirm grasp" not in steps


@pytest.mark.parametrize("sensor", SENSORS)
def test_a_grip_sensor_confirms_the_grasp(cell, sensor):
    cycle, _, _, _, steps, _ = cell
    reply = cycle.pick(defaults(**SENSORS[sensor]))
    assert reply["ok"] and reply["grasp_confirmed"] is True
    assert steps[steps.index("close gripper"):steps.index("above place")] == [
        "close gripper", "confirm grasp", "lift", "check grasp"]


@pytest.mark.parametrize("sensor", SENSORS)
def test_a_missed_grasp_opens_the_gripper_and_retreats_along_the_approach(cell, sensor):
    cycle, robot, _, _, steps, warnings = cell
    robot.part_under_jaws = False
    with pytest.raises(CycleError) as err:
        cycle.pick(defaults(**SENSORS[sensor]))
    name = {"tool_digital_input": "tool digital input 0", "standard_digital_input": "standard digital input 3",
            "standard_analog_input": "standard analog input 0", "tool_analog_input": "tool analog input 0"}[sensor]
    assert err.value.step == "confirm grasp"
    assert err.value.reason == f"the grip sensor ({name}) did not report a part within 0.5 s: missed grasp"
    assert steps[-4:] == ["close gripper", "confirm grasp", "open gripper", "retreat"]
    outputs = [c for c in robot.calls if c.startswith("setStandardDigitalOut")]
    assert outputs == ["setStandardDigitalOut(0, True)", "setStandardDigitalOut(0, False)"]
    pre_grasp, grasp = robot.moves[-3], robot.moves[-2]
    assert len(robot.moves) == 4 and np.allclose(robot.moves[-1], pre_grasp)  # view, pre-grasp, grasp, back up
    assert robot.moves[-1][2, 3] - grasp[2, 3] == pytest.approx(defaults().approach_m + defaults().grasp_depth_m)
    assert not robot.digital_out[0] and any("missed grasp" in w for w in warnings)


def test_a_part_slipping_out_during_the_lift_stops_the_cycle_with_the_gripper_closed(cell):
    cycle, robot, _, _, steps, _ = cell
    robot.slips_on_lift = True
    with pytest.raises(CycleError) as err:
        cycle.pick(defaults(**SENSORS["tool_digital_input"]))
    assert (err.value.step, err.value.reason) == ("lift", "the part slipped out of the gripper during the lift")
    assert steps[-2:] == ["lift", "check grasp"] and len(robot.moves) == 4  # nothing after the lift
    cycle.abort(err.value)
    assert robot.calls[-2:] == ["stopL", "kill"] and robot.digital_out[0]  # left closed where it stopped


def test_a_dry_run_with_a_grip_sensor_reads_nothing_and_confirms_nothing(cell):
    cycle, robot, _, _, steps, _ = cell
    robot.connect()
    robot.q = robot.arm.solve(cycle.view_pose(defaults()), HOME)
    reply = cycle.pick(defaults(dry_run=True, **SENSORS["tool_analog_input"]))
    assert reply["ok"] and reply["grasp_confirmed"] is False and robot.sensor_reads == 0
    assert "confirm grasp" not in steps and touched(robot) == []


def test_a_grip_sensor_naming_no_input_is_refused_before_anything_moves(cell):
    cycle, robot, _, _, _, _ = cell
    with pytest.raises(MotionRefused, match=re.escape("grip_sensor_input 3 is not a tool digital input (0-1)")):
        cycle.pick(defaults(grip_sensor="tool_digital_input", grip_sensor_input=3))
    assert touched(robot) == []


def test_the_pick_after_a_slip_opens_the_gripper_before_it_moves(cell):
    cycle, robot, _, _, steps, _ = cell
    robot.slips_on_lift = True
    with pytest.raises(CycleError):
        cycle.pick(defaults(**SENSORS["tool_digital_input"]))
    cycle.abort(CycleError("lift", "the part slipped out of the gripper during the lift"))
    robot.slips_on_lift = False
    steps.clear()
    moves = len(robot.moves)
    reply = cycle.pick(defaults(**SENSORS["tool_digital_input"]))
    assert reply["ok"] and reply["grasp_confirmed"]
    assert steps[:2] == ["open gripper", "move to view pose"] and len(robot.moves) == moves + 8


def test_a_closed_gripper_that_still_holds_a_part_is_not_opened(cell):
    cycle, robot, _, _, _, _ = cell
    robot.digital_out[0], robot.holding = True, True  # a cycle stopped with a part in the jaws
    with pytest.raises(MotionRefused, match=r"the gripper is closed and its sensor .* reports a part: take it out"):
        cycle.pick(defaults(**SENSORS["tool_digital_input"]))
    assert robot.digital_out[0] and robot.moves == []


def test_a_missed_grasp_whose_retreat_is_stopped_says_both(cell):
    cycle, robot, _, _, _, _ = cell
    robot.part_under_jaws = False
    robot.protective_stop_at = "3"  # the fourth move: the retreat
    with pytest.raises(GraspMissed) as err:
        cycle.pick(defaults(**SENSORS["tool_digital_input"]))
    assert err.value.step == "retreat"
    assert err.value.reason.endswith("missed grasp; then protective or emergency stop during the move")
    assert not robot.digital_out[0]  # opened before the retreat


def test_a_picks_time_budget_says_what_each_step_took():
    arm = Arm(tool0_T_tcp=from_pose_vector(defaults().tcp))
    robot, laser = StandInRobot(arm), StandInLaser()
    scene = Scene(robot, laser, face_transform([-0.447, -0.252, 0.12], [0.0, 0.0, 1.0]))
    now = [100.0]  # the cycle's clock: only the settle and the measurement take time here

    def measure(timeout: float) -> dict:
        now[0] += 0.4  # the call: capture and transport, then 50 ms of the locator's own
        return {**scene.measure(timeout), "time_ms": 50.0}

    def sleep(seconds: float) -> None:
        now[0] += seconds

    cycle = PickCycle(ArmSupervisor(robot, arm, sleep=lambda s: None), RIG, TCP_T_CAMERA, laser,
                      StandInService(measure, scene, "measure"), None, sleep=sleep, clock=lambda: now[0])
    reply = cycle.pick(defaults(settle_s=0.25))
    budget = reply["time_budget"]
    assert [name for name, _ in budget["steps"]] == [
        "move to view pose", "laser on", "settle", "measure", "validate", "pre_grasp", "grasp", "close gripper",
        "lift", "above place", "place", "open gripper", "leave place", "back to view"]
    steps = dict(budget["steps"])
    assert steps["settle"] == pytest.approx(0.25) and steps["measure"] == pytest.approx(0.4)
    kinds = budget["by_kind"]
    assert kinds["settle"] == pytest.approx(0.25) and kinds["locate"] == pytest.approx(0.05)
    assert kinds["capture"] == pytest.approx(0.35)
    assert sum(kinds.values()) == pytest.approx(reply["cycle_s"]) == pytest.approx(0.65)

"""The UR arm as the pick cycle drives it: made ready, moved and watched, the gripper confirmed, stopped safely.

Every call reads the robot's own state back: a linear move is watched until it finished (protective or
emergency stop, a stopped program or a missed deadline end it with a reason) and the TCP is checked to
have arrived within 1 mm and come to rest (a measurement made next must see the arm still). The state
and the control link are separate RTDE connections that may disagree
for a few packages, so an arrival or the reason a program stopped is read for up to LINK_LAG_S. A gripper
output must be reported changed; a grip sensor (:class:`GripSensor`) is read for whether it holds a part.
Poses are base_T_tcp transforms (base frame, metres). Any doubt is a :class:`CycleError` naming the step.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cyl_locator.robot.grip_sensor import GripSensor
from cyl_locator.robot.pick import PickRefused, PickSettings, check_motion
from cyl_locator.robot.poses import from_pose_vector, to_pose_vector
from cyl_locator.robot.ur_client import RobotState, URClient, URError
from cyl_locator.robot.ur_kinematics import Arm

ROBOT_RUNNING = 7
SAFETY_NORMAL = 1  # RTDE safety_mode NORMAL (2 reduced, 3 protective stop, ...)
POLL_S = 0.02
GRIPPER_CONFIRM_S = 2.0  # the robot must report the changed output within this time
ARRIVAL_TOLERANCE_M = 0.001
AT_REST_M, AT_REST_S = 2e-5, 0.01  # at rest: the TCP moved less than this over at least this controller time
LINK_LAG_S = 0.5  # how long the state link may lag the control link (s)
RUNNING_WITHIN_S = 15.0  # after power on and brake release
MOVE_BACKSTOP_S = 10.0  # a move also ends at twice its time plus this much by our clock (the controller's stopped)
STOPPED_DURING_MOVE = "protective or emergency stop during the move"


class CycleError(RuntimeError):
    """A pick cycle step that failed; ``step`` names it."""

    def __init__(self, step: str, reason: str) -> None:
        super().__init__(f"{step}: {reason}")
        self.step, self.reason = step, reason


class MotionRefused(CycleError):  # noqa: N818 (an outcome, like the cycle's refusals)
    """The arm may not be moved now (motion disabled, local control, safety not normal): nothing was commanded."""


@dataclass(frozen=True)
class Motion:
    """How linear moves are made: TCP speed (m/s), acceleration (m/s²), extra time before a move is stopped (s)."""

    speed: float
    acceleration: float
    timeout_margin_s: float


def _not_running(why: str) -> str:
    """The refusal of a robot that is not running, with what to do."""
    return (f"the robot is not running ({why}): power it on and release the brakes on the teach pendant, or call "
            "~/recover_arm with power_on (needs allow_remote_power_on)")


class ArmSupervisor:
    """Drives one robot link (a URClient, or anything with its calls; URError on failure).

    Nothing here powers the arm on, releases its brakes or unlocks a stop unasked: a stopped or powered-off
    robot is refused (:class:`MotionRefused`) until a person restarts it, or :meth:`recover` is asked to
    (power-on only with ``allow_power_on``, the node's ``allow_remote_power_on``; an emergency stop never).
    ``sleep`` and ``clock`` are injectable so that tests run the cycle without waiting.
    """

    def __init__(self, robot: URClient, arm: Arm, sleep: Callable[[float], None] = time.sleep,
                 clock: Callable[[], float] = time.monotonic, allow_power_on: bool = False) -> None:
        self.robot, self.arm = robot, arm
        self._sleep, self._clock = sleep, clock
        self.allow_power_on = allow_power_on

    def ready(self, tcp: list[float], dry_run: bool = False) -> None:
        """Connect (rebuilding after faults), check that the arm may move, start control and set the TCP.

        Refused (MotionRefused, nothing commanded) unless the robot is running, not stopped, in normal safety
        and remote control (the teach pendant's choice). A dry run only connects and reads: no control
        script, no TCP, no check that would refuse (nothing will move).
        """
        step = "robot"
        try:
            if self.robot.connected and not self.robot.state().link_ok:
                self.robot.kill()  # a link ur_rtde is reconnecting by itself: rebuild instead
            if not self.robot.connected:
                self.robot.connect(control=False)
            if dry_run:
                self.robot.state()
                return
            state = self.robot.state()
            if state.emergency_stopped:
                raise MotionRefused(step, "emergency stop: release it on the robot, then power on and release the "
                                    "brakes on the teach pendant")
            if state.protective_stopped:
                raise MotionRefused(step, "protective stop: inspect the cell, then call ~/recover")
            if state.robot_mode != ROBOT_RUNNING:
                raise MotionRefused(step, _not_running(f"robot mode {state.robot_mode}, 7 is running"))
            mode = str(self.robot.dashboard("robotmode"))  # answers at once; the state stream may lag a power-off
            if not mode.strip().upper().endswith("RUNNING"):
                raise MotionRefused(step, _not_running(f"the dashboard says {mode.strip()!r}"))
            if state.safety_mode != SAFETY_NORMAL:
                raise MotionRefused(step, f"the controller's safety mode is {state.safety_mode}, not normal (1): "
                                    "clear the safety condition on the robot first")
            if not self.robot.dashboard("isInRemoteControl"):
                raise MotionRefused(step, "the controller is in local control: switch the teach pendant to remote "
                                    "control to let this node move the arm")
            if not state.program_running:
                self.robot.start_control()
                self.robot.control("setTcp", list(tcp))
        except URError as err:
            self.robot.kill()
            raise CycleError(step, str(err)) from None

    def recover(self, tcp: list[float], power_on: bool = False) -> None:
        """A person's restart after a fault: unlock a protective stop, power on if asked and allowed, ready.

        An emergency stop is never cleared from here. ``power_on`` (power on and release the brakes) only
        with ``allow_power_on``; otherwise a powered-off robot is refused as :meth:`ready` refuses it.
        """
        step = "recover"
        try:
            if not self.robot.connected:
                self.robot.connect(control=False)
            state = self.robot.state()
            if state.emergency_stopped:
                raise MotionRefused(step, "emergency stop: it is never cleared remotely; release it on the robot")
            if state.protective_stopped:
                self.robot.dashboard("unlockProtectiveStop")
                self.robot.dashboard("closeSafetyPopup")
            if power_on:
                self.power_on(step)
            self.robot.kill()  # a fresh link: ur_rtde's own reconnect is not trusted after faults
        except URError as err:
            self.robot.kill()
            raise CycleError(step, str(err)) from None
        self.ready(tcp)

    def power_on(self, step: str) -> None:
        """Power on and release the brakes when the robot is not running (asked for), wait for RUNNING.

        MotionRefused without ``allow_power_on`` or during an emergency stop; URError when the link fails.
        """
        if not self.robot.connected:
            self.robot.connect(control=False)
        state = self.robot.state()
        if state.robot_mode == ROBOT_RUNNING:
            return
        if state.emergency_stopped:
            raise MotionRefused(step, "emergency stop: it is never cleared remotely; release it on the robot")
        if not self.allow_power_on:
            raise MotionRefused(step, "remote power-on is not allowed (allow_remote_power_on: false): "
                                "power on and release the brakes on the teach pendant")
        self.robot.dashboard("closeSafetyPopup")
        self.robot.dashboard("powerOn")
        self.robot.dashboard("brakeRelease")
        deadline = self._clock() + RUNNING_WITHIN_S
        while self.robot.state().robot_mode != ROBOT_RUNNING:
            if self._clock() > deadline:
                raise CycleError(step, f"robot did not reach RUNNING within {RUNNING_WITHIN_S:.0f} s after power on")
            self._sleep(0.1)

    def state(self, step: str) -> RobotState:
        """The robot's state now (CycleError naming ``step`` when the link fails)."""
        try:
            return self.robot.state()
        except URError as err:
            raise CycleError(step, str(err)) from None

    def pose(self, step: str) -> np.ndarray:
        """base_T_tcp now."""
        return from_pose_vector(self.state(step).tcp_pose)

    def move(self, step: str, target: np.ndarray, motion: Motion) -> None:
        """A linear move to base_T_tcp ``target``, watched until it finished and arrived.

        Its time is the planned one plus ``timeout_margin_s``, by the controller's clock (a real one keeps
        time; a starved simulator's runs slow), and at most twice that plus MOVE_BACKSTOP_S by this
        process's clock (a controller whose time stopped).
        """
        try:
            first = self.robot.state()
            start = np.array(first.tcp_pose)
            goal = to_pose_vector(target)
            if not self.robot.control("moveL", goal.tolist(), motion.speed, motion.acceleration, True):
                raise CycleError(step, "the robot refused the move (program stopped or protective stop)")
            length = float(np.linalg.norm(goal[:3] - start[:3]))
            budget = length / motion.speed + 1.0 + motion.timeout_margin_s
            backstop = self._clock() + 2.0 * budget + MOVE_BACKSTOP_S
            self._sleep(POLL_S)
            while True:
                state = self.robot.state()
                if _safety_stopped(state):
                    raise CycleError(step, STOPPED_DURING_MOVE)
                if not state.program_running:
                    raise CycleError(step, self._why_stopped())
                if self.robot.control("getAsyncOperationProgress") < 0:
                    break
                if state.timestamp - first.timestamp > budget or self._clock() > backstop:
                    raise CycleError(step, f"the move did not finish in time ({budget:.1f} s planned with the margin; "
                                     f"{state.timestamp - first.timestamp:.1f} s passed on the controller)")
                self._sleep(POLL_S)
            self._arrived(step, target)
        except URError as err:
            raise CycleError(step, str(err)) from None

    def _why_stopped(self) -> str:
        """Why the program stopped during a move: a protective or emergency stop if the state link shows one."""
        stopped, _ = self._read_until(_safety_stopped, LINK_LAG_S)
        return STOPPED_DURING_MOVE if stopped else "the robot program stopped during the move"

    def _arrived(self, step: str, target: np.ndarray) -> None:
        """Return once the reported TCP is within ARRIVAL_TOLERANCE_M of ``target`` and at rest; else CycleError.

        At rest: two reads at least AT_REST_S apart by the controller's clock, less than AT_REST_M apart (a
        lagging state link shows the last millimetre of the braking as well as the stop). Read for LINK_LAG_S.
        """
        def position(state: RobotState) -> np.ndarray:
            return from_pose_vector(state.tcp_pose)[:3, 3]

        def miss(state: RobotState) -> float:
            return float(np.linalg.norm(position(state) - target[:3, 3]))

        resting: list[RobotState] = []  # the first read of the arm at its present place

        def at_rest(state: RobotState) -> bool:
            if miss(state) > ARRIVAL_TOLERANCE_M:
                resting.clear()
                return False
            if not resting or np.linalg.norm(position(state) - position(resting[0])) > AT_REST_M:
                resting[:] = [state]
            return state.timestamp - resting[0].timestamp >= AT_REST_S

        # a stop ends the move on the control link before the state link may show it: read on until it does
        arrived, state = self._read_until(lambda s: _safety_stopped(s) or at_rest(s), LINK_LAG_S)
        if _safety_stopped(state):
            raise CycleError(step, STOPPED_DURING_MOVE)
        if not arrived:
            raise CycleError(step, f"the arm stopped {1000 * miss(state):.1f} mm from the target" if
                             miss(state) > ARRIVAL_TOLERANCE_M else "the arm did not come to rest at the target")

    def _read_until(self, holds: Callable[[RobotState], bool], within_s: float) -> tuple[bool, RobotState]:
        """Read the robot's state until ``holds(state)`` or ``within_s`` passed: (held, the last state)."""
        deadline = self._clock() + within_s
        while True:
            state = self.robot.state()
            held = holds(state)
            if held or self._clock() > deadline:
                return held, state
            self._sleep(POLL_S)

    def gripper(self, close: bool, output: int, wait_s: float) -> None:
        """Set the gripper's digital output, wait for the jaws, confirm the robot reports it changed."""
        step = "close gripper" if close else "open gripper"
        try:
            self.robot.io("setStandardDigitalOut", output, close)
            self._sleep(wait_s)  # the jaws' travel
            changed, _ = self._read_until(lambda s: s.digital_out[output] == close, GRIPPER_CONFIRM_S)
            if not changed:
                raise CycleError(step, f"the gripper output did not change within {GRIPPER_CONFIRM_S} s")
        except URError as err:
            raise CycleError(step, str(err)) from None

    def holding(self, step: str, sensor: GripSensor, within_s: float) -> bool:
        """Whether the grip sensor reports a part within ``within_s`` (s; read until it does)."""
        def holds(state: RobotState) -> bool:
            tool = self.robot.tool_analog_in() if sensor.kind == "tool_analog_input" else None
            return sensor.holding(sensor.reading(state, tool))

        try:
            return self._read_until(holds, within_s)[0]
        except URError as err:
            raise CycleError(step, str(err)) from None

    def check(self, route: list[tuple[str, np.ndarray]], settings: PickSettings) -> None:
        """Every straight segment of ``route`` (named TCP poses, from the current pose) inside the limits."""
        try:
            check_motion(self.arm, route, np.array(self.robot.state().q), settings)
        except (PickRefused, URError) as err:
            raise CycleError("validate", str(err)) from None

    def stop(self) -> list[str]:
        """After a fault: stopL if a program runs, then drop the link (the next request rebuilds it).

        Returns what could not be done, for the log.
        """
        problems = []
        if self.robot.connected:
            try:
                if self.robot.state().program_running:
                    self.robot.control("stopL", 2.0)
            except URError as err:
                problems.append(f"stopL after the fault failed: {err}")
        self.robot.kill()
        return problems


def _safety_stopped(state: RobotState) -> bool:
    """Whether the robot reports a protective or an emergency stop."""
    return state.protective_stopped or state.emergency_stopped

"""The pick cycle without ROS: measure, validate, approach, grasp, lift, place, with a coarse-to-fine search.

Collaborators are injected: the arm (:class:`ArmSupervisor`), the laser switch (or None), and the
measurement and recognition services (:class:`Service`), whose answers are the locator's ``~/measure``
and the recognizer's ``~/recognize`` JSON (``ok`` false when refused). Coarse to fine: when the locator
finds no part at the view pose, or one outside the detection range, the recognizer looks from the
overview poses and the rig moves over what it found.
Frames: ``base`` -> TCP -> left camera optical frame (``tcp_T_camera``); poses are base_T_* transforms
(metres); results carry UR pose vectors [x, y, z, rx, ry, rz].
"""

import dataclasses
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.robot.arm_supervisor import ArmSupervisor, CycleError, Motion, MotionRefused
from cyl_locator.robot.grip_sensor import GripSensor, GripSensorError
from cyl_locator.robot.laser import LaserError, LaserSwitch
from cyl_locator.robot.pick import (
    PickRefused,
    PickSettings,
    check_detection_range,
    check_range,
    face_in_base,
    overview_direction,
    plan,
    target_frame,
    tcp_seeing,
)
from cyl_locator.robot.poses import face_transform, from_pose_vector, to_pose_vector

GRIP_SENSE_S = 0.5  # the grip sensor must report the part this soon after the jaws closed, and after the lift
# what each step of a cycle is spent on (a step not named here: "other"); "measure" is split into capture and locate
STEP_KINDS = {"move": ("move over the part", "re-centre", "re-measure", "pre_grasp", "grasp",
                       "lift", "back to view", "retreat"),
              "place": ("above place", "place", "leave place"),
              "settle": ("settle",), "laser": ("laser on",),
              "grip": ("open gripper", "close gripper", "confirm grasp", "check grasp"),
              "recognize": ("recognize",), "validate": ("validate",)}


class ServiceError(RuntimeError):
    """A service that is missing or did not answer in time; the message says which."""


class Service(Protocol):
    """A measuring service as the cycle calls it (ServiceError when missing or silent)."""

    def wait(self) -> None:
        """Return once the service is there."""

    def call(self, timeout: float) -> dict:
        """Its JSON answer within ``timeout`` (s); ``ok`` false when it refused."""


class MeasurementRefused(CycleError):  # noqa: N818 (an outcome, like PickRefused)
    """The locator answered but found no measurable part: a coarse search may still find it."""


class CoarseMiss(CycleError):  # noqa: N818 (an outcome)
    """The recognizer found no part in the search range from one overview pose: another one may."""


class GraspMissed(CycleError):  # noqa: N818 (an outcome)
    """The grip sensor reported no part after closing: the gripper was opened and the arm retreated."""


class PartSlipped(CycleError):  # noqa: N818 (an outcome)
    """The grip sensor lost the part during the lift."""


@dataclass(frozen=True)
class CycleSettings:
    """The grasp node's parameters the cycle uses, by the same names (base frame, metres, degrees, seconds)."""

    tcp: list[float]
    working_distance: float
    view_pose: list[float] | None
    expected_face_position: list[float]
    expected_face_normal: list[float]
    max_offset_m: float
    max_tilt_deg: float
    min_score: float
    approach_m: float
    grasp_depth_m: float
    lift_m: float
    place_pose: list[float]
    speed: float
    acceleration: float
    workspace_min: list[float]
    workspace_max: list[float]
    gripper_output: int
    gripper_wait_s: float
    grip_sensor: str
    grip_sensor_input: int
    grip_sensor_holding_level: bool
    grip_sensor_threshold: float
    grip_sensor_holding_above: bool
    settle_s: float
    measure_timeout_s: float
    recognize_timeout_s: float
    overview_pose: list[float] | None
    overview_distance: float
    overview_tilt_deg: float
    overview_azimuths_deg: list[float]
    search_radius_m: float
    search_tilt_deg: float
    move_timeout_margin_s: float
    dry_run: bool
    motion_enabled: bool

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> "CycleSettings":
        """The settings from a dict holding (at least) every field by name."""
        return cls(**{f.name: values[f.name] for f in fields(cls)})

    def pick(self) -> PickSettings:
        """The detection range, approach and workspace of the planner."""
        return PickSettings(expected_position=np.array(self.expected_face_position),
                            expected_normal=np.array(self.expected_face_normal), max_offset=self.max_offset_m,
                            max_tilt_deg=self.max_tilt_deg, approach=self.approach_m, grasp_depth=self.grasp_depth_m,
                            lift=self.lift_m, workspace_min=tuple(self.workspace_min),
                            workspace_max=tuple(self.workspace_max))

    def check_motion_allowed(self) -> None:
        """MotionRefused unless this node may move the arm (``motion_enabled``; a dry run moves nothing)."""
        if not (self.motion_enabled or self.dry_run):
            raise MotionRefused("robot", "motion is disabled (motion_enabled: false): enable it once the cell is "
                             "ready for this node to move the arm, or use dry_run")

    def sensor(self) -> GripSensor:
        """The grip sensor; MotionRefused when its setting names no input of the robot."""
        try:
            return GripSensor(self.grip_sensor, self.grip_sensor_input, self.grip_sensor_holding_level,
                              self.grip_sensor_threshold, self.grip_sensor_holding_above)
        except GripSensorError as err:
            raise MotionRefused("grip sensor", str(err)) from None

    def motion(self) -> Motion:
        """How the arm moves."""
        return Motion(self.speed, self.acceleration, self.move_timeout_margin_s)


def _ignore(*_: object) -> None:
    return None


@dataclass(frozen=True)
class CycleEvents:
    """Where the cycle reports: each step as it starts, warnings, errors, and every face measured in base."""

    step: Callable[[str], None] = _ignore
    warning: Callable[[str], None] = _ignore
    error: Callable[[str], None] = _ignore
    face: Callable[[np.ndarray, dict], None] = _ignore  # base_T_face, the locator's answer


@dataclass
class _Located:
    """A face measured in base, the locator's answer, the view it was measured from, the range it is checked in."""

    base_T_face: np.ndarray
    result: dict
    view: np.ndarray
    settings: PickSettings
    coarse: dict | None = None


class PickCycle:
    """One robot cell's cycle; one action at a time (the caller serialises them)."""

    def __init__(self, supervisor: ArmSupervisor, rig: StereoRig, tcp_T_camera: np.ndarray,
                 laser: LaserSwitch | None, measure: Service, recognize: Service | None,
                 events: CycleEvents = CycleEvents(), sleep: Callable[[float], None] = time.sleep,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.arm, self.rig, self.tcp_T_camera, self.laser = supervisor, rig, tcp_T_camera, laser
        self._measure_service, self._recognize_service = measure, recognize
        self.events = events
        self._sleep, self._clock = sleep, clock
        self._timeline: list[tuple[str, float]] = []  # (step, start) of the cycle running, from the clock
        self._locate_s = 0.0  # the locator's own time in this cycle's measurements (s)

    # ---- actions ----------------------------------------------------------------------------------------
    def pick(self, s: CycleSettings) -> dict:
        """One full cycle: view, measure, validate, pre-grasp, grasp, close, lift, place, release, back.

        With a grip sensor the grasp is confirmed after closing (else: open, retreat, :class:`GraspMissed`)
        and after the lift (else :class:`PartSlipped`); ``grasp_confirmed`` says whether it was.
        ``time_budget`` says where the cycle's time went (:meth:`time_budget`).
        """
        start = self._clock()
        self._restart_timeline()
        s.check_motion_allowed()
        sensor = s.sensor()
        self.arm.ready(s.tcp, s.dry_run)
        if not s.dry_run and self.arm.state("open gripper").digital_out[s.gripper_output]:
            # left closed by a failed cycle (a slip): never approach a part with closed jaws, never drop one
            if sensor.configured and self.arm.holding("open gripper", sensor, 0.0):
                raise MotionRefused("open gripper", f"the gripper is closed and its sensor ({sensor.name()}) "
                                    "reports a part: take it out by hand, then pick again")
            self._grip(False, s)
        found = self._locate(s)
        self._begin("validate")
        doubt = self._doubt(found.result, s)
        if doubt:  # once more, centred on what was measured; picked only if that one is trusted
            try:
                self._check_search_range(found.base_T_face, s)
            except PickRefused:
                raise CycleError("validate", f"{doubt}; not picked") from None
            self.events.warning(f"{doubt}: measuring once more, centred on it")
            again = self._measure_over(found.base_T_face, found.settings, "re-measure", s)
            found = dataclasses.replace(again, settings=found.settings, coarse=found.coarse)  # planned as before
            self._begin("validate")
            doubt = self._doubt(found.result, s)
            if doubt:
                raise CycleError("validate", f"{doubt} (measured twice); not picked")
        try:
            waypoints = plan(found.base_T_face, found.view, found.settings)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        place = from_pose_vector(s.place_pose)
        above = place.copy()
        above[:3, 3] += np.array([0.0, 0.0, s.lift_m])
        route = [("pre_grasp", waypoints["pre_grasp"]), ("grasp", waypoints["grasp"]), ("lift", waypoints["lift"]),
                 ("above place", above), ("place", place), ("leave place", above), ("back to view", found.view)]
        self.arm.check(route, s.pick())
        self._go(route[:2], s)
        self._grip(True, s)
        confirmed = self._confirm_grasp(sensor, waypoints["pre_grasp"], s)
        self._go(route[2:3], s)
        if confirmed:
            self._check_held(sensor)
        self._go(route[3:5], s)
        self._grip(False, s)
        self._go(route[5:], s)
        cycle_s = self._clock() - start
        self._begin("idle")
        budget = self.time_budget()
        result = found.result
        return {"ok": True, "part": result.get("part"), "face_pose_base": to_pose_vector(found.base_T_face).tolist(),
                "commanded": {name: to_pose_vector(t).tolist() for name, t in route},
                "camera_result": {k: result[k] for k in ("position", "normal", "radius", "stamp") if k in result},
                "coarse": found.coarse, "cycle_s": cycle_s, "dry_run": s.dry_run, "grasp_confirmed": confirmed,
                "time_budget": budget}

    def measure_in_base(self, s: CycleSettings) -> dict:
        """Move to the view pose, measure with the laser on, report the face pose in base."""
        start = self._clock()
        self._restart_timeline()
        s.check_motion_allowed()
        self.arm.ready(s.tcp, s.dry_run)
        found = self._locate(s)
        self._begin("idle")
        return {"ok": True, "face_pose_base": to_pose_vector(found.base_T_face).tolist(),
                "camera_result": found.result, "coarse": found.coarse, "time_s": self._clock() - start,
                "time_budget": self.time_budget()}

    def recover(self, s: CycleSettings, power_on: bool = False) -> dict:
        """A person's recovery after a fault: unlock a protective stop (power on if asked), restart control."""
        s.check_motion_allowed()
        if s.dry_run:
            raise MotionRefused("recover", "a dry run touches nothing on the robot (dry_run: true)")
        self.arm.recover(s.tcp, power_on)
        self._begin("idle")
        return {"ok": True, "state": self.arm.state("recover").__dict__}

    def abort(self, err: CycleError, dry_run: bool = False) -> None:
        """Stop safely after a failed step: stopL, laser off, gripper left as it is; the next move needs a request.

        After a dry run nothing on the robot is touched (nothing was commanded). After a slip the gripper
        stays closed where the lift ended: opening it there could drop what it still holds; a person looks.
        """
        self.events.error(f"cycle aborted at {err}")
        for problem in ([] if dry_run else self.arm.stop()):
            self.events.error(problem)
        if self.laser is not None:
            try:
                self.laser.set(False)
            except LaserError as laser_err:
                self.events.error(f"laser could not be switched off: {laser_err}")
        self._begin(f"fault at {err.step}: {err.reason}")

    # ---- poses ------------------------------------------------------------------------------------------
    def view_pose(self, s: CycleSettings) -> np.ndarray:
        """base_T_tcp to measure from: the parameter, or the expected face at the rig's working point."""
        if s.view_pose is not None:
            return from_pose_vector(s.view_pose)
        target = target_frame(s.expected_face_position, s.expected_face_normal)
        return tcp_seeing(self.rig, self.tcp_T_camera, target, s.working_distance)

    def overview_poses(self, s: CycleSettings) -> list[np.ndarray]:
        """base_T_tcp of the coarse search, tried in turn.

        The parameter, or the expected face seen from above and aside: tilted toward the robot, turned by
        each of ``overview_azimuths_deg``.
        """
        if s.overview_pose is not None:
            return [from_pose_vector(s.overview_pose)]
        position, normal = s.expected_face_position, s.expected_face_normal
        return [tcp_seeing(self.rig, self.tcp_T_camera,
                           target_frame(position, overview_direction(position, normal, s.overview_tilt_deg, azimuth)),
                           s.overview_distance)
                for azimuth in s.overview_azimuths_deg]

    # ---- steps ------------------------------------------------------------------------------------------
    def _begin(self, step: str, publish: bool = True) -> None:
        """A step starts (reported on ``events.step`` unless ``publish`` is false): timed until the next one."""
        self._timeline.append((step, self._clock()))
        if publish:
            self.events.step(step)

    def _restart_timeline(self) -> None:
        self._timeline, self._locate_s = [], 0.0

    def time_budget(self) -> dict:
        """Where the cycle's time went so far (s): ``steps`` in order, ``by_kind`` summed per :data:`STEP_KINDS`.

        The measurement is split into ``capture`` (the service call without the locator's own time: the
        capture, its transport, the wait) and ``locate`` (the locator's pipeline time it reported).
        """
        marks = [*self._timeline, ("end", self._clock())]
        steps = [(name, end - start) for (name, start), (_, end) in itertools.pairwise(marks) if name != "idle"]
        kind_of = {name: kind for kind, names in STEP_KINDS.items() for name in names}
        by_kind: dict[str, float] = {}
        for name, seconds in steps:
            kind = "capture" if name == "measure" else kind_of.get(name) or (
                "move" if name.startswith("move to") else "other")  # the overview poses are numbered
            by_kind[kind] = by_kind.get(kind, 0.0) + seconds
        if "capture" in by_kind:
            by_kind["locate"] = min(self._locate_s, by_kind["capture"])
            by_kind["capture"] -= by_kind["locate"]
        return {"steps": [[name, seconds] for name, seconds in steps], "by_kind": by_kind}

    def _go(self, route: list[tuple[str, np.ndarray]], s: CycleSettings) -> None:
        """Each named linear move in turn (a dry run only reports the steps)."""
        for name, target in route:
            self._begin(name)
            if not s.dry_run:
                self.arm.move(name, target, s.motion())

    def _grip(self, close: bool, s: CycleSettings) -> None:
        self._begin("close gripper" if close else "open gripper")
        if not s.dry_run:
            self.arm.gripper(close, s.gripper_output, s.gripper_wait_s)

    def _confirm_grasp(self, sensor: GripSensor, retreat: np.ndarray, s: CycleSettings) -> bool:
        """Whether the grip sensor reports the part after closing (False without one, or in a dry run).

        If it does not within GRIP_SENSE_S: the gripper opens, the arm moves back along the approach to
        ``retreat`` (the pre-grasp pose, base_T_tcp) and :class:`GraspMissed` says so.
        """
        if not sensor.configured or s.dry_run:
            return False
        step = "confirm grasp"
        self._begin(step)
        if self.arm.holding(step, sensor, GRIP_SENSE_S):
            return True
        missed = f"the grip sensor ({sensor.name()}) did not report a part within {GRIP_SENSE_S} s: missed grasp"
        self.events.warning(f"{missed}: opening the gripper and retreating")
        try:
            self._grip(False, s)
            self._go([("retreat", retreat)], s)
        except CycleError as err:
            raise GraspMissed(err.step, f"{missed}; then {err.reason}") from None
        raise GraspMissed(step, missed)

    def _check_held(self, sensor: GripSensor) -> None:
        """:class:`PartSlipped` unless the grip sensor still reports the part (after the lift)."""
        self._begin("check grasp")
        if not self.arm.holding("lift", sensor, GRIP_SENSE_S):
            raise PartSlipped("lift", "the part slipped out of the gripper during the lift")

    def _call(self, service: Service, step: str, timeout: float) -> tuple[dict, np.ndarray]:
        """A service call made while the arm stands still: (answer JSON, base_T_tcp at the call).

        CycleError when the service is missing, slow or the arm moved; the answer may still say ``ok: false``.
        """
        try:
            service.wait()
            before = self.arm.pose(step)
            result = service.call(timeout)
        except ServiceError as err:
            raise CycleError(step, str(err)) from None
        after = self.arm.pose(step)
        if np.linalg.norm(after[:3, 3] - before[:3, 3]) > 2e-4:
            raise CycleError(step, f"the arm moved during the {step}")
        return result, before

    def _laser(self, on: bool) -> None:
        if self.laser is None:
            return
        try:
            self.laser.set(on)
        except LaserError as err:
            raise CycleError("laser on" if on else "laser off", str(err)) from None

    def _laser_measure(self, s: CycleSettings) -> tuple[np.ndarray, dict]:
        """base_T_face from a fresh measurement at the current (still) TCP pose, the laser on meanwhile."""
        self._begin("laser on")
        self._laser(True)
        try:
            self._begin("settle", publish=False)
            self._sleep(s.settle_s)
            self._begin("measure")
            result, base_T_tcp = self._call(self._measure_service, "measure", s.measure_timeout_s)
            self._locate_s += float(result.get("time_ms") or 0.0) / 1000.0
            if not result.get("ok"):
                raise MeasurementRefused("measure", f"measurement refused: {result.get('error', 'no reason given')}")
            camera_T_face = face_transform(np.array(result["position"]), np.array(result["normal"]))
            base_T_face = face_in_base(base_T_tcp, self.tcp_T_camera, camera_T_face)
            self.events.face(base_T_face, result)
            return base_T_face, result
        finally:
            self._laser(False)

    def _locate(self, s: CycleSettings) -> _Located:
        """Measure at the view pose; when the part is not measurable there, coarse to fine.

        Coarse to fine: recognise from the overview poses, move the rig over the recognised part, measure
        again (and once more centred on that measurement when it lies outside the detection range around
        the coarse pose); the measurement must lie in the detection range around the pose it was measured
        over and in the search range around the expected one.
        """
        settings = s.pick()
        view = self.view_pose(s)
        self.arm.check([("view pose", view)], settings)
        self._go([("move to view pose", view)], s)
        try:
            base_T_face, result = self._laser_measure(s)
        except MeasurementRefused as err:
            if self._recognize_service is None:
                raise
            why = err.reason
        else:
            try:
                check_detection_range(base_T_face, settings)
                return _Located(base_T_face, result, view, settings)
            except PickRefused as err:
                if self._recognize_service is None:  # reported as measured; a pick refuses it when planning
                    return _Located(base_T_face, result, view, settings)
                why = str(err)
        self.events.warning(f"{why}: coarse search from the overview pose")
        coarse, coarse_info = self._coarse_search(why, s)
        found = self._measure_over(coarse, settings, "move over the part", s)
        try:
            check_detection_range(found.base_T_face, found.settings)
        except PickRefused as err:  # a coarse pose off by more than the range: centre on the measurement, once
            self.events.warning(f"{err}: measuring again centred on the measured part")
            found = self._measure_over(found.base_T_face, found.settings, "re-centre", s)
        return dataclasses.replace(found, coarse=coarse_info)

    def _measure_over(self, guess: np.ndarray, settings: PickSettings, step: str, s: CycleSettings) -> _Located:
        """Move the rig over a face guess (base_T_face) and measure there, checked in the range around the guess.

        The guess and the measurement must lie in the search range.
        """
        try:
            self._check_search_range(guess, s)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        view = tcp_seeing(self.rig, self.tcp_T_camera, target_frame(guess[:3, 3], guess[:3, 2]), s.working_distance)
        self.arm.check([(step, view)], s.pick())
        self._go([(step, view)], s)
        base_T_face, result = self._laser_measure(s)
        try:
            self._check_search_range(base_T_face, s)
        except PickRefused as err:
            raise CycleError("validate", str(err)) from None
        return _Located(base_T_face, result, view,
                        dataclasses.replace(settings, expected_position=guess[:3, 3], expected_normal=guess[:3, 2]))

    def _coarse_search(self, why: str, s: CycleSettings) -> tuple[np.ndarray, dict]:
        """Recognise from each overview pose in turn until a part in the search range is found."""
        misses = []
        for k, overview in enumerate(self.overview_poses(s)):
            name = "overview pose" if k == 0 else f"overview pose {k + 1}"
            try:
                self.arm.check([(name, overview)], s.pick())
            except CycleError as err:  # this overview cannot be reached from here: the next one may be
                misses.append(err.reason)
                self.events.warning(misses[-1])
                continue
            self._go([(f"move to {name}", overview)], s)
            self._begin("recognize")
            try:
                return self._recognize(why, s)
            except CoarseMiss as miss:
                misses.append(f"{name}: {miss.reason}")
                self.events.warning(misses[-1])
        raise CycleError("recognize", f"{why}; " + "; ".join(misses))

    def _recognize(self, why: str, s: CycleSettings) -> tuple[np.ndarray, dict]:
        """base_T_face of the recognised part nearest the expected position, inside the search range.

        CoarseMiss when nothing usable was recognised (another overview may find it); CycleError on faults.
        """
        step = "recognize"
        try:
            result, base_T_tcp = self._call(self._recognize_service, step, s.recognize_timeout_s)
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
        expected = np.array(s.expected_face_position)
        base_T_face, obj = min(found, key=lambda f: float(np.linalg.norm(f[0][:3, 3] - expected)))
        try:
            self._check_search_range(base_T_face, s)
        except PickRefused as err:
            raise CoarseMiss(step, f"the nearest recognised {obj.get('part', 'part')} is {err}") from None
        return base_T_face, {"part": obj.get("part"), "face_pose_base": to_pose_vector(base_T_face).tolist(),
                             "fitness": obj.get("fitness")}

    @staticmethod
    def _check_search_range(base_T_face: np.ndarray, s: CycleSettings) -> None:
        """PickRefused when a face is farther from the expected pose than the coarse search may look."""
        check_range(base_T_face, np.array(s.expected_face_position), np.array(s.expected_face_normal),
                    s.search_radius_m, s.search_tilt_deg, "search range")

    @staticmethod
    def _doubt(result: dict, s: CycleSettings) -> str:
        """Why a measurement is too doubtful to pick ('' when its quality score reaches min_score)."""
        quality = result.get("quality") or {}
        score = quality.get("score")
        scored = isinstance(score, (int, float))
        if scored and score >= s.min_score:
            return ""
        flags = ", ".join(quality.get("flags") or []) or "none"
        shown = f"{score:.2f}" if scored else "missing"
        return f"doubtful measurement: quality score {shown} below min_score {s.min_score} (flags: {flags})"

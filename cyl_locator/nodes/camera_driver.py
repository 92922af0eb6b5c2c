"""camera_driver: publishes synchronised stereo images and camera infos from the simulator, files or OpenCV.

Topics (relative, meant for a namespace such as ``/stereo``): ``left/image_raw``, ``right/image_raw``
(sensor_msgs/Image), ``left/camera_info``, ``right/camera_info``; one stamp for all four of a capture;
frames ``<frame_prefix>left_camera_optical_frame`` / ``...right...``. In ``sim`` mode also
``~/ground_truth`` (geometry_msgs/PoseStamped, the true face pose, same stamp). Service ``~/capture``
(std_srvs/Trigger) captures and publishes one pair (any trigger mode).
"""

import json
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from cyl_locator.calibration.boards import board_from_spec
from cyl_locator.capture.files import FileReplay
from cyl_locator.capture.opencv_camera import DeviceSettings, OpenCVStereo
from cyl_locator.capture.sim_camera import SimCamera, SimSettings, settings_in_world
from cyl_locator.nodes.image_encoding import array_to_image
from cyl_locator.nodes.messages import camera_info, face_pose
from cyl_locator.nodes.parameters import Param, declare, log_parameters
from cyl_locator.nodes.rig_parameters import CALIBRATION_PARAMS, load_rig_from
from cyl_locator.nodes.runner import run
from cyl_locator.robot.poses import from_pose_vector, inverse
from cyl_locator.robot.ur_client import URClient, URError
from cyl_locator.sim.board import render_board
from cyl_locator.sim.cell_truth import CellTruth, load_truth
from cyl_locator.sim.laser_controller import read_state_file
from cyl_locator.sim.scene import load_sim_config

SOURCES = ("sim", "files", "opencv")
TRIGGERS = ("free_run", "on_demand")


def _vector(length: int) -> Callable[[object], str | None]:
    def check(value: object) -> str | None:
        if value is None:
            return None
        v = list(value)
        if len(v) != length or not all(np.isfinite(v)):
            return f"needs {length} finite numbers, got {v}"
        return None
    return check


def parameter_table() -> tuple[Param, ...]:
    """The driver's parameters (defaults as in config/camera_driver.yaml)."""
    return (
        Param("source", "sim", "where pairs come from", choices=SOURCES, read_only=True),
        Param("trigger", "free_run", "free_run: capture at rate_hz; on_demand: only on ~/capture", choices=TRIGGERS),
        Param("rate_hz", 5.0, "capture rate in free_run (Hz)", low=0.1, high=60.0),
        *CALIBRATION_PARAMS,
        Param("frame_prefix", "", "prefix of the optical frame ids (e.g. 'cell1_')", read_only=True),
        Param("files_dir", "", "files source: folder of pairs (<dir>/<scene>/left.png, right.png)", read_only=True),
        Param("files_loop", True, "files source: start again after the last pair"),
        Param("sim.config", "", "sim source: simulator configuration (empty: the package's config/sim.yaml)",
              read_only=True),
        Param("sim.part", "", "sim source: part-table entry (empty: the first part)"),
        Param("sim.position", Parameter.Type.DOUBLE_ARRAY, "sim source: face centre [x, y, z] in the left "
              "optical frame (m); unset: the simulator's nominal pose", check=_vector(3)),
        Param("sim.normal", Parameter.Type.DOUBLE_ARRAY, "sim source: outward face normal [nx, ny, nz] (left "
              "optical frame); unset: facing the rig", check=_vector(3)),
        Param("sim.roll", 0.0, "sim source: turn of the part about its axis (rad)", low=-6.3, high=6.3),
        Param("sim.ambient", 1.0, "sim source: room light (1 = nominal)", low=0.0, high=10.0),
        Param("sim.exposure", 0.45, "sim source: exposure (255 * exposure DN for white under ambient 1)",
              low=0.01, high=10.0),
        Param("sim.seed", 0, "sim source: texture and noise seed", low=0, high=2**31 - 1),
        Param("sim.robot_host", "", "sim source, world mode: the simulated robot (cyl-ursim) whose TCP pose, read "
              "over RTDE at each capture (with sim.cell_truth: its true pose, from the world file), carries the "
              "camera (empty: poses are in the camera frame)", read_only=True),
        Param("sim.world_file", "", "sim source, world mode: cyl-ursim's world file (the part's pose in base)",
              read_only=True),
        Param("sim.tcp_T_camera", [-0.035, 0.075, -0.09, 0.0, 0.0, 0.0], "sim source, world mode: the TRUE "
              "hand-eye, left optical frame in the TCP frame as a UR pose vector (m, rad)", check=_vector(6)),
        Param("sim.cell_truth", "", "sim source, world mode: a simulated cell's hidden truth (cell_truth.json): "
              "the images are rendered with its true rig from its true camera mount on the arm's true pose "
              "(cyl-ursim --cell-truth); camera_info still comes from the calibration parameters", read_only=True),
        Param("sim.laser_on", True, "sim source: laser state when sim.laser_state_file is empty"),
        Param("sim.laser_state_file", "", "sim source: state file of the simulated laser controller "
              "(cyl-laser-sim --state-file): the stripes follow the real switch; unreadable = laser off"),
        Param("opencv.left_device", "0", "opencv source: left device index or path", read_only=True),
        Param("opencv.right_device", "1", "opencv source: right device index or path", read_only=True),
        Param("opencv.side_by_side", False, "opencv source: one device delivering left|right halves",
              read_only=True),
        Param("opencv.width", 0, "opencv source: frame width (px, 0 = device default)", low=0, high=8192,
              read_only=True),
        Param("opencv.height", 0, "opencv source: frame height (px, 0 = device default)", low=0, high=8192,
              read_only=True),
        Param("opencv.exposure", -1.0, "opencv source: CAP_PROP_EXPOSURE (device units, < 0 = default)",
              low=-1.0, high=1e6, read_only=True),
        Param("opencv.gain", -1.0, "opencv source: CAP_PROP_GAIN (device units, < 0 = default)", low=-1.0,
              high=1e6, read_only=True),
    )


class CameraDriver(Node):
    """Publishes one synchronised pair per capture (timer or service)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("camera_driver", **kwargs)
        self.p = declare(self, parameter_table(), self._on_change)
        log_parameters(self, self.p)
        self.rig = load_rig_from(self.p)
        prefix = self.p["frame_prefix"]
        self.frames = {side: f"{prefix}{side}_camera_optical_frame" for side in ("left", "right")}
        self._infos = {side: camera_info(self.rig, side, Header()) for side in ("left", "right")}  # rectification once
        self._source = self.p["source"]
        self._sim: SimCamera | None = None
        self._files: FileReplay | None = None
        self._cams: OpenCVStereo | None = None
        self._robot: URClient | None = None
        self._board_frame = 0
        self._truth: CellTruth | None = None
        if self._source == "sim":
            if self.p["sim.cell_truth"]:
                self._truth = load_truth(self.p["sim.cell_truth"])
            self._render_rig = self._truth.rig if self._truth else self.rig
            self._sim = SimCamera(load_sim_config(self.p["sim.config"] or None, rig=self._render_rig),
                                  self._sim_settings(self.p))
            if self.p["sim.robot_host"] and not self.p["sim.world_file"]:
                raise ValueError("sim.robot_host needs sim.world_file (cyl-ursim --world-file)")
            if self.p["sim.robot_host"] and self._truth is None:  # with a truth the world file has the true pose
                self._robot = URClient(self.p["sim.robot_host"])
                try:
                    self._robot.connect(receive_only=True)
                except URError as err:
                    raise OSError(f"cannot read the simulated robot: {err}") from None
        elif self._source == "files":
            if not self.p["files_dir"]:
                raise ValueError("source 'files' needs files_dir")
            self._files = FileReplay(self.p["files_dir"], loop=self.p["files_loop"])
        else:
            self._cams = OpenCVStereo(DeviceSettings(
                left=self.p["opencv.left_device"], right=self.p["opencv.right_device"],
                side_by_side=self.p["opencv.side_by_side"], width=self.p["opencv.width"],
                height=self.p["opencv.height"], exposure=self.p["opencv.exposure"], gain=self.p["opencv.gain"]))
        self._capture_lock = threading.Lock()
        self.captured = 0
        self.pub = {side: self.create_publisher(Image, f"{side}/image_raw", 5) for side in ("left", "right")}
        self.info_pub = {side: self.create_publisher(CameraInfo, f"{side}/camera_info", 5)
                         for side in ("left", "right")}
        self.truth_pub = self.create_publisher(PoseStamped, "~/ground_truth", 5) if self._sim else None
        group = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "~/capture", self._on_capture, callback_group=group)
        self._timer_group = MutuallyExclusiveCallbackGroup()
        self._timer = None
        self._set_timer(self.p["trigger"], self.p["rate_hz"])
        self.get_logger().info(f"camera_driver ready: source={self._source}, trigger={self.p['trigger']}, "
                               f"rig {self.rig.source}")

    @staticmethod
    def _sim_settings(p: dict) -> SimSettings:
        return SimSettings(part=p["sim.part"], position=tuple(p["sim.position"] or ()),
                           normal=tuple(p["sim.normal"] or ()),
                           roll=p["sim.roll"], ambient=p["sim.ambient"], exposure=p["sim.exposure"],
                           seed=p["sim.seed"])

    def _on_change(self, changed: dict) -> str | None:
        new = {**self.p, **changed}
        if self._sim is not None and any(k.startswith("sim.") for k in changed):
            try:
                self._sim.configure(self._sim_settings(new))
            except ValueError as err:
                return str(err)
        if self._files is not None and "files_loop" in changed:
            self._files.loop = changed["files_loop"]
        if "trigger" in changed or "rate_hz" in changed:
            self._set_timer(new["trigger"], new["rate_hz"])
        return None

    def _set_timer(self, trigger: str, rate_hz: float) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if trigger == "free_run":
            self._timer = self.create_timer(1.0 / rate_hz, self._on_timer, callback_group=self._timer_group)

    def _on_timer(self) -> None:
        try:
            self.capture()
        except (OSError, URError) as err:  # DeviceError included
            self.get_logger().error(f"capture failed: {err}", throttle_duration_sec=5.0)

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            stamp = self.capture()
        except (OSError, URError) as err:  # DeviceError included
            response.success, response.message = False, f"capture failed: {err}"
            return response
        if stamp is None:
            response.success, response.message = False, "no more pairs: the files source played every pair once"
        else:
            response.success, response.message = True, f"captured pair stamped {stamp.sec}.{stamp.nanosec:09d}"
        return response

    def capture(self):
        """Capture and publish one pair; returns its stamp, or None when the files source is exhausted."""
        with self._capture_lock:
            truth = None
            world = self._world() if self._sim is not None and self.p["sim.robot_host"] else None
            if world is not None and world.get("board"):  # a calibration board in the simulated cell
                stamp = self.get_clock().now().to_msg()
                left, right = self._board_images(world["board"], world["base_T_camera"])
            elif self._sim is not None:
                if world is not None:
                    self._sim.configure(self._world_settings(world))
                self._sim.prepare()  # a changed scene is rendered before the exposure instant
                # the simulated exposure happens at this instant, in the state read now
                stamp = self.get_clock().now().to_msg()
                shot = self._sim.capture(laser_on=self._laser_on())
                left, right, truth = shot.left, shot.right, shot.truth
            elif self._files is not None:
                pair = self._files.next_pair()
                if pair is None:
                    return None
                left, right, _ = pair
            else:
                left, right = self._cams.grab()
            if self._sim is None:  # a replayed pair was just read, a device frame just grabbed
                stamp = self.get_clock().now().to_msg()
            for side, image in (("left", left), ("right", right)):
                header = Header(stamp=stamp, frame_id=self.frames[side])
                info = self._infos[side]
                info.header = header
                self.info_pub[side].publish(info)
                self.pub[side].publish(array_to_image(image, header=header))
            if truth is not None and truth.get("centre") is not None:
                header = Header(stamp=stamp, frame_id=self.frames["left"])
                self.truth_pub.publish(face_pose(np.array(truth["centre"]), np.array(truth["normal"]), header))
            self.captured += 1
            return stamp

    def _world(self) -> dict:
        """cyl-ursim's world file, with the camera's pose in base now.

        With a cell truth: the arm's true pose where it last came to rest x the true mount; without: the TCP
        over RTDE x ``sim.tcp_T_camera``.
        """
        world = json.loads(Path(self.p["sim.world_file"]).read_text(encoding="utf-8"))
        if self._truth is not None:
            world["base_T_camera"] = from_pose_vector(world["true_tcp_pose"]) @ self._truth.tcp_T_camera
        else:
            world["base_T_camera"] = (from_pose_vector(self._robot.tcp_pose())
                                      @ from_pose_vector(self.p["sim.tcp_T_camera"]))
        return world

    def _board_images(self, spec: dict, base_T_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both images of the world's calibration board seen from ``base_T_camera``."""
        board = board_from_spec(spec)
        camera_T_board = inverse(base_T_camera) @ from_pose_vector(spec["pose"])
        self._board_frame += 1
        return render_board(self._render_rig, board, camera_T_board, np.random.default_rng([7, self._board_frame]))

    def _world_settings(self, world: dict) -> SimSettings:
        """The scene as the arm's camera sees it now: the part from the world file."""
        base_T_camera = world["base_T_camera"]
        part = world.get("part") or None
        face = from_pose_vector(world["face_pose"]) if world.get("face_pose") else None
        parts = self._sim.config.parts
        length = parts[part].length if part in parts else 0.1
        if self._truth is not None and part:
            length += self._truth.part_length_m.get(part, 0.0)
        return settings_in_world(self._sim_settings(self.p), base_T_camera, part, face, length)

    def _laser_on(self) -> bool:
        path = self.p["sim.laser_state_file"]
        if not path:
            return self.p["sim.laser_on"]
        try:
            return read_state_file(path)
        except (OSError, ValueError) as err:
            self.get_logger().warning(f"laser state unknown, rendering it off: {err}", throttle_duration_sec=5.0)
            return False

    def close(self) -> None:
        """Release the cameras and the robot link."""
        if self._cams is not None:
            self._cams.close()
        if self._robot is not None:
            self._robot.kill()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``camera_driver``."""
    return run(CameraDriver, "camera_driver", __doc__, parameter_table(), args)

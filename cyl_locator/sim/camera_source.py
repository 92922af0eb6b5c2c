"""The camera driver's ``sim`` source: the simulated stereo camera, alone or on the simulated cell's arm.

Alone, the part stands where the ``sim.*`` parameters put it (left optical frame). In world mode
(``sim.robot_host``) the camera rides on the arm simulator's TCP: the part's pose in base and any
calibration board come from cyl-ursim's world file, the TCP pose over RTDE (or, with a cell truth, the
arm's true pose from the world file), the stripes follow the simulated laser controller's state file.
"""

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.boards import board_from_spec
from cyl_locator.capture.pair_source import Shot
from cyl_locator.robot.poses import from_pose_vector, inverse
from cyl_locator.robot.ur_client import URClient, URError
from cyl_locator.sim.board import render_board
from cyl_locator.sim.camera import SimCamera, SimSettings, settings_in_world
from cyl_locator.sim.cell_truth import CellTruth, load_truth
from cyl_locator.sim.laser_controller import read_state_file
from cyl_locator.sim.scene import load_sim_config


def _settings(values: dict[str, Any]) -> SimSettings:
    return SimSettings(part=values["sim.part"], position=tuple(values["sim.position"] or ()),
                       normal=tuple(values["sim.normal"] or ()), roll=values["sim.roll"],
                       ambient=values["sim.ambient"], exposure=values["sim.exposure"], seed=values["sim.seed"])


class SimSource:
    """Renders the pair the driver's parameters describe; the true face comes with every capture."""

    has_ground_truth = True
    paced = False

    def __init__(self, values: dict[str, Any], rig: StereoRig, warn: Callable[[str], None]) -> None:
        self._values, self._warn = values, warn
        self._truth: CellTruth | None = load_truth(values["sim.cell_truth"]) if values["sim.cell_truth"] else None
        self._rig = self._truth.rig if self._truth else rig  # what the images are rendered with
        self._camera = SimCamera(load_sim_config(values["sim.config"] or None, rig=self._rig), _settings(values))
        self._robot: URClient | None = None
        self._board_frame = 0
        if values["sim.robot_host"] and not values["sim.world_file"]:
            raise ValueError("sim.robot_host needs sim.world_file (cyl-ursim --world-file)")
        if values["sim.robot_host"] and self._truth is None:  # with a truth the world file has the true pose
            self._robot = URClient(values["sim.robot_host"])
            try:  # now, so that the first capture does not wait for it (seconds on a busy machine)
                self._robot.connect(receive_only=True)
            except URError as err:
                warn(f"sim.robot_host: {err}; connecting again at the first capture")

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Re-validate the scene when a ``sim.*`` parameter changes."""
        if any(k.startswith("sim.") for k in changed):
            try:
                self._camera.configure(_settings(values))
            except ValueError as err:
                return str(err)
        return None

    def capture(self, now: Callable[[], Any]) -> Shot:
        """Render (if the scene changed) and expose one pair; OSError when the world cannot be read."""
        world = self._world() if self._values["sim.robot_host"] else None
        if world is not None and world.get("board"):  # a calibration board in the simulated cell
            stamp = now()
            left, right = self._board_images(world["board"], world["base_T_camera"])
            return Shot(left, right, stamp)
        if world is not None:
            self._camera.configure(self._world_settings(world))
        self._camera.prepare()  # a changed scene is rendered before the exposure instant
        stamp = now()  # the simulated exposure happens at this instant, in the state read now
        shot = self._camera.capture(laser_on=self._laser_on())
        truth = shot.truth
        face = (np.array(truth["centre"]), np.array(truth["normal"])) if truth.get("centre") is not None else None
        return Shot(shot.left, shot.right, stamp, face)

    def _world(self) -> dict:
        """cyl-ursim's world file, with the camera's pose in base now.

        With a cell truth: the arm's true pose where it last came to rest x the true mount; without: the TCP
        over RTDE x ``sim.tcp_T_camera``.
        """
        path = self._values["sim.world_file"]
        try:
            world = json.loads(Path(path).read_text(encoding="utf-8"))
            if self._truth is not None:
                world["base_T_camera"] = from_pose_vector(world["true_tcp_pose"]) @ self._truth.tcp_T_camera
            else:
                world["base_T_camera"] = (from_pose_vector(self._tcp_pose())
                                          @ from_pose_vector(self._values["sim.tcp_T_camera"]))
        except URError as err:
            raise OSError(f"cannot read the simulated robot: {err}") from None
        except (ValueError, KeyError, TypeError) as err:
            raise OSError(f"world file {path}: unusable ({err})") from None
        return world

    def _tcp_pose(self) -> list[float]:
        """The TCP over RTDE, the link rebuilt when it is down: ur_rtde's own reconnect keeps the stale pose."""
        if not self._robot.connected or not self._robot.state().link_ok:
            self._robot.connect(receive_only=True)
        return self._robot.tcp_pose()

    def _board_images(self, spec: dict, base_T_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both images of the world's calibration board seen from ``base_T_camera``."""
        board = board_from_spec(spec)
        camera_T_board = inverse(base_T_camera) @ from_pose_vector(spec["pose"])
        self._board_frame += 1
        return render_board(self._rig, board, camera_T_board, np.random.default_rng([7, self._board_frame]))

    def _world_settings(self, world: dict) -> SimSettings:
        """The scene as the arm's camera sees it now: the part from the world file."""
        part = world.get("part") or None
        face = from_pose_vector(world["face_pose"]) if world.get("face_pose") else None
        parts = self._camera.config.parts
        length = parts[part].length if part in parts else 0.1
        if self._truth is not None and part:
            length += self._truth.part_length_m.get(part, 0.0)
        return settings_in_world(_settings(self._values), world["base_T_camera"], part, face, length)

    def _laser_on(self) -> bool:
        path = self._values["sim.laser_state_file"]
        if not path:
            return self._values["sim.laser_on"]
        try:
            return read_state_file(path)
        except (OSError, ValueError) as err:
            self._warn(f"laser state unknown, rendering it off: {err}")
            return False

    def close(self) -> None:
        """Close the link to the simulated robot."""
        if self._robot is not None:
            self._robot.kill()

"""The simulated stereo camera: a scene rendered once, re-exposed with fresh noise for every capture.

Rendering a 1280x960 pair takes seconds, exposing it tens of milliseconds, so a render is cached until
the part, pose or lighting changes; exposure and the laser state only change the exposure. Poses are in
the left camera optical frame (metres).
"""

import threading
from dataclasses import dataclass, replace

import numpy as np

from cyl_locator.calibration.rig import SIDES
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scene import Pose, Scene, SimConfig
from cyl_locator.sim.truth import ground_truth


@dataclass(frozen=True)
class SimSettings:
    """What a user may change in the simulated cell; empty position/normal mean the nominal pose."""

    part: str = ""
    position: tuple[float, ...] = ()
    normal: tuple[float, ...] = ()
    roll: float = 0.0
    ambient: float = 1.0
    exposure: float | None = None
    seed: int = 0
    no_part: bool = False                       # an empty scene (laser on the background only)
    background: tuple[float, ...] = ()          # (nx, ny, nz, distance): the plane behind the part

    def scene(self, config: SimConfig) -> Scene:
        """The scene these settings describe; ValueError names a bad setting."""
        if self.part and self.part not in config.parts:
            raise ValueError(f"unknown part {self.part!r}; the part table has {', '.join(config.parts)}")
        nominal = config.nominal_pose()
        centre = np.array(self.position, dtype=float) if len(self.position) else nominal.centre
        normal = np.array(self.normal, dtype=float) if len(self.normal) else nominal.normal
        if centre.shape != (3,) or not np.all(np.isfinite(centre)) or centre[2] <= 0:
            raise ValueError(f"position must be [x, y, z] in metres with z > 0 (in front of the cameras), got "
                             f"{list(self.position)}")
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) < 1e-9:
            raise ValueError(f"normal must be a non-zero [nx, ny, nz], got {list(self.normal)}")
        if not self.ambient >= 0:
            raise ValueError(f"ambient must be >= 0, got {self.ambient}")
        template = config.template
        exposure = template.sensor.exposure if self.exposure is None else self.exposure
        if not exposure > 0:
            raise ValueError(f"exposure must be > 0, got {exposure}")
        scene = config.scene(self.part or None, Pose(centre=centre, normal=normal / np.linalg.norm(normal),
                                                     roll=self.roll), seed=self.seed)
        scene = scene.with_(lighting=replace(template.lighting, ambient=self.ambient),
                            sensor=replace(template.sensor, exposure=exposure))
        if self.background:
            nx, ny, nz, distance = self.background
            scene = scene.with_(background=replace(scene.background, normal=np.array([nx, ny, nz]),
                                                   distance=distance))
        return scene.with_(part=None) if self.no_part else scene


@dataclass
class SimCapture:
    """One simulated capture: both 8-bit images and the ground truth of the scene."""

    left: np.ndarray
    right: np.ndarray
    truth: dict


class SimCamera:
    """Thread-safe simulated stereo camera; ``capture`` renders only when the scene changed.

    The viewing rays of every pixel are computed when it is made, so that no capture waits for them.
    """

    def __init__(self, config: SimConfig, settings: SimSettings | None = None) -> None:
        self.config = config
        self._renderer = Renderer(config.rig, config.template.sensor.supersample)
        for side in SIDES:  # now (a second or so), not in the first capture
            self._renderer.pixel_rays(side)
        self._lock = threading.Lock()
        self._settings = settings or SimSettings()
        self._scene = self._settings.scene(config)
        self._cache: tuple[SimSettings, dict] | None = None
        self._frame = 0

    @property
    def settings(self) -> SimSettings:
        """The current settings."""
        return self._settings

    def configure(self, settings: SimSettings) -> None:
        """Change the scene (validated first: a bad setting raises ValueError and changes nothing)."""
        scene = settings.scene(self.config)
        with self._lock:
            self._settings, self._scene = settings, scene

    def prepare(self) -> None:
        """Render now if the scene changed (seconds), so that the next ``capture`` only exposes."""
        with self._lock:
            self._render_if_changed()

    def _render_if_changed(self) -> None:
        geometry = replace(self._settings, exposure=None)  # what the render depends on
        if self._cache is None or self._cache[0] != geometry:
            self._cache = (geometry, self._renderer.render(self._scene))

    def capture(self, laser_on: bool) -> SimCapture:
        """Expose one pair with the laser on or off; renders first if the scene changed."""
        with self._lock:
            scene = self._scene.with_(laser=replace(self._scene.laser, on=laser_on))
            self._render_if_changed()
            self._frame += 1
            left, right = expose_pair(self._cache[1], scene, frame=self._frame)
        return SimCapture(left=left, right=right, truth=ground_truth(scene, self.config.rig))


def settings_in_world(base: SimSettings, base_T_camera: np.ndarray, part: str | None,
                      base_T_face: np.ndarray | None, length: float) -> SimSettings:
    """Settings for a camera at ``base_T_camera`` seeing a part's face at ``base_T_face`` (base frame).

    The part stands on a table: the background is its face plane moved back by the part's ``length``.
    Without a part the table is where the last one stood (or 0.5 m ahead).
    """
    if base_T_face is None:
        return replace(base, no_part=True, background=(0.0, 0.0, -1.0, 0.5))
    camera_T_face = np.linalg.inv(base_T_camera) @ base_T_face
    centre, normal = camera_T_face[:3, 3], camera_T_face[:3, 2]
    distance = float(normal @ (centre - length * normal)) / float(normal[2])
    return replace(base, part=part or "", position=tuple(centre), normal=tuple(normal), no_part=False,
                   background=(*normal, distance))

"""The coarse recogniser's knowledge of each part, built from its part-table entry alone.

A part's views are rendered by a virtual pinhole depth camera looking at the part alone on its optical
axis (its face turned by a list of tilts): the points become the 3-D branch's templates, the outlines
the 2-D branch's shapes. Points and poses are in the virtual camera's optical frame (metres).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.parts import Part
from cyl_locator.recognition.part_model import FACE, cast_part
from cyl_locator.recognition.pipeline import PartShape, StereoRecognizer
from cyl_locator.recognition.recognize import Settings
from cyl_locator.recognition.silhouette_fit import Cylinder
from cyl_locator.recognition.templates import TemplateDatabase, make_template
from cyl_locator.robot.poses import axes_about

TEMPLATE_TILTS_DEG = np.arange(0.0, 65.0, 5.0)  # face tilts of the template views (a scene sees up to ~55°)
VIEW_DISTANCE = 0.75  # m from the virtual camera to the part's middle
TEMPLATE_VOXEL = 0.003  # m


@dataclass(frozen=True)
class DepthCamera:
    """Pinhole depth sensor at the frame origin looking along +z: focal length and size in pixels."""

    focal_px: float = 580.0
    width: int = 640
    height: int = 480
    noise_at_1m: float = 0.0015  # depth sigma (m) at 1 m range; scales with range squared

    def rays(self) -> np.ndarray:
        """Unit ray directions (height * width, 3), row by row."""
        u, v = np.meshgrid(np.arange(self.width) - (self.width - 1) / 2, np.arange(self.height) - (self.height - 1) / 2)
        d = np.stack([u.ravel() / self.focal_px, v.ravel() / self.focal_px, np.ones(u.size)], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def _view(part: Part, camera: DepthCamera, tilt: float, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Range along each ray (inf where the part is missed) and camera_T_part of the part turned ``tilt`` (rad)."""
    normal = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
    camera_T_part = np.eye(4)
    camera_T_part[:3, :3] = axes_about(normal)
    camera_T_part[:3, 3] = np.array([0.0, 0.0, distance]) + normal * part.length / 2
    frame = camera_T_part[:3, :3].T  # rows: the part axes
    t, surface = cast_part(frame @ -camera_T_part[:3, 3], camera.rays() @ frame.T, part)
    return np.where(surface >= FACE, t, np.inf), camera_T_part


def part_views(part: Part, camera: DepthCamera, tilts_deg: np.ndarray, distance: float = VIEW_DISTANCE,
               rng: np.random.Generator | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The part alone on the optical axis, its face turned ``tilt`` from the camera: (points, camera_T_part).

    One view per tilt is enough for a cylinder: other azimuths are rolls about the viewing axis, which the
    VFH ignores and the registration finds. Noise-free unless ``rng`` is given (the camera's range noise).
    """
    views = []
    rays = camera.rays()
    for tilt in np.deg2rad(np.asarray(tilts_deg, dtype=float)):
        t, camera_T_part = _view(part, camera, tilt, distance)
        if rng is not None:
            t = t + rng.standard_normal(len(t)) * camera.noise_at_1m * np.where(np.isfinite(t), t, 0.0) ** 2
        hit = np.isfinite(t)
        views.append((t[hit, None] * rays[hit], camera_T_part))
    return views


def part_silhouettes(part: Part, camera: DepthCamera, tilts_deg: np.ndarray = TEMPLATE_TILTS_DEG,
                     distance: float = VIEW_DISTANCE) -> list[np.ndarray]:
    """The part's outline (N, 2 pixels) seen by ``camera`` at each face tilt, for 2-D shape matching."""
    outlines = []
    for tilt in np.deg2rad(np.asarray(tilts_deg, dtype=float)):
        t, _ = _view(part, camera, tilt, distance)
        mask = np.isfinite(t).reshape(camera.height, camera.width).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outlines.append(max(contours, key=len).reshape(-1, 2))
    return outlines


def part_templates(parts: dict[str, Part], camera: DepthCamera, voxel: float = TEMPLATE_VOXEL,
                   tilts_deg: np.ndarray = TEMPLATE_TILTS_DEG) -> TemplateDatabase:
    """A template database of every part, one view per tilt, seen by ``camera`` and down-sampled by ``voxel``."""
    return TemplateDatabase([make_template(name, points, voxel, camera_T_part)
                             for name, part in parts.items()
                             for points, camera_T_part in part_views(part, camera, tilts_deg)], voxel)


def part_recognizer(rig: StereoRig, parts: dict[str, Part], database: TemplateDatabase | None = None,
                    settings: Settings | None = None,
                    depth_range: tuple[float, float] = (0.45, 1.1)) -> StereoRecognizer:
    """The stereo recogniser with the part table's shapes and outlines, and its templates (built if not given)."""
    camera = DepthCamera()
    shapes = {name: PartShape(Cylinder(p.radius, p.fillet_radius, p.length), p.bore_radius)
              for name, p in parts.items()}
    outlines = {name: part_silhouettes(p, camera) for name, p in parts.items()}
    database = database if database is not None else part_templates(parts, camera)
    return StereoRecognizer(rig, database, shapes, outlines, settings, depth_range)

"""Coarse recognition from a stereo pair (laser off): 3-D branch, 2-D branch and their fusion.

- 3-D: dense stereo cloud (SGBM at reduced scale), segmentation, VFH, template ICP (``recognize``):
  which part, its face centre and axis.
- 2-D: the left image's silhouettes; the part class by Hu-moment shape matching against template
  outlines, and the pose from the face's ellipse alone (depth only from the known part size).
- Fused, as the reference method: the face plane (orientation and depth) from the stereo pair, refined
  photometrically on the face (``face_plane``), and the face centre's position in that plane from the
  silhouette; the class from the 3-D branch. A refinement that moves beyond the 3-D branch's error gates
  is not taken (the 3-D value stays).
All poses in the left optical frame, metres; every branch's result is reported.
"""

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.recognition.contours import face_ellipse, outline_points, shape_distance, silhouettes
from cyl_locator.recognition.face_plane import face_pixels, refine_face_plane
from cyl_locator.recognition.recognize import Match, Settings, recognize
from cyl_locator.recognition.silhouette_fit import Cylinder, fit_silhouette
from cyl_locator.recognition.stereo_cloud import DenseStereo
from cyl_locator.recognition.templates import TemplateDatabase
from cyl_locator.robot.poses import rotation_matrix

FACE_MARGIN = 0.004  # m kept clear of the rounded edge (and of the bore) when aligning the face
# the fusion keeps the 3-D branch's plane or centre when a refinement moves beyond what that branch's
# errors allow (measured: 3-D branch p95 4.6 mm, 0.9°): an occluded face or a merged silhouette
MAX_PLANE_TURN_DEG = 2.0
MAX_PLANE_SHIFT = 0.003
MAX_SILHOUETTE_SHIFT = 0.004
MAX_SILHOUETTE_RMS = 0.0015


@dataclass(frozen=True)
class PartShape:
    """What the 2-D branch and the fusion need of a part: its cylinder and bore radius (m)."""

    cylinder: Cylinder
    bore_radius: float = 0.0


@dataclass(frozen=True)
class Estimate:
    """Face centre (m) and unit outward normal of one branch."""

    centre: np.ndarray
    normal: np.ndarray


@dataclass(frozen=True)
class RecognisedObject:
    """One part: class, fused pose, each branch's result and the quality figures."""

    name: str
    fused: Estimate
    branch_3d: Estimate
    branch_2d: Estimate | None
    name_2d: str | None
    fitness: float
    rmse: float
    signature_distance: float
    coverage: float
    silhouette_rms: float | None
    face_rms: float | None


@dataclass
class Recognition:
    """All objects of a pair and the time of each stage (ms)."""

    objects: list[RecognisedObject]
    clusters: int
    cloud_points: int
    timings_ms: dict[str, float] = field(default_factory=dict)


class StereoRecognizer:
    """The recogniser for one rig, template database and part table (built once, used per pair)."""

    def __init__(self, rig: StereoRig, database: TemplateDatabase, shapes: dict[str, PartShape],
                 outlines: dict[str, list[np.ndarray]] | None = None, settings: Settings | None = None,
                 depth_range: tuple[float, float] = (0.45, 1.1), scale: float = 0.5) -> None:
        missing = sorted(set(database.names) - set(shapes))
        if missing:
            raise ValueError(f"templates of parts without a shape: {', '.join(missing)}")
        self.rig, self.database, self.shapes = rig, database, shapes
        self.settings = settings if settings is not None else Settings()
        self.outlines = outlines or {}
        self.stereo = DenseStereo(rig, depth_range, scale)

    def recognize(self, left: np.ndarray, right: np.ndarray) -> Recognition:
        """Every recognised part of the pair (8-bit mono images, laser off)."""
        timings = {}
        start = time.perf_counter()
        cloud = self.stereo.cloud(left, right)
        timings["stereo"] = 1000 * (time.perf_counter() - start)
        start = time.perf_counter()
        seg, matches = recognize(cloud, self.database, self.settings)
        timings["3d"] = 1000 * (time.perf_counter() - start)
        start = time.perf_counter()
        outlines = silhouettes(left)
        objects = [self._object(left, right, match, outlines) for match in matches]
        timings["2d_and_fusion"] = 1000 * (time.perf_counter() - start)
        return Recognition(objects, len(seg.clusters), len(cloud), timings)

    def _object(self, left: np.ndarray, right: np.ndarray, match: Match,
                outlines: list[np.ndarray]) -> RecognisedObject:
        shape = self.shapes[match.name]
        cyl = shape.cylinder
        c3, n3 = match.scene_T_part[:3, 3], match.scene_T_part[:3, 2]
        branch_3d = Estimate(c3, n3)
        rng = np.random.default_rng(0)
        pixels = face_pixels(self.rig, c3, n3, cyl.radius - cyl.fillet - FACE_MARGIN,
                             shape.bore_radius + FACE_MARGIN if shape.bore_radius else 0.0, rng)
        plane = refine_face_plane(self.rig, left, right, pixels, n3, float(n3 @ c3)) if len(pixels) > 100 else None
        if plane is not None and not _agrees(plane.normal, plane.d - plane.normal @ c3, n3):
            plane = None  # the alignment ran off (occluded face, little texture): keep the 3-D plane
        normal, d = (plane.normal, plane.d) if plane is not None else (n3, float(n3 @ c3))
        start = c3 + (d - normal @ c3) * normal
        fused, only_2d, name_2d, silhouette_rms = Estimate(start, normal), None, None, None
        outline = _silhouette_of(outlines, self.rig.project("left", c3[None])[0])
        if outline is not None:
            origin, rays = self.rig.rays("left", outline_points(left, outline))
            fit = fit_silhouette(origin, rays, cyl, start, normal, d)
            if np.linalg.norm(fit.centre - start) < MAX_SILHOUETTE_SHIFT and fit.silhouette_rms < MAX_SILHOUETTE_RMS:
                fused, silhouette_rms = Estimate(fit.centre, fit.normal), fit.silhouette_rms
            only_2d, name_2d = self._ellipse_pose(left, outline, cyl), self._shape_class(outline)
        return RecognisedObject(match.name, fused, branch_3d, only_2d, name_2d, match.fitness, match.rmse,
                                match.signature_distance, match.coverage, silhouette_rms,
                                plane.rms if plane else None)

    def _ellipse_pose(self, left: np.ndarray, outline: np.ndarray, cyl: Cylinder) -> Estimate | None:
        """The 2-D-only pose: the face's ellipse and the part's known radius (weak perspective).

        Depth from the major axis, tilt from the axis ratio about the major axis; of the two tilts, the one
        putting the body's middle nearest the silhouette's centre.
        """
        ellipse = face_ellipse(left, outline)
        if ellipse is None:
            return None
        f = float(self.rig.left.K[0, 0])
        (xc, yc), (w, h), deg = cv2.fitEllipse((self.rig.left.normalised(ellipse.points) * f).astype(np.float32))
        a, b = max(w, h) / 2, min(w, h) / 2
        theta = np.deg2rad(deg) + (np.pi / 2 if h > w else 0.0)
        centre = np.array([xc / f, yc / f, 1.0]) * f * cyl.radius / a  # the outline is the rim's outside
        view = centre / np.linalg.norm(centre)
        axis = np.array([np.cos(theta), np.sin(theta), 0.0])
        axis = axis - (axis @ view) * view
        axis /= np.linalg.norm(axis)
        tilt = float(np.arccos(np.clip(b / a, 0.0, 1.0)))
        body = outline.mean(axis=0)
        candidates = [rotation_matrix(axis * s * tilt) @ -view for s in (1.0, -1.0)]
        normal = min(candidates, key=lambda n: np.linalg.norm(
            self.rig.project("left", (centre - n * cyl.length / 2)[None])[0] - body))
        return Estimate(centre, normal)

    def _shape_class(self, outline: np.ndarray) -> str | None:
        """The part whose template outline is nearest by Hu moments, if outlines were given."""
        if not self.outlines:
            return None
        return min(self.outlines, key=lambda name: min(shape_distance(outline, t) for t in self.outlines[name]))


def _agrees(normal: np.ndarray, shift: float, reference: np.ndarray) -> bool:
    """Whether a refined face plane stays within the gates of the 3-D branch's plane."""
    turn = np.degrees(np.arccos(np.clip(normal @ reference, -1.0, 1.0)))
    return bool(turn < MAX_PLANE_TURN_DEG and abs(shift) < MAX_PLANE_SHIFT)


def from_match(match: Match) -> RecognisedObject:
    """A part recognised by the 3-D branch alone (a depth camera's cloud): its estimate is the fused one."""
    estimate = Estimate(match.scene_T_part[:3, 3], match.scene_T_part[:3, 2])
    return RecognisedObject(match.name, estimate, estimate, None, None, match.fitness, match.rmse,
                            match.signature_distance, match.coverage, None, None)


def _silhouette_of(outlines: list[np.ndarray], pixel: np.ndarray) -> np.ndarray | None:
    """The silhouette holding the pixel (the projected face centre), or None."""
    for outline in outlines:
        if cv2.pointPolygonTest(outline.reshape(-1, 1, 2).astype(np.int32), (float(pixel[0]), float(pixel[1])),
                                False) >= 0:
            return outline
    return None

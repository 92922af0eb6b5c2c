"""Template database: part views (points, normals, VFH signature) and a KD-tree over their signatures.

A template is one view of a part: its points in the frame of the sensor that saw it (metres, optical
frame), and ``sensor_T_part``, the part frame (origin at the face centre, z the outward face normal) in
that frame, known for simulator views and the identity for templates read from a file (their own frame
is then the part frame). The signature search uses the square roots of the VFH, so the KD-tree's Euclidean
distance is the Hellinger distance of ``vfh.hellinger``.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from cyl_locator.recognition.cloud_filters import CloudError, estimate_normals, require, voxel_downsample
from cyl_locator.recognition.vfh import SIZE, vfh

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Template:
    """One view of one part."""

    name: str
    points: np.ndarray
    normals: np.ndarray
    signature: np.ndarray
    sensor_T_part: np.ndarray


def make_template(name: str, points: np.ndarray, voxel: float, sensor_T_part: np.ndarray | None = None,
                  viewpoint: np.ndarray | None = None, normals_k: int = 16) -> Template:
    """A template from a view's points: down-sampled like the scenes, normals towards ``viewpoint``."""
    pts = voxel_downsample(points[np.all(np.isfinite(points), axis=1)], voxel)
    require(pts, normals_k, f"template {name}")
    normals = estimate_normals(pts, normals_k, viewpoint)
    return Template(name, pts, normals, vfh(pts, normals, viewpoint),
                    np.eye(4) if sensor_T_part is None else np.asarray(sensor_T_part, dtype=float))


def face_tilt(sensor_T_part: np.ndarray) -> float | None:
    """Angle (rad) between a part's face normal and the direction to the sensor; None without a part pose."""
    centre = sensor_T_part[:3, 3]
    if np.linalg.norm(centre) < 1e-9:
        return None  # a template from a cloud file: its part frame is the sensor's
    return float(np.arccos(np.clip(-centre @ sensor_T_part[:3, 2] / np.linalg.norm(centre), -1.0, 1.0)))


class TemplateDatabase:
    """Templates and the nearest-signature search over them."""

    def __init__(self, templates: list[Template], voxel: float) -> None:
        if not templates:
            raise CloudError("a template database needs at least one template")
        self.templates = templates
        self.voxel = voxel
        self.names = sorted({t.name for t in templates})
        self._tree = cKDTree(np.sqrt(np.stack([t.signature for t in templates])))
        self._point_trees: dict[int, cKDTree] = {}
        self._radii: dict[str, float | None] = {}

    def point_tree(self, index: int) -> cKDTree:
        """The KD-tree of a template's points (built on first use, then kept)."""
        if index not in self._point_trees:
            self._point_trees[index] = cKDTree(self.templates[index].points)
        return self._point_trees[index]

    def nearest_per_name(self, signature: np.ndarray, per_name: int = 1) -> list[tuple[int, float]]:
        """The ``per_name`` nearest templates of each name: (template index, Hellinger distance), nearest first."""
        k = min(len(self.templates), max(per_name * len(self.names) * 8, 16))
        dist, idx = self._tree.query(np.sqrt(signature), k=k)
        taken: dict[str, int] = {}
        out = []
        for d, i in zip(np.atleast_1d(dist), np.atleast_1d(idx), strict=True):
            name = self.templates[i].name
            if taken.get(name, 0) < per_name:
                taken[name] = taken.get(name, 0) + 1
                out.append((int(i), float(d)))
        return out

    def nearest_tilt(self, name: str, tilt: float) -> int | None:
        """The view of ``name`` whose face is turned nearest ``tilt`` (rad) from its sensor, if any has a part pose."""
        tilts = [(abs(view_tilt - tilt), i) for i, t in enumerate(self.templates)
                 if t.name == name and (view_tilt := face_tilt(t.sensor_T_part)) is not None]
        return min(tilts)[1] if tilts else None

    def radius(self, name: str) -> float | None:
        """A part's radius (m) from its views with a part pose: the largest distance of their points from the axis.

        None for a part known only from cloud files (no part pose).
        """
        if name not in self._radii:
            radii = [float(np.percentile(np.hypot(*local[:, :2].T), 99)) for t in self.templates
                     if t.name == name and face_tilt(t.sensor_T_part) is not None
                     for local in [(t.points - t.sensor_T_part[:3, 3]) @ t.sensor_T_part[:3, :3]]]
            self._radii[name] = max(radii) if radii else None
        return self._radii[name]

    def save(self, path: str | Path) -> None:
        """Write the database as one compressed ``.npz`` file."""
        counts = np.array([len(t.points) for t in self.templates])
        np.savez_compressed(
            path, version=FORMAT_VERSION, voxel=self.voxel, names=np.array([t.name for t in self.templates]),
            counts=counts, points=np.concatenate([t.points for t in self.templates]),
            normals=np.concatenate([t.normals for t in self.templates]),
            signatures=np.stack([t.signature for t in self.templates]),
            sensor_T_part=np.stack([t.sensor_T_part for t in self.templates]))

    @classmethod
    def load(cls, path: str | Path) -> "TemplateDatabase":
        """Read a database written by ``save``; CloudError when the file is not one."""
        try:
            with np.load(path, allow_pickle=False) as f:
                if int(f["version"]) != FORMAT_VERSION:
                    raise CloudError(f"{path}: template database version {int(f['version'])}, "
                                     f"expected {FORMAT_VERSION}")
                voxel, names, counts = float(f["voxel"]), f["names"], f["counts"]
                points, normals, signatures, poses = f["points"], f["normals"], f["signatures"], f["sensor_T_part"]
        except (KeyError, ValueError, OSError) as err:
            raise CloudError(f"{path}: not a template database ({err})") from None
        if signatures.shape[1:] != (SIZE,) or counts.sum() != len(points):
            raise CloudError(f"{path}: inconsistent template database")
        starts = np.concatenate([[0], np.cumsum(counts)])
        templates = [Template(str(n), points[a:b], normals[a:b], s, p)
                     for n, a, b, s, p in zip(names, starts[:-1], starts[1:], signatures, poses, strict=True)]
        return cls(templates, voxel)

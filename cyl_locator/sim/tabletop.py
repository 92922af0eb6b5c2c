"""Tabletop scenes for the coarse recogniser: several parts standing on a table, clutter, a depth camera.

A scene holds parts (the part table's cylinders, face centre and outward normal in the camera optical
frame), clutter spheres that match no template, and the table plane. ``depth_cloud`` ray-casts it from a
pinhole depth camera at the frame origin and returns the points seen (metres, camera optical frame) with
depth noise growing with the square of the range, like a stereo or structured-light sensor, and a label per
point: the part index, or TABLE / CLUTTER. ``random_scene`` places parts at least a gap apart.
"""

from dataclasses import dataclass, field

import numpy as np

from cyl_locator.parts import Part
from cyl_locator.recognition.part_model import FACE, cast_part, part_normals
from cyl_locator.recognition.part_views import DepthCamera
from cyl_locator.robot.poses import rotation_matrix
from cyl_locator.sim.scene import Pose, unit

TABLE, CLUTTER, NOTHING = -1, -2, -3


@dataclass(frozen=True)
class Placed:
    """A part at a pose (face centre, outward face normal; camera optical frame)."""

    part: Part
    pose: Pose


@dataclass(frozen=True)
class Sphere:
    """A clutter object."""

    centre: np.ndarray
    radius: float


@dataclass(frozen=True)
class Tabletop:
    """Parts, clutter and the table plane n . x = d (n towards the camera)."""

    parts: list[Placed]
    clutter: list[Sphere] = field(default_factory=list)
    table_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    table_d: float = -0.6


def cast_scene(scene: Tabletop, directions: np.ndarray,
               origin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Range, label, unit normal and surface coordinates of the first hit of each ray (inf / NOTHING if none).

    Surface coordinates (metres, for textures): the table's in-plane position (x, y, 0); a part's frame
    coordinates; a ball's point relative to its centre.
    """
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=float)
    n = len(directions)
    t = np.full(n, np.inf)
    label = np.full(n, NOTHING, dtype=np.int64)
    normal = np.zeros((n, 3))
    surface = np.zeros((n, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        denom = directions @ scene.table_normal
        t_table = np.where(denom < 0, (scene.table_d - scene.table_normal @ o) / denom, np.inf)
    hit = (t_table > 0) & (t_table < t)
    t[hit], label[hit], normal[hit] = t_table[hit], TABLE, scene.table_normal
    surface[hit, :2] = (o + t_table[hit, None] * directions[hit]) @ _plane_basis(scene.table_normal).T
    for sphere in scene.clutter:
        rel = sphere.centre - o
        b = directions @ rel
        disc = b**2 - (rel @ rel - sphere.radius**2)
        with np.errstate(invalid="ignore"):
            ts = np.where(disc > 0, b - np.sqrt(disc), np.inf)
        hit = (ts > 0) & (ts < t)
        t[hit], label[hit] = ts[hit], CLUTTER
        normal[hit] = (o + ts[hit, None] * directions[hit] - sphere.centre) / sphere.radius
        surface[hit] = normal[hit] * sphere.radius
    for k, placed in enumerate(scene.parts):
        frame = placed.pose.frame()
        tp, sid = cast_part(frame @ (o - placed.pose.centre), directions @ frame.T, placed.part)
        hit = (sid >= FACE) & (tp < t)
        t[hit], label[hit] = tp[hit], k
        local = (o + tp[hit, None] * directions[hit] - placed.pose.centre) @ frame.T
        normal[hit] = part_normals(local, sid[hit], placed.part) @ frame
        surface[hit] = local
    return t, label, normal, surface


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """Rows e1, e2: an orthonormal basis of the plane with this normal."""
    e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(normal, e1)])


def depth_cloud(scene: Tabletop, camera: DepthCamera, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points seen (N, 3) with range noise, and their labels (part index, TABLE or CLUTTER)."""
    dirs = camera.rays()
    t, label, _, _ = cast_scene(scene, dirs)
    seen = np.isfinite(t) & (label >= CLUTTER)
    t = t[seen] + rng.standard_normal(seen.sum()) * camera.noise_at_1m * t[seen] ** 2
    return t[:, None] * dirs[seen], label[seen]


def standing_pose(table_normal: np.ndarray, table_d: float, foot: np.ndarray, part: Part, tilt: np.ndarray,
                  roll: float = 0.0) -> Pose:
    """A part standing on the table at ``foot`` (a table point), its axis tilted by rotation vector ``tilt``."""
    axis = rotation_matrix(tilt) @ table_normal
    foot = foot + (table_d - foot @ table_normal) * table_normal  # onto the plane
    return Pose(centre=foot + axis * part.length, normal=unit(axis), roll=roll)


def random_scene(parts: dict[str, Part], rng: np.random.Generator, n_parts: int = 3, n_clutter: int = 2,
                 gap: float = 0.03, max_tilt_deg: float = 15.0, view_tilt_deg: float = 25.0,
                 distance: float = 0.75, spread: float = 0.22) -> tuple[Tabletop, list[str]]:
    """Parts (drawn from the table, repeats allowed) on a table seen obliquely; their names in order."""
    tilt = np.deg2rad(view_tilt_deg)
    table_normal = rotation_matrix([tilt, 0.0, 0.0]) @ np.array([0.0, 0.0, -1.0])
    table_d = float(table_normal @ np.array([0.0, 0.0, distance]))
    ex, ey = _plane_basis(table_normal)
    centre = np.array([0.0, 0.0, distance])
    names = list(parts)
    placed, chosen, footprints = [], [], []
    for _ in range(200 * n_parts):
        if len(placed) == n_parts:
            break
        name = names[rng.integers(len(names))]
        part = parts[name]
        foot = centre + rng.uniform(-spread, spread) * ex + rng.uniform(-spread, spread) * ey
        # a tilted part leans over by length * tilt: keep that clear of the others too
        lean = part.length * np.sin(np.deg2rad(max_tilt_deg))
        if any(np.linalg.norm(foot - f) < r + part.radius + lean + gap for f, r in footprints):
            continue
        axis_tilt = rng.normal(size=3)
        axis_tilt -= (axis_tilt @ table_normal) * table_normal
        axis_tilt *= np.deg2rad(rng.uniform(0, max_tilt_deg)) / max(np.linalg.norm(axis_tilt), 1e-12)
        placed.append(Placed(part, standing_pose(table_normal, table_d, foot, part, axis_tilt,
                                                 rng.uniform(0, 2 * np.pi))))
        chosen.append(name)
        footprints.append((foot, part.radius + lean))
    clutter = []
    for _ in range(200 * max(n_clutter, 1)):
        if len(clutter) == n_clutter:
            break
        radius = rng.uniform(0.015, 0.03)
        foot = centre + rng.uniform(-spread, spread) * ex + rng.uniform(-spread, spread) * ey
        foot = foot + (table_d - foot @ table_normal) * table_normal
        if any(np.linalg.norm(foot - f) < r + radius + gap for f, r in footprints):
            continue
        clutter.append(Sphere(foot + radius * table_normal, radius))
        footprints.append((foot, radius))
    return Tabletop(placed, clutter, table_normal, table_d), chosen

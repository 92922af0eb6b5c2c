"""The light plane of each laser line in a measurement, and where it came from.

Each laser line is a plane fixed to the rig; a stripe's 3-D line on the face lies in it. The plane is
known, in this order of preference, from:

- ``calibration``: the rig's ``laser_planes`` (``cyl-calibrate laser``), when the face line lies in one;
- ``frame``: the stripe's 3-D line on the face and its continuation on the background, both in it;
- ``online``: the planes refined from accepted measurements (:class:`OnlineLightPlanes`), where the frame
  shows no continuation (a measurement depends on its own pair where it can: a replay gives the same).

A calibrated or online plane the face line does not lie in (the laser was moved) is not used. Frames:
left camera optical frame, metres.
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.laser_planes import LaserPlane, fit_plane, plane_from_normal
from cyl_locator.calibration.rig import SIDES
from cyl_locator.compiled import B12, F8, F81, F82, I8, I81, kernel
from cyl_locator.locate.cross import Candidate, same_image_line
from cyl_locator.locate.spatial import FacePlane, Line3D, cross3

SOURCES = ("calibration", "frame", "online")


@dataclass(frozen=True)
class LightPlane:
    """A stripe's light plane and its ``source`` (one of :data:`SOURCES`)."""

    plane: LaserPlane
    source: str


def _across(line: Line3D) -> np.ndarray:
    """Two unit vectors (2, 3) normal to the line and to each other."""
    d = line.direction
    e1 = cross3(d, np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, cross3(d, e1)])


def planes_through_line(line: Line3D, points: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point set the plane containing ``line`` that fits it best (least squares).

    The sets are consecutive runs of ``points`` (N, 3), ``sizes`` (K,) points each. Returns the planes'
    unit normals (K, 3) and their RMS residuals (K,) (m). Only the points' offsets across the line count:
    the normal is the direction normal to the line in which they spread least.
    """
    across = _across(line)
    ab = (points - line.point) @ across.T
    moments = np.add.reduceat(np.stack([ab[:, 0] ** 2, ab[:, 0] * ab[:, 1], ab[:, 1] ** 2], axis=1),
                              np.cumsum(sizes) - sizes, axis=0)
    spread = moments[:, [[0, 1], [1, 2]]]  # each set's 2x2 scatter across the line
    _, vecs = np.linalg.eigh(spread)
    least = vecs[:, :, 0]  # the eigenvector of the smallest spread, per set
    rms = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", least, spread, least), 0.0) / sizes)
    return least @ across, rms


def assign(planes: tuple[LaserPlane, ...], segments: list[np.ndarray], tolerance_m: float) -> list[LaserPlane | None]:
    """For each face line (its two end points, (2, 3)) the given plane it lies in, or None."""
    out = []
    for ends in segments:
        fits = [(float(np.abs(p.signed_distance(ends)).max()), p) for p in planes]
        best = min(fits, key=lambda f: f[0], default=(np.inf, None))
        out.append(best[1] if best[0] <= tolerance_m else None)
    return out


def background_planes(rig: StereoRig, found: dict[str, list[Candidate]], chosen: dict[str, list[Candidate]],
                      lines3: list[Line3D], plane: FacePlane, min_depth_m: float, tolerance_m: float,
                      min_points: int = 20) -> list[LaserPlane | None]:
    """Each stripe's plane from its face line and its continuation behind the face (None where not seen).

    The continuation is any pair of left and right candidates (other image lines than the face stripes')
    whose 3-D line lies at least ``min_depth_m`` behind the face and within ``tolerance_m`` (RMS) of one
    plane with the face line, its samples from both cameras on it; of several, the one with the most
    samples, and with it the others in the same plane.
    """
    pixel = {side: 1.0 / float(rig.camera(side).K[0, 0]) for side in SIDES}
    others = {side: [c for c in found[side] if not any(same_image_line(c, face, pixel[side]) for face in chosen[side])]
              for side in SIDES}
    if not others["left"] or not others["right"]:
        return [None] * len(lines3)
    planes = {side: np.array([c.plane for c in others[side]]) for side in SIDES}
    centres = {side: rig.camera_centre(side) for side in SIDES}
    # each camera's samples on the plane of every candidate of the other camera, all pairs at once: their
    # ray parameters (m), depths from the face (m), which meet it in front, and per pair how many do and
    # how many of those lie behind the face
    t, depth = {}, {}
    for side, other in (("left", "right"), ("right", "left")):
        rays = [c.rays for c in others[side]]
        with np.errstate(divide="ignore", invalid="ignore"):
            t[side] = [-(planes[other][:, :3] @ centres[side] + planes[other][:, 3]) / (r @ planes[other][:, :3].T)
                       for r in rays]
            depth[side] = [(centres[side] - plane.point) @ plane.normal + tt * (r @ plane.normal)[:, None]
                           for tt, r in zip(t[side], rays, strict=True)]
    similar = np.abs(np.array([c.line.direction for c in others["left"]])
                     @ np.array([c.line.direction for c in others["right"]]).T) >= 0.9
    parallel = np.linalg.norm(np.cross(planes["left"][:, None, :3], planes["right"][None, :, :3]), axis=2) <= 1e-12
    bounds = {side: np.cumsum([0] + [len(c.rays) for c in others[side]]) for side in SIDES}
    points, sizes = _behind(*(a for side in SIDES for a in (np.concatenate(t[side]), np.concatenate(depth[side]),
                                                           np.concatenate([c.rays for c in others[side]]),
                                                           bounds[side], centres[side])),
                            similar & ~parallel, min_depth_m, min_points)
    starts = np.cumsum(sizes) - sizes
    out: list[LaserPlane | None] = []
    for line in lines3:
        if not len(sizes):
            out.append(None)
            continue
        normals, rms = planes_through_line(line, points, sizes)
        fits = np.flatnonzero(rms <= tolerance_m)
        if not len(fits):
            out.append(None)
            continue
        best = fits[int(np.argmax(sizes[fits]))]  # the first of equal counts
        same = [k for k in fits if abs(normals[k] @ normals[best]) > np.cos(np.deg2rad(0.5))]
        count = int(sizes[same].sum())
        normal, residual = planes_through_line(line, np.concatenate([points[starts[k]:starts[k] + sizes[k]]
                                                                     for k in same]), np.array([count]))
        out.append(plane_from_normal(normal[0], line.point, float(residual[0]), count))
    return out


@kernel((F82, F82, F82, I81, F81, F82, F82, F82, I81, F81, B12, F8, I8))
def _behind(t_left: np.ndarray, depth_left: np.ndarray, rays_left: np.ndarray, bounds_left: np.ndarray,
            centre_left: np.ndarray, t_right: np.ndarray, depth_right: np.ndarray, rays_right: np.ndarray,
            bounds_right: np.ndarray, centre_right: np.ndarray, candidate: np.ndarray, min_depth_m: float,
            min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The samples (M, 3) of the candidate pairs whose 3-D line lies behind the face, and each pair's count.

    Each camera's samples (candidate k's are rows ``bounds[k]:bounds[k + 1]``) have a ray parameter ``t``
    (m) and a depth from the face (m) on the plane of every candidate of the other camera. Of the pairs
    ``candidate`` allows, those with ``min_points`` samples meeting the other's plane in front, most of them
    ``min_depth_m`` behind the face (their median, where an even count splits evenly), give their samples
    on the 3-D line, in the order of the pairs (left index, then right).
    """
    n_left, n_right = len(bounds_left) - 1, len(bounds_right) - 1
    front_left, front_right = _in_front(t_left), _in_front(t_right)
    count, deep = np.zeros((n_left, n_right), np.int64), np.zeros((n_left, n_right), np.int64)
    _tally(front_left, depth_left, bounds_left, min_depth_m, count, deep)
    _tally(front_right, depth_right, bounds_right, min_depth_m, count.T, deep.T)
    points, sizes = np.empty((len(t_left) + len(t_right), 3)), np.empty(n_left * n_right, np.int64)
    m = pairs = 0
    for a in range(n_left):
        for b in range(n_right):
            n = count[a, b]
            undecided = n % 2 == 0 and deep[a, b] == n // 2
            if not candidate[a, b] or n < min_points or not (deep[a, b] > n // 2 or undecided):
                continue
            if undecided:  # the median depth decides
                depths = np.empty((n, 1))
                k = _gather(front_left, depth_left, bounds_left, a, b, np.zeros(1), depths, 0)
                _gather(front_right, depth_right, bounds_right, b, a, np.zeros(1), depths, k)
                if not np.median(depths[:, 0]) <= -min_depth_m:
                    continue
            if m + n > len(points):
                points = np.concatenate((points, np.empty((m + n, 3))))
            m = _gather(front_left, t_left, bounds_left, a, b, centre_left, points, m, rays_left)
            m = _gather(front_right, t_right, bounds_right, b, a, centre_right, points, m, rays_right)
            sizes[pairs], pairs = n, pairs + 1
    return points[:m], sizes[:pairs]


@kernel()
def _in_front(t: np.ndarray) -> np.ndarray:
    """Which rays meet the other camera's candidate planes in front of the camera (finite t > 0)."""
    out = np.empty(t.shape, dtype=np.bool_)
    for i in range(t.shape[0]):
        for j in range(t.shape[1]):
            out[i, j] = np.isfinite(t[i, j]) and t[i, j] > 0
    return out


@kernel()
def _tally(front: np.ndarray, depth: np.ndarray, bounds: np.ndarray, min_depth_m: float, count: np.ndarray,
           deep: np.ndarray) -> None:
    """Add one camera's samples to ``count`` (own candidate, other's) and those behind the face to ``deep``."""
    for own in range(len(bounds) - 1):
        for i in range(bounds[own], bounds[own + 1]):
            for other in range(front.shape[1]):
                if front[i, other]:
                    count[own, other] += 1
                    deep[own, other] += depth[i, other] <= -min_depth_m


@kernel()
def _gather(front: np.ndarray, values: np.ndarray, bounds: np.ndarray, own: int, other: int, origin: np.ndarray,
            out: np.ndarray, start: int, rays: np.ndarray | None = None) -> int:
    """Write candidate ``own``'s samples in front of ``other``'s plane into ``out`` from row ``start``; the next row.

    Each is its value there (a depth) or, given ``rays``, the point ``origin + t ray`` (``values`` the t).
    """
    row = start
    for i in range(bounds[own], bounds[own + 1]):
        if front[i, other]:
            if rays is None:
                out[row, 0] = values[i, other]
            else:
                for k in range(3):
                    out[row, k] = origin[k] + values[i, other] * rays[i, k]
            row += 1
    return row


class OnlineLightPlanes:
    """The light planes refined from accepted measurements: each measurement's two face lines add their ends.

    The lines of one laser line at several distances or tilts fix its plane; a plane is ready once its
    lines span ``min_spread_m`` across their direction and fit it within ``max_residual_m``. A
    measurement's two lines go to the two planes they fit best (both lines lie in the face plane, so
    they never share one, and a line keeps its direction within 45°); a measurement that fits neither way
    within ``max_residual_m`` adds nothing and is counted as rejected. :meth:`reset` forgets everything (a
    calibration change).
    """

    def __init__(self, min_spread_m: float = 0.01, max_residual_m: float = 1e-4, max_lines: int = 200) -> None:
        self.min_spread_m, self.max_residual_m, self.max_lines = min_spread_m, max_residual_m, max_lines
        self.reset()

    def reset(self) -> None:
        """Forget every line (the calibration changed)."""
        self._lines: list[list[np.ndarray]] = [[], []]
        self._planes: tuple[LaserPlane, ...] | None = None  # planes() of these lines, once fitted
        self.rejected = 0

    def add(self, segments: list[np.ndarray]) -> bool:
        """Add an accepted measurement's two face lines (each its end points, (2, 3)); False if rejected."""
        segments = [np.asarray(s, dtype=float) for s in segments]
        if len(segments) != 2:
            return False
        if self._lines[0]:
            costs = [max(self._residual(self._lines[k], segments[i]) for k, i in enumerate(order))
                     for order in ((0, 1), (1, 0))]
            if min(costs) > self.max_residual_m:
                self.rejected += 1
                return False
            if costs[1] < costs[0]:
                segments = segments[::-1]
        for slot, ends in zip(self._lines, segments, strict=True):
            slot.append(ends)
            del slot[: -self.max_lines]
        self._planes = None
        return True

    def planes(self) -> tuple[LaserPlane, ...]:
        """Both refined planes once both are ready, else none (fitted once after each change)."""
        if self._planes is None:
            fitted = [self._fit(s) for s in self._lines]
            self._planes = tuple(fitted) if all(p is not None for p in fitted) else ()
        return self._planes

    def state(self) -> dict:
        """What the refinement holds, for diagnostics: lines per plane, ready planes, residuals, rejections."""
        fitted = [self._fit(s) for s in self._lines]
        return {"lines": [len(s) for s in self._lines], "ready": sum(p is not None for p in fitted),
                "residual_m": [p.residual_m if p is not None else None for p in fitted], "rejected": self.rejected}

    @staticmethod
    def _residual(segments: list[np.ndarray], ends: np.ndarray) -> float:
        """RMS residual of one plane through the recent lines and a new one (inf if turned over 45°).

        The two face lines of a measurement in the same face plane as an earlier one would fit one plane
        whichever way round: a laser line's trace keeps its direction within the face tilts, the two
        lines differ by the cross angle.
        """
        last, new = segments[-1][1] - segments[-1][0], ends[1] - ends[0]
        if abs(last @ new) < np.cos(np.deg2rad(45.0)) * np.linalg.norm(last) * np.linalg.norm(new):
            return np.inf
        return fit_plane(np.concatenate([*segments[-20:], ends])).residual_m

    def _fit(self, segments: list[np.ndarray]) -> LaserPlane | None:
        if len(segments) < 2:
            return None
        pts = np.concatenate(segments)
        plane = fit_plane(pts)
        d = segments[-1][1] - segments[-1][0]
        across = cross3(plane.normal, d / np.linalg.norm(d))
        if float(np.ptp(pts @ across)) < self.min_spread_m or plane.residual_m > self.max_residual_m:
            return None
        return plane

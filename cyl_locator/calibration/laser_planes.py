"""The cross laser's light planes, fixed to the rig: the type, the plane fit and the ``laser_planes`` file entry.

A light plane is ``n · X = distance`` for points X in the left camera optical frame (metres), n unit.
In ``stereo.yaml`` (written by ``cyl-calibrate laser``)::

    laser_planes:
      - {normal: [nx, ny, nz], distance: d, residual_m: r, points: k}
      - {...}                       # the second line of the cross
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration.errors import CalibrationError

LASER_LINES = 2
MAX_DISTANCE_M = 10.0
MIN_PLANE_ANGLE_DEG = 10.0  # the two planes of a cross laser are far from parallel


@dataclass(frozen=True)
class LaserPlane:
    """One light plane: unit ``normal``, ``distance`` (m), the RMS ``residual_m`` of its fit and its point count."""

    normal: np.ndarray
    distance: float
    residual_m: float = 0.0
    points: int = 0

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distances (m) of points (N, 3) from the plane, positive on the side the normal points to."""
        return np.asarray(points, dtype=float) @ self.normal - self.distance

    def intersect_rays(self, origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) where rays ``origin + t d`` meet the plane, and |cos| of each ray's angle to the normal.

        A ray (nearly) in the plane has a cosine near 0; its point is then ill-defined (inf or far off).
        """
        cos = directions @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.distance - origin @ self.normal) / cos
        return origin + t[:, None] * directions, np.abs(cos)

    def to_dict(self) -> dict:
        """The ``laser_planes`` entry (floats and ints only)."""
        return {"normal": [float(v) for v in self.normal], "distance": float(self.distance),
                "residual_m": float(self.residual_m), "points": int(self.points)}


def plane_from_normal(normal: np.ndarray, point: np.ndarray, residual: float = 0.0, points: int = 0) -> LaserPlane:
    """The plane through ``point`` with ``normal`` (made unit; distance made non-negative)."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    d = float(n @ point)
    if d < 0:
        n, d = -n, -d
    return LaserPlane(n, d, float(residual), int(points))


def fit_plane(points: np.ndarray) -> LaserPlane:
    """Least-squares plane (total least squares) through points (N, 3), N ≥ 3; its RMS residual."""
    centre = points.mean(axis=0)
    d = points - centre
    _, vecs = np.linalg.eigh(d.T @ d)
    normal = vecs[:, 0]
    rms = float(np.sqrt(np.mean((d @ normal) ** 2)))
    return plane_from_normal(normal, centre, rms, len(points))


def parse_laser_planes(source: str, value: object) -> tuple[LaserPlane, ...]:
    """The ``laser_planes`` entry of a calibration file, checked; CalibrationError naming the field otherwise."""
    if not isinstance(value, list) or len(value) != LASER_LINES:
        raise CalibrationError(source, "laser_planes", f"expected a list of {LASER_LINES} planes (one per laser line)")
    planes = []
    for k, entry in enumerate(value):
        key = f"laser_planes[{k}]"
        if not isinstance(entry, dict):
            raise CalibrationError(source, key, "expected a mapping {normal, distance, residual_m, points}")
        try:
            normal = np.array([float(v) for v in entry["normal"]])
            distance = float(entry["distance"])
            residual = float(entry.get("residual_m", 0.0))
            count = int(entry.get("points", 0))
        except KeyError as err:
            raise CalibrationError(source, f"{key}.{err.args[0]}", "missing") from None
        except (TypeError, ValueError):
            raise CalibrationError(source, key, "normal must be 3 numbers, distance and residual_m numbers, "
                                   "points an integer") from None
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or abs(np.linalg.norm(normal) - 1.0) > 1e-3:
            raise CalibrationError(source, f"{key}.normal", "expected a unit vector of 3 finite numbers")
        if not np.isfinite(distance) or abs(distance) > MAX_DISTANCE_M:
            raise CalibrationError(source, f"{key}.distance", f"expected a finite number within ±{MAX_DISTANCE_M} m")
        if not np.isfinite(residual) or not 0.0 <= residual < 1.0:
            raise CalibrationError(source, f"{key}.residual_m", "expected a number in [0, 1) m")
        planes.append(LaserPlane(normal / np.linalg.norm(normal), distance, residual, max(count, 0)))
    angle = np.degrees(np.arccos(min(abs(float(planes[0].normal @ planes[1].normal)), 1.0)))
    if angle < MIN_PLANE_ANGLE_DEG:
        raise CalibrationError(source, "laser_planes", f"the two planes are {angle:.1f}° apart: not a cross laser's "
                               f"(at least {MIN_PLANE_ANGLE_DEG:.0f}°)")
    return tuple(planes)

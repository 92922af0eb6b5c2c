"""Spatial-line stereo matching: back-projected planes of image lines, their intersection, the face plane.

Planes are (4,) arrays π with π · (X, 1) = 0 for points X in the left camera optical frame (metres).
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors: ``np.cross``'s arithmetic without its overhead (small vectors)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def backprojected_plane(rig: StereoRig, side: str, line_homogeneous: np.ndarray) -> np.ndarray:
    """Plane through a camera centre and an image line given on normalised coordinates (unit normal)."""
    plane = np.zeros(4)
    if side == "left":
        plane[:3] = line_homogeneous
    else:  # P = [R | T]: π = Pᵀ l
        plane[:3], plane[3] = rig.R.T @ line_homogeneous, rig.T @ line_homogeneous
    normal = plane[:3]
    return plane / np.sqrt(normal.dot(normal))  # np.linalg.norm's arithmetic without its overhead


def rays_on_plane(plane: np.ndarray, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Points (M, 3) where the rays ``origin + t * ray`` (N, 3) meet the plane π, in front (t > 0).

    Rays along the plane (no finite meeting) and those meeting it behind the origin are left out.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(plane[:3] @ origin + plane[3]) / (rays @ plane[:3])
    keep = np.isfinite(t) & (t > 0)
    return origin + t[keep, None] * rays[keep]


@dataclass(frozen=True)
class Line3D:
    """3-D line ``point + s * direction`` (unit direction) and the angle between the two planes it came from."""

    point: np.ndarray
    direction: np.ndarray
    plane_angle_deg: float


def intersect_planes(p1: np.ndarray, p2: np.ndarray) -> Line3D:
    """Line where two planes meet; the point is the one closest to the left camera centre."""
    n1, n2 = p1[:3], p2[:3]
    direction = cross3(n1, n2)
    sine = float(np.linalg.norm(direction))
    direction = direction / sine if sine > 0 else direction
    # closest point to the origin on both planes: solve [n1; n2; d] X = [-d1, -d2, 0]
    A = np.stack([n1, n2, direction])
    point = np.linalg.solve(A, np.array([-p1[3], -p2[3], 0.0])) if sine > 1e-12 else np.full(3, np.nan)
    return Line3D(point=point, direction=direction, plane_angle_deg=float(np.degrees(np.arcsin(min(sine, 1.0)))))


@dataclass(frozen=True)
class FacePlane:
    """End-face plane from two 3-D stripe lines: a point on it, the outward unit normal, the skew gap (m)."""

    point: np.ndarray
    normal: np.ndarray
    skew_gap: float
    crossing_angle_deg: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (m) of points (N, 3) from the plane, positive toward the cameras."""
        return (points - self.point) @ self.normal

    def intersect_rays(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Points (N, 3) where rays ``origin + t * direction`` meet the plane."""
        t = ((self.point - origin) @ self.normal) / (directions @ self.normal)
        return origin + t[:, None] * directions


def face_plane(a: Line3D, b: Line3D) -> FacePlane:
    """Plane of two (nearly) intersecting lines: midpoint of their common perpendicular, normal a x b.

    The normal is oriented toward the left camera (outward from the face seen by the cameras).
    """
    normal = cross3(a.direction, b.direction)
    sine = float(np.linalg.norm(normal))
    normal = normal / sine
    w = a.point - b.point
    p, q, r = a.direction @ a.direction, a.direction @ b.direction, b.direction @ b.direction
    d, e = a.direction @ w, b.direction @ w
    denom = p * r - q * q
    s1, s2 = (q * e - r * d) / denom, (p * e - q * d) / denom
    c1, c2 = a.point + s1 * a.direction, b.point + s2 * b.direction
    centre = 0.5 * (c1 + c2)
    if normal @ centre > 0:  # must point from the face back toward the camera at the origin
        normal = -normal
    return FacePlane(point=centre, normal=normal, skew_gap=float(np.linalg.norm(c1 - c2)),
                     crossing_angle_deg=float(np.degrees(np.arcsin(min(sine, 1.0)))))

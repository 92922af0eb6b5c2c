"""The cross-line laser: irradiance of its two light planes on surfaces, and their analytic traces.

Units: irradiance relative to the room light's (1 = a surface facing the room light at ambient 1).
Frames: left camera optical frame, metres.
"""

import numpy as np

from cyl_locator.sim.scene import Laser

_FAN_EDGE_RAD = np.deg2rad(1.0)
CUTOFF_SIGMAS = 6.0


def irradiance(laser: Laser, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(2, N) irradiance of line 1 and line 2 at surface points with unit normals (no shadowing).

    Gaussian profile across each light plane with a width growing with distance, fluence falling as
    1/distance along the fan, Lambert's cosine at the surface, a soft fan edge.
    """
    rel = points - laser.position
    dist = np.linalg.norm(rel, axis=1)
    v = rel / dist[:, None]
    cos_inc = np.clip(-np.einsum("ij,ij->i", normals, v), 0.0, None)
    sigma = laser.sigma(dist)
    sigma_ref = laser.sigma(laser.reference_distance)
    scale = laser.peak_irradiance * (laser.reference_distance / dist) * (sigma_ref / sigma) * cos_inc
    zp = laser.axes()[2]
    out = np.zeros((2, len(points)))
    for i, (n_plane, u_fan) in enumerate(zip(laser.plane_normals(), laser.line_directions(), strict=True)):
        s = rel @ n_plane
        near = np.abs(s) < CUTOFF_SIGMAS * sigma
        fan = np.abs(np.arctan2(v[near] @ u_fan, v[near] @ zp))
        edge = np.clip((np.deg2rad(laser.fan_angle_deg) / 2 - fan) / _FAN_EDGE_RAD + 0.5, 0.0, 1.0)
        out[i, near] = scale[near] * np.exp(-0.5 * (s[near] / sigma[near]) ** 2) * edge
    return out


def plane_trace(laser: Laser, line: int, point: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3-D line (point, unit direction) where light plane ``line`` (0 or 1) cuts a surface plane."""
    n1 = laser.plane_normals()[line]
    n2 = np.asarray(normal, dtype=float)
    direction = np.cross(n1, n2)
    direction /= np.linalg.norm(direction)
    # point on both planes closest to the projector: solve [n1; n2; dir] x = [n1·P, n2·Q, dir·P]
    A = np.stack([n1, n2, direction])
    b = np.array([n1 @ laser.position, n2 @ point, direction @ laser.position])
    return np.linalg.solve(A, b), direction

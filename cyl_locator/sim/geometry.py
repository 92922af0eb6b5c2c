"""Ray casting against the part (flat face, rounded edge, side, bore) and the background plane.

Rays are given in the left camera optical frame (metres). The part frame has its origin at the face
centre, z along the outward face normal; the face is the disc z = 0, the body lies at z < 0.
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.parts import Part
from cyl_locator.recognition.part_model import BORE, FACE, FILLET, NONE, SIDE, cast_part, part_normals
from cyl_locator.sim.scene import Background, Pose

BACKGROUND = 0
SURFACE_NAMES = {NONE: "none", BACKGROUND: "background", FACE: "face", FILLET: "fillet", SIDE: "side",
                 BORE: "bore"}
_CHUNK = 400_000


@dataclass
class Hits:
    """First surface hit along each ray; ``local`` holds part-frame (or background-plane) coordinates."""

    t: np.ndarray
    surface: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    local: np.ndarray


def background_basis(background: Background) -> np.ndarray:
    """Rows eu, ev, n of the background plane's texture frame."""
    n, _ = background.plane()
    eu = np.cross([0.0, 1.0, 0.0], n)
    eu /= np.linalg.norm(eu)
    return np.stack([eu, np.cross(n, eu), n])


def cast(origin: np.ndarray, directions: np.ndarray, part: Part | None, pose: Pose,
         background: Background) -> Hits:
    """First hits of rays ``origin + t * directions`` (unit directions, left optical frame)."""
    origin = np.asarray(origin, dtype=float)
    out_t, out_s = [], []
    frame = pose.frame()
    o_local = frame @ (origin - pose.centre)
    n_bg, d_bg = background.plane()
    for start in range(0, len(directions), _CHUNK):
        d = directions[start : start + _CHUNK]
        with np.errstate(invalid="ignore", divide="ignore"):
            denom = d @ n_bg
            t_bg = np.where(denom < 0, (d_bg - n_bg @ origin) / denom, np.inf)
        t = np.where(t_bg > 0, t_bg, np.inf)
        s = np.where(np.isfinite(t), BACKGROUND, NONE).astype(np.int8)
        if part is not None:
            t_part, s_part = cast_part(o_local, d @ frame.T, part)
            closer = t_part < t
            t[closer] = t_part[closer]
            s[closer] = s_part[closer]
        out_t.append(t)
        out_s.append(s)
    t = np.concatenate(out_t) if out_t else np.zeros(0)
    surface = np.concatenate(out_s) if out_s else np.zeros(0, dtype=np.int8)
    finite = np.isfinite(t)
    point = origin + np.where(finite, t, 0.0)[:, None] * directions
    local = np.zeros_like(point)
    normal = np.zeros_like(point)
    is_part = surface >= FACE
    if part is not None and np.any(is_part):
        local[is_part] = (point[is_part] - pose.centre) @ frame.T
        normal[is_part] = part_normals(local[is_part], surface[is_part], part) @ frame
    bg = surface == BACKGROUND
    basis = background_basis(background)
    local[bg] = point[bg] @ basis.T
    normal[bg] = n_bg
    return Hits(t=t, surface=surface, point=point, normal=normal, local=local)

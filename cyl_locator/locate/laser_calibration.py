"""The cross laser's two light planes from stereo views of a flat surface under it (``cyl-calibrate laser``).

Each view shows the two stripes on one flat surface (a board, the table, a wall); the locator's first stages
find the cross and make each stripe's 3-D line (the spatial-line stereo match). One laser line's 3-D lines at
two or more distances span its light plane, as laser-triangulation sensors are calibrated. Frames: left
camera optical frame, metres.
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.laser_planes import LaserPlane, fit_plane
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.cross import find_cross, match_stripes
from cyl_locator.locate.failure import LocateFailure
from cyl_locator.locate.pipeline import prepare_images
from cyl_locator.locate.spatial import backprojected_plane, rays_on_plane


class LaserCalibrationError(ValueError):
    """The views do not determine the light planes (the message says why)."""


@dataclass(frozen=True)
class LaserView:
    """One view's two stripe lines on the flat surface: points (N, 3) along each, and the surface's depth (m)."""

    lines: tuple[np.ndarray, np.ndarray]
    depth: float


def view_lines(rig: StereoRig, left: np.ndarray, right: np.ndarray, cfg: LocatorConfig | None = None,
               max_skew_gap_m: float = 2e-4) -> LaserView:
    """The two stripes of one view as 3-D points on their lines; LocateFailure names what is missing.

    Each left stripe sample's ray meets the right stripe's back-projected plane: points along the stripe's
    3-D line where both cameras see it.
    """
    cfg = cfg or LocatorConfig()
    images = prepare_images(rig, left, right, cfg, {})
    stripes = find_cross(rig, images, cfg).stripes
    _, plane = match_stripes(rig, stripes["left"], stripes["right"])
    if plane.skew_gap > max_skew_gap_m:
        raise LocateFailure(f"the two stripes pass {1000 * plane.skew_gap:.2f} mm apart: not one flat surface")
    out = []
    for left_stripe, right_stripe in zip(stripes["left"], stripes["right"], strict=True):
        origin, rays = rig.rays("left", left_stripe.pixels)
        out.append(rays_on_plane(backprojected_plane(rig, "right", right_stripe.line.homogeneous), origin, rays))
    return LaserView(lines=(out[0], out[1]), depth=float(plane.point[2]))


def fit_laser_planes(views: list[LaserView], min_spread_m: float = 0.02,
                     max_residual_m: float = 3e-4) -> tuple[LaserPlane, LaserPlane]:
    """Both light planes from the views' stripe lines; LaserCalibrationError when they do not fix them.

    The first view's two lines name the planes; each later view's lines go to the plane whose direction they
    keep (a laser line keeps its direction on any surface within 45°). A plane needs lines over
    ``min_spread_m`` of depth and must fit them within ``max_residual_m`` RMS.
    """
    if len(views) < 2:
        raise LaserCalibrationError(f"{len(views)} usable view(s): at least two, at different distances, are needed")
    reference = [_direction(p) for p in views[0].lines]
    groups: list[list[np.ndarray]] = [[views[0].lines[0]], [views[0].lines[1]]]
    for view in views[1:]:
        d = [_direction(p) for p in view.lines]
        straight = abs(d[0] @ reference[0]) + abs(d[1] @ reference[1])
        crossed = abs(d[0] @ reference[1]) + abs(d[1] @ reference[0])
        order = (0, 1) if straight >= crossed else (1, 0)
        for k, j in enumerate(order):
            groups[k].append(view.lines[j])
    depths = [v.depth for v in views]
    if max(depths) - min(depths) < min_spread_m:
        raise LaserCalibrationError(f"the views span {1000 * (max(depths) - min(depths)):.0f} mm of depth: move the "
                                    f"surface over at least {1000 * min_spread_m:.0f} mm")
    planes = []
    for k, lines in enumerate(groups):
        plane = fit_plane(np.concatenate(lines))
        if plane.residual_m > max_residual_m:
            raise LaserCalibrationError(f"laser line {k}: its stripes fit one plane only within "
                                        f"{1000 * plane.residual_m:.2f} mm RMS (the laser or the rig moved, or a "
                                        "surface was not flat)")
        planes.append(plane)
    return planes[0], planes[1]


def _direction(points: np.ndarray) -> np.ndarray:
    """Unit direction of the points' line (principal axis)."""
    _, _, vt = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)
    return vt[0]

"""Model-based pose of a cylindrical part from its silhouette in the left image.

Every sub-pixel silhouette point's viewing ray grazes the part: the smallest signed distance between the
ray and the part's surface (a rounded cylinder: radius, fillet, length) is zero. Least squares over the
face centre and the normal (two angles), or over the centre alone in a known face plane, with a robust
loss, so outline points where another object touches the silhouette do not pull the fit. Left optical
frame, metres; the part frame is the simulator's (origin at the face centre, z the outward face normal).
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from cyl_locator.robot.poses import axes_about, rotation_matrix

_SAMPLES = 24
_REFINES = 3
MAX_RAYS = 160
RIM_WEIGHT = 0.5  # of the rays at the face's rounded edge in a fit in a known plane (see fit_silhouette)


@dataclass(frozen=True)
class Cylinder:
    """Outer radius, fillet radius of the rounded edge and axial length (m)."""

    radius: float
    fillet: float
    length: float


@dataclass(frozen=True)
class FitResult:
    """Face centre and unit normal, RMS miss distance (m) of the silhouette rays that fit, and their count."""

    centre: np.ndarray
    normal: np.ndarray
    silhouette_rms: float
    inliers: int


def rounded_cylinder_sdf(local: np.ndarray, shape: Cylinder) -> np.ndarray:
    """Signed distance (m) of part-frame points (..., 3) from the part's surface.

    The face z = 0 meets the side through the rounded edge; the body ends sharp-edged at z = -length.
    Exact at the surface, a bound elsewhere.
    """
    return _sdf_rz(np.hypot(local[..., 0], local[..., 1]), local[..., 2], shape)


def _sdf_rz(rho: np.ndarray, z: np.ndarray, shape: Cylinder) -> np.ndarray:
    """The signed distance at distance ``rho`` from the axis and height ``z`` (the part is symmetric about z)."""
    qx = rho - (shape.radius - shape.fillet)
    qz = z + shape.fillet
    top = np.hypot(np.maximum(qx, 0.0), np.maximum(qz, 0.0)) + np.minimum(np.maximum(qx, qz), 0.0) - shape.fillet
    return np.maximum(top, -(z + shape.length))


def _part_frame_rays(origin: np.ndarray, directions: np.ndarray, centre: np.ndarray,
                     normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray origin (3,) and directions (N, 3) in the part frame."""
    frame = axes_about(normal).T
    return frame @ (origin - centre), directions @ frame.T


def closest_approach(origin: np.ndarray, directions: np.ndarray, centre: np.ndarray, normal: np.ndarray,
                     shape: Cylinder, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(miss, t): each ray's smallest signed distance (m) to the part and the ray parameter where it occurs.

    The ray is sampled over the part's extent about its closest approach to the part's middle, then around
    the best sample, refined. ``guess`` (ray parameters of a nearby pose, as a fit's previous evaluation
    gives) skips the first, coarsest round; rays whose minimum then lies outside the window are searched
    afresh.
    """
    o, d = _part_frame_rays(origin, directions, centre, normal)
    mid = centre - normal * shape.length / 2
    t0 = (mid - origin) @ directions.T
    reach = shape.length / 2 + shape.radius
    if guess is None:
        lo, hi, rounds = t0 - reach, t0 + reach, _REFINES + 1
    else:
        wide = 4 * reach / (_SAMPLES - 1)  # the window the first round leaves
        lo, hi, rounds = guess - wide, guess + wide, _REFINES
    # along a ray the squared distance from the axis is quadratic in t and the height linear
    a = (d[:, 0] ** 2 + d[:, 1] ** 2)[:, None]
    b = (2 * (o[0] * d[:, 0] + o[1] * d[:, 1]))[:, None]
    c = o[0] ** 2 + o[1] ** 2
    fractions = np.linspace(0, 1, _SAMPLES)[None, :]
    rows, lost = np.arange(len(directions)), None
    for _ in range(rounds):
        t = lo[:, None] + (hi - lo)[:, None] * fractions
        sdf = _sdf_rz(np.sqrt(np.maximum((a * t + b) * t + c, 0.0)), o[2] + t * d[:, 2:], shape)
        k = np.argmin(sdf, axis=1)
        if lost is None and guess is not None:
            lost = (k == 0) | (k == _SAMPLES - 1)
        step = (hi - lo) / (_SAMPLES - 1)
        centre_t = t[rows, k]
        lo, hi = centre_t - 2 * step, centre_t + 2 * step
    miss = sdf[rows, k]
    if lost is not None and lost.any():
        miss[lost], centre_t[lost] = closest_approach(origin, directions[lost], centre, normal, shape)
    return miss, centre_t


def ray_miss(origin: np.ndarray, directions: np.ndarray, centre: np.ndarray, normal: np.ndarray,
             shape: Cylinder) -> np.ndarray:
    """Smallest signed distance (m) between each ray and the part (0 for a grazing ray, < 0 if it enters)."""
    return closest_approach(origin, directions, centre, normal, shape)[0]


def _sdf_along(origin: np.ndarray, directions: np.ndarray, t: np.ndarray, centre: np.ndarray, normal: np.ndarray,
               shape: Cylinder) -> np.ndarray:
    """The part's signed distance at the ray points origin + t * direction."""
    o, d = _part_frame_rays(origin, directions, centre, normal)
    return rounded_cylinder_sdf(o + t[:, None] * d, shape)


def _behind_rounded_edge(origin: np.ndarray, directions: np.ndarray, centre: np.ndarray, normal: np.ndarray,
                         shape: Cylinder) -> np.ndarray:
    """Mask of the rays whose closest approach to the part lies behind its face's rounded edge (and as much again)."""
    _, t = closest_approach(origin, directions, centre, normal, shape)
    return (origin + t[:, None] * directions - centre) @ normal < -2 * shape.fillet


def fit_silhouette(origin: np.ndarray, directions: np.ndarray, shape: Cylinder, centre: np.ndarray,
                   normal: np.ndarray, plane_d: float | None = None, scale_m: float = 0.0005) -> FitResult:
    """Face centre and normal from silhouette rays, starting from ``centre`` / ``normal``.

    With ``plane_d`` the face plane n . x = d is known (normal and offset, from the stereo pair): only the
    centre's position in that plane is fitted, the rays grazing the face's rounded edge weighted by
    RIM_WEIGHT: the outline there is found inside the silhouette (the fillet turns away from the light and
    darkens towards the edge; measured 0.3-1.9 mm in), while the side and the back end are sharp. On the
    simulated tabletop half weight brings the fused position error from 0.60 to 0.42 mm median.
    ``scale_m`` is the robust loss's scale: misses beyond it count less (another object touching the
    outline, a shadowed edge).
    """
    if len(directions) > MAX_RAYS:
        keep = np.linspace(0, len(directions) - 1, MAX_RAYS).astype(int)
        directions = directions[keep]
    base = axes_about(normal)
    weight = np.ones(len(directions))
    if plane_d is not None:
        centre = centre + (plane_d - normal @ centre) * normal
        weight[~_behind_rounded_edge(origin, directions, centre, normal, shape)] = RIM_WEIGHT

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if plane_d is not None:
            return centre + base[:, 0] * x[0] + base[:, 1] * x[1], normal
        return x[:3], (base @ rotation_matrix(np.array([x[3], x[4], 0.0])))[:, 2]

    last: dict[str, np.ndarray] = {}

    def residuals(x: np.ndarray) -> np.ndarray:
        miss, last["t"] = closest_approach(origin, directions, *unpack(x), shape, last.get("t"))
        last["x"], last["miss"] = x.copy(), miss
        return weight * miss

    def jacobian(x: np.ndarray) -> np.ndarray:
        """Each miss is a minimum over its ray: to first order its change is the SDF's at the fixed closest point."""
        if "x" not in last or not np.array_equal(last["x"], x):
            residuals(x)
        columns = []
        for i, h in enumerate(steps):
            moved = x.copy()
            moved[i] += h
            change = _sdf_along(origin, directions, last["t"], *unpack(moved), shape) - last["miss"]
            columns.append(weight * change / h)
        return np.stack(columns, axis=1)

    x0 = np.zeros(2) if plane_d is not None else np.concatenate([centre, [0.0, 0.0]])
    scale = [0.001] * 2 if plane_d is not None else [0.001] * 3 + [0.01] * 2
    steps = [1e-4 * s for s in scale]  # 0.1 µm, 1 µrad
    # tolerances: 1e-3 relative (steps of a few µm) is far below the silhouette's noise; 1e-5 took twice the evaluations
    fit = least_squares(residuals, x0, jac=jacobian, loss="soft_l1", f_scale=scale_m, x_scale=scale, max_nfev=60,
                        ftol=1e-3, xtol=1e-3)
    c, n = unpack(fit.x)
    miss = ray_miss(origin, directions, c, n, shape)
    good = np.abs(miss) < 3 * scale_m
    return FitResult(c, n, float(np.sqrt(np.mean(miss[good] ** 2))) if good.any() else float("inf"), int(good.sum()))

"""The end face's plane from both images directly: the plane that maps the left face pixels onto the right image.

Dense block matching is biased on slanted surfaces (the smoothness terms favour fronto-parallel disparity;
on the simulated tabletop 0.35 px, about 1 mm of depth at 0.8 m). On the flat, textured face the plane is
found instead by photometric alignment: each left pixel inside the face is cast onto a candidate plane,
projected into the right image (with distortion) and compared there, with a gain and an offset between
the cameras; least squares over the plane's normal (two angles) and distance. Left optical frame, metres.
"""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from cyl_locator.calibration import StereoRig
from cyl_locator.recognition.image_window import smoothed_window
from cyl_locator.robot.poses import axes_about, rotation_matrix

MAX_PIXELS = 3000
SMOOTH_PX = 1.5
RIGHT_MARGIN_PX = 24  # how far the face may move in the right image during the fit


@dataclass(frozen=True)
class FacePlane:
    """Unit normal n (towards the cameras), the plane n . x = d, and the photometric RMS (grey levels)."""

    normal: np.ndarray
    d: float
    rms: float
    pixels: int


def _outline(rig: StereoRig, centre: np.ndarray, basis: np.ndarray, radius: float) -> np.ndarray:
    ring = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    return rig.project("left", centre + radius * (np.cos(ring)[:, None] * basis[:, 0] +
                                                  np.sin(ring)[:, None] * basis[:, 1]))


def face_pixels(rig: StereoRig, centre: np.ndarray, normal: np.ndarray, radius: float, inner: float,
                rng: np.random.Generator, limit: int = MAX_PIXELS) -> np.ndarray:
    """Left-image pixels (N, 2) whose rays meet the face's annulus ``inner`` < r < ``radius`` (at most ``limit``)."""
    basis = axes_about(normal)
    outline = _outline(rig, centre, basis, radius)
    lo = np.maximum(np.floor(outline.min(axis=0)).astype(int), 0)
    hi = np.minimum(np.ceil(outline.max(axis=0)).astype(int), [rig.left.width - 1, rig.left.height - 1])
    if np.any(hi <= lo):
        return np.zeros((0, 2))
    mask = np.zeros((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), np.uint8)
    cv2.fillPoly(mask, [np.round(outline - lo).astype(np.int32).reshape(-1, 1, 2)], 1)
    if inner > 0:  # the bore
        cv2.fillPoly(mask, [np.round(_outline(rig, centre, basis, inner) - lo).astype(np.int32).reshape(-1, 1, 2)], 0)
    v, u = np.nonzero(mask)
    pixels = np.stack([u + lo[0], v + lo[1]], axis=1).astype(float)
    if len(pixels) > limit:
        pixels = pixels[rng.choice(len(pixels), limit, replace=False)]
    return pixels


def _bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Image values at sub-pixel points, in float64 (cv2.remap would round the positions to 1/32 px)."""
    h, w = image.shape
    x = np.clip(uv[:, 0], 0, w - 1.001)
    y = np.clip(uv[:, 1], 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    a, b = image[y0, x0].astype(float), image[y0, x0 + 1].astype(float)
    c, d = image[y0 + 1, x0].astype(float), image[y0 + 1, x0 + 1].astype(float)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def refine_face_plane(rig: StereoRig, left: np.ndarray, right: np.ndarray, pixels: np.ndarray,
                      normal: np.ndarray, d: float) -> FacePlane:
    """The plane (start: n . x = d) best mapping the left ``pixels`` onto the right image."""
    gl, left_at = smoothed_window(left, pixels, SMOOTH_PX)
    values = gl[pixels[:, 1].astype(int) - left_at[1], pixels[:, 0].astype(int) - left_at[0]].astype(float)
    origin, rays = rig.rays("left", pixels)
    basis = axes_about(normal)

    def plane(x: np.ndarray) -> tuple[np.ndarray, float]:
        n = (basis @ rotation_matrix(np.array([x[0], x[1], 0.0])))[:, 2]
        return n, d + x[2]

    def in_right(x: np.ndarray) -> np.ndarray:
        """Where the left pixels fall in the right image for plane parameters ``x``."""
        n, dist = plane(x)
        t = (dist - origin @ n) / (rays @ n)
        return rig.project("right", origin + t[:, None] * rays)

    start = in_right(np.zeros(3))
    gr, right_at = smoothed_window(right, start, SMOOTH_PX, RIGHT_MARGIN_PX)
    gradient = np.dstack([cv2.Sobel(gr, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8),
                          cv2.Sobel(gr, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)])
    # the pixels' motion per unit of each parameter, at the start: within the fit's few degrees and
    # millimetres it changes by a few per cent, which costs the solver no more iterations than exact columns
    motion = np.stack([(in_right(np.eye(3)[i] * h) - start) / h for i, h in enumerate((1e-4, 1e-4, 1e-6))], axis=2)
    last: dict[str, object] = {}

    def residuals(x: np.ndarray) -> np.ndarray:
        uv = in_right(x) - right_at  # in the smoothed window
        seen = _bilinear(gr, uv)
        centred = seen - seen.mean()  # gain and offset between the cameras, by linear regression
        gain = float(centred @ (values - values.mean())) / max(float(centred @ centred), 1e-12)
        last.update(x=x.copy(), uv=uv, gain=gain)
        return values - values.mean() - gain * centred

    def jacobian(x: np.ndarray) -> np.ndarray:
        """The right image's gradient times the pixels' motion; gain and offset held (variable projection)."""
        if "x" not in last or not np.array_equal(last["x"], x):
            residuals(x)
        uv = last["uv"].astype(np.float32)
        grad = cv2.remap(gradient, uv[:, :1], uv[:, 1:], cv2.INTER_LINEAR)  # 1/32 px is ample for a gradient
        grad = grad.reshape(-1, 2)
        return -last["gain"] * (grad[:, :1] * motion[:, 0] + grad[:, 1:] * motion[:, 1])

    fit = least_squares(residuals, np.zeros(3), jac=jacobian, loss="soft_l1", f_scale=5.0,
                        x_scale=[0.005, 0.005, 0.0005], max_nfev=100, ftol=1e-3, xtol=1e-3)
    n, dist = plane(fit.x)
    return FacePlane(n, float(dist), float(np.sqrt(np.mean(fit.fun**2))), len(pixels))

"""OpenCV's plumb_bob (5) and rational_polynomial (8) lens distortion on normalised coordinates.

Coefficients are ordered as OpenCV and ROS store them: k1, k2, p1, p2, k3[, k4, k5, k6].
Points are (N, 2) arrays of normalised image coordinates (x/z, y/z) of the camera optical frame.
"""

import numpy as np

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}


def _coefficients(dist: np.ndarray) -> np.ndarray:
    c = np.zeros(8)
    c[: len(dist)] = dist
    return c


def distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply lens distortion to ideal normalised points (N, 2)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _coefficients(dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def undistort(xy_distorted: np.ndarray, dist: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Invert :func:`distort` by Newton's method with the analytic Jacobian (converges to ~1e-15)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _coefficients(dist)
    target = np.asarray(xy_distorted, dtype=float)
    if not np.any(_coefficients(dist)):
        return target.copy()
    xy = target.copy()
    for _ in range(iterations):
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        a = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        b = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = a / b
        da = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        db = k4 + r2 * (2 * k5 + 3 * k6 * r2)
        d_radial = (da * b - a * db) / (b * b)
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - target[..., 0]
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - target[..., 1]
        j11 = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x
        j12 = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
        j21 = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
        j22 = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x
        det = j11 * j22 - j12 * j21
        step_x = (j22 * fx - j12 * fy) / det
        step_y = (j11 * fy - j21 * fx) / det
        xy = xy - np.stack([step_x, step_y], axis=-1)
        if max(np.max(np.abs(step_x), initial=0.0), np.max(np.abs(step_y), initial=0.0)) < 1e-15:
            break
    return xy

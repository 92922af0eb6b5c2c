"""OpenCV's plumb_bob (5) and rational_polynomial (8) lens distortion on normalised coordinates.

Coefficients are ordered as OpenCV and ROS store them: k1, k2, p1, p2, k3[, k4, k5, k6].
Points are (N, 2) arrays of normalised image coordinates (x/z, y/z) of the camera optical frame.
"""

import math

import numpy as np

from cyl_locator.compiled import F81, F82, kernel

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}
_ITERATIONS, _EPSILON = 50, 1e-14  # OpenCV's criteria (COUNT | EPS) as this module runs them


def _coefficients(dist: np.ndarray) -> np.ndarray:
    c = np.zeros(8)
    c[: len(dist)] = dist
    return c


def distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply lens distortion to ideal normalised points (N, 2)."""
    return _distort(np.asarray(xy, dtype=float).reshape(-1, 2), _coefficients(dist))


@kernel((F82, F81))
def _distort(xy: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """:func:`distort` with all eight coefficients."""
    k1, k2, p1, p2, k3, k4, k5, k6 = coefficients
    out = np.empty_like(xy)
    for i in range(len(xy)):
        x, y = xy[i, 0], xy[i, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        out[i, 0] = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        out[i, 1] = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return out


def undistort(xy_distorted: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort`: OpenCV's iterative undistortion (``undistortPointsIter``, as 4.10 computes it).

    Run to 1e-14 in normalised units or 50 iterations.
    """
    target = np.asarray(xy_distorted, dtype=float)
    if not np.any(dist) or not len(target):
        return target.copy()
    return _undistort(np.ascontiguousarray(target.reshape(-1, 2)), _coefficients(dist)).reshape(target.shape)


@kernel((F82, F81))
def _undistort(xy: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """:func:`undistort` with all eight coefficients."""
    k1, k2, p1, p2, k3, k4, k5, k6 = coefficients
    out = np.empty_like(xy)
    for i in range(len(xy)):
        x0, y0 = xy[i, 0], xy[i, 1]
        x, y = x0, y0
        for _ in range(_ITERATIONS):
            r2 = x * x + y * y
            icdist = (1 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1 + ((k3 * r2 + k2) * r2 + k1) * r2)
            if icdist < 0:  # beyond where the model folds back: left as it is
                x, y = x0, y0
                break
            dx, dy = 2 * p1 * x * y + p2 * (r2 + 2 * x * x), p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x, y = (x0 - dx) * icdist, (y0 - dy) * icdist
            r2 = x * x + y * y  # distorted again, in OpenCV's order of operations, for its stopping test
            r4, r6 = r2 * r2, r2 * r2 * r2
            cdist, icdist2 = 1 + k1 * r2 + k2 * r4 + k3 * r6, 1.0 / (1 + k4 * r2 + k5 * r4 + k6 * r6)
            xd = x * cdist * icdist2 + p1 * (2 * x * y) + p2 * (r2 + 2 * x * x)
            yd = y * cdist * icdist2 + p1 * (r2 + 2 * y * y) + p2 * (2 * x * y)
            if math.sqrt((xd - x0) ** 2 + (yd - y0) ** 2) < _EPSILON:
                break
        out[i, 0], out[i, 1] = x, y
    return out

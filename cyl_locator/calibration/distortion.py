"""OpenCV's plumb_bob (5) and rational_polynomial (8) lens distortion on normalised coordinates.

Coefficients are ordered as OpenCV and ROS store them: k1, k2, p1, p2, k3[, k4, k5, k6].
Points are (N, 2) arrays of normalised image coordinates (x/z, y/z) of the camera optical frame.
"""

import cv2
import numpy as np

from cyl_locator.compiled import F81, F82, kernel

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}
_IDENTITY = np.eye(3)
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-14)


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
    """Invert :func:`distort` (OpenCV's iterative undistortion, run to 1e-14 in normalised units)."""
    target = np.asarray(xy_distorted, dtype=float)
    if not np.any(dist) or not len(target):
        return target.copy()
    out = cv2.undistortPointsIter(target.reshape(-1, 1, 2), _IDENTITY, np.asarray(dist, dtype=float), None, None,
                                  _CRITERIA)
    return out.reshape(target.shape)

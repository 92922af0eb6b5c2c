"""OpenCV's plumb_bob (5) and rational_polynomial (8) lens distortion on normalised coordinates.

Coefficients are ordered as OpenCV and ROS store them: k1, k2, p1, p2, k3[, k4, k5, k6].
Points are (N, 2) arrays of normalised image coordinates (x/z, y/z) of the camera optical frame.
"""

import cv2
import numpy as np

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}
_IDENTITY = np.eye(3)
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-14)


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


def undistort(xy_distorted: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort` (OpenCV's iterative undistortion, run to 1e-14 in normalised units)."""
    target = np.asarray(xy_distorted, dtype=float)
    if not np.any(dist) or not len(target):
        return target.copy()
    out = cv2.undistortPointsIter(target.reshape(-1, 1, 2), _IDENTITY, np.asarray(dist, dtype=float), None, None,
                                  _CRITERIA)
    return out.reshape(target.shape)

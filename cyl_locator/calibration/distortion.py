"""OpenCV's plumb_bob (5) and rational_polynomial (8) lens distortion on normalised coordinates.

Coefficients are ordered as OpenCV and ROS store them: k1, k2, p1, p2, k3[, k4, k5, k6].
Points are (N, 2) arrays of normalised image coordinates (x/z, y/z) of the camera optical frame.
"""

import functools
from types import ModuleType

import numpy as np

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}


def coefficients(dist: np.ndarray) -> np.ndarray:
    """All eight of OpenCV's coefficients (the missing ones zero), as the lens kernels take them."""
    c = np.zeros(8)
    c[: len(dist)] = dist
    return c


@functools.cache
def _kernels() -> ModuleType:
    """The compiled lens model, imported at its first use.

    A process that never distorts a point (the grasp node, a real camera's driver) never loads numba and LLVM
    (0.3 s and some 70 MiB).
    """
    from cyl_locator.calibration import lens_kernels  # noqa: PLC0415
    return lens_kernels


def distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply lens distortion to ideal normalised points (N, 2)."""
    return _kernels().distort(np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(-1, 2)), coefficients(dist))


def undistort(xy_distorted: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort`: OpenCV's iterative undistortion (``undistortPointsIter``, as 4.10 computes it).

    Run to 1e-14 in normalised units or 50 iterations.
    """
    target = np.asarray(xy_distorted, dtype=float)
    if not np.any(dist) or not len(target):
        return target.copy()
    return _kernels().undistort(np.ascontiguousarray(target.reshape(-1, 2)), coefficients(dist)).reshape(target.shape)


def normalised(pixels: np.ndarray, intrinsics: np.ndarray, eight: np.ndarray) -> np.ndarray:
    """Ideal normalised points (N, 2) of distorted pixels; ``intrinsics`` (fx, fy, cx, cy), ``eight`` coefficients."""
    return _kernels().normalised(np.ascontiguousarray(pixels, dtype=float).reshape(-1, 2), intrinsics, eight)


def rays(pixels: np.ndarray, intrinsics: np.ndarray, eight: np.ndarray) -> np.ndarray:
    """Unit viewing directions (N, 3) of distorted pixels; ``intrinsics`` (fx, fy, cx, cy), ``eight`` coefficients."""
    return _kernels().rays(np.ascontiguousarray(pixels, dtype=float).reshape(-1, 2), intrinsics, eight)


def unit_rays(xy: np.ndarray) -> np.ndarray:
    """Unit viewing directions (N, 3) through ideal normalised points (N, 2)."""
    return _kernels().unit_rays(np.ascontiguousarray(xy, dtype=float).reshape(-1, 2))


def pixels(xy: np.ndarray, intrinsics: np.ndarray, eight: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) of ideal normalised points; ``intrinsics`` (fx, fy, cx, cy), ``eight`` coefficients."""
    return _kernels().pixels(np.ascontiguousarray(xy, dtype=float).reshape(-1, 2), intrinsics, eight)

"""The lens model's compiled kernels (numba), imported by :mod:`cyl_locator.calibration.distortion` at first use.

Points are C-contiguous (N, 2) normalised coordinates or pixels; coefficients all eight of OpenCV's,
intrinsics (fx, fy, cx, cy) in pixels.
"""

import math

import numpy as np

from cyl_locator.compiled import F81, F82, kernel

ITERATIONS, EPSILON = 50, 1e-14  # OpenCV's criteria (COUNT | EPS) as undistort runs them


@kernel((F82, F81))
def distort(xy: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Distorted normalised points (N, 2) of ideal ones, all eight coefficients given."""
    k1, k2, p1, p2, k3, k4, k5, k6 = coefficients
    out = np.empty_like(xy)
    for i in range(len(xy)):
        x, y = xy[i, 0], xy[i, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        out[i, 0] = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        out[i, 1] = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return out


@kernel((F82, F81))
def undistort(xy: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Ideal normalised points (N, 2) of distorted ones, all eight coefficients given.

    OpenCV 4.10's ``undistortPointsIter``, to 1e-14 or 50 iterations; a point beyond where the model folds back
    is left as it is.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = coefficients
    out = np.empty_like(xy)
    for i in range(len(xy)):
        x0, y0 = xy[i, 0], xy[i, 1]
        x, y = x0, y0
        for _ in range(ITERATIONS):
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
            if math.sqrt((xd - x0) ** 2 + (yd - y0) ** 2) < EPSILON:
                break
        out[i, 0], out[i, 1] = x, y
    return out


@kernel((F82, F81, F81))
def normalised(pixels: np.ndarray, intrinsics: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Ideal normalised points (N, 2) of distorted pixels (N, 2)."""
    fx, fy, cx, cy = intrinsics
    xy = np.empty_like(pixels)
    for i in range(len(pixels)):
        xy[i, 0], xy[i, 1] = (pixels[i, 0] - cx) / fx, (pixels[i, 1] - cy) / fy
    return undistort(xy, coefficients)


@kernel((F82, F81, F81))
def rays(pixels: np.ndarray, intrinsics: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Unit viewing directions (N, 3) of distorted pixels (N, 2), in the camera's optical frame."""
    return unit_rays(normalised(pixels, intrinsics, coefficients))


@kernel((F82,))
def unit_rays(xy: np.ndarray) -> np.ndarray:
    """Unit viewing directions (N, 3) through ideal normalised points (N, 2): (x, y, 1) / |(x, y, 1)|."""
    out = np.empty((len(xy), 3))
    for i in range(len(xy)):
        x, y = xy[i, 0], xy[i, 1]
        length = math.sqrt((x * x + y * y) + 1.0)
        out[i, 0], out[i, 1], out[i, 2] = x / length, y / length, 1.0 / length
    return out


@kernel((F82, F81, F81))
def pixels(xy: np.ndarray, intrinsics: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) of ideal normalised points (N, 2)."""
    fx, fy, cx, cy = intrinsics
    out = distort(xy, coefficients)
    for i in range(len(out)):
        out[i, 0], out[i, 1] = fx * out[i, 0] + cx, fy * out[i, 1] + cy
    return out

"""Gaussian-smoothed windows of an image around a set of points (smoothing only where it is needed)."""

import cv2
import numpy as np


def smoothed_window(image: np.ndarray, points: np.ndarray, sigma_px: float,
                    margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The image around ``points`` (N, 2) plus ``margin_px``, smoothed in float32, and its top-left corner (u, v).

    The window reaches four sigmas beyond the margin, so values inside the margin are those of smoothing the
    whole image (up to the image border, which is replicated as OpenCV does).
    """
    pad = int(np.ceil(margin_px + 4 * sigma_px))
    h, w = image.shape
    lo = np.clip(np.floor(points.min(axis=0)).astype(int) - pad, 0, [w - 2, h - 2])
    hi = np.clip(np.ceil(points.max(axis=0)).astype(int) + pad + 1, lo + 2, [w, h])
    window = image[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float32)
    return cv2.GaussianBlur(window, (0, 0), sigma_px), lo

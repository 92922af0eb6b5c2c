"""Laser stripe extraction: coarse lines of the cross, then sub-pixel stripe centres along each line.

Pixel coordinates are distorted image pixels (OpenCV convention, centre of the top-left pixel at 0, 0).
Centres are the grey-gravity centroid across the stripe (unbiased on saturated cores), re-centred once
on the first estimate so the window is symmetric about the stripe.
"""

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from cyl_locator.locate.lines import signed

COARSE_SCALE = 4
_TOPHAT = np.ones((5, 5), np.uint8)


@dataclass
class StripeSamples:
    """Sub-pixel stripe centres along a curve.

    Pixels (N, 2), peak height above background (DN), whether saturated, and which of the sampled
    points each one is (index).
    """

    pixels: np.ndarray
    strength: np.ndarray
    saturated: np.ndarray
    index: np.ndarray


def coarse_lines(image: np.ndarray, max_lines: int = 12, min_votes: int = 25, candidates: int = 40,
                 same_angle_deg: float = 3.0, same_offset_px: float = 12.0, max_pixels: int = 5000,
                 ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Up to ``max_lines`` distinct bright straight ridges, strongest first.

    Each is (point, unit direction, score) in full-resolution pixels; the score is the summed ridge response.

    The image is reduced 4x (two Gaussian pyramid levels), ridges enhanced by a white top-hat and the
    ridge pixels above an eighth of the brightest ridges' response voted into a Hough transform. The
    strongest peaks, ranked by their summed ridge response (over at most ``max_pixels`` of the strongest
    ridge pixels), are refined by a total-least-squares fit of their ridge pixels; a line within
    ``same_angle_deg`` and ``same_offset_px`` of a stronger one is the same line. Which of them are the
    cross on the face is for stereo to decide: a stripe on a dark face may be fainter than its
    continuation on a bright background.
    """
    small = cv2.pyrDown(cv2.pyrDown(image))  # COARSE_SCALE = 4; small pixel i sits on full pixel 4 i
    ridge = cv2.morphologyEx(small, cv2.MORPH_TOPHAT, _TOPHAT)
    counts = np.cumsum(cv2.calcHist([ridge], [0], None, [256], [0, 256]).ravel())
    level = float(np.searchsorted(counts, 0.999 * counts[-1]))  # 99.9th percentile of the ridge response
    if level < 8:
        return []
    mask = (ridge > max(0.12 * level, 4.0)).astype(np.uint8)
    found = cv2.HoughLines(mask, 1, np.pi / 180, min_votes)
    if found is None:
        return []
    pts = cv2.findNonZero(mask).reshape(-1, 2)
    response = ridge[pts[:, 1], pts[:, 0]].astype(float)
    if len(pts) > max_pixels:  # a textured scene: the strongest ridge pixels carry the lines
        strongest = np.argpartition(-response, max_pixels)[:max_pixels]
        pts, response = pts[strongest], response[strongest]
    pts = pts.astype(float)
    rho, theta = found[:candidates, 0, 0], found[:candidates, 0, 1]
    near = np.abs(np.stack([np.cos(theta), np.sin(theta)], axis=1) @ pts.T - rho[:, None]) < 1.5
    votes, score = np.count_nonzero(near, axis=1), near @ response
    centres = (near @ pts) / np.maximum(votes, 1)[:, None]
    same_cos = np.cos(np.deg2rad(same_angle_deg))
    chosen: list[tuple[np.ndarray, np.ndarray, float]] = []
    for k in np.argsort(-score):
        if votes[k] < min_votes:
            continue
        _, _, vt = np.linalg.svd(pts[near[k]] - centres[k], full_matrices=False)
        c, d = centres[k] * COARSE_SCALE, signed(vt[0])
        normal = np.array([-d[1], d[0]])
        if any(abs(d @ other) > same_cos and abs((c - p) @ normal) < same_offset_px for p, other, _ in chosen):
            continue
        chosen.append((c, d, float(score[k])))
        if len(chosen) == max_lines:
            break
    return chosen


def profile_centres(profiles: np.ndarray, offsets: np.ndarray, half_window: float = 3.5,
                    saturation: float = 254.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stripe centre offset, peak height and saturation of each profile row (N, K) sampled at ``offsets``.

    Background is the lower of the two profile ends; the centroid uses the background-subtracted values in
    a window of ±``half_window`` samples with soft (one-sample) edges, re-centred on its own result, so the
    window is symmetric about the stripe and the truncation bias is small. A saturated core (a plateau of
    equal maxima) starts the window at its middle, widened by its half length. A peak within two samples of
    a profile's end gives a NaN offset and a zero height.
    """
    centre, height, saturated = _centres(np.ascontiguousarray(profiles, dtype=float), half_window, saturation)
    return offsets[0] + centre * (offsets[1] - offsets[0]), height, saturated


@numba.njit(cache=True, nogil=True)
def _centres(profiles: np.ndarray, half_window: float, saturation: float,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`profile_centres` in sample indices (NaN where the peak is too near an end)."""
    n, k = profiles.shape
    centre, height = np.full(n, np.nan), np.zeros(n)
    saturated = np.zeros(n, dtype=np.bool_)
    signal = np.empty(k)
    for r in range(n):
        row = profiles[r]
        background = 0.5 * min(row[0] + row[1], row[k - 1] + row[k - 2])
        peak = np.argmax(row)
        last = k - 1 - np.argmax(row[::-1])  # a clipped core is a plateau: start at its middle
        saturated[r] = row[peak] >= saturation
        if not 2 <= peak <= k - 3:
            continue
        for i in range(k):
            signal[i] = max(row[i] - background, 0.0)
        height[r] = signal[peak]
        c, half = 0.5 * (peak + last), half_window + 0.5 * (last - peak)
        for _ in range(2):
            total = moment = 0.0
            for i in range(k):
                weighted = signal[i] * min(max(half + 0.5 - abs(i - c), 0.0), 1.0)
                total += weighted
                moment += weighted * i
            if total > 0:
                c = moment / total
        centre[r] = c
    return centre, height, saturated


def _twice_background(profiles: np.ndarray) -> np.ndarray:
    """Twice the background of each profile row: the lower sum of its two end samples (exact for 8-bit rows)."""
    ends = profiles[:, [0, 1, -1, -2]]
    if ends.dtype.kind in "ui":
        ends = ends.astype(np.int32)
    return np.minimum(ends[:, 0] + ends[:, 1], ends[:, 2] + ends[:, 3])


def sample_along(image: np.ndarray, points: np.ndarray, normals: np.ndarray, half_width: float,
                 step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear profiles (N, K) across a curve: ``points`` (N, 2) and unit ``normals`` (N, 2), pixels.

    8-bit images are interpolated in fixed point (1/32 px, values rounded to integers): noise far below
    the sensor's.
    """
    values, offsets = _remapped(image, points, normals, half_width, step)
    return values.astype(float), offsets


def _remapped(image: np.ndarray, points: np.ndarray, normals: np.ndarray, half_width: float,
              step: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_along`'s profiles in the image's own type."""
    offsets = np.arange(-half_width, half_width + 1e-9, step)
    step_x, step_y = np.outer(normals[:, 0], offsets), np.outer(normals[:, 1], offsets)
    mapx = (points[:, :1] + step_x).astype(np.float32)
    mapy = (points[:, 1:] + step_y).astype(np.float32)
    return cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), offsets


def stripe_samples(image: np.ndarray, points: np.ndarray, normals: np.ndarray, half_width: float,
                   min_height: float) -> StripeSamples:
    """Stripe centres across a curve; samples with a peak below ``min_height`` DN are dropped.

    Profiles whose maximum is below ``min_height`` above :func:`profile_centres`' background are
    dropped before their centres are measured (most of a long curve is no stripe).
    """
    values, offsets = _remapped(image, points, normals, half_width, 1.0)
    rows = np.flatnonzero(2 * values.max(axis=1).astype(np.int32) - _twice_background(values) >= 2 * min_height)
    offset, height, saturated = profile_centres(values[rows].astype(float), offsets)
    keep = np.isfinite(offset) & (height >= min_height)
    rows = rows[keep]
    pixels = points[rows] + offset[keep, None] * normals[rows]
    return StripeSamples(pixels=pixels, strength=height[keep], saturated=saturated[keep], index=rows)


def clip_to_image(point: np.ndarray, direction: np.ndarray, width: int, height: int,
                  margin: float = 2.0) -> tuple[float, float]:
    """Parameter interval [s0, s1] of ``point + s * direction`` inside the image (minus a margin)."""
    lo, hi = -np.inf, np.inf
    for axis, size in ((0, width), (1, height)):
        d, p = direction[axis], point[axis]
        if abs(d) < 1e-12:
            if not margin <= p <= size - 1 - margin:
                return 0.0, -1.0
            continue
        a, b = (margin - p) / d, (size - 1 - margin - p) / d
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    return lo, hi

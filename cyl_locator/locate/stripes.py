"""Laser stripe extraction: coarse lines of the cross, then sub-pixel stripe centres along each line.

Pixel coordinates are distorted image pixels (OpenCV convention, centre of the top-left pixel at 0, 0).
Centres are the grey-gravity centroid across the stripe (unbiased on saturated cores), re-centred once
on the first estimate so the window is symmetric about the stripe.
"""

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cyl_locator.compiled import F4, F8, F41, F81, F82, I8, I81, U12, kernel
from cyl_locator.locate.lines import along_lines, signed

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
    pts, response = _ridge_pixels(ridge, max(0.12 * level, 4.0))
    rho, theta = hough_lines(pts, ridge.shape[1], ridge.shape[0], min_votes, candidates)
    if not len(rho):
        return []
    if len(pts) > max_pixels:  # a textured scene: the strongest ridge pixels carry the lines
        strongest = np.argpartition(-response, max_pixels)[:max_pixels]
        pts, response = pts[strongest], response[strongest]
    normals = np.stack([np.cos(theta), np.sin(theta)], axis=1).astype(float)
    votes, score, centres, axes = _hough_support(pts, response, normals, rho.astype(float))
    order = np.argsort(-score, kind="stable")  # equal scores in order: the same on every CPU
    points, directions, kept = _distinct(order[votes[order] >= min_votes], centres * COARSE_SCALE, axes,
                                         np.cos(np.deg2rad(same_angle_deg)), same_offset_px, max_lines)
    return [(points[i], directions[i], float(score[k])) for i, k in enumerate(kept)]


@kernel((U12, F8))
def _ridge_pixels(ridge: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """The pixels (x, y) of ``ridge`` above ``threshold``, row by row, and their responses."""
    height, width = ridge.shape
    count = 0
    for y in range(height):
        for x in range(width):
            count += ridge[y, x] > threshold
    pts, response = np.empty((count, 2)), np.empty(count)
    k = 0
    for y in range(height):
        for x in range(width):
            if ridge[y, x] > threshold:
                pts[k, 0], pts[k, 1], response[k] = x, y, ridge[y, x]
                k += 1
    return pts, response


def _hough_tables(count: int = 180) -> tuple[np.ndarray, np.ndarray, np.float32]:
    """OpenCV's Hough tables for 1° steps: cos and sin (float32) of angles summed in float32, and the step."""
    step = np.float32(np.pi / 180)
    cos, sin = np.empty(count, np.float32), np.empty(count, np.float32)
    angle = np.float32(0.0)
    for n in range(count):
        cos[n], sin[n] = math.cos(float(angle)), math.sin(float(angle))
        angle = np.float32(angle + step)
    return cos, sin, step


_HOUGH_COS, _HOUGH_SIN, _HOUGH_STEP = _hough_tables()


def hough_lines(pts: np.ndarray, width: int, height: int, threshold: int, count: int,
                ) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` strongest lines x cos θ + y sin θ = ρ through pixels (N, 2) of a width x height image.

    ``cv2.HoughLines(mask, 1, np.pi / 180, threshold)[:count]`` of the pixels' mask, to the last bit (ρ and θ
    float32): 1 px and 1° cells, peaks above ``threshold`` votes that no neighbour cell exceeds, by votes, then
    by θ and ρ. Votes for one angle at a time, so its accumulator row stays in the cache.
    """
    return _hough(pts[:, 0].astype(np.float32), pts[:, 1].astype(np.float32), width, height, _HOUGH_COS, _HOUGH_SIN,
                  _HOUGH_STEP, threshold, count)


@kernel((F41, F41, I8, I8, F41, F41, F4, I8, I8))
def _hough(xs: np.ndarray, ys: np.ndarray, width: int, height: int, cos: np.ndarray, sin: np.ndarray,
           step: np.float32, threshold: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`hough_lines` with its tables; ρ cells -(w + h) ... w + h, each angle's row padded by one cell."""
    n_angles, n_rho = len(cos), 2 * (width + height) + 1
    stride = n_rho + 2
    accum = np.zeros((n_angles + 2) * stride, np.int32)
    rounding = np.float32(12582912.0)  # 1.5 * 2**23: adding and subtracting it rounds to nearest, ties to even
    cell = np.empty(len(xs), np.int64)
    for n in range(n_angles):
        row = (n + 1) * stride + 1 + (n_rho - 1) // 2
        for i in range(len(xs)):
            cell[i] = row + np.int64(((xs[i] * cos[n] + ys[i] * sin[n]) + rounding) - rounding)
        for i in range(len(xs)):
            accum[cell[i]] += 1
    peaks, found = np.empty(64, np.int64), 0
    last = (n_angles + 1) * stride - 1
    for first in range(stride + 1, last, 64):  # a block of cells at a time: few hold more than the threshold
        over = 0
        for base in range(first, min(first + 64, last)):
            over += accum[base] > threshold
        if over == 0:
            continue
        for base in range(first, min(first + 64, last)):
            v = accum[base]
            if (v > threshold and v > accum[base - 1] and v >= accum[base + 1] and v > accum[base - stride]
                    and v >= accum[base + stride]):
                if found == len(peaks):
                    peaks = np.concatenate((peaks, np.empty(found, np.int64)))
                peaks[found] = base
                found += 1
    order = np.argsort(-accum[peaks[:found]].astype(np.int64) * (stride * (n_angles + 2)) + peaks[:found])
    m = min(count, found)
    rho, theta = np.empty(m, np.float32), np.empty(m, np.float32)
    middle = np.float32((n_rho - 1) * np.float32(0.5))
    for k in range(m):
        base = peaks[order[k]]
        n = base // stride - 1
        rho[k] = np.float32(base - (n + 1) * stride - 1) - middle
        theta[k] = np.float32(n) * step
    return rho, theta


@kernel((I81, F82, F82, F8, F8, I8))
def _distinct(order: np.ndarray, centres: np.ndarray, axes: np.ndarray, same_cos: float, same_offset_px: float,
              max_lines: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``max_lines`` of the lines in ``order`` that are no earlier one's (within the angle and offset).

    Returns their points (full resolution), signed directions and indices.
    """
    points, directions = np.empty((max_lines, 2)), np.empty((max_lines, 2))
    kept = np.empty(max_lines, dtype=np.int64)
    count = 0
    for k in order:
        d = signed(axes[k])
        c = centres[k]
        same = False
        for j in range(count):
            p, other = points[j], directions[j]
            if (abs(d[0] * other[0] + d[1] * other[1]) > same_cos
                    and abs((c[0] - p[0]) * -d[1] + (c[1] - p[1]) * d[0]) < same_offset_px):
                same = True
                break
        if not same:
            points[count], directions[count], kept[count] = c, d, k
            count += 1
            if count == max_lines:
                break
    return points[:count], directions[:count], kept[:count]


@kernel((F82, F81, F82, F81))
def _hough_support(pts: np.ndarray, response: np.ndarray, normals: np.ndarray, rho: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ridge pixels within 1.5 px of each line n·x = ρ: (votes, summed response, centroid, principal axis).

    The principal axis (L, 2) is the total-least-squares direction of those pixels, of either sign.
    """
    n_lines, n = len(rho), len(pts)
    votes, score = np.zeros(n_lines, dtype=np.int64), np.zeros(n_lines)
    centres, axes = np.zeros((n_lines, 2)), np.zeros((n_lines, 2))
    near = np.zeros(n, dtype=np.bool_)
    for k in range(n_lines):
        for i in range(n):
            near[i] = abs(normals[k, 0] * pts[i, 0] + normals[k, 1] * pts[i, 1] - rho[k]) < 1.5
            if near[i]:
                votes[k] += 1
                score[k] += response[i]
                centres[k, 0] += pts[i, 0]
                centres[k, 1] += pts[i, 1]
        centres[k] /= max(votes[k], 1)
        sxx = sxy = syy = 0.0
        for i in range(n):
            if near[i]:
                dx, dy = pts[i, 0] - centres[k, 0], pts[i, 1] - centres[k, 1]
                sxx, sxy, syy = sxx + dx * dx, sxy + dx * dy, syy + dy * dy
        angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # the scatter matrix's larger eigenvector
        axes[k, 0], axes[k, 1] = math.cos(angle), math.sin(angle)
    return votes, score, centres, axes


def profile_centres(profiles: np.ndarray, offsets: np.ndarray, half_window: float = 3.5,
                    saturation: float = 254.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stripe centre offset, peak height and saturation of each profile row (N, K) sampled at ``offsets``.

    Background is the lower of the two profile ends; the centroid uses the background-subtracted values in
    a window of ±``half_window`` samples with soft (one-sample) edges, re-centred on its own result, so the
    window is symmetric about the stripe and the truncation bias is small. A saturated core (a plateau of
    equal maxima) starts the window at its middle, widened by its half length. A peak within two samples of
    a profile's end gives a NaN offset and a zero height.
    """
    _, centre, height, saturated = _centres(np.ascontiguousarray(profiles, dtype=float), half_window, saturation,
                                            -np.inf)
    return offsets[0] + centre * (offsets[1] - offsets[0]), height, saturated


@kernel((U12, F8, F8, F8), (F82, F8, F8, F8))
def _centres(profiles: np.ndarray, half_window: float, saturation: float, min_peak: float,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`profile_centres` in sample indices, of the rows whose maximum is ``min_peak`` above the background.

    Returns those rows' indices, centres (NaN where the peak is too near an end), heights and saturation.
    The background is the lower sum of each end's two samples, halved (exact for integer rows).
    """
    n, k = profiles.shape
    rows, centre, height = np.empty(n, dtype=np.int64), np.full(n, np.nan), np.zeros(n)
    saturated = np.zeros(n, dtype=np.bool_)
    signal = np.empty(k)
    count = 0
    for r in range(n):
        row = profiles[r]
        twice_background = min(row[0] + row[1], row[k - 1] + row[k - 2])
        peak = np.argmax(row)
        if 2.0 * row[peak] - twice_background < 2.0 * min_peak:
            continue
        rows[count], saturated[count] = r, row[peak] >= saturation
        count += 1
        if not 2 <= peak <= k - 3:
            continue
        background = 0.5 * twice_background
        for i in range(k):
            signal[i] = max(row[i] - background, 0.0)
        last = k - 1 - np.argmax(row[::-1])  # a clipped core is a plateau: start at its middle
        height[count - 1] = signal[peak]
        c, half = 0.5 * (peak + last), half_window + 0.5 * (last - peak)
        for _ in range(2):
            total = moment = 0.0
            for i in range(k):
                weighted = signal[i] * min(max(half + 0.5 - abs(i - c), 0.0), 1.0)
                total += weighted
                moment += weighted * i
            if total > 0:
                c = moment / total
        centre[count - 1] = c
    return rows[:count], centre[:count], height[:count], saturated[:count]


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
    mapx, mapy = _maps(np.asarray(points, dtype=float), np.asarray(normals, dtype=float), offsets)
    return cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), offsets


@kernel((F82, F82, F81))
def _maps(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pixel maps (N, K, float32) of profiles across ``points`` along ``normals`` at ``offsets``."""
    mapx, mapy = np.empty((len(points), len(offsets)), np.float32), np.empty((len(points), len(offsets)), np.float32)
    for i in range(len(points)):
        for j in range(len(offsets)):
            mapx[i, j] = points[i, 0] + normals[i, 0] * offsets[j]
            mapy[i, j] = points[i, 1] + normals[i, 1] * offsets[j]
    return mapx, mapy


@kernel((F82, I81, F8, I8, I8))
def path_normals(px: np.ndarray, start: np.ndarray, edge: float, width: int, height: int,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (N, 2) of pixel paths, and which points lie ``edge`` inside the image.

    Path k is rows ``start[k]:start[k + 1]`` of ``px``. The tangents are neighbour differences (dense enough:
    they follow the distortion), one-sided at each path's ends; the normal is the tangent turned left.
    """
    n = len(px)
    tangent = np.zeros((n, 2))
    for i in range(1, n - 1):
        for j in range(2):
            tangent[i, j] = (px[i + 1, j] - px[i - 1, j]) / 2.0
    for k in range(len(start) - 1):
        a, b = start[k], start[k + 1] - 1
        if b > a:
            for j in range(2):
                tangent[a, j], tangent[b, j] = px[a + 1, j] - px[a, j], px[b, j] - px[b - 1, j]
    normal, inside = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
    for i in range(n):
        length = max(math.sqrt(tangent[i, 0] * tangent[i, 0] + tangent[i, 1] * tangent[i, 1]), 1e-12)
        normal[i, 0], normal[i, 1] = -(tangent[i, 1] / length), tangent[i, 0] / length
        inside[i] = edge <= px[i, 0] <= width - edge - 1 and edge <= px[i, 1] <= height - edge - 1
    return normal, inside


def stripe_samples(image: np.ndarray, points: np.ndarray, normals: np.ndarray, half_width: float,
                   min_height: float) -> StripeSamples:
    """Stripe centres across a curve; samples with a peak below ``min_height`` DN are dropped.

    Profiles whose maximum is below ``min_height`` above :func:`profile_centres`' background are
    dropped before their centres are measured (most of a long curve is no stripe).
    """
    values, offsets = _remapped(image, points, normals, half_width, 1.0)
    return StripeSamples(*_stripe_centres(values, np.asarray(points, dtype=float), np.asarray(normals, dtype=float),
                                          float(offsets[0]), float(offsets[1] - offsets[0]), min_height))


@kernel((U12, F82, F82, F8, F8, F8))
def _stripe_centres(profiles: np.ndarray, points: np.ndarray, normals: np.ndarray, first: float, step: float,
                    min_height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`stripe_samples` of profiles sampled at ``first + k step`` across the points: its four arrays."""
    rows, centre, height, saturated = _centres(profiles, 3.5, 254.0, min_height)
    pixels, keep = np.empty((len(rows), 2)), np.empty(len(rows), dtype=np.bool_)
    for k in range(len(rows)):
        offset = first + centre[k] * step
        keep[k] = np.isfinite(offset) and height[k] >= min_height
        for j in range(2):
            pixels[k, j] = points[rows[k], j] + offset * normals[rows[k], j]
    return pixels[keep], height[keep], saturated[keep], rows[keep]


@kernel((F81, F81, I8, I8, F8))
def clip_to_image(point: np.ndarray, direction: np.ndarray, width: int, height: int,
                  margin: float = 2.0) -> tuple[float, float]:
    """Parameter interval [s0, s1] of ``point + s * direction`` inside the image (minus a margin)."""
    lo, hi = -np.inf, np.inf
    for axis in range(2):
        size = width if axis == 0 else height
        d, p = direction[axis], point[axis]
        if abs(d) < 1e-12:
            if not margin <= p <= size - 1 - margin:
                return 0.0, -1.0
            continue
        a, b = (margin - p) / d, (size - 1 - margin - p) / d
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    return lo, hi


@kernel((F82, F82, I8, I8, F8, F8))
def line_paths(points: np.ndarray, directions: np.ndarray, width: int, height: int, margin: float,
               step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every ``step`` px along each line ``points[k] + s directions[k]`` inside the image, and normals.

    Returns the points (N, 2), their normals (the direction turned left) and each line's count (L,): the
    positions s of :func:`along_lines` over the line's stretch in the image (:func:`clip_to_image`).
    """
    spans = np.empty((len(points), 2))
    for k in range(len(points)):
        spans[k, 0], spans[k, 1] = clip_to_image(points[k], directions[k], width, height, margin)
    px, counts = along_lines(points, directions, spans, step)
    normals = np.empty_like(px)
    row = 0
    for k in range(len(points)):
        for _ in range(counts[k]):
            normals[row, 0], normals[row, 1] = -directions[k, 1], directions[k, 0]
            row += 1
    return px, normals, counts

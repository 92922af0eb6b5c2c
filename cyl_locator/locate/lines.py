"""Robust 2-D line fitting (RANSAC, then weighted total least squares) and the flat-face segment.

Points are undistorted normalised image coordinates (x/z, y/z) unless a name says pixels.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from cyl_locator.compiled import B11, F8, F81, F82, I8, I81, RO_F82, kernel


@dataclass(frozen=True)
class Line2D:
    """Line through ``point`` along unit ``direction``; ``homogeneous`` l has l · (x, y, 1) = 0."""

    point: np.ndarray
    direction: np.ndarray

    @functools.cached_property
    def normal(self) -> np.ndarray:
        """Unit normal (left of the direction); read-only, computed once."""
        return _read_only(np.array([-self.direction[1], self.direction[0]]))

    @functools.cached_property
    def homogeneous(self) -> np.ndarray:
        """(a, b, c) with a x + b y + c = 0 and (a, b) unit; read-only, computed once."""
        n = self.normal
        return _read_only(np.array([n[0], n[1], -n @ self.point]))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of points (N, 2) from the line."""
        return (points - self.point) @ self.normal

    def position(self, points: np.ndarray) -> np.ndarray:
        """Positions of points (N, 2) along the line from ``point``."""
        return (points - self.point) @ self.direction


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@kernel((F82, F82, F82, F8))
def along_lines(points: np.ndarray, directions: np.ndarray, spans: np.ndarray, step: float,
                ) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` along each line ``points[k] + s directions[k]``, s in ``spans[k]`` = [lo, hi).

    Returns the points (N, 2) and each line's count (L,); the positions are ``np.arange(lo, hi, step)``'s to the
    last bit (its first two values, then lo + i times their difference).
    """
    counts = np.zeros(len(points), dtype=np.int64)
    for k in range(len(points)):
        if spans[k, 1] > spans[k, 0]:
            counts[k] = math.ceil((spans[k, 1] - spans[k, 0]) / step)
    out = np.empty((counts.sum(), 2))
    row = 0
    for k in range(len(points)):
        lo = spans[k, 0]
        delta = (lo + step) - lo
        for i in range(counts[k]):
            s = lo if i == 0 else (lo + step if i == 1 else lo + i * delta)
            out[row, 0], out[row, 1] = points[k, 0] + s * directions[k, 0], points[k, 1] + s * directions[k, 1]
            row += 1
    return out, counts


@kernel((F81,))
def signed(direction: np.ndarray) -> np.ndarray:
    """The direction with a fixed sign: x > 0, or y > 0 when x is 0.

    An eigen- or SVD solver's sign is arbitrary and differs between LAPACK builds; it sets where a line's
    samples start, so every machine must get the same one.
    """
    return -direction if direction[0] < 0 or (direction[0] == 0 and direction[1] < 0) else direction


def fit_tls(points: np.ndarray, weights: np.ndarray | None = None) -> Line2D:
    """Weighted total-least-squares line (principal axis of the weighted points); unweighted if no weight is > 0."""
    points = np.asarray(points, dtype=float)
    centre, direction = _tls(points, np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float))
    return Line2D(point=centre, direction=direction)


@kernel((F82, F81))
def _tls(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_tls`' centre and signed direction."""
    if not weights.sum() > 0:
        weights = np.ones(len(points))
    total = sx = sy = 0.0
    for i in range(len(points)):
        total, sx, sy = total + weights[i], sx + weights[i] * points[i, 0], sy + weights[i] * points[i, 1]
    cx, cy = sx / total, sy / total
    sxx = sxy = syy = 0.0
    for i in range(len(points)):
        dx, dy = points[i, 0] - cx, points[i, 1] - cy
        sxx, sxy, syy = sxx + weights[i] * dx * dx, sxy + weights[i] * dx * dy, syy + weights[i] * dy * dy
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # the scatter matrix's larger eigenvector
    return np.array([cx, cy]), signed(np.array([math.cos(angle), math.sin(angle)]))


def ransac_line(points: np.ndarray, scores: np.ndarray, threshold: float, iterations: int = 64,
                seed: int = 0) -> np.ndarray:
    """Inlier mask of the line with the largest summed ``scores`` of points within ``threshold``.

    Hypotheses (pairs of points) are drawn with probability proportional to the scores (the lit face's
    stripe is the brightest; with no positive score every point counts one). Deterministic for a seed.
    """
    return _ransac(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(scores, dtype=float),
                   _uniform_draws(seed, iterations), threshold)


@kernel((F82, F81, RO_F82, F8))
def _ransac(points: np.ndarray, scores: np.ndarray, draws: np.ndarray, threshold: float) -> np.ndarray:
    """:func:`ransac_line` with its uniform draws (2, iterations).

    The draws become point indices as numpy's ``Generator.choice(n, p=scores / scores.sum())`` makes them.
    """
    if len(points) < 2:
        return np.zeros(len(points), dtype=np.bool_)
    total = pairwise_sum(scores)
    if not total > 0:
        scores, total = np.ones(len(points)), float(len(points))
    cdf = np.cumsum(scores / total)
    cdf = cdf / cdf[-1]
    return _best_line(points, scores, np.searchsorted(cdf, draws[0], side="right"),
                      np.searchsorted(cdf, draws[1], side="right"), threshold)


@kernel((F81,))
def pairwise_sum(values: np.ndarray) -> float:
    """Numpy's sum of a 1-D array, bit for bit: the sum of its buffers (8192 values) in turn, each summed pairwise."""
    total = 0.0
    for start in range(0, len(values), 8192):
        total += _pairwise(values, start, min(8192, len(values) - start))
    return total


@kernel()
def _pairwise(values: np.ndarray, first: int, count: int) -> float:
    """Numpy's pairwise sum of ``values[first:first + count]``: halves down to blocks of 128, 8 lanes.

    The recursion runs on a stack of its own (a cached kernel must not call itself).
    """
    starts, sizes = np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64)
    state, left = np.zeros(64, dtype=np.int64), np.empty(64)
    top, starts[0], sizes[0], total = 0, first, count, 0.0
    while top >= 0:
        start, n = starts[top], sizes[top]
        half = n // 2 - (n // 2) % 8
        if n <= 128:
            total, top = _block_sum(values, start, n), top - 1
        elif state[top] == 0:  # its first half next
            state[top], top = 1, top + 1
            starts[top], sizes[top], state[top] = start, half, 0
        elif state[top] == 1:  # the first half's sum is in; its second half next
            left[top], state[top], top = total, 2, top + 1
            starts[top], sizes[top], state[top] = start + half, n - half, 0
        else:
            total, top = left[top] + total, top - 1
    return total


@kernel()
def _block_sum(values: np.ndarray, start: int, n: int) -> float:
    """Numpy's sum of ``values[start:start + n]`` for n up to 128."""
    if n < 8:
        total = 0.0
        for i in range(start, start + n):
            total += values[i]
        return total
    lanes = values[start:start + 8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            lanes[j] += values[start + i + j]
        i += 8
    total = ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]))
    for k in range(start + i, start + n):
        total += values[k]
    return total


@functools.lru_cache(maxsize=8)
def _uniform_draws(seed: int, iterations: int) -> np.ndarray:
    """Uniform [0, 1) draws (2, ``iterations``) of a generator seeded ``seed``: the same for every call."""
    draws = np.random.default_rng(seed).random((2, iterations))
    draws.flags.writeable = False
    return draws


@kernel((F82, F81, I81, I81, F8))
def _best_line(points: np.ndarray, scores: np.ndarray, first: np.ndarray, second: np.ndarray,
               threshold: float) -> np.ndarray:
    """Inlier mask of the best-supported line through point pairs (none if every pair is one point)."""
    best, best_support, normal, offset = -1, -np.inf, np.zeros(2), 0.0
    for q in range(len(first)):
        i, j = first[q], second[q]
        dx, dy = points[j, 0] - points[i, 0], points[j, 1] - points[i, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if not length > 1e-12:
            continue
        nx, ny = -dy / length, dx / length
        c = nx * points[i, 0] + ny * points[i, 1]
        support = 0.0
        for k in range(len(points)):
            if abs(nx * points[k, 0] + ny * points[k, 1] - c) < threshold:
                support += scores[k]
        if support > best_support:
            best, best_support, normal[0], normal[1], offset = q, support, nx, ny, c
    mask = np.zeros(len(points), dtype=np.bool_)
    if best >= 0:
        for k in range(len(points)):
            mask[k] = abs(normal[0] * points[k, 0] + normal[1] * points[k, 1] - offset) < threshold
    return mask


def refine(points: np.ndarray, weights: np.ndarray, inliers: np.ndarray, threshold: float,
           rounds: int = 3) -> tuple[Line2D, np.ndarray]:
    """Alternate TLS fits and inlier re-selection from a RANSAC inlier set."""
    centre, direction, inliers = _refine(np.asarray(points, dtype=float), np.asarray(weights, dtype=float),
                                         inliers, threshold, rounds)
    return Line2D(point=centre, direction=direction), inliers


@kernel((F82, F81, B11, F8, I8))
def _refine(points: np.ndarray, weights: np.ndarray, inliers: np.ndarray, threshold: float,
            rounds: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`refine` on arrays: the line's centre and direction, and its inliers."""
    centre, direction = _tls(points[inliers], weights[inliers])
    for _ in range(rounds):
        new = np.abs((points[:, 0] - centre[0]) * -direction[1] + (points[:, 1] - centre[1]) * direction[0]) < threshold
        if new.sum() < 2 or np.array_equal(new, inliers):
            break
        inliers = new
        centre, direction = _tls(points[inliers], weights[inliers])
    return centre, direction, inliers


def separate_lines(xy: np.ndarray, strength: np.ndarray, bounds: np.ndarray, threshold: float, separation: float,
                   min_samples: int, same_cos: float, same_offset: float, iterations: int = 32,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The lines (points, directions) in the samples of several coarse lines, taken in turn.

    Coarse line c's samples are rows ``bounds[c]:bounds[c + 1]`` of ``xy`` (N, 2) and ``strength``. Those
    within ``separation`` of a line already found are that line's; of the rest up to two lines are fitted in
    turn (:func:`ransac_line` with ``iterations`` and ``threshold``, then :func:`refine`), each taking the
    samples within ``separation`` of it. A line within ``same_cos`` in direction and ``same_offset`` at its
    inliers of one found before is that one again.
    """
    return _separate_lines(np.ascontiguousarray(xy, dtype=float), np.ascontiguousarray(strength, dtype=float),
                           np.ascontiguousarray(bounds, dtype=np.int64), _uniform_draws(0, iterations), threshold,
                           separation, min_samples, same_cos, same_offset)


@kernel((F82, F81, I81, RO_F82, F8, F8, I8, F8, F8))
def _separate_lines(xy: np.ndarray, strength: np.ndarray, bounds: np.ndarray, draws: np.ndarray, threshold: float,
                    separation: float, min_samples: int, same_cos: float, same_offset: float,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`separate_lines` with its uniform draws."""
    n_coarse = len(bounds) - 1
    points, directions = np.empty((2 * n_coarse, 2)), np.empty((2 * n_coarse, 2))
    count = 0
    for c in range(n_coarse):
        rows = np.arange(bounds[c], bounds[c + 1])
        rest = np.ones(len(rows), dtype=np.bool_)
        for k in range(count):  # samples of lines already found (a coarse line is often a stronger one again)
            rest &= np.abs(_distances(xy[rows], points[k], directions[k])) > separation
        for _ in range(2):
            own = rows[rest]
            if len(own) < min_samples:
                break
            sub, weights = xy[own], strength[own]
            centre, direction, inliers = _refine(sub, weights, _ransac(sub, weights, draws, threshold), threshold, 3)
            if inliers.sum() < min_samples:
                break
            known = False
            for k in range(count):
                if (abs(direction[0] * directions[k, 0] + direction[1] * directions[k, 1]) >= same_cos
                        and np.abs(_distances(sub[inliers], points[k], directions[k])).max() < same_offset):
                    known = True
                    break
            if not known:
                points[count], directions[count] = centre, direction
                count += 1
            rest[rest] = np.abs(_distances(sub, centre, direction)) > separation  # not this stripe's scatter
    return points[:count], directions[:count]


@kernel()
def _distances(xy: np.ndarray, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Signed distances of points (N, 2) from a line (as :meth:`Line2D.distance`)."""
    return (xy[:, 0] - point[0]) * -direction[1] + (xy[:, 1] - point[1]) * direction[0]


def face_segments(positions: np.ndarray, inliers: np.ndarray, max_gap: float, min_samples: int,
                  trim: float = 0.0) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Mask of the inliers in runs (split at gaps wider than ``max_gap``) of at least ``min_samples``.

    A stripe crossing a bored face is two collinear runs; the outermost ends of the runs kept are where
    the stripe leaves the flat face. With ``trim`` > 0 also returns the mask without the samples within
    ``trim`` of a run's ends, where the stripe starts to bend over an edge.
    """
    mask, core = _segments(np.ascontiguousarray(positions, dtype=float), np.ascontiguousarray(inliers, dtype=bool),
                           max_gap, min_samples, trim)
    return (mask, core) if trim > 0 else mask


@kernel((F81, B11, F8, I8, F8))
def _segments(positions: np.ndarray, inliers: np.ndarray, max_gap: float, min_samples: int, trim: float,
              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`face_segments`' masks: in a long enough run, and that without its ends' ``trim``."""
    mask, core = np.zeros(len(positions), dtype=np.bool_), np.zeros(len(positions), dtype=np.bool_)
    idx = np.nonzero(inliers)[0]
    idx = idx[np.argsort(positions[idx])]  # equal positions are neighbours in any order: the same runs
    start = 0
    for i in range(1, len(idx) + 1):
        if i < len(idx) and not positions[idx[i]] - positions[idx[i - 1]] > max_gap:
            continue
        if i - start >= min_samples:  # a run ends at i
            lo, hi = positions[idx[start]] + trim, positions[idx[i - 1]] - trim
            for j in idx[start:i]:
                mask[j] = True
                core[j] = lo < positions[j] < hi
        start = i
    return mask, core

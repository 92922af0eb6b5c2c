"""Robust 2-D line fitting (RANSAC, then weighted total least squares) and the flat-face segment.

Points are undistorted normalised image coordinates (x/z, y/z) unless a name says pixels.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from cyl_locator.compiled import B11, F8, F81, F82, I8, I81, kernel


@dataclass(frozen=True)
class Line2D:
    """Line through ``point`` along unit ``direction``; ``homogeneous`` l has l · (x, y, 1) = 0."""

    point: np.ndarray
    direction: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        """Unit normal (left of the direction)."""
        return np.array([-self.direction[1], self.direction[0]])

    @property
    def homogeneous(self) -> np.ndarray:
        """(a, b, c) with a x + b y + c = 0 and (a, b) unit."""
        n = self.normal
        return np.array([n[0], n[1], -n @ self.point])

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of points (N, 2) from the line."""
        return (points - self.point) @ self.normal

    def position(self, points: np.ndarray) -> np.ndarray:
        """Positions of points (N, 2) along the line from ``point``."""
        return (points - self.point) @ self.direction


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
    stripe is the brightest). Deterministic for a seed.
    """
    n = len(points)
    if n < 2:
        return np.zeros(n, dtype=bool)
    if scores.sum() > 0:  # as numpy's Generator.choice(n, p=...) draws, from draws made once
        cdf = np.cumsum(scores / scores.sum())
        i, j = np.searchsorted(cdf / cdf[-1], _uniform_draws(seed, iterations), side="right")
    else:
        i, j = np.random.default_rng(seed).choice(n, (2, iterations))
    return _best_line(np.asarray(points, dtype=float), np.asarray(scores, dtype=float), i, j, threshold)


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


def face_segments(positions: np.ndarray, inliers: np.ndarray, max_gap: float, min_samples: int,
                  trim: float = 0.0) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Mask of the inliers in runs (split at gaps wider than ``max_gap``) of at least ``min_samples``.

    A stripe crossing a bored face is two collinear runs; the outermost ends of the runs kept are where
    the stripe leaves the flat face. With ``trim`` > 0 also returns the mask without the samples within
    ``trim`` of a run's ends, where the stripe starts to bend over an edge.
    """
    idx = np.flatnonzero(inliers)
    mask = np.zeros(len(positions), dtype=bool)
    core = np.zeros(len(positions), dtype=bool)
    if len(idx):
        idx = idx[np.argsort(positions[idx])]
        breaks = np.flatnonzero(np.diff(positions[idx]) > max_gap)
        for run in np.split(idx, breaks + 1):
            if len(run) >= min_samples:
                mask[run] = True
                pos = positions[run]
                core[run[(pos > pos[0] + trim) & (pos < pos[-1] - trim)]] = True
    return (mask, core) if trim > 0 else mask

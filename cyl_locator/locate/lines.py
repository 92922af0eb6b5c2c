"""Robust 2-D line fitting (RANSAC, then weighted total least squares) and the flat-face segment.

Points are undistorted normalised image coordinates (x/z, y/z) unless a name says pixels.
"""

from dataclasses import dataclass

import numpy as np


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


def signed(direction: np.ndarray) -> np.ndarray:
    """The direction with a fixed sign: x > 0, or y > 0 when x is 0.

    An eigen- or SVD solver's sign is arbitrary and differs between LAPACK builds; it sets where a line's
    samples start, so every machine must get the same one.
    """
    return -direction if direction[0] < 0 or (direction[0] == 0 and direction[1] < 0) else direction


def fit_tls(points: np.ndarray, weights: np.ndarray | None = None) -> Line2D:
    """Weighted total-least-squares line (principal axis of the weighted points)."""
    w = np.ones(len(points)) if weights is None or not weights.sum() > 0 else weights
    centre = (w[:, None] * points).sum(axis=0) / w.sum()
    d = points - centre
    cov = (w[:, None] * d).T @ d
    _, vecs = np.linalg.eigh(cov)
    return Line2D(point=centre, direction=signed(vecs[:, 1]))


def ransac_line(points: np.ndarray, scores: np.ndarray, threshold: float, iterations: int = 64,
                seed: int = 0) -> np.ndarray:
    """Inlier mask of the line with the largest summed ``scores`` of points within ``threshold``.

    Hypotheses (pairs of points) are drawn with probability proportional to the scores (the lit face's
    stripe is the brightest) and all scored at once. Deterministic for a seed.
    """
    n = len(points)
    if n < 2:
        return np.zeros(n, dtype=bool)
    rng = np.random.default_rng(seed)
    p = scores / scores.sum() if scores.sum() > 0 else None
    i, j = rng.choice(n, (2, iterations), p=p)
    d = points[j] - points[i]
    length = np.linalg.norm(d, axis=1)
    good = length > 1e-12
    if not np.any(good):
        return np.zeros(n, dtype=bool)
    i, d, length = i[good], d[good], length[good]
    normals = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
    dist = np.abs(points @ normals.T - np.einsum("hk,hk->h", normals, points[i])).T
    support = (dist < threshold) @ scores
    best = int(np.argmax(support))
    return dist[best] < threshold


def refine(points: np.ndarray, weights: np.ndarray, inliers: np.ndarray, threshold: float,
           rounds: int = 3) -> tuple[Line2D, np.ndarray]:
    """Alternate TLS fits and inlier re-selection from a RANSAC inlier set."""
    line = fit_tls(points[inliers], weights[inliers])
    for _ in range(rounds):
        new = np.abs(line.distance(points)) < threshold
        if new.sum() < 2 or np.array_equal(new, inliers):
            break
        inliers = new
        line = fit_tls(points[inliers], weights[inliers])
    return line, inliers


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

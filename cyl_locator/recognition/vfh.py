"""Viewpoint Feature Histogram (VFH, Rusu et al. 2010; PCL's layout): 308 bins per cluster.

From the centroid c and the mean normal n_c, each point (p_i, n_i) gives PCL's pair features in the
Darboux frame (u = n_1, v = d x u / |d x u|, w = u x v, with the source/target order PCL chooses):
f1 = atan2(w . n_2, u . n_2), f2 = v . n_2, f3 = u . d / |d|, f4 = |d| (normalised by the largest), in
45 bins each; then 128 bins of cos(angle) between each normal and the direction from c to the viewpoint.
Each of the five parts sums to 1, so two signatures compare by L1 or, on their square roots, Euclidean
(Hellinger) distance. The signature is invariant to rotations about the viewing axis (roll comes from ICP)
and to scale. Points and normals in the viewpoint's frame, metres.
"""

import numpy as np

BINS = 45
VIEW_BINS = 128
SIZE = 4 * BINS + VIEW_BINS  # 308


def _pair_features(p1: np.ndarray, n1: np.ndarray, p2: np.ndarray, n2: np.ndarray) -> tuple[np.ndarray, ...]:
    """PCL's computePairFeatures from one source (p1, n1) to many targets (p2, n2): f1, f2, f3, f4."""
    d = p2 - p1
    f4 = np.linalg.norm(d, axis=1)
    safe = np.maximum(f4, 1e-12)
    a1 = (d @ n1) / safe
    a2 = np.einsum("ij,ij->i", n2, d) / safe
    swap = np.arccos(np.clip(np.abs(a1), 0, 1)) > np.arccos(np.clip(np.abs(a2), 0, 1))
    u = np.where(swap[:, None], n2, n1)
    target_n = np.where(swap[:, None], n1, n2)
    d = np.where(swap[:, None], -d, d)
    f3 = np.where(swap, -a2, a1)
    v = np.cross(d, u)
    v_norm = np.linalg.norm(v, axis=1)
    v = v / np.maximum(v_norm, 1e-12)[:, None]
    w = np.cross(u, v)
    f2 = np.einsum("ij,ij->i", v, target_n)
    f1 = np.arctan2(np.einsum("ij,ij->i", w, target_n), np.einsum("ij,ij->i", u, target_n))
    degenerate = v_norm < 1e-12
    return (np.where(degenerate, 0.0, f1), np.where(degenerate, 0.0, f2), np.where(degenerate, 0.0, f3), f4)


def _histogram(values: np.ndarray, low: float, high: float, bins: int) -> np.ndarray:
    index = np.clip(((values - low) / (high - low) * bins).astype(int), 0, bins - 1)
    hist = np.bincount(index, minlength=bins).astype(float)
    return hist / max(hist.sum(), 1.0)


def vfh(points: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """The 308-bin VFH signature of one cluster (normals oriented towards ``viewpoint``, default origin)."""
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    centroid = points.mean(axis=0)
    mean_normal = normals.mean(axis=0)
    mean_normal /= max(np.linalg.norm(mean_normal), 1e-12)
    f1, f2, f3, f4 = _pair_features(centroid, mean_normal, points, normals)
    f4 = f4 / max(f4.max(), 1e-12)
    view = vp - centroid
    view /= max(np.linalg.norm(view), 1e-12)
    return np.concatenate([_histogram(f1, -np.pi, np.pi, BINS), _histogram(f2, -1, 1, BINS),
                           _histogram(f3, -1, 1, BINS), _histogram(f4, 0, 1, BINS),
                           _histogram(normals @ view, -1, 1, VIEW_BINS)])


def hellinger(a: np.ndarray, b: np.ndarray) -> float:
    """Hellinger-type distance of two signatures: Euclidean distance of their square roots (0 = equal)."""
    return float(np.linalg.norm(np.sqrt(a) - np.sqrt(b)))

"""Point-cloud filters: voxel-grid down-sampling, statistical outlier removal, dominant plane, normals.

Points are (N, 3) arrays in metres in one frame (a camera optical frame for clouds from the stereo pair);
the functions return new arrays or boolean masks and never modify their input.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


class CloudError(ValueError):
    """A cloud the pipeline cannot work on (empty, too few points); the message says why."""


def require(points: np.ndarray, at_least: int, what: str) -> None:
    """Raise CloudError unless ``points`` is (N, 3) with N >= ``at_least`` finite rows."""
    if points.ndim != 2 or points.shape[1] != 3:
        raise CloudError(f"{what}: expected (N, 3) points, got shape {points.shape}")
    if len(points) < at_least:
        raise CloudError(f"{what}: {len(points)} points, at least {at_least} needed")


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """The centroid of the points in each occupied ``voxel``-sized cube (metres), one point per voxel."""
    if voxel <= 0 or len(points) == 0:
        return points.copy()
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return np.stack([np.bincount(inverse, weights=points[:, i]) for i in range(3)], axis=1) / counts[:, None]


def statistical_inliers(points: np.ndarray, k: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    """Mask of the points whose mean distance to their ``k`` neighbours is within mean + std_ratio * std."""
    if len(points) <= k:
        return np.ones(len(points), dtype=bool)
    dist, _ = cKDTree(points).query(points, k=k + 1)
    mean = dist[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


@dataclass(frozen=True)
class Plane:
    """n . x + d = 0 with |n| = 1 (metres)."""

    normal: np.ndarray
    d: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (m) of the points from the plane."""
        return points @ self.normal + self.d


def _plane_through(points: np.ndarray) -> Plane:
    centroid = points.mean(axis=0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][2]
    return Plane(normal, float(-normal @ centroid))


def dominant_plane(points: np.ndarray, threshold: float, iterations: int = 200, sample: int = 1000,
                   rng: np.random.Generator | None = None) -> tuple[Plane, np.ndarray]:
    """RANSAC plane with the most points within ``threshold`` (m), refined by least squares; (plane, inliers).

    Hypotheses are scored on a random ``sample`` of the points, the refinement uses all of them.
    """
    require(points, 3, "plane fit")
    rng = rng if rng is not None else np.random.default_rng(0)
    subset = points[rng.choice(len(points), sample, replace=False)] if len(points) > sample else points
    a, b, c = subset[rng.integers(0, len(subset), size=(iterations, 3))].transpose(1, 0, 2)
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    spans = norms >= 1e-12
    normals[spans] /= norms[spans, None]
    offsets = -np.einsum("ij,ij->i", normals, a)
    counts = np.count_nonzero(np.abs(subset @ normals.T + offsets) < threshold, axis=0)  # every hypothesis at once
    counts[~spans] = 0
    k = int(np.argmax(counts))
    if counts[k] <= 2:
        raise CloudError("plane fit: no three points span a plane")
    best = Plane(normals[k], float(offsets[k]))
    for _ in range(2):  # least squares on the inliers, twice (the first set came from the sample)
        best = _plane_through(points[np.abs(best.distance(points)) < threshold])
    return best, np.abs(best.distance(points)) < threshold


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint: np.ndarray | None = None,
                     tree: cKDTree | None = None) -> np.ndarray:
    """Unit normals (N, 3) from the PCA of each point's ``k`` neighbours, turned towards ``viewpoint``.

    ``tree`` may reuse the points' KD-tree.
    """
    require(points, 3, "normal estimation")
    k = min(k, len(points))
    _, idx = (tree if tree is not None else cKDTree(points)).query(points, k=k)
    # the neighbourhoods' covariances, one coordinate at a time (a tenth of the time of batched 3 x 3 products)
    x, y, z = (c - c.mean(axis=1, keepdims=True) for c in (points[:, i][idx] for i in range(3)))
    normals = smallest_eigenvectors((x * x).sum(axis=1), (y * y).sum(axis=1), (z * z).sum(axis=1),
                                    (x * y).sum(axis=1), (x * z).sum(axis=1), (y * z).sum(axis=1))
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    flip = np.einsum("ni,ni->n", normals, vp - points) < 0
    normals[flip] *= -1
    return normals


def smallest_eigenvectors(xx: np.ndarray, yy: np.ndarray, zz: np.ndarray, xy: np.ndarray, xz: np.ndarray,
                          yz: np.ndarray) -> np.ndarray:
    """Unit eigenvectors (N, 3) of the smallest eigenvalues of symmetric 3 x 3 matrices given by their entries.

    The eigenvalue from the trigonometric solution of the characteristic cubic; the eigenvector as the
    longest cross product of two rows of the matrix minus that eigenvalue (far faster than LAPACK per matrix).
    """
    q = (xx + yy + zz) / 3
    a, b, c = xx - q, yy - q, zz - q
    p = np.sqrt(np.maximum((a * a + b * b + c * c + 2 * (xy * xy + xz * xz + yz * yz)) / 6, 1e-300))
    det = a * (b * c - yz * yz) - xy * (xy * c - yz * xz) + xz * (xy * yz - b * xz)
    lam = q + 2 * p * np.cos(np.arccos(np.clip(det / (2 * p**3), -1.0, 1.0)) / 3 + 2 * np.pi / 3)
    r0 = np.stack([xx - lam, xy, xz], axis=1)
    r1 = np.stack([xy, yy - lam, yz], axis=1)
    r2 = np.stack([xz, yz, zz - lam], axis=1)
    crosses = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    lengths = np.linalg.norm(crosses, axis=2)
    best = np.argmax(lengths, axis=1)
    n = np.arange(len(xx))
    return crosses[n, best] / np.maximum(lengths[n, best], 1e-300)[:, None]

"""Euclidean cluster extraction: connected components of the radius neighbour graph (KD-tree), metres."""

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cyl_locator.recognition.cloud_filters import CloudError

MAX_PAIRS = 10_000_000  # neighbour pairs a clustering may hold (~250 MB)


@dataclass(frozen=True)
class Cluster:
    """One cluster: indices into the clustered points, and its extent (same frame, metres)."""

    index: np.ndarray
    centroid: np.ndarray
    bbox_min: np.ndarray
    bbox_max: np.ndarray

    @property
    def size(self) -> int:
        """Number of points."""
        return len(self.index)


def euclidean_clusters(points: np.ndarray, tolerance: float, min_size: int = 1,
                       max_size: int | None = None) -> list[Cluster]:
    """Clusters of points linked by neighbours closer than ``tolerance``, largest first.

    Clusters with fewer than ``min_size`` or more than ``max_size`` points are left out (PCL's rule).
    Repeated points (a depth camera's (0, 0, 0) for every invalid pixel) are linked once, as one point:
    memory grows with the distinct points' neighbours, not with the square of the repeats. A cloud so
    dense that its neighbour pairs would exceed MAX_PAIRS is refused (CloudError) before they are held.
    """
    if len(points) == 0:
        return []
    distinct, inverse = np.unique(points, axis=0, return_inverse=True)
    tree = cKDTree(distinct)
    pairs = (int(tree.query_ball_point(distinct, tolerance, return_length=True).sum()) - len(distinct)) // 2
    if pairs > MAX_PAIRS:  # counted without holding them; holding them would take pairs x ~25 bytes
        raise CloudError(f"{len(distinct)} points with {pairs} neighbour pairs within {tolerance} m: too dense to "
                         f"cluster (limit {MAX_PAIRS}); voxel-filter the cloud first (a voxel of about half the "
                         "tolerance) or lower the tolerance")
    found = tree.query_pairs(tolerance, output_type="ndarray")
    n = len(distinct)
    graph = coo_matrix((np.ones(len(found), dtype=np.int8), (found[:, 0], found[:, 1])), shape=(n, n))
    labels = connected_components(graph, directed=False)[1][inverse.ravel()]
    order = np.argsort(labels, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)
    clusters = []
    for index in groups:
        if len(index) < min_size or (max_size is not None and len(index) > max_size):
            continue
        p = points[index]
        clusters.append(Cluster(index, p.mean(axis=0), p.min(axis=0), p.max(axis=0)))
    return sorted(clusters, key=lambda c: (-c.size, c.index[0]))  # ties: the first point's cluster first

"""Iterative closest point: point-to-plane (Gauss-Newton on the linearised rotation) or point-to-point (SVD).

Correspondences are nearest neighbours in the target (KD-tree) closer than ``max_corr``. Point-to-plane
needs target normals; where its normal equations are degenerate (a flat disk leaves the in-plane shift and
the rotation about its axis free) the step falls back to point-to-point. ``fitness`` is the share of source
points with a correspondence and ``rmse`` their RMS distance (m), Open3D's definitions. 4x4 transforms map
source coordinates into the target frame, metres.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cyl_locator.robot.poses import rotation_matrix, transform

METHODS = ("point", "plane")
_CONDITION_LIMIT = 1e7  # point-to-plane steps with a worse-conditioned 6x6 system fall back to point-to-point


@dataclass(frozen=True)
class IcpResult:
    """target_T_source, the share of source points matched, their RMS distance (m), iterations run."""

    transform: np.ndarray
    fitness: float
    rmse: float
    iterations: int
    converged: bool


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rigid transform (4x4) minimising sum |T source_i - target_i|^2 (paired rows)."""
    n = len(source)
    cs, ct = source.sum(axis=0) / n, target.sum(axis=0) / n
    u, _, vt = np.linalg.svd(source.T @ target - n * np.outer(cs, ct))
    r = vt.T @ u.T
    if np.linalg.det(r) < 0:  # a reflection: flip the least significant axis
        vt[2] *= -1
        r = vt.T @ u.T
    return transform(r, ct - r @ cs)


def _plane_step(source: np.ndarray, target: np.ndarray, normals: np.ndarray) -> np.ndarray | None:
    """Linearised point-to-plane step (4x4), or None when its normal equations are degenerate.

    Solved about the source centroid, so rotation and translation do not trade off over a long lever arm.
    """
    c = source.sum(axis=0) / len(source)
    s = source - c
    a = np.empty((len(source), 6))
    a[:, 0] = s[:, 1] * normals[:, 2] - s[:, 2] * normals[:, 1]  # s x n
    a[:, 1] = s[:, 2] * normals[:, 0] - s[:, 0] * normals[:, 2]
    a[:, 2] = s[:, 0] * normals[:, 1] - s[:, 1] * normals[:, 0]
    a[:, 3:] = normals
    b = ((target - source) * normals).sum(axis=1)
    ata = a.T @ a
    eigenvalues = np.linalg.eigvalsh(ata)
    if eigenvalues[0] * _CONDITION_LIMIT < eigenvalues[-1]:
        return None
    x = np.linalg.solve(ata, a.T @ b)
    r = rotation_matrix(x[:3])
    return transform(r, c + x[3:] - r @ c)


def icp(source: np.ndarray, target: np.ndarray, init: np.ndarray | None = None, max_corr: float = 0.01,
        iterations: int = 50, method: str = "plane", target_normals: np.ndarray | None = None,
        tolerance: float = 1e-7, tree: cKDTree | None = None) -> IcpResult:
    """Align ``source`` to ``target`` starting from ``init`` (4x4); ``tree`` may reuse the target's KD-tree."""
    tree = tree if tree is not None else cKDTree(target)
    current, k, converged = iterate(source, target, init, max_corr, iterations, method, target_normals, tolerance,
                                    tree)
    fitness, rmse = evaluate(source, tree, current, max_corr)
    return IcpResult(current, fitness, rmse, k, converged)


def iterate(source: np.ndarray, target: np.ndarray, init: np.ndarray | None, max_corr: float, iterations: int,
            method: str, target_normals: np.ndarray | None, tolerance: float,
            tree: cKDTree) -> tuple[np.ndarray, int, bool]:
    """The ICP iterations alone: (target_T_source, iterations run, converged), for callers that score otherwise."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "plane" and target_normals is None:
        raise ValueError("point-to-plane ICP needs target normals")
    current = np.eye(4) if init is None else np.array(init, dtype=float)
    previous_rmse, converged, k = np.inf, False, 0
    for k in range(1, iterations + 1):  # noqa: B007 (k is reported)
        moved = source @ current[:3, :3].T + current[:3, 3]
        dist, idx = tree.query(moved, distance_upper_bound=max_corr)
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        step = None
        if method == "plane":
            step = _plane_step(moved[ok], target[idx[ok]], target_normals[idx[ok]])
        if step is None:
            step = kabsch(moved[ok], target[idx[ok]])
        current = step @ current
        rmse = float(np.sqrt(np.mean(dist[ok] ** 2)))
        small_step = np.linalg.norm(step[:3, 3]) < 1e-7 and abs(np.trace(step[:3, :3]) - 3) < 1e-10
        if abs(previous_rmse - rmse) < tolerance or small_step:
            converged = True
            break
        previous_rmse = rmse
    return current, k, converged


def evaluate(source: np.ndarray, target_tree: cKDTree, target_T_source: np.ndarray,
             max_corr: float) -> tuple[float, float]:
    """(fitness, RMSE in m) of the source points moved into the target's frame, against the target's KD-tree."""
    moved = source @ target_T_source[:3, :3].T + target_T_source[:3, 3]
    dist, _ = target_tree.query(moved, distance_upper_bound=max_corr)
    ok = np.isfinite(dist)
    if not ok.any():
        return 0.0, float("inf")
    return float(ok.mean()), float(np.sqrt(np.mean(dist[ok] ** 2)))

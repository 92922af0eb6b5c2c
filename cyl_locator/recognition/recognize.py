"""3-D recognition: segment a scene cloud into objects and match each to the template database.

Stages: dominant plane (the table, fitted to a sample of the cloud) removed, voxel grid, statistical
outliers removed, Euclidean clusters;
per cluster normals and a VFH signature, the nearest templates of each part name by signature (and, for
a cluster mostly in one plane, a face seen nearly along the part's axis, each part's view at that face's
tilt, started with its face on the cluster's), and a registration of each candidate: coarse point-to-point
ICP from rolls about the viewing axis (the VFH leaves the roll open), then point-to-plane ICP from the best
start. The candidate that best explains the cluster and is best covered by it (ICP fitness plus template
coverage) names the object if its fitness and coverage reach their minimums and its RMSE and (unless it
came from the face) signature distance stay within their limits (anything else is clutter). Poses are
4x4 transforms in the scene cloud's frame (a camera optical frame), metres.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cyl_locator.recognition.cloud_filters import (
    Plane,
    dominant_plane,
    estimate_normals,
    statistical_inliers,
    voxel_downsample,
)
from cyl_locator.recognition.clusters import Cluster, euclidean_clusters
from cyl_locator.recognition.icp import IcpResult, evaluate, iterate
from cyl_locator.recognition.templates import TemplateDatabase
from cyl_locator.recognition.vfh import hellinger, vfh
from cyl_locator.robot.poses import axes_about, rotation_matrix, transform

COARSE_REACH = 5.0  # coarse ICP pairs points up to this many max_corr apart (occluded clusters start far off)
CONFIDENT_FITNESS = 0.97  # a coarse alignment explaining this share of the sample needs no other start
FACE_ON_SHARE = 0.5  # a cluster this much in one plane is an end face seen nearly head-on (a ball's cap far less)
FACE_SIZE_SHARE = 0.5  # a face smaller than this share of a part's radius is not tried as its face
SETTLED_COVERAGE = 0.8  # a confident coarse alignment covering this much of its template: no face route needed
COVERAGE_POINTS = 1000  # coverage is counted over at most this many of a template's points (evenly spread)
PLANE_POINTS = 4000  # the table plane is fitted to this many of the scene's points
COARSE_TOLERANCE = 1e-5  # m of RMSE change that ends a coarse (point-to-point) ICP
FINE_TOLERANCE = 3e-5  # and a fine (point-to-plane) one: about five steps; 1e-6 took twenty for the same accuracy


@dataclass(frozen=True)
class Settings:
    """Segmentation and matching parameters (metres unless named)."""

    voxel: float = 0.003
    remove_plane: bool = True
    plane_threshold: float = 0.004
    outlier_k: int = 8
    outlier_std: float = 2.5
    tolerance: float = 0.008
    min_size: int = 100
    max_size: int | None = None
    normals_k: int = 16
    candidates_per_name: int = 1
    signature_margin: float = 0.6  # candidates farther than the nearest one by more than this are not tried
    rolls: int = 4
    coarse_points: int = 200  # the coarse alignments are scored on this sample of a cluster
    coarse_icp_points: int = 100  # and aligned with this many of it (scoring needs more points than aligning)
    coarse_iterations: int = 20
    fine_points: int = 1500
    max_corr: float = 0.008
    iterations: int = 20
    min_fitness: float = 0.85
    max_rmse: float = 0.0025  # measured on the simulated sensor: parts <= 1.9 mm, clutter >= 2.6 mm
    max_signature_distance: float = 1.25  # Hellinger; parts <= 1.0, clutter >= 1.5
    min_coverage: float = 0.25  # share of the template explained by the cluster (occlusion lowers it)


@dataclass(frozen=True)
class Segmentation:
    """The filtered scene points, the table plane (or None) and the clusters (indices into ``points``)."""

    points: np.ndarray
    plane: Plane | None
    clusters: list[Cluster]


@dataclass(frozen=True)
class Match:
    """A cluster recognised as a template: template_T... the template-to-scene transform and the part pose."""

    cluster: Cluster
    template: int
    name: str
    scene_T_template: np.ndarray
    scene_T_part: np.ndarray
    fitness: float
    rmse: float
    signature_distance: float
    coverage: float


def segment(points: np.ndarray, settings: Settings = Settings(), viewpoint: np.ndarray | None = None) -> Segmentation:
    """Down-sample, remove the table and outliers, and cluster the rest.

    Of the points off the table only those on the sensor's side (``viewpoint``, default the origin) are kept.
    """
    pts = points[np.all(np.isfinite(points), axis=1)]
    plane = None
    if settings.remove_plane and len(pts) >= 3:
        sample = np.random.default_rng(0).choice(len(pts), min(len(pts), PLANE_POINTS), replace=False)
        plane, _ = dominant_plane(pts[sample], settings.plane_threshold)
        offset = plane.distance(pts)
        side = plane.distance(np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=float))
        keep = np.abs(offset) >= settings.plane_threshold
        pts = pts[keep if abs(side) < settings.plane_threshold else keep & (offset * side > 0)]
    pts = voxel_downsample(pts, settings.voxel)
    if np.isfinite(settings.outlier_std):
        pts = pts[statistical_inliers(pts, settings.outlier_k, settings.outlier_std)]
    clusters = euclidean_clusters(pts, settings.tolerance, settings.min_size, settings.max_size)
    return Segmentation(pts, plane, clusters)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    return rotation_matrix(axis / s * np.arctan2(s, c)) if s > 1e-12 else np.eye(3)


def _starts(template_points: np.ndarray, template_normals: np.ndarray, cluster_points: np.ndarray,
            cluster_normals: np.ndarray, rolls: int, count: int) -> list[np.ndarray]:
    """Template-to-scene guesses: the template's view direction turned onto the cluster's, then rolled about it.

    The first roll lines up the mean normals as seen along the viewing axis (for a tilted cylinder face that
    is the tilt direction); the others are spread evenly around it (``rolls`` in all), for when the first is
    wrong. The first ``count`` of them.
    """
    if count <= 0:
        return []
    tc, cc = template_points.mean(axis=0), cluster_points.mean(axis=0)
    view = _unit(cc)
    turn = _turn(_unit(tc), view)
    a = turn @ template_normals.mean(axis=0)
    b = cluster_normals.mean(axis=0)
    a, b = a - (a @ view) * view, b - (b @ view) * view
    first = float(np.arctan2(view @ np.cross(a, b), a @ b))
    out = []
    for k in range(min(count, rolls)):
        r = rotation_matrix(view * (first + 2 * np.pi * k / rolls)) @ turn
        out.append(transform(r, cc - r @ tc))
    return out


def face_on(points: np.ndarray, threshold: float,
            viewpoint: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(centre, unit normal towards the viewpoint, radius in m) of a cluster's plane if it holds most of it.

    A cylinder seen within some 35° of its axis shows little of its side (and dense stereo matches little of
    that grazing side): its cluster is mostly the face, whose centroid is the face centre. The radius is that
    of a uniform disk with the same spread about it (a little more for a bored face, less for an occluded one).
    """
    plane, inliers = dominant_plane(points, threshold)
    if inliers.mean() < FACE_ON_SHARE:
        return None
    normal = plane.normal if plane.distance(viewpoint) > 0 else -plane.normal
    face = points[inliers]
    centre = face.mean(axis=0)
    offsets = face - centre
    spread = np.mean(np.sum(offsets**2, axis=1) - (offsets @ normal) ** 2)
    return centre - plane.distance(centre) * plane.normal, normal, float(np.sqrt(2 * spread))


def _azimuth(part_axes: np.ndarray, direction: np.ndarray) -> float:
    """Azimuth (rad) of a direction about a part frame's z axis (columns of ``part_axes``)."""
    local = part_axes.T @ direction
    return float(np.arctan2(local[1], local[0]))


def face_start(sensor_T_part: np.ndarray, centre: np.ndarray, normal: np.ndarray,
               viewpoint: np.ndarray) -> np.ndarray:
    """Template-to-scene guess putting a template's face on a scene face, the sensor on the same side of it.

    The part is symmetric about its axis; only the side a view shows depends on the roll about it.
    """
    axes = axes_about(normal)
    roll = _azimuth(axes, _unit(viewpoint - centre)) - _azimuth(sensor_T_part[:3, :3], _unit(-sensor_T_part[:3, 3]))
    return transform(axes @ rotation_matrix([0.0, 0.0, roll]), centre) @ np.linalg.inv(sensor_T_part)


def _confident(result: IcpResult, settings: Settings) -> bool:
    return result.fitness >= CONFIDENT_FITNESS and result.rmse < settings.max_corr / 2


def coarse_align(cluster_points: np.ndarray, cluster_normals: np.ndarray, template_points: np.ndarray,
                 template_normals: np.ndarray, tree: cKDTree, settings: Settings, rng: np.random.Generator,
                 starts: int | None = None, first: np.ndarray | None = None) -> IcpResult:
    """template_T_cluster by point-to-point ICP of a sample of the cluster from the first ``starts`` starts.

    ``first`` (template-to-scene) is tried before the rolls. It stops at the first confident start (all are
    tried by default). The ICP aligns ``coarse_icp_points`` of the ``coarse_points`` sample; fitness and RMSE
    are those of the whole sample at ``max_corr``, so candidates compare on one scale.
    """
    coarse = cluster_points[rng.choice(len(cluster_points), min(settings.coarse_points, len(cluster_points)),
                                       replace=False)]
    best, best_score = None, (-1.0, 0.0)
    guesses = [] if first is None else [first]
    rolls = settings.rolls if starts is None else starts - len(guesses)
    for start in guesses + _starts(template_points, template_normals, cluster_points, cluster_normals,
                                   settings.rolls, rolls):
        # the cluster moves onto the template: every cluster point should lie on the template's surface
        aligned, k, converged = iterate(coarse[:settings.coarse_icp_points], template_points, np.linalg.inv(start),
                                        COARSE_REACH * settings.max_corr, settings.coarse_iterations, "point", None,
                                        COARSE_TOLERANCE, tree)
        fitness, rmse = evaluate(coarse, tree, aligned, settings.max_corr)
        if (fitness, -rmse) > best_score:
            best, best_score = IcpResult(aligned, fitness, rmse, k, converged), (fitness, -rmse)
        if _confident(best, settings):
            break
    return best


def register(cluster_points: np.ndarray, template_points: np.ndarray, template_normals: np.ndarray,
             template_T_cluster: np.ndarray, tree: cKDTree, settings: Settings,
             rng: np.random.Generator) -> IcpResult:
    """scene_T_template by point-to-plane ICP from a coarse alignment; fitness and RMSE over every cluster point."""
    sample = rng.choice(len(cluster_points), min(settings.fine_points, len(cluster_points)), replace=False)
    fine, k, converged = iterate(cluster_points[sample], template_points, template_T_cluster, settings.max_corr,
                                 settings.iterations, "plane", template_normals, FINE_TOLERANCE, tree)
    fitness, rmse = evaluate(cluster_points, tree, fine, settings.max_corr)
    return IcpResult(np.linalg.inv(fine), fitness, rmse, k, converged)


def coverage(cluster_tree: cKDTree, template_points: np.ndarray, template_T_cluster: np.ndarray,
             max_corr: float) -> float:
    """Share of the template's points with a cluster point within ``max_corr`` (the cluster moved onto it).

    Fitness alone cannot tell a small part from a larger one it fits on (a face-on roll on a disk's face);
    the larger template is then only partly covered. The template's points are moved into the cluster's
    frame instead, so the cluster's KD-tree serves every candidate.
    """
    cluster_T_template = np.linalg.inv(template_T_cluster)
    template_points = template_points[::max(1, len(template_points) // COVERAGE_POINTS)]
    moved = template_points @ cluster_T_template[:3, :3].T + cluster_T_template[:3, 3]
    dist, _ = cluster_tree.query(moved, distance_upper_bound=max_corr)
    return float(np.isfinite(dist).mean())


def recognize(points: np.ndarray, database: TemplateDatabase, settings: Settings = Settings(),
              viewpoint: np.ndarray | None = None) -> tuple[Segmentation, list[Match]]:
    """Segment the scene and recognise each cluster; unrecognised clusters are left out of the matches."""
    seg = segment(points, settings, viewpoint)
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    matches = []
    for cluster in seg.clusters:
        pts = seg.points[cluster.index]
        cluster_tree = cKDTree(pts)
        normals = estimate_normals(pts, settings.normals_k, viewpoint, cluster_tree)
        signature = vfh(pts, normals, viewpoint)
        rng = np.random.default_rng(0)
        best = _best_aligned(pts, normals, cluster_tree, _by_signature(signature, database, settings), database,
                             settings, rng)
        if best is None or not (_confident(best.coarse, settings) and best.covered >= SETTLED_COVERAGE):
            best = _best_aligned(pts, normals, cluster_tree, _by_face(pts, signature, database, settings, vp),
                                 database, settings, rng, best)
        if best is None:
            continue  # no template looks like it: clutter
        template = database.templates[best.index]
        result = register(pts, template.points, template.normals, best.coarse.transform,
                          database.point_tree(best.index), settings, rng)
        covered = coverage(cluster_tree, template.points, np.linalg.inv(result.transform), settings.max_corr)
        if (result.fitness < settings.min_fitness or result.rmse > settings.max_rmse or covered < settings.min_coverage
                or (best.distance > settings.max_signature_distance and not best.by_face)):
            continue
        matches.append(Match(cluster, best.index, template.name, result.transform,
                             result.transform @ template.sensor_T_part, result.fitness, result.rmse, best.distance,
                             covered))
    return seg, matches


@dataclass(frozen=True)
class _Aligned:
    """A candidate template coarsely aligned to a cluster: its ICP result, signature distance and coverage."""

    index: int
    coarse: IcpResult
    distance: float
    covered: float
    by_face: bool

    @property
    def rank(self) -> tuple[float, float]:
        """Fitness plus coverage, then the lower RMSE."""
        return self.coarse.fitness + self.covered, -self.coarse.rmse


def _best_aligned(points: np.ndarray, normals: np.ndarray, cluster_tree: cKDTree,
                  tries: dict[int, tuple[float, np.ndarray | None]], database: TemplateDatabase, settings: Settings,
                  rng: np.random.Generator, best: _Aligned | None = None) -> _Aligned | None:
    """The best of ``best`` and the coarse alignments of the tries (index -> (signature distance, first start))."""
    for index, (distance, first) in tries.items():
        template, tree = database.templates[index], database.point_tree(index)
        # a face's start needs no rolls; once a candidate is confident, the others get one start too
        starts = 1 if first is not None or (best is not None and _confident(best.coarse, settings)) else None
        coarse = coarse_align(points, normals, template.points, template.normals, tree, settings, rng, starts, first)
        covered = coverage(cluster_tree, template.points, coarse.transform, settings.max_corr)
        aligned = _Aligned(index, coarse, distance, covered, first is not None)
        if best is None or aligned.rank > best.rank:
            best = aligned
    return best


def _by_signature(signature: np.ndarray, database: TemplateDatabase,
                  settings: Settings) -> dict[int, tuple[float, None]]:
    """Views by signature: index -> (signature distance, no start of its own).

    The nearest view of each part, those within ``signature_margin`` of the nearest and within
    ``max_signature_distance`` (a farther one could not pass the signature gate, only displace one that can).
    """
    candidates = database.nearest_per_name(signature, settings.candidates_per_name)
    limit = min(candidates[0][1] + settings.signature_margin, settings.max_signature_distance)
    return {i: (d, None) for i, d in candidates if d <= limit}


def _by_face(points: np.ndarray, signature: np.ndarray, database: TemplateDatabase, settings: Settings,
             viewpoint: np.ndarray) -> dict[int, tuple[float, np.ndarray]]:
    """Views by face: index -> (signature distance, start).

    For a cluster that is mostly one face (its signature is then unreliable), each part's view at the face's
    tilt, starting with its face on the cluster's; not the parts whose radius is more than twice the face's
    (a ball's nearly flat cap, a small patch).
    """
    face = face_on(points, settings.plane_threshold, viewpoint)
    if face is None:
        return {}
    centre, normal, radius = face
    tilt = float(np.arccos(np.clip(normal @ _unit(viewpoint - centre), -1.0, 1.0)))
    tries = {}
    for name in database.names:
        index = database.nearest_tilt(name, tilt)
        if index is not None and radius >= FACE_SIZE_SHARE * database.radius(name):
            template = database.templates[index]
            tries[index] = (hellinger(signature, template.signature),
                            face_start(template.sensor_T_part, centre, normal, viewpoint))
    return tries

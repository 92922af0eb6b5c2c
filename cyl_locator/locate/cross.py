"""The laser cross on the face in both images: candidate lines, the stereo choice, the two stripes.

A stripe on a dark face may be fainter than its continuation on a bright background, and the
continuations run nearly parallel to it, offset by the parallax of the depth step. So every bright
straight ridge is a candidate: refined at full resolution (up to two collinear-ish lines per coarse
line), then the cross is chosen by stereo. Pairs of left candidates with the right candidates of similar
direction give 3-D lines; a face line with a background line meet in no plane, the continuations on the
background meet in a plane behind the part; the cross on the face is the coplanar pair nearest the
cameras (of the pairs not much fainter than the strongest). Each chosen stripe is then
sampled densely along its line through the lens distortion.

Pixel coordinates are distorted image pixels; lines are on undistorted normalised coordinates.
"""

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from cyl_locator.calibration import CameraModel, StereoRig
from cyl_locator.calibration.distortion import unit_rays
from cyl_locator.calibration.rig import SIDES
from cyl_locator.compiled import F8, F81, F82, I8, I81, kernel
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.failure import LocateFailure
from cyl_locator.locate.lines import Line2D, _refine, along_lines, face_segments, fit_tls, refine, separate_lines
from cyl_locator.locate.quantiles import percentile
from cyl_locator.locate.spatial import FacePlane, Line3D, backprojected_plane, face_plane, intersect_planes
from cyl_locator.locate.stripes import coarse_lines, line_paths, path_normals, stripe_samples

SIMILAR_DIRECTION = 0.9  # |cos| of the angle between a left and a right line that may be one stripe
SAME_LINE_COS = float(np.cos(np.deg2rad(2.0)))  # lines of one image within 2° (and 3 px) are one


@dataclass
class Stripe:
    """One laser stripe in one image: its flat-face samples, line (normalised coords) and end pixels."""

    pixels: np.ndarray
    line: Line2D
    ends: np.ndarray
    rms_px: float
    saturated_fraction: float
    spans: list[tuple[float, float]] = field(default_factory=list)  # flat runs along the line (normalised)


@dataclass
class Candidate:
    """A refined candidate line of one image.

    Its line (normalised coordinates), its samples (normalised), their stripe heights (DN), viewing rays
    (unit, left optical frame), the line's back-projected plane (left optical frame) and the least and
    greatest of the samples' positions along the line (normalised).
    """

    line: Line2D
    xy: np.ndarray
    strength: np.ndarray
    rays: np.ndarray
    plane: np.ndarray
    extent: tuple[float, float]

    @property
    def score(self) -> float:
        """Summed stripe height of the line's samples (DN)."""
        return float(self.strength.sum())


def candidates(rig: StereoRig, side: str, image: np.ndarray, cfg: LocatorConfig) -> list[Candidate]:
    """Bright straight stripe segments of one image, each with its samples along the whole image.

    Each coarse line is sampled every few pixels and up to two lines are fitted to its samples in turn (a
    face stripe and its continuation on the background, nearly collinear in a camera near the laser);
    each line found is sampled again along its whole length, and where its samples fall apart in runs
    (gaps over twice ``max_gap_px``) each run is a candidate of its own too. A candidate has at least
    ``min_candidate_samples`` samples. All lines of a pass are sampled together.
    """
    cam = rig.camera(side)
    f = float(cam.K[0, 0])
    threshold = cfg.line_threshold_px / f
    min_samples = max(3, round(cfg.min_stripe_samples * cfg.sample_step_px / cfg.coarse_step_px))
    margin = cfg.stripe_half_width_px + 4
    coarse = coarse_lines(image)
    if not coarse:
        return []
    points, normals, counts = line_paths(np.array([p for p, _, _ in coarse]), np.array([d for _, d, _ in coarse]),
                                         cam.width, cam.height, margin, cfg.coarse_step_px)
    if not len(points):
        return []
    xy, strength, bounds = _sample(image, cam, points, normals, counts, margin, cfg)
    found = separate_lines(xy, strength, bounds, threshold, cfg.candidate_separation_px / f, min_samples,
                           SAME_LINE_COS, 3.0 / f)
    lines = [Line2D(point=p, direction=d) for p, d in zip(*found, strict=True)]
    if not lines:
        return []
    # each line sampled again along its whole length: the whole stripe, wherever the coarse line strayed
    along, heights, bounds = _sample(image, cam, *_image_paths(cam, lines, cfg.coarse_step_px, margin), margin, cfg)
    line_points, line_directions, starts, members, extents = _line_runs(
        along, heights, bounds, np.array([line.point for line in lines]), np.array([line.direction for line in lines]),
        cfg.run_threshold_px / f, min_samples, cfg.min_candidate_samples, 2 * cfg.max_gap_px / f, threshold)
    xy, strength = along[members], heights[members]
    rays = unit_rays(xy) @ rig.rotation_to_left(side).T
    out = []
    for k, (a, b) in enumerate(itertools.pairwise(starts)):
        line = Line2D(point=line_points[k], direction=line_directions[k])
        out.append(Candidate(line, xy[a:b], strength[a:b], rays[a:b], backprojected_plane(rig, side, line.homogeneous),
                             (float(extents[k, 0]), float(extents[k, 1]))))
    return out


@kernel((F82, F81, I81, F82, F82, F8, I8, I8, F8, F8))
def _line_runs(along: np.ndarray, heights: np.ndarray, bounds: np.ndarray, points: np.ndarray, directions: np.ndarray,
               near: float, min_samples: int, min_candidate: int, gap: float, threshold: float,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The candidates of the lines' samples: each line's samples within ``near`` of it, and their runs.

    Line k's samples are rows ``bounds[k]:bounds[k + 1]`` of ``along`` (N, 2, normalised) and ``heights``. A
    line with at least ``min_candidate`` samples near it is a candidate; where those fall apart in runs (gaps
    over ``gap``), each run of at least ``min_samples`` and ``min_candidate`` is one more, its line refitted
    (:func:`refine` within ``threshold``). Returns the candidates' points and directions (C, 2), bounds (C + 1,)
    of their rows in the sample indices (M,) into ``along``, and their extents along their lines (C, 2).
    """
    n_lines = len(points)
    most = 2 * len(along) + n_lines
    line_points, line_directions = np.empty((most, 2)), np.empty((most, 2))
    starts, extents = np.zeros(most + 1, dtype=np.int64), np.empty((most, 2))
    members = np.empty(2 * len(along), dtype=np.int64)
    count = used = 0
    for k in range(n_lines):
        p, d = points[k], directions[k]
        idx = np.empty(bounds[k + 1] - bounds[k], dtype=np.int64)
        n = 0
        for i in range(bounds[k], bounds[k + 1]):
            if abs((along[i, 0] - p[0]) * -d[1] + (along[i, 1] - p[1]) * d[0]) < near:
                idx[n] = i
                n += 1
        if n < min_samples:
            continue
        idx = idx[:n]
        pos = np.empty(n)
        for j in range(n):
            pos[j] = (along[idx[j], 0] - p[0]) * d[0] + (along[idx[j], 1] - p[1]) * d[1]
        if n >= min_candidate:
            line_points[count], line_directions[count] = p, d
            members[used:used + n] = idx
            extents[count, 0], extents[count, 1] = pos.min(), pos.max()
            used += n
            count += 1
            starts[count] = used
        order = np.argsort(pos, kind="mergesort")
        first = 0
        split = False
        for j in range(1, n + 1):
            if j < n and not pos[order[j]] - pos[order[j - 1]] > gap:
                continue
            if j < n:
                split = True
            if split and j - first >= max(min_samples, min_candidate):
                run = idx[order[first:j]]
                centre, direction, _ = _refine(along[run], heights[run], np.ones(len(run), dtype=np.bool_),
                                               threshold, 3)
                line_points[count], line_directions[count] = centre, direction
                members[used:used + len(run)] = run
                lo, hi = np.inf, -np.inf
                for i in run:
                    s = (along[i, 0] - centre[0]) * direction[0] + (along[i, 1] - centre[1]) * direction[1]
                    lo, hi = min(lo, s), max(hi, s)
                extents[count, 0], extents[count, 1] = lo, hi
                used += len(run)
                count += 1
                starts[count] = used
            first = j
    return line_points[:count], line_directions[:count], starts[:count + 1], members[:used], extents[:count]


def _sample(image: np.ndarray, cam: CameraModel, points: np.ndarray, normals: np.ndarray, counts: np.ndarray,
            half_width: float, cfg: LocatorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stripe samples along several curves at once: normalised coordinates, heights, each curve's bounds.

    Curve k is ``counts[k]`` consecutive rows of ``points`` and ``normals``. The bounds (C + 1,) delimit each
    curve's samples: curve k's are ``bounds[k]:bounds[k + 1]``.
    """
    counts = np.concatenate(([0], np.cumsum(counts)))
    if counts[-1] == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(len(counts), dtype=np.int64)
    found = stripe_samples(image, points, normals, half_width, cfg.min_stripe_height_dn)  # in the points' order
    return cam.normalised(found.pixels), found.strength, np.searchsorted(found.index, counts)


def _image_path(cam: CameraModel, line: Line2D, step_px: float, half_width: float,
                span: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel points every ``step_px`` along a normalised line, inside the image, and their normals.

    ``span`` is the stretch of normalised positions along the line; the points follow the lens distortion.
    """
    px, normals, _ = _image_paths(cam, [line], step_px, half_width, [span])
    return px, normals


def _image_paths(cam: CameraModel, lines: list[Line2D], step_px: float, half_width: float,
                 spans: list[tuple[float, float]] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_image_path` of several lines at once, and each line's count (L,) of the points (N, 2).

    Without ``spans``, across the image's whole width.
    """
    f = float(cam.K[0, 0])
    if spans is None:  # the image's extent along each line, from its corners' normalised coordinates
        corners = cam.normalised(np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1],
                                           [cam.width - 1, cam.height - 1]], float))
        spans = [(-reach, reach) for reach in (float(np.abs(line.position(corners)).max()) for line in lines)]
    xy, counts = along_lines(np.array([line.point for line in lines]).reshape(-1, 2),
                             np.array([line.direction for line in lines]).reshape(-1, 2),
                             np.array(spans, dtype=float).reshape(-1, 2), step_px / f)
    if not np.any(counts >= 2):
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(len(lines), dtype=np.int64)
    px = cam.pixels(xy)
    start = np.cumsum([0, *counts])
    normal, inside = path_normals(px, start, half_width + 2, cam.width, cam.height)
    inside &= np.repeat(counts >= 2, counts)  # a single point is no path
    return px[inside], normal[inside], np.diff(np.concatenate(([0], np.cumsum(inside)))[start])


def _same_line(line: Line2D, other: Line2D, samples: np.ndarray, pixel: float) -> bool:
    """Whether a line with these samples is an already found one (within 2° and 3 px at its samples)."""
    if abs(line.direction @ other.direction) < SAME_LINE_COS:
        return False
    return float(np.abs(other.distance(samples)).max()) < 3 * pixel


def _line3(rig: StereoRig, left: Line2D, right: Line2D) -> Line3D:
    return intersect_planes(backprojected_plane(rig, "left", left.homogeneous),
                            backprojected_plane(rig, "right", right.homogeneous))


def select_cross(rig: StereoRig, found: dict[str, list[Candidate]],
                 cfg: LocatorConfig) -> dict[str, list[Candidate]] | None:
    """The two lines of the cross on the face in each image, the right ones paired to the left ones.

    Every left candidate with every right candidate of similar direction gives a 3-D line; of the pairs
    of such lines from different candidates, crossing at ``min_cross_angle_deg`` or more in the left
    image and coplanar (gap below ``max_coarse_gap_m``), and whose lines reach the junction in both
    images: pairs sharing two of their four lines are one surface, the strongest standing for it; the
    cross on the face is the nearest surface whose lines' mean stripe height is at least
    ``min_cross_strength`` of the brightest's (a chance coplanarity of faint lines does not count, a small
    part's short stripes do); of the surfaces within
    ``same_surface_depth_m`` of it (other lines of the same stripes) the one strongest where the cameras
    agree (strength times the lesser overlap). None when no pair is coplanar.
    """
    left, right = found["left"], found["right"]
    li, ri, P, D, planes, dirs = _stereo_lines(found)
    if len(li) < 2:
        return None
    score = np.array([c.score for c in left])[li] + np.array([c.score for c in right])[ri]
    count = np.array([len(c.xy) for c in left])[li] + np.array([len(c.xy) for c in right])[ri]
    k, m, depth = _coplanar_pairs(li, ri, dirs, P, D, float(np.cos(np.deg2rad(cfg.min_cross_angle_deg))),
                                  cfg.max_coarse_gap_m)
    good = np.ones(len(k), dtype=bool)
    for side, idx in (("left", li), ("right", ri)):  # both stripes reach the junction in both images
        within = _reaches_junction(found[side], cfg.junction_margin_px / float(rig.camera(side).K[0, 0]))
        good &= within[idx[k], idx[m]] & within[idx[m], idx[k]]
    # the left and right samples of both lines cover the same stretch of them (checked where it matters)
    origins, bin_angle = _overlap_frame(rig, cfg)
    overlap = np.zeros(len(li))
    for row in np.unique(np.concatenate([k[good], m[good]])):
        pair, other = (left[li[row]], right[ri[row]]), (planes["right"][ri[row]], planes["left"][li[row]])
        overlap[row], _ = _overlap(pair, other, origins, Line3D(P[row], D[row], 0.0), bin_angle)
    good &= np.minimum(overlap[k], overlap[m]) >= cfg.min_stripe_overlap
    if not np.any(good):
        return None
    k, m, depth, strength = k[good], m[good], depth[good], score[k[good]] + score[m[good]]
    height = strength / (count[k] + count[m])  # mean stripe height (DN): a small part's stripes are short, not faint
    agreement = np.minimum(overlap[k], overlap[m])
    # combinations sharing two of their four lines are variants of one surface: its strongest stands for it
    groups: list[tuple[int, set]] = []  # (representative combination, its lines)
    for c in np.argsort(-strength):
        lines = {("l", li[k[c]]), ("l", li[m[c]]), ("r", ri[k[c]]), ("r", ri[m[c]])}
        if not any(len(lines & members) >= 2 for _, members in groups):
            groups.append((int(c), lines))
    reps = np.array([c for c, _ in groups])
    strong = reps[height[reps] >= cfg.min_cross_strength * height[reps].max()]
    # the nearest surface; of its variants (other lines of the same stripes, a few mm at most from it) the
    # strongest where both cameras agree: a line with samples beyond the face in one image agrees less
    near = strong[depth[strong] <= depth[strong].min() + cfg.same_surface_depth_m]
    best = near[int(np.argmax(strength[near] * agreement[near]))]
    first, second = k[best], m[best]
    return {"left": [left[li[first]], left[li[second]]], "right": [right[ri[first]], right[ri[second]]]}


def _stereo_lines(found: dict[str, list[Candidate]],
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Every left candidate with every right one of similar direction: the 3-D line their planes meet in.

    Returns the left and right candidates' indices and each line's point (the nearest the left camera
    centre) and unit direction (left optical frame); pairs whose planes are parallel give none. Also each
    side's candidate planes (K, 4) and the left candidates' image directions (K, 2).
    """
    planes = {side: np.array([c.plane for c in found[side]]).reshape(-1, 4) for side in SIDES}
    directions = {side: np.array([c.line.direction for c in found[side]]).reshape(-1, 2) for side in SIDES}
    li, ri = np.nonzero(np.abs(directions["left"] @ directions["right"].T) >= SIMILAR_DIRECTION)
    n1, n2 = planes["left"][li, :3], planes["right"][ri, :3]
    D = np.cross(n1, n2).reshape(-1, 3)
    sine = np.linalg.norm(D, axis=1)
    valid = sine > 1e-12
    li, ri, n1, n2, D = li[valid], ri[valid], n1[valid], n2[valid], D[valid] / sine[valid, None]
    rhs = np.stack([-planes["left"][li, 3], -planes["right"][ri, 3], np.zeros(len(li))], axis=1)
    P = np.linalg.solve(np.stack([n1, n2, D], axis=1), rhs[..., None])[..., 0] if len(li) else np.zeros((0, 3))
    return li, ri, P, D, planes, directions["left"]


@kernel((I81, I81, F82, F82, F82, F8, F8))
def _coplanar_pairs(li: np.ndarray, ri: np.ndarray, dirs: np.ndarray, P: np.ndarray, D: np.ndarray, max_cos: float,
                    max_gap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (k < m) of 3-D lines that may be the cross: k, m and the depth (m) where they meet.

    Line k is the planes' intersection ``P[k] + s D[k]`` of left candidate ``li[k]`` and right candidate
    ``ri[k]``; a pair shares neither, its left lines (``dirs``) cross at an angle whose cosine is below
    ``max_cos``, and its lines' common perpendicular is shorter than ``max_gap`` (m) and in front (the
    depth of its midpoint above 0).
    """
    n = len(li)
    pairs = n * (n - 1) // 2
    ks, ms, depths = np.empty(pairs, dtype=np.int64), np.empty(pairs, dtype=np.int64), np.empty(pairs)
    count = 0
    for k in range(n):
        for m in range(k + 1, n):
            if li[k] == li[m] or ri[k] == ri[m]:
                continue
            a, c = dirs[li[k]], dirs[li[m]]
            if not abs(a[0] * c[0] + a[1] * c[1]) < max_cos:
                continue
            # the common perpendicular: closest points, their gap and midpoint depth
            w0, w1, w2 = P[k, 0] - P[m, 0], P[k, 1] - P[m, 1], P[k, 2] - P[m, 2]
            b = D[k, 0] * D[m, 0] + D[k, 1] * D[m, 1] + D[k, 2] * D[m, 2]
            d = D[k, 0] * w0 + D[k, 1] * w1 + D[k, 2] * w2
            e = D[m, 0] * w0 + D[m, 1] * w1 + D[m, 2] * w2
            denom = max(1.0 - b * b, 1e-12)
            s1, s2 = (b * e - d) / denom, (e - b * d) / denom
            gap2 = 0.0
            for j in range(3):
                gap2 += ((P[k, j] + s1 * D[k, j]) - (P[m, j] + s2 * D[m, j])) ** 2
            gap = math.sqrt(gap2)
            depth = 0.5 * ((P[k, 2] + s1 * D[k, 2]) + (P[m, 2] + s2 * D[m, 2]))
            if gap < max_gap and depth > 0:
                ks[count], ms[count], depths[count] = k, m, depth
                count += 1
    return ks[:count], ms[:count], depths[:count]


def _overlap_frame(rig: StereoRig, cfg: LocatorConfig) -> tuple[tuple[np.ndarray, np.ndarray], float]:
    """The camera centres and the bin angle (radians) :func:`_overlap` measures with."""
    origins = (rig.camera_centre("left"), rig.camera_centre("right"))
    return origins, 2.0 * cfg.coarse_step_px / max(float(rig.camera(side).K[0, 0]) for side in SIDES)


def _overlap(pair: tuple[Candidate, Candidate], other_planes: tuple[np.ndarray, np.ndarray],
             origins: tuple[np.ndarray, np.ndarray], line: Line3D, bin_angle: float) -> tuple[float, float]:
    """How much the left and right samples of a 3-D stripe line cover the same stretch of it; their depth.

    The overlap is an IoU, the depth (m) the samples' median. Each camera's samples are put on the 3-D line
    (their rays meet the other camera's back-projected plane, ``other_planes`` in the order of ``pair``) and
    binned at ``bin_angle`` (radians) times their median depth; one stripe seen by both cameras fills the
    same bins, unrelated lines do not. A few stray samples far along the line add a bin each, not the
    stretch up to them.
    """
    (a, b), (plane_a, plane_b), (origin_a, origin_b) = pair, other_planes, origins
    return _binned_overlap(a.rays, plane_a, origin_a, b.rays, plane_b, origin_b, line.point, line.direction,
                           bin_angle)


@kernel((F82, F81, F81, F82, F81, F81, F81, F81, F8))
def _binned_overlap(rays_a: np.ndarray, plane_a: np.ndarray, origin_a: np.ndarray, rays_b: np.ndarray,
                    plane_b: np.ndarray, origin_b: np.ndarray, point: np.ndarray, direction: np.ndarray,
                    bin_angle: float) -> tuple[float, float]:
    """:func:`_overlap` on arrays: each camera's rays, the other camera's plane and its own centre."""
    cameras = ((rays_a, plane_a, origin_a), (rays_b, plane_b, origin_b))
    positions = np.empty((2, max(len(rays_a), len(rays_b))))
    depths, counts = np.empty(len(rays_a) + len(rays_b)), np.zeros(2, np.int64)
    for c in range(2):
        rays, plane, origin = cameras[c]
        reach = -(plane[0] * origin[0] + plane[1] * origin[1] + plane[2] * origin[2] + plane[3])
        start = ((origin[0] - point[0]) * direction[0] + (origin[1] - point[1]) * direction[1]
                 + (origin[2] - point[2]) * direction[2])
        for i in range(len(rays)):
            t = reach / (rays[i, 0] * plane[0] + rays[i, 1] * plane[1] + rays[i, 2] * plane[2])
            pos = start + t * (rays[i, 0] * direction[0] + rays[i, 1] * direction[1] + rays[i, 2] * direction[2])
            if np.isfinite(pos) and t > 0:
                positions[c, counts[c]] = pos
                depths[counts[0] + counts[1]] = origin[2] + t * rays[i, 2]
                counts[c] += 1
        if counts[c] < 2:
            return 0.0, np.inf
    depth = np.median(depths[:counts[0] + counts[1]])
    width = bin_angle * max(depth, 1e-3)
    first = np.unique(np.floor(positions[0, :counts[0]] / width).astype(np.int64))
    second = np.unique(np.floor(positions[1, :counts[1]] / width).astype(np.int64))
    i = j = common = 0
    while i < len(first) and j < len(second):  # both sorted: the bins they share
        if first[i] == second[j]:
            common, i, j = common + 1, i + 1, j + 1
        elif first[i] < second[j]:
            i += 1
        else:
            j += 1
    return common / (len(first) + len(second) - common), depth


def lone_stripe_depth(rig: StereoRig, found: dict[str, list[Candidate]], cfg: LocatorConfig) -> float:
    """Depth (m) of the nearest laser line both cameras see on one stretch (inf when none).

    A left and a right candidate of similar direction whose samples cover the same stretch of their 3-D
    line (``min_stripe_overlap``) and whose mean stripe height is ``min_cross_strength`` of the brightest
    such line's. Nearer than the cross, or with no cross at all, it is a stripe on a face that the cross's
    other line misses.
    """
    origins, bin_angle = _overlap_frame(rig, cfg)
    seen: list[tuple[float, float]] = []  # (mean height, depth)
    li, ri, P, D, *_ = _stereo_lines(found)
    for row in range(len(li)):
        a, b = found["left"][li[row]], found["right"][ri[row]]
        overlap, depth = _overlap((a, b), (b.plane, a.plane), origins, Line3D(P[row], D[row], 0.0), bin_angle)
        if overlap >= cfg.min_stripe_overlap and depth > 0:
            seen.append(((a.score + b.score) / (len(a.xy) + len(b.xy)), depth))
    if not seen:
        return np.inf
    brightest = max(h for h, _ in seen)
    return min(d for h, d in seen if h >= cfg.min_cross_strength * brightest)


LONE_STRIPE = ("one laser line only found on the face: the cross's other line misses the part (a small part, or "
               "the cross near the face's edge) or is lost in the background's texture; bring the cross's centre "
               "onto the face")


def _reaches_junction(cands: list[Candidate], margin: float) -> np.ndarray:
    """(n, n): whether candidate i's samples reach (within ``margin``) to where it crosses candidate j."""
    n = len(cands)
    p = np.array([c.line.point for c in cands])
    d = np.array([c.line.direction for c in cands])
    lo = np.array([c.extent[0] for c in cands]) - margin
    hi = np.array([c.extent[1] for c in cands]) + margin
    # p_i + s d_i = p_j + t d_j: s = cross(p_j - p_i, d_j) / cross(d_i, d_j)
    w = p[None, :, :] - p[:, None, :]
    cross_dd = d[:, None, 0] * d[None, :, 1] - d[:, None, 1] * d[None, :, 0]
    cross_wd = w[..., 0] * d[None, :, 1] - w[..., 1] * d[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = cross_wd / cross_dd
    out = (s >= lo[:, None]) & (s <= hi[:, None]) & (np.abs(cross_dd) > 1e-9)
    out[np.arange(n), np.arange(n)] = False
    return out


def _junction(a: Line2D, b: Line2D) -> np.ndarray | None:
    """Normalised point where two lines cross (None when parallel)."""
    A = np.stack([a.direction, -b.direction], axis=1)
    if abs(np.linalg.det(A)) < 1e-12:
        return None
    s = np.linalg.solve(A, b.point - a.point)
    return a.point + s[0] * a.direction


def extract_stripe(rig: StereoRig, side: str, image: np.ndarray, candidate: Candidate,
                   junction: np.ndarray | None, cfg: LocatorConfig) -> Stripe:
    """Dense stripe centres along a chosen candidate's line through the lens distortion; its flat runs.

    The candidate's samples in runs (split at gaps wider than ``max_gap_px``) bound the dense pass; the
    runs of the dense samples within ``run_threshold_px`` of the refitted line are the flat face (two
    across a bore); the line is fitted to the samples within ``line_threshold_px``, less
    ``stripe_end_trim_px`` at each run end where the stripe starts to bend. Samples fainter than
    ``min_relative_stripe_height`` of the stripe's typical height are not the stripe (texture along its line).
    """
    cam = rig.camera(side)
    f = float(cam.K[0, 0])
    threshold = cfg.line_threshold_px / f
    line = candidate.line
    coarse_run = face_segments(line.position(candidate.xy), np.ones(len(candidate.xy), bool), cfg.max_gap_px / f, 2)
    pos = line.position(candidate.xy[coarse_run])
    margin = (cfg.coarse_step_px + cfg.stripe_extent_margin_px) / f
    px, normal = _image_path(cam, line, cfg.sample_step_px, cfg.stripe_half_width_px,
                             span=(pos.min() - margin, pos.max() + margin))
    if junction is not None:
        far = np.linalg.norm(px - cam.pixels(junction[None]), axis=1) > cfg.junction_exclusion_px
        px, normal = px[far], normal[far]
    fine = stripe_samples(image, px, normal, cfg.stripe_half_width_px, cfg.min_stripe_height_dn)
    xy = cam.normalised(fine.pixels)
    line, inl = refine(xy, fine.strength, np.abs(line.distance(xy)) < threshold, threshold)
    near = np.abs(line.distance(xy)) < cfg.run_threshold_px / f  # runs tolerate a saturated core's scatter
    if near.any():  # a ridge far fainter than the stripe (a texture band along its line beyond the face) is not it
        near &= fine.strength >= cfg.min_relative_stripe_height * percentile(fine.strength[near], 75)
    run, core = face_segments(line.position(xy), near, cfg.max_gap_px / f, cfg.min_segment_samples,
                              trim=cfg.stripe_end_trim_px / f)
    core &= inl
    if core.sum() < cfg.min_stripe_samples:
        raise LocateFailure(f"{side} image: no straight flat-face stripe segment ({int(core.sum())} samples)")
    line, _ = refine(xy[core], fine.strength[core], np.ones(int(core.sum()), bool), threshold, rounds=0)
    pos = np.sort(line.position(xy[run]))
    ends_xy = line.point + np.array([pos[0], pos[-1]])[:, None] * line.direction
    rms = float(np.sqrt(np.mean(line.distance(xy[core]) ** 2)) * f)
    breaks = np.flatnonzero(np.diff(pos) > cfg.max_gap_px / f)
    spans = [(float(r[0]), float(r[-1])) for r in np.split(pos, breaks + 1)]
    return Stripe(pixels=fine.pixels[run], line=line, ends=cam.pixels(ends_xy), rms_px=rms,
                  saturated_fraction=float(fine.saturated[core].mean()), spans=spans)


@dataclass
class Cross:
    """The cross found in both images: the two stripes, the candidate lines and the two chosen of them."""

    stripes: dict[str, list[Stripe]]
    candidates: dict[str, list[Candidate]]
    chosen: dict[str, list[Candidate]]


def find_cross(rig: StereoRig, images: dict[str, np.ndarray], cfg: LocatorConfig) -> Cross:
    """The two stripes of the cross on the face in both images (right stripes in the left ones' order)."""
    found = {}
    for side in SIDES:
        found[side] = candidates(rig, side, images[side], cfg)
        if not found[side]:
            raise LocateFailure(f"no laser found in the {side} image")
        directions = [c.line.direction for c in found[side]]
        if all(abs(d @ directions[0]) > np.cos(np.deg2rad(cfg.min_cross_angle_deg)) for d in directions):
            raise LocateFailure(f"one laser line only in the {side} image: the cross needs both lines")
    chosen = select_cross(rig, found, cfg)
    if chosen is None:
        worst = min(_epipolar_angle(rig, c.line) for c in found["left"])
        if worst < cfg.min_epipolar_angle_deg:
            raise LocateFailure(f"degenerate stripe: a laser line lies within {worst:.1f}° of the epipolar direction; "
                                "turn the laser cross (about 45° to the baseline)")
        if np.isfinite(lone_stripe_depth(rig, found, cfg)):
            raise LocateFailure(LONE_STRIPE)
        raise LocateFailure("lines not coplanar: no two laser lines of the left and right images meet in one plane")
    stripes = {}
    for side in SIDES:
        pair = chosen[side]
        junction = _junction(pair[0].line, pair[1].line)
        stripes[side] = [extract_stripe(rig, side, images[side], c, junction, cfg) for c in pair]
    return Cross(stripes, found, chosen)


def same_image_line(a: Candidate, b: Candidate, pixel: float) -> bool:
    """Whether two candidates of one image lie on one line (a run of a line is the same line as the whole).

    ``pixel`` is the size of a pixel in normalised coordinates (1 / f).
    """
    return _same_line(a.line, b.line, a.xy, pixel) or _same_line(b.line, a.line, b.xy, pixel)


def match_stripes(rig: StereoRig, left: list[Stripe], right: list[Stripe]) -> tuple[list[Line3D], FacePlane]:
    """The stripes' 3-D lines (left and right stripe k are the same laser line) and the face plane."""
    lines3 = [_line3(rig, a.line, b.line) for a, b in zip(left, right, strict=True)]
    if not all(np.all(np.isfinite(x.point)) for x in lines3):
        raise LocateFailure("degenerate stripe: a stripe's left and right planes coincide (stripe along the "
                            "epipolar lines); turn the laser cross about 45° to the baseline")
    return lines3, face_plane(lines3[0], lines3[1])


def epipolar_angle_deg(rig: StereoRig, stripe: Stripe) -> float:
    """Angle (degrees) between a left-image stripe and the epipolar line through its centre.

    Near 0 the stripe's left and right back-projected planes coincide and their intersection is undefined.
    """
    return _epipolar_angle(rig, stripe.line)


def _epipolar_angle(rig: StereoRig, line: Line2D) -> float:
    centre = rig.camera_centre("right")  # the epipole, homogeneous in left normalised coordinates
    x, y = line.point
    epipolar = np.array([centre[0] - x * centre[2], centre[1] - y * centre[2]])
    cosine = abs(epipolar @ line.direction) / max(float(np.linalg.norm(epipolar)), 1e-15)
    return float(np.degrees(np.arccos(min(cosine, 1.0))))


def _along(rig: StereoRig, side: str, stripe: Stripe, other: Stripe, line: Line3D, u: np.ndarray) -> np.ndarray:
    """Positions along the 3-D stripe line (m) of points ``u`` on a stripe's image line (normalised)."""
    xy = stripe.line.point + np.asarray(u)[:, None] * stripe.line.direction
    origin, rays = rig.rays(side, rig.camera(side).pixels(xy))
    plane = backprojected_plane(rig, "right" if side == "left" else "left", other.line.homogeneous)
    t = -(plane[:3] @ origin + plane[3]) / (rays @ plane[:3])
    return (origin - line.point) @ line.direction + t * (rays @ line.direction)


def _on_image(rig: StereoRig, side: str, stripe: Stripe, line: Line3D, s: np.ndarray) -> np.ndarray:
    """Positions on a stripe's image line (normalised) of points ``s`` along the 3-D stripe line (m)."""
    X = line.point + np.asarray(s)[:, None] * line.direction
    xy = rig.camera(side).normalised(rig.project(side, X))
    return stripe.line.position(xy)


def seen_by_both(rig: StereoRig, stripes: dict[str, list[Stripe]], lines3: list[Line3D],
                 tolerance: float, trim: float) -> dict[str, list[Stripe]]:
    """The stripes' flat runs cut to the stretches of their 3-D line that both cameras see (± ``tolerance`` m).

    A stripe's continuation on the background may run on in one camera's image nearly in line with the
    face's stripe (the camera close to the laser plane sees little parallax); put on the 3-D line, it
    extends the face's run beyond the edge, where the other camera, seeing it elsewhere, has no run.
    A stripe cut so is fitted again to what is left (``trim`` (normalised) off each end).
    """
    out: dict[str, list[Stripe]] = {side: [] for side in SIDES}
    for i, line in enumerate(lines3):
        pair = {"left": stripes["left"][i], "right": stripes["right"][i]}
        spans = {}
        for side in SIDES:
            other = pair["right" if side == "left" else "left"]
            ends = np.array(pair[side].spans).ravel()
            s = _along(rig, side, pair[side], other, line, ends).reshape(-1, 2)
            spans[side] = np.sort(s, axis=1)
        common = [(max(a0, b0), min(a1, b1)) for a0, a1 in spans["left"] for b0, b1 in spans["right"]
                  if min(a1, b1) > max(a0, b0)]
        for side in SIDES:
            stripe = pair[side]
            if not common:
                out[side].append(stripe)
                continue
            cut = []
            for lo, hi in common:
                u = np.sort(_on_image(rig, side, stripe, line, np.array([lo - tolerance, hi + tolerance])))
                for a, b in stripe.spans:
                    if min(b, u[1]) > max(a, u[0]):
                        cut.append((max(a, u[0]), min(b, u[1])))
            cut.sort()
            if not cut:
                out[side].append(stripe)
                continue
            out[side].append(_cut(rig.camera(side), stripe, cut, trim))
    return out


def _cut(cam: CameraModel, stripe: Stripe, spans: list[tuple[float, float]], trim: float) -> Stripe:
    """The stripe with only its samples in ``spans`` (normalised positions along its line).

    Its line is fitted again to them, less ``trim`` at each span end, where the stripe starts to bend.
    """
    xy = cam.normalised(stripe.pixels)
    pos = stripe.line.position(xy)
    keep = np.zeros(len(pos), bool)
    core = np.zeros(len(pos), bool)
    for a, b in spans:
        keep |= (pos >= a) & (pos <= b)
        core |= (pos > a + trim) & (pos < b - trim)
    line = stripe.line
    if keep.sum() < len(pos) and core.sum() >= 10:
        line = fit_tls(xy[core])
    # the spans' ends as points of the old line, placed on the refitted one (another point, maybe sense)
    u = line.position(stripe.line.point + np.ravel(spans)[:, None] * stripe.line.direction).reshape(-1, 2)
    spans = sorted((float(a), float(b)) for a, b in np.sort(u, axis=1))
    ends = cam.pixels(line.point + np.array([spans[0][0], spans[-1][1]])[:, None] * line.direction)
    return replace(stripe, pixels=stripe.pixels[keep], line=line, ends=ends, spans=spans)

"""The face rim in both images: silhouette samples and the rounded-edge contour model.

Once the face plane is known, the outline of the face against the background is searched along radial
profiles in both images. Where the part's side surface faces away from a camera, the outline is the
contour of the rounded edge (a quarter torus of the fillet radius): a viewing ray d grazes the tube at
the angle φ from the face normal n with tan φ = -(d·n)/(d·e_ρ), i.e. at radius R - r_f + r_f sin φ and
height -r_f + r_f cos φ below the face. Each silhouette ray thus gives one point and one radius for a
circle fit of the face centre. Where the side surface is visible its outline is not the face's, and
those azimuths are skipped. Frames: left camera optical frame, metres.
"""

import math
from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.compiled import B1, B11, F8, F81, F82, I8, kernel
from cyl_locator.locate.circle import (
    CircleFit,
    consensus,
    consensus_free_radius,
    geometric_fit,
    sector_covariance,
)
from cyl_locator.locate.spatial import FacePlane
from cyl_locator.locate.stripes import sample_along

_LARGEST = float(np.finfo(np.float64).max)


@dataclass(frozen=True)
class RimModel:
    """Outer radius R and fillet radius r_f (m) of the face edge; r_f = 0 for a sharp edge."""

    radius: float
    fillet: float


@dataclass
class RimSamples:
    """Silhouette samples of one camera: edge pixels (N, 2), their unit rays (N, 3) and edge contrast (DN).

    ``paired`` (N,): whether the other camera's edge at the same azimuth agreed with the sample's.
    """

    side: str
    pixels: np.ndarray
    rays: np.ndarray
    contrast: np.ndarray
    paired: np.ndarray


def contour_points(plane: FacePlane, basis: np.ndarray, centre: np.ndarray, model: RimModel,
                   camera: np.ndarray, azimuths: np.ndarray, radius: np.ndarray | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Predicted 3-D contour points (N, 3) at azimuths and whether each lies on the hidden-side rim.

    ``radius`` (N,) replaces the model's outer radius per azimuth (m).
    """
    radii = np.full(len(azimuths), model.radius) if radius is None else np.asarray(radius, dtype=float)
    return _contour(np.asarray(plane.point, dtype=float), np.asarray(plane.normal, dtype=float),
                    np.asarray(basis, dtype=float), np.asarray(centre, dtype=float), radii, float(model.fillet),
                    np.asarray(camera, dtype=float), np.asarray(azimuths, dtype=float))


@kernel((F81, F81, F82, F81, F81, F8, F81, F81))
def _contour(point: np.ndarray, normal: np.ndarray, basis: np.ndarray, centre: np.ndarray, radii: np.ndarray,
             fillet: float, camera: np.ndarray, azimuths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`contour_points` on arrays: the face plane's point and normal, the tube's tangency by 3 iterations."""
    n = len(azimuths)
    p, usable = np.empty((n, 3)), np.empty(n, dtype=np.bool_)
    origin = point + centre[0] * basis[0] + centre[1] * basis[1]
    e_rho, d = np.empty(3), np.empty(3)
    for i in range(n):
        cos_a, sin_a = math.cos(azimuths[i]), math.sin(azimuths[i])
        for k in range(3):
            e_rho[k] = cos_a * basis[0, k] + sin_a * basis[1, k]
        phi, outward = np.pi / 2, 0.0
        for _ in range(3):
            radial, height = radii[i] - fillet + fillet * math.sin(phi), fillet * (math.cos(phi) - 1)
            for k in range(3):
                p[i, k] = origin[k] + (radial * e_rho[k] + height * normal[k])
                d[k] = p[i, k] - camera[k]
            length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            outward = (d[0] * e_rho[0] + d[1] * e_rho[1] + d[2] * e_rho[2]) / length
            phi = math.atan2(-(d[0] * normal[0] + d[1] * normal[1] + d[2] * normal[2]) / length, max(outward, 1e-9))
        usable[i] = outward > 0.02
    return p, usable


def find_rim(rig: StereoRig, images: dict[str, np.ndarray], plane: FacePlane, basis: np.ndarray,
             centre: np.ndarray, model: RimModel, half_width_px: float, exclude_azimuths: np.ndarray,
             expected_m: float, n_azimuths: int = 240, exclude_halfwidth: float = np.deg2rad(4.0),
             min_contrast: float = 12.0, min_gradient: float = 6.0, match_m: float = 3e-4,
             candidates: int = 4, relative: float = 0.3, unpaired: bool = True) -> list[RimSamples]:
    """Silhouette edge samples in both images around the predicted contour (sub-pixel, either polarity).

    At each azimuth the profile across the predicted contour is searched for up to ``candidates`` edges
    in each image; each edge's offset is turned into the outline radius it means on the face plane. An
    edge of the outline means the same radius in both images, an edge behind the face (the background's
    texture, its shadow) does not: the left and right edges that agree within ``match_m`` are paired,
    and scored by their edges' strength, weighted by how near they are to the prediction (``expected_m``:
    its radial σ); the outermost pair scoring ``relative`` of the best is kept (inside the outline the
    rounded edge's shading makes edges on the face plane too). Where only one camera sees the face's own
    outline (the other sees the side surface there), that camera's edges are chosen alike, unpaired, if
    ``unpaired`` (a search about a fitted outline, in a window too narrow for the background's edges).
    ``images`` should have the laser stripes removed (a grey opening), so they are not taken for edges.
    """
    azimuths = np.linspace(0, 2 * np.pi, n_azimuths, endpoint=False)
    azimuths = azimuths[_away_from(azimuths, np.asarray(exclude_azimuths, dtype=float), exclude_halfwidth)]
    n = len(azimuths)
    # the contour and the contour 1 mm larger, for the image shift per metre of radius
    radius = np.repeat([model.radius, model.radius + 1e-3], n)
    found = {}
    for side in SIDES:
        cam = rig.camera(side)
        pts, usable = contour_points(plane, basis, centre, model, rig.camera_centre(side), np.tile(azimuths, 2),
                                     radius)
        projected = rig.project(side, np.vstack([pts, plane.point + centre @ basis]))
        px, normal, px_per_m, seen = _profile_frame(projected, usable, half_width_px, cam.width, cam.height)
        edge = np.full((n, candidates), np.nan)
        strength, contrast = np.zeros_like(edge), np.zeros_like(edge)
        if np.any(seen):
            profiles, offsets = sample_along(images[side], px[seen], normal[seen], half_width_px, step=0.5)
            edge[seen], strength[seen], contrast[seen] = _edges(profiles, offsets, min_gradient, candidates)
        radial, score = _scores(edge, strength, contrast, px_per_m, min_contrast, max(expected_m, 1e-5))
        found[side] = (px, normal, edge, contrast, radial, score, seen)
    (*_, r_l, s_l, seen_l), (*_, r_r, s_r, seen_r) = found["left"], found["right"]
    chosen = _choose_edges(r_l, s_l, seen_l, r_r, s_r, seen_r, match_m, relative, unpaired)
    out = []
    for side, (rows, j, paired) in zip(SIDES, (chosen[:3], chosen[3:]), strict=True):
        px, normal, edge, contrast, *_ = found[side]
        pixels = px[rows] + edge[rows, j, None] * normal[rows]
        _, rays = rig.rays(side, pixels)
        out.append(RimSamples(side, pixels, rays, contrast[rows, j], paired))
    return out


@kernel((F81, F81, F8))
def _away_from(azimuths: np.ndarray, exclude: np.ndarray, halfwidth: float) -> np.ndarray:
    """Which ``azimuths`` (rad) lie more than ``halfwidth`` from every one of ``exclude``, the long way round too."""
    keep = np.ones(len(azimuths), dtype=np.bool_)
    for i in range(len(azimuths)):
        for e in exclude:
            d = azimuths[i] - e
            if not abs(math.atan2(math.sin(d), math.cos(d))) > halfwidth:
                keep[i] = False
                break
    return keep


@kernel((F82, F82, F82, F81, F8, F8))
def _scores(edge: np.ndarray, strength: np.ndarray, contrast: np.ndarray, px_per_m: np.ndarray, min_contrast: float,
            expected_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Each edge's outline radius (m, from the prediction) and its score (0 where there is no edge).

    The score is the edge's strength where its contrast is over ``min_contrast``, weighted by a Gaussian of σ
    ``expected_m`` in that radius.
    """
    radial, score = np.empty_like(edge), np.empty_like(edge)
    for i in range(edge.shape[0]):
        scale = max(px_per_m[i], 1e-12)
        for j in range(edge.shape[1]):
            radial[i, j] = edge[i, j] / scale
            weighted = (0.0 if contrast[i, j] <= min_contrast else strength[i, j]) * math.exp(
                -0.5 * (radial[i, j] / expected_m) ** 2)
            score[i, j] = 0.0 if math.isnan(weighted) else min(max(weighted, -_LARGEST), _LARGEST)  # np.nan_to_num
    return radial, score


@kernel((F82, B11, F8, I8, I8))
def _profile_frame(projected: np.ndarray, usable: np.ndarray, half_width_px: float, width: int, height: int,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The outline's search profiles from its projection: pixels, outward normals, px per metre, which are seen.

    ``projected`` (2 N + 1, 2) holds the contour's pixels, the 1 mm larger contour's and the face centre's;
    a profile is seen where its contour point is ``usable`` and its whole profile lies inside the image.
    """
    n = (len(projected) - 1) // 2
    cx, cy = projected[2 * n, 0], projected[2 * n, 1]
    px, normal = projected[:n].copy(), np.empty((n, 2))
    px_per_m, seen = np.empty(n), np.empty(n, dtype=np.bool_)
    for i in range(n):
        ox, oy = projected[n + i, 0] - px[i, 0], projected[n + i, 1] - px[i, 1]
        length = math.sqrt(ox * ox + oy * oy)
        px_per_m[i] = length / 1e-3  # the image shift of the contour per metre of radius
        nx, ny = ox / max(length, 1e-12), oy / max(length, 1e-12)
        sign = np.sign(nx * (px[i, 0] - cx) + ny * (px[i, 1] - cy))  # pointing away from the centre
        normal[i, 0], normal[i, 1] = nx * sign, ny * sign
        seen[i] = (usable[i] and px_per_m[i] > 0
                   and half_width_px + 2 < px[i, 0] < width - half_width_px - 3
                   and half_width_px + 2 < px[i, 1] < height - half_width_px - 3)
    return px, normal, px_per_m, seen


@kernel((F82, F82, B11, F82, F82, B11, F8, F8, B1))
def _choose_edges(radial_l: np.ndarray, score_l: np.ndarray, seen_l: np.ndarray, radial_r: np.ndarray,
                  score_r: np.ndarray, seen_r: np.ndarray, match_m: float, relative: float, unpaired: bool,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`find_rim`'s choice of edges: per camera the azimuths kept, the edge chosen at each, whether paired.

    ``radial`` (N, C) are the edges' outline radii and ``score`` their scores (0: none) per azimuth.
    """
    n, c = radial_l.shape
    pair_score, pair_r = np.empty(c * c), np.empty(c * c)
    rows_l, j_l, paired_l = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.bool_)
    rows_r, j_r, paired_r = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.bool_)
    count_l = count_r = 0
    for i in range(n):
        both = seen_l[i] and seen_r[i]
        for a in range(c):
            for b in range(c):
                close = abs(radial_l[i, a] - radial_r[i, b]) <= match_m
                pair_score[a * c + b] = score_l[i, a] + score_r[i, b] if close else 0.0
                pair_r[a * c + b] = 0.5 * (radial_l[i, a] + radial_r[i, b])
        if both:
            pair = _outermost_strong(pair_score, pair_r, relative)
            if pair_score[pair] > 0:
                rows_l[count_l], j_l[count_l], paired_l[count_l] = i, pair // c, True
                rows_r[count_r], j_r[count_r], paired_r[count_r] = i, pair % c, True
                count_l, count_r = count_l + 1, count_r + 1
        elif unpaired:  # where only one camera sees the face's outline, that camera's edges alone
            if seen_l[i]:
                count_l = _alone(score_l[i], radial_l[i], relative, i, rows_l, j_l, paired_l, count_l)
            if seen_r[i]:
                count_r = _alone(score_r[i], radial_r[i], relative, i, rows_r, j_r, paired_r, count_r)
    return (rows_l[:count_l], j_l[:count_l], paired_l[:count_l], rows_r[:count_r], j_r[:count_r],
            paired_r[:count_r])


@kernel()
def _alone(score: np.ndarray, radial: np.ndarray, relative: float, i: int, rows: np.ndarray, j: np.ndarray,
           paired: np.ndarray, count: int) -> int:
    """One camera's edge at azimuth ``i`` on its own, appended at ``count`` if it has one; the new count."""
    alone = _outermost_strong(score, radial, relative)
    if not score[alone] > 0:
        return count
    rows[count], j[count], paired[count] = i, alone, False
    return count + 1


@kernel()
def _outermost_strong(score: np.ndarray, radial: np.ndarray, relative: float) -> int:
    """The index of the largest ``radial`` among the scores of at least ``relative`` of the best (0 if none)."""
    top = -np.inf
    for k in range(len(score)):
        top = max(top, score[k])
    best, best_r = 0, -np.inf
    for k in range(len(score)):
        if score[k] >= relative * top and score[k] > 0:
            r = -np.inf if np.isnan(radial[k]) else min(max(radial[k], -_LARGEST), _LARGEST)  # as np.nan_to_num
            if r > best_r:
                best, best_r = k, r
    return best


def _edges(profiles: np.ndarray, offsets: np.ndarray, min_gradient: float,
           count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``count`` strongest intensity steps of each profile: sub-pixel offsets, gradients, contrasts.

    Either polarity: the face may be brighter or darker than what lies behind it, and the grazing rounded
    edge either. A step is a local maximum of the smoothed gradient magnitude of at least ``min_gradient``
    DN/px (of equal ones, the first along the profile ranks first); its contrast is the step in level
    across ±3 px. Missing steps have offset NaN and gradient 0.
    """
    step = float(offsets[1] - offsets[0])
    return _steps(np.asarray(profiles, dtype=float), np.asarray(offsets, dtype=float), min_gradient, count,
                  max(1, round(3.0 / step)))


@kernel((F82, F81, F8, I8, I8))
def _steps(profiles: np.ndarray, offsets: np.ndarray, min_gradient: float, count: int,
           span: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_edges`, the contrast taken ``span`` samples either side."""
    n, k = profiles.shape
    step = offsets[1] - offsets[0]
    edge, gradient, contrast = np.full((n, count), np.nan), np.zeros((n, count)), np.zeros((n, count))
    smooth, g = np.empty(k), np.zeros(k)
    peaks = np.empty(k, dtype=np.int64)
    for r in range(n):
        row = profiles[r]
        smooth[0], smooth[k - 1] = row[0], row[k - 1]
        for i in range(1, k - 1):
            smooth[i] = 0.25 * row[i - 1] + 0.5 * row[i] + 0.25 * row[i + 1]
        for i in range(1, k - 1):
            g[i] = abs(smooth[i + 1] - smooth[i - 1]) / (2 * step)
        n_peaks = 0
        for i in range(3, k - 3):
            if g[i] >= g[i - 1] and g[i] > g[i + 1] and g[i] >= min_gradient:
                peaks[n_peaks] = i
                n_peaks += 1
        for c in range(min(count, n_peaks)):  # the strongest remaining peak, the first of equal ones
            best = c
            for q in range(c + 1, n_peaks):
                if g[peaks[q]] > g[peaks[best]]:
                    best = q
            j = peaks[best]
            peaks[c + 1:best + 1] = peaks[c:best].copy()  # the rest keep their order along the profile
            peaks[c] = j
            a, b, d = g[j - 1], g[j], g[j + 1]
            denom = a - 2 * b + d
            frac = 0.5 * (a - d) / denom if abs(denom) > 1e-12 else 0.0
            edge[r, c] = offsets[j] + min(max(frac, -0.5), 0.5) * step
            gradient[r, c] = b
            contrast[r, c] = abs(smooth[min(j + span, k - 1)] - smooth[max(j - span, 0)])
    return edge, gradient, contrast


def fit_rim(rig: StereoRig, samples: list[RimSamples], plane: FacePlane, basis: np.ndarray, centre: np.ndarray,
            model: RimModel, fit_radius: bool, outer_iterations: int = 2, consensus_threshold: float = 1e-4,
            outside_weight: float = 2.0, max_offset: float = np.inf,
            arc_floor: float = 3e-5, inliers: np.ndarray | None = None) -> tuple[CircleFit, np.ndarray, np.ndarray]:
    """Face centre (plane frame) from silhouette rays of both cameras under the rounded-edge contour model.

    The samples that agree on one circle (within ``consensus_threshold`` m, samples outside it counting
    ``outside_weight`` against it: a silhouette never lies outside the outline) are found first; then the
    model is iterated on them; with ``fit_radius`` the radius is fitted too, at most ``max_offset`` from the
    model's (the consensus would otherwise prefer background texture outside the part). Returns the fit
    (``radius`` = fitted radius offset when ``fit_radius``), the 3-D contour points and the inlier mask.
    The fit's covariance is the larger of the samples' and the arcs' (:func:`sector_covariance`, each arc's
    scatter at least ``arc_floor``); infinite when the samples hold too few arcs. Given ``inliers``, the
    consensus is not searched again.
    """
    origins = np.repeat([rig.camera_centre(s.side) for s in samples], [len(s.rays) for s in samples], axis=0)
    rays = np.concatenate([s.rays for s in samples])
    c = np.asarray(centre, dtype=float)
    offset = 0.0
    fit = None
    for _ in range(outer_iterations):
        pts3, pts2, radii = _tangent_points(origins, rays, np.asarray(plane.point, dtype=float),
                                            np.asarray(plane.normal, dtype=float), np.asarray(basis, dtype=float), c,
                                            model.radius + offset, model.fillet)
        if inliers is None:  # the model's radius may be off by more than the threshold: fit it in the consensus
            if fit_radius:
                inliers = consensus_free_radius(pts2, radii, c, consensus_threshold, outside_weight=outside_weight,
                                                max_offset=max_offset)
            else:
                inliers = consensus(pts2, radii, c, consensus_threshold, outside_weight=outside_weight)
        fit = geometric_fit(pts2[inliers], c, radii[inliers], fit_radius=fit_radius, reject=3.0, min_scale=2e-5)
        c = fit.centre
        offset += fit.radius if fit_radius else 0.0
    assert fit is not None
    arcs = sector_covariance(pts2[inliers], fit.centre, fit.residuals, fit.weights, fit_radius, floor=arc_floor)
    if arcs is None:  # the outline's samples lie on too short an arc to tell their scatter
        covariance = np.full_like(fit.covariance, np.inf)
    else:
        covariance = fit.covariance if np.trace(arcs) < np.trace(fit.covariance) else arcs
    result = CircleFit(centre=fit.centre, radius=offset, residuals=fit.residuals, weights=fit.weights,
                       covariance=covariance)
    return result, pts3, inliers


@kernel((F82, F82, F81, F81, F82, F81, F8, F8))
def _tangent_points(origins: np.ndarray, rays: np.ndarray, point: np.ndarray, normal: np.ndarray,
                    basis: np.ndarray, centre: np.ndarray, radius: float, fillet: float,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where silhouette rays graze the rounded edge: 3-D points (N, 3), in the plane frame (N, 2), their radii.

    Each ray's radial direction is taken where it meets the face plane (about ``centre``, plane frame), its
    tangency angle φ on the tube then gives the point's height r_f (cos φ - 1) and radius R - r_f + r_f sin φ.
    """
    n = len(rays)
    pts3, pts2, radii = np.empty((n, 3)), np.empty((n, 2)), np.empty(n)
    q = np.empty(3)
    for i in range(n):
        along = depth = 0.0
        for k in range(3):
            along += rays[i, k] * normal[k]
            depth += (point[k] - origins[i, k]) * normal[k]
        for k in range(3):
            q[k] = origins[i, k] + depth / along * rays[i, k] - point[k]
        u = q[0] * basis[0, 0] + q[1] * basis[0, 1] + q[2] * basis[0, 2] - centre[0]
        v = q[0] * basis[1, 0] + q[1] * basis[1, 1] + q[2] * basis[1, 2] - centre[1]
        length = math.sqrt(u * u + v * v)
        outward = t = 0.0
        for k in range(3):
            outward += rays[i, k] * ((u / length) * basis[0, k] + (v / length) * basis[1, k])
        phi = math.atan2(-along, max(outward, 1e-9))
        height = fillet * (math.cos(phi) - 1)
        radii[i] = radius - fillet + fillet * math.sin(phi)
        for k in range(3):
            t += (point[k] + height * normal[k] - origins[i, k]) * normal[k]
        for k in range(3):
            pts3[i, k] = origins[i, k] + t / along * rays[i, k]
        for j in range(2):
            pts2[i, j] = 0.0
            for k in range(3):
                pts2[i, j] += (pts3[i, k] - point[k]) * basis[j, k]
    return pts3, pts2, radii

"""Circle fits in the face plane's 2-D frame (metres): algebraic (Hyper), then geometric refinement.

Geometric fits minimise Σ w (|p_i - c| - r_i)² by Gauss-Newton with Huber re-weighting; ``r_i`` is one
radius for all points, or per point (the rim model gives each silhouette sample its own radius).
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from cyl_locator.compiled import B1, B11, F8, F81, F82, I8, RO_I81, kernel
from cyl_locator.locate.spatial import cross3

SINGULAR = 1e-12  # relative determinant of a circle fit's normal equations: its points do not determine it


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Rows e1, e2 spanning the plane normal to ``normal`` (e1 as close to the camera x axis as possible)."""
    e1 = np.array([1.0, 0.0, 0.0]) - normal * normal[0]
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, cross3(normal, e1)])


def hyper_fit(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Al-Sharadqah & Chernov's Hyper fit: unbiased algebraic circle (centre (2,), radius)."""
    mean = points.mean(axis=0)
    x, y = (points - mean).T
    z = x * x + y * y
    m = np.stack([z, x, y, np.ones_like(x)], axis=1)
    _, s, vt = np.linalg.svd(m, full_matrices=False)
    if s[3] / s[0] < 1e-12:
        a = vt[3]
    else:
        r = m.mean(axis=0)
        n = np.array([[8 * r[0], 4 * r[1], 4 * r[2], 2], [4 * r[1], 1, 0, 0], [4 * r[2], 0, 1, 0], [2, 0, 0, 0]])
        w = vt.T @ np.diag(s) @ vt
        vals, vecs = np.linalg.eig(w @ np.linalg.inv(n) @ w)
        vals, vecs = vals.real, vecs.real
        positive = np.flatnonzero(vals > 0)
        k = positive[np.argmin(vals[positive])]
        a = np.linalg.solve(w, vecs[:, k])
    centre = -a[1:3] / (2 * a[0]) + mean
    radius = np.sqrt(a[1] ** 2 + a[2] ** 2 - 4 * a[0] * a[3]) / (2 * abs(a[0]))
    return centre, float(radius)


@kernel()
def _median(values: np.ndarray) -> float:
    """Median of a 1-D array (by sorting: np.median's overhead dominates on a few hundred values)."""
    if len(values) == 0:  # compiled code does not check bounds
        return np.nan
    v = np.sort(values)
    m = len(v) // 2
    return float(v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m]))


@kernel((F81,))
def robust_scale(values: np.ndarray) -> float:
    """Normal-consistent median absolute deviation of 1-D ``values``."""
    return 1.4826 * _median(np.abs(values - _median(values)))


@dataclass(frozen=True)
class CircleFit:
    """Fitted centre (2,), radius offset or radius, residuals (m) and the final robust weights."""

    centre: np.ndarray
    radius: float
    residuals: np.ndarray
    weights: np.ndarray
    covariance: np.ndarray

    @property
    def rms(self) -> float:
        """Weighted RMS residual (m)."""
        return float(np.sqrt((self.weights * self.residuals**2).sum() / max(self.weights.sum(), 1e-12)))


def geometric_fit(points: np.ndarray, centre: np.ndarray, radius: float | np.ndarray, fit_radius: bool,
                  huber: float = 2.5, iterations: int = 12, reject: float | None = None,
                  min_scale: float = 0.0) -> CircleFit:
    """Refine a circle on points (N, 2): centre, and a common radius (offset, for per-point radii).

    With ``fit_radius`` the returned radius is the fitted common radius, or with per-point radii the
    fitted offset added to all of them; otherwise the radius is fixed. Huber weights beyond ``huber``
    times the robust residual scale; with ``reject``, points beyond ``reject`` times that scale (at least
    ``min_scale``) get weight 0 in a final re-fit. Points that do not determine the circle (all at one place,
    or all weights 0: the normal equations' determinant below ``SINGULAR`` of their diagonal's product) stop
    the fit where it is, with an infinite covariance.
    """
    per_point = np.ndim(radius) > 0
    base = np.asarray(radius, dtype=float) if per_point else np.zeros(len(points))
    c, offset, res, w, H, determined, kept = _robust_fit(
        np.asarray(points, dtype=float), np.asarray(centre, dtype=float), base, 0.0 if per_point else float(radius),
        fit_radius, huber, iterations, reject is not None, 0.0 if reject is None else reject, min_scale)
    n = len(H)
    if not determined:
        return _undetermined(c, offset, res, w, n)
    cov = np.linalg.inv(H) * (w * res**2).sum() / max(kept - n, 1)
    return CircleFit(centre=c, radius=offset, residuals=res, weights=w, covariance=cov)


@kernel((F82, F81, F81, F8, B1, F8, I8, B1, F8, F8))
def _robust_fit(points: np.ndarray, centre: np.ndarray, base: np.ndarray, offset: float, fit_radius: bool,
                huber: float, iterations: int, refit: bool, reject: float, min_scale: float,
                ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, bool, int]:
    """:func:`geometric_fit`'s Gauss-Newton fits, the points beyond ``reject`` scales dropped if ``refit``.

    Returns :func:`_circle_steps`' results of the last fit and how many points it kept.
    """
    keep = np.ones(len(points), dtype=np.bool_)
    c, offset, res, w, H, determined = _circle_steps(points, centre, base, offset, fit_radius, huber, iterations,
                                                     keep)
    if not refit:
        return c, offset, res, w, H, determined, len(points)
    scale = max(robust_scale(res), min_scale)
    for i in range(len(points)):
        keep[i] = abs(res[i]) <= reject * scale
    kept = int(keep.sum())
    if kept < 3 + fit_radius or kept == len(points):
        return c, offset, res, w, H, determined, len(points)
    c, offset, res, w, H, determined = _circle_steps(points, c, base, offset, fit_radius, huber, iterations, keep)
    return c, offset, res, w, H, determined, kept


@kernel((F82, F81, F81, F8, B1, F8, I8, B11))
def _circle_steps(points: np.ndarray, centre: np.ndarray, base: np.ndarray, offset: float, fit_radius: bool,
                  huber: float, iterations: int, keep: np.ndarray,
                  ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, bool]:
    """:func:`_gauss_newton`'s iterations: centre, offset, residuals, weights, normal matrix, determined.

    Each point's radius is ``base`` plus the common ``offset``.
    """
    c = centre.copy()
    n_pts, n = len(points), 3 if fit_radius else 2
    res, w, ux, uy = np.empty(n_pts), np.empty(n_pts), np.empty(n_pts), np.empty(n_pts)
    H, step = np.zeros((n, n)), np.zeros(n)
    scale = 0.0
    for k in range(iterations):
        for i in range(n_pts):
            dx, dy = points[i, 0] - c[0], points[i, 1] - c[1]
            dist = max(math.sqrt(dx * dx + dy * dy), 1e-15)
            res[i], ux[i], uy[i] = dist - (base[i] + offset), dx / dist, dy / dist
        if k < 2:  # the robust scale settles after the first step
            scale = robust_scale(res[keep]) + 1e-9
        sxx = sxy = syy = gx = gy = sx = sy = sw = gr = 0.0
        for i in range(n_pts):
            w[i] = min(1.0, huber * scale / max(abs(res[i]), 1e-15)) * keep[i]
            wx, wy = w[i] * ux[i], w[i] * uy[i]
            sxx, sxy, syy = sxx + wx * ux[i], sxy + wx * uy[i], syy + wy * uy[i]
            gx, gy, gr = gx + wx * res[i], gy + wy * res[i], gr + w[i] * res[i]
            sx, sy, sw = sx + wx, sy + wy, sw + w[i]
        # normal equations of J = [-ux, -uy(, -1)]
        H[0, 0], H[0, 1], H[1, 0], H[1, 1] = sxx, sxy, sxy, syy
        if fit_radius:
            H[0, 2], H[1, 2], H[2, 0], H[2, 1], H[2, 2] = sx, sy, sx, sy, sw
            if not np.linalg.det(H) > SINGULAR * sxx * syy * sw:
                return c, offset, res, w, H, False
            step = np.linalg.solve(H, np.array([gx, gy, gr]))
            offset += step[2]
        else:  # 2x2 in closed form
            det = sxx * syy - sxy * sxy
            if not det > SINGULAR * sxx * syy:
                return c, offset, res, w, H, False
            step[0], step[1] = (syy * gx - sxy * gy) / det, (sxx * gy - sxy * gx) / det
        c[0] += step[0]
        c[1] += step[1]
        if np.abs(step).max() < 1e-8:
            break
    return c, offset, res, w, H, True


def _undetermined(centre: np.ndarray, radius: float, residuals: np.ndarray, weights: np.ndarray,
                  n: int) -> CircleFit:
    """A fit its points do not determine: where it stands, with an infinite (n, n) covariance."""
    return CircleFit(centre=centre, radius=radius, residuals=residuals, weights=weights,
                     covariance=np.full((n, n), np.inf))


def consensus(points: np.ndarray, radii: np.ndarray, guess: np.ndarray, threshold: float,
              hypotheses: int = 128, seed: int = 0, outside_weight: float = 1.0) -> np.ndarray:
    """Inlier mask of the known-radius circle that most points agree with (RANSAC over point pairs).

    Each pair (p_i, p_j) with radii (r_i, r_j) fixes two centres; the one nearer ``guess`` is scored by
    the number of points within ``threshold`` of their radius, minus ``outside_weight`` times the number
    beyond it. Finds the consistent part of the rim when a whole arc is biased inward (a shading edge
    taken for the outline).
    """
    n = len(points)
    if n < 3:
        return np.ones(n, dtype=bool)
    i, j = _random_indices(n, hypotheses, seed, 2)
    centres = _pair_centres(np.asarray(points, dtype=float), np.asarray(radii, dtype=float),
                            np.asarray(guess, dtype=float), i, j)
    if not len(centres):
        return np.ones(n, dtype=bool)
    return _best_supported(points, radii, centres, np.zeros(len(centres)), threshold, outside_weight, 0.0)


@functools.lru_cache(maxsize=256)
def _random_indices(n: int, hypotheses: int, seed: int, count: int) -> tuple[np.ndarray, ...]:
    """``count`` arrays of ``hypotheses`` indices below ``n``, drawn in turn by a generator seeded ``seed``.

    Kept, read-only: the consensus searches of one measurement draw for the same sample counts again.
    """
    rng = np.random.default_rng(seed)
    draws = tuple(rng.integers(0, n, hypotheses) for _ in range(count))
    for d in draws:
        d.flags.writeable = False
    return draws


@kernel((F82, F81, F81, RO_I81, RO_I81))
def _pair_centres(points: np.ndarray, radii: np.ndarray, guess: np.ndarray, first: np.ndarray,
                  second: np.ndarray) -> np.ndarray:
    """Centres (H, 2) of the circles through point pairs with their radii: of the two, the nearer ``guess``.

    Pairs that fix no centre (coincident, too far apart or too near for their radii) give none.
    """
    centres = np.empty((len(first), 2))
    count = 0
    for q in range(len(first)):
        i, j = first[q], second[q]
        dx, dy = points[j, 0] - points[i, 0], points[j, 1] - points[i, 1]
        ri, rj = radii[i], radii[j]
        dist = math.sqrt(dx * dx + dy * dy)
        if not (dist > 1e-6 and dist < ri + rj and dist > abs(ri - rj)):
            continue
        a = (ri * ri - rj * rj + dist * dist) / (2 * dist)
        h = math.sqrt(max(ri * ri - a * a, 0.0))
        ux, uy = dx / dist, dy / dist
        bx, by = points[i, 0] + a * ux, points[i, 1] + a * uy
        c1x, c1y, c2x, c2y = bx + h * -uy, by + h * ux, bx - h * -uy, by - h * ux
        near_first = (math.sqrt((c1x - guess[0]) ** 2 + (c1y - guess[1]) ** 2)
                      < math.sqrt((c2x - guess[0]) ** 2 + (c2y - guess[1]) ** 2))
        centres[count, 0], centres[count, 1] = (c1x, c1y) if near_first else (c2x, c2y)
        count += 1
    return centres[:count]


@kernel((F82, F81, F82, F81, F8, F8, F8))
def _best_supported(points: np.ndarray, radii: np.ndarray, centres: np.ndarray, offsets: np.ndarray,
                    threshold: float, outside_weight: float, inside_weight: float) -> np.ndarray:
    """Inlier mask of the best-supported circle hypothesis (centre, radius offset added to ``radii``).

    A point within ``threshold`` of its radius counts for it, one beyond it ``outside_weight`` against
    it, one inside it ``inside_weight`` against it; the first of equal scores wins.
    """
    best, best_support = 0, -np.inf
    for q in range(len(centres)):
        inside = outside = within = 0
        for i in range(len(points)):
            dx, dy = points[i, 0] - centres[q, 0], points[i, 1] - centres[q, 1]
            res = math.sqrt(dx * dx + dy * dy) - radii[i] - offsets[q]
            within += abs(res) < threshold
            outside += res > threshold
            inside += res < -threshold
        support = within - outside_weight * outside - inside_weight * inside
        if support > best_support:
            best, best_support = q, support
    mask = np.empty(len(points), dtype=np.bool_)
    for i in range(len(points)):
        dx, dy = points[i, 0] - centres[best, 0], points[i, 1] - centres[best, 1]
        mask[i] = abs(math.sqrt(dx * dx + dy * dy) - radii[i] - offsets[best]) < threshold
    return mask


def consensus_free_radius(points: np.ndarray, radii: np.ndarray, guess: np.ndarray, threshold: float,
                          hypotheses: int = 192, seed: int = 0, outside_weight: float = 1.0,
                          inside_weight: float = 0.25, max_offset: float = np.inf) -> np.ndarray:
    """Like :func:`consensus`, with a radius offset common to all points free (three-point hypotheses).

    Each point is first moved radially (about ``guess``) by its radius' difference from the mean, so the
    circle through three moved points fixes a centre and the common offset. Scored as :func:`consensus`:
    a silhouette outside the outline costs ``outside_weight``, one inside it (a shading edge) only
    ``inside_weight``, so the outermost consistent circle wins but a larger one through background texture,
    with the whole true outline inside it, does not; offsets beyond ``max_offset`` do not count.
    """
    n = len(points)
    if n < 4:
        return np.ones(n, dtype=bool)
    i, j, k = _random_indices(n, hypotheses, seed, 3)
    points, radii = np.asarray(points, dtype=float), np.asarray(radii, dtype=float)
    return _free_radius_consensus(points, radii, np.asarray(guess, dtype=float), float(radii.mean()), i, j, k,
                                  threshold, outside_weight, inside_weight, max_offset)


@kernel((F82, F81, F81, F8, RO_I81, RO_I81, RO_I81, F8, F8, F8, F8))
def _free_radius_consensus(points: np.ndarray, radii: np.ndarray, guess: np.ndarray, mean_r: float,
                           first: np.ndarray, second: np.ndarray, third: np.ndarray, threshold: float,
                           outside_weight: float, inside_weight: float, max_offset: float) -> np.ndarray:
    """:func:`consensus_free_radius` with its draws of three points and the radii's mean ``mean_r``."""
    n = len(points)
    moved = np.empty((n, 2))
    for q in range(n):
        rx, ry = points[q, 0] - guess[0], points[q, 1] - guess[1]
        shift = (radii[q] - mean_r) / max(math.sqrt(rx * rx + ry * ry), 1e-12)
        moved[q, 0], moved[q, 1] = points[q, 0] - shift * rx, points[q, 1] - shift * ry
    centres, offsets = np.empty((len(first), 2)), np.empty(len(first))
    count = 0
    for q in range(len(first)):
        ax, ay = moved[first[q], 0], moved[first[q], 1]
        bx, by = moved[second[q], 0], moved[second[q], 1]
        cx, cy = moved[third[q], 0], moved[third[q], 1]
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        if not abs(d) > 1e-12:
            continue
        a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
        offset = math.sqrt((ax - ux) * (ax - ux) + (ay - uy) * (ay - uy)) - mean_r
        if abs(offset) <= max_offset:
            centres[count, 0], centres[count, 1], offsets[count] = ux, uy, offset
            count += 1
    if count == 0:
        return np.ones(n, dtype=np.bool_)
    return _best_supported(points, radii, centres[:count], offsets[:count], threshold, outside_weight, inside_weight)


def sector_covariance(points: np.ndarray, centre: np.ndarray, residuals: np.ndarray, weights: np.ndarray,
                      fit_radius: bool, sectors: int = 12, floor: float = 0.0) -> np.ndarray | None:
    """Centre (and radius) covariance of a circle fit from the scatter of its arcs, not of its points.

    Neighbouring samples of an outline share their errors (blur, shading, the edge model): each of
    ``sectors`` equal arcs holding points counts as one observation, its weighted mean residual along its
    mean direction; their scatter about the circle that fits them (at least ``floor``, m) is each arc's
    uncertainty. None when too few arcs hold points for a residual.
    """
    covariance = _sector_covariance(np.asarray(points, dtype=float), np.asarray(centre, dtype=float),
                                    np.asarray(residuals, dtype=float), np.asarray(weights, dtype=float),
                                    3 if fit_radius else 2, sectors, floor)
    return None if covariance.shape[0] == 0 else covariance


@kernel((F82, F81, F81, F81, I8, I8, F8))
def _sector_covariance(points: np.ndarray, centre: np.ndarray, residuals: np.ndarray, weights: np.ndarray,
                       n_par: int, sectors: int, floor: float) -> np.ndarray:
    """:func:`sector_covariance` with ``n_par`` parameters; a (0, 0) array for None."""
    total, mean, direction = np.zeros(sectors), np.zeros(sectors), np.zeros((sectors, 2))
    for i in range(len(points)):
        rx, ry = points[i, 0] - centre[0], points[i, 1] - centre[1]
        arc = min(int((math.atan2(ry, rx) + np.pi) / (2 * np.pi) * sectors), sectors - 1)
        length = max(math.sqrt(rx * rx + ry * ry), 1e-15)
        total[arc] += weights[i]
        mean[arc] += weights[i] * residuals[i]
        direction[arc, 0] += weights[i] * (rx / length)
        direction[arc, 1] += weights[i] * (ry / length)
    held = np.flatnonzero(total > 0)
    if len(held) <= n_par:
        return np.zeros((0, 0))
    J = np.zeros((len(held), n_par))
    y = np.empty(len(held))
    for row in range(len(held)):
        k = held[row]
        length = max(math.sqrt(direction[k, 0] ** 2 + direction[k, 1] ** 2), 1e-15)
        J[row, 0], J[row, 1] = -direction[k, 0] / length, -direction[k, 1] / length
        if n_par == 3:
            J[row, 2] = -1.0
        y[row] = mean[k] / total[k]
    solution = np.linalg.lstsq(J, y)[0]
    res = y - J @ solution
    s2 = max(float(res @ res) / (len(y) - n_par), floor**2)
    return np.linalg.inv(J.T @ J) * s2

"""Where the stripes leave the flat face: ends traced over the rounded edge and fitted together.

Over a fillet of radius ρ the stripe's 3-D path leaves the face plane by ρ(1 − cos θ), so its image bends
away from the fitted line. Each end is traced outward from inside its flat run (the stripe centre
followed column by column, wherever it bends), the left and right traces are matched along epipolar
lines and triangulated, and in the face frame (radius r from the centre, height h above the face) every
point should lie on the profile of a rounded cylinder: flat out to the flat radius a, a quarter circle of
radius ρ, then the side wall at R = a + ρ (the bore's edge the same way, mirrored). The centre, a, ρ (and
the bore's b, ρ_b) are fitted to the points of all ends together by robust Gauss-Newton, so the ends
share one centre and one edge shape; a uniform offset of the ends moves a, not the centre. Where an edge
is sharp (ρ → 0) the stripe simply stops; the last sample of each trace then bounds a from above.

Pixels are distorted image pixels; 3-D points are in the left camera optical frame (metres).
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.laser_planes import LaserPlane
from cyl_locator.calibration.rig import SIDES
from cyl_locator.compiled import B1, B11, F8, F81, F82, F83, I8, I81, kernel
from cyl_locator.locate.circle import robust_scale
from cyl_locator.locate.lines import Line2D, pairwise_sum
from cyl_locator.locate.quantiles import median
from cyl_locator.locate.spatial import FacePlane
from cyl_locator.locate.stripes import path_normals, sample_along


@dataclass(frozen=True)
class EndSpec:
    """One end of a flat run of a stripe in one image.

    ``u``: position along the image line (normalised coordinates); ``outward`` (+1 / -1): the direction
    along the line away from the run; ``outer``: the face's outer edge (False: the bore's).
    """

    u: float
    outward: int
    outer: bool


@dataclass
class Trace:
    """The stripe centre followed across one end: pixels (N, 2) from inside the run outward, peak heights.

    ``track``/``track_height``: every column along the track (continued past where the trace stopped) and
    the peak height there, from which the stripe's fade is found.
    """

    side: str
    stripe: int
    spec: EndSpec
    pixels: np.ndarray
    strength: np.ndarray
    track: np.ndarray
    track_height: np.ndarray


@dataclass(frozen=True)
class EdgeFit:
    """The rounded-edge fit of all stripe ends (metres, plane frame).

    Centre (2,), flat radius a, fillet ρ (σ ``fillet_sigma``), bore b and its fillet (None without a bore),
    the 2x2 centre covariance, RMS residual, point count and the flat-end points (3-D, left optical frame).
    """

    centre: np.ndarray
    flat_radius: float
    fillet: float
    bore_radius: float | None
    bore_fillet: float | None
    covariance: np.ndarray
    rms: float
    points: int
    end_points: np.ndarray
    sharp: bool = False
    cameras: dict = field(default_factory=dict)  # camera (0 left, 1 right) -> (its own centre (2,), σ (m))
    offsets: list = field(default_factory=list)  # EndOffset of every end
    fillet_sigma: float = 0.0  # σ of the fitted fillet (m); 0 when it is held (a sharp edge)

    @property
    def left_right(self) -> tuple[float, float] | None:
        """Distance between the left-only and right-only centres (m) and its σ, or None without both."""
        if len(self.cameras) < 2:
            return None
        (c0, s0), (c1, s1) = self.cameras[0], self.cameras[1]
        return float(np.linalg.norm(c0 - c1)), float(np.hypot(s0, s1))

    @property
    def radius(self) -> float:
        """Outer radius of the face R = a + ρ (m)."""
        return self.flat_radius + self.fillet

    @property
    def sigma(self) -> float:
        """Standard uncertainty of the centre in the face plane (m): sqrt(trace of its covariance)."""
        return float(np.sqrt(max(np.trace(self.covariance), 0.0)))


def trace_ends(image: np.ndarray, rig: StereoRig, side: str, ends: list[tuple[Line2D, EndSpec]], reach_px: float,
               inside_px: float = 20.0, half_window_px: float = 16.0, track_px: float = 2.5, max_misses: int = 4,
               min_height_dn: float = 9.0, min_fraction: float = 0.1, step_px: float = 1.0,
               ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Follow the stripe from ``inside_px`` inside each end to ``reach_px`` beyond it.

    Per end: the traced pixels and their peak heights, and for every column along the track (its
    prediction continued past where the trace stopped) the pixel and the peak height there, for the
    stripe's fade. ``ends`` pairs each end with its stripe's image line. Profiles across the line
    (±``half_window_px``) are sampled at every ``step_px`` along it; from the run's inside the centre is
    followed outward within ±``track_px`` of its linear prediction. A column counts when its peak is at
    least ``min_height_dn`` and ``min_fraction`` of the run's median peak above the profile's floor; the
    trace stops after ``max_misses`` columns in a row that do not. All ends of one image are traced together.
    """
    cam = rig.camera(side)
    f = float(cam.K[0, 0])
    steps = np.arange(-inside_px, reach_px + 1e-9, step_px)
    n_col = len(steps)
    specs = [spec for _, spec in ends]
    pts_all = cam.pixels(np.concatenate([line.point + (spec.u + spec.outward * steps / f)[:, None] * line.direction
                                         for line, spec in ends]))
    start = np.arange(len(ends) + 1) * n_col
    nrm_all, _ = path_normals(pts_all, start, 0.0, cam.width, cam.height)
    pts, nrm = np.split(pts_all, start[1:-1]), np.split(nrm_all, start[1:-1])
    profiles, offsets = sample_along(image, pts_all, nrm_all, half_window_px)
    profiles = profiles.reshape(len(specs), n_col, -1)
    profiles -= profiles.min(axis=2, keepdims=True)  # height above the profile's floor
    n_in = max(1, round(inside_px / step_px))
    run_level = np.median(profiles[:, :n_in].max(axis=2), axis=1)
    threshold = np.maximum(min_height_dn, min_fraction * run_level)
    found, height, track, tops = _follow(profiles, threshold, track_px, max_misses)
    out = []
    step = offsets[1] - offsets[0]
    for e in range(len(specs)):
        cols = np.flatnonzero(np.isfinite(found[e]))
        if len(cols):  # the trace ends at the last column before the misses stopped it
            gaps = np.flatnonzero(np.diff(cols) > max_misses)  # columns, not pixels
            cols = cols[: gaps[0] + 1] if len(gaps) else cols
        off = offsets[0] + found[e, cols] * step
        along = offsets[0] + track[e] * step
        out.append((pts[e][cols] + off[:, None] * nrm[e][cols], height[e, cols], pts[e] + along[:, None] * nrm[e],
                    tops[e]))
    return out


CENTROID_WEIGHTS = ((-3, 0.5), (-2, 1.0), (-1, 1.0), (0, 1.0), (1, 1.0), (2, 1.0), (3, 0.5))  # ±3.5 px, soft edges


@kernel((F83, F81, F8, I8))
def _follow(profiles: np.ndarray, threshold: np.ndarray, track_px: float, max_misses: int,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Follow each trace's peak column by column: (found, height, track, tops), each (traces, columns).

    ``profiles`` (traces, columns, K) are heights above the floor; from the middle index, each column's
    peak is sought within ±``track_px`` of the linear prediction, its centre is the centroid over ±3.5
    samples; a column counts when its peak reaches ``threshold`` (per trace) away from the profile ends,
    and a trace stops after ``max_misses`` misses in a row. ``found``: the centre (NaN where missed);
    ``track``: the centre, or the prediction where missed; ``tops``: each column's peak height. The loop
    is sequential (each column's prediction follows the last): compiled.
    """
    n_trace, n_col, k = profiles.shape
    found = np.full((n_trace, n_col), np.nan)
    height = np.zeros((n_trace, n_col))
    track = np.zeros((n_trace, n_col))
    tops = np.zeros((n_trace, n_col))
    for e in range(n_trace):
        position, slope, misses, level = (k - 1) / 2.0, 0.0, 0, threshold[e]
        for j in range(n_col):
            prof = profiles[e, j]
            predicted = position + slope
            lo, hi = max(math.ceil(predicted - track_px), 0), min(math.floor(predicted + track_px), k - 1)
            peak = 0
            if lo <= hi:
                peak = lo + np.argmax(prof[lo:hi + 1])  # the first of equal maxima
            top = prof[peak]
            total = moment = 0.0
            for d, w in CENTROID_WEIGHTS:
                i = peak + d
                if 0 <= i < k:
                    total += w * prof[i]
                    moment += w * prof[i] * i
            centroid = moment / max(total, 1e-12)
            tops[e, j] = top
            if top >= level and misses < max_misses and 1 < peak < k - 2:
                found[e, j], height[e, j], track[e, j] = centroid, top, centroid
                if j > 0:
                    slope = 0.5 * slope + 0.5 * (centroid - position)
                position, misses = centroid, 0
            else:
                track[e, j] = predicted
                position, misses = predicted, misses + 1
    return found, height, track, tops


def _match(rig: StereoRig, left: np.ndarray, right: np.ndarray, max_gap_px: float = 3.0) -> np.ndarray:
    """Triangulated points (M, 3) of left samples where their epipolar lines cross the right trace."""
    if len(left) < 2 or len(right) < 2:
        return np.zeros((0, 3))
    xl = rig.left.normalised(left)
    xr = rig.right.normalised(right)
    epipolar = np.concatenate([xl, np.ones((len(xl), 1))], axis=1) @ rig.essential_matrix().T
    side = np.concatenate([xr, np.ones((len(xr), 1))], axis=1) @ epipolar.T  # (Nr, Nl)
    close = np.linalg.norm(np.diff(right, axis=0), axis=1) <= max_gap_px
    cols, k = _first_crossings(side, close)
    if not len(cols):
        return np.zeros((0, 3))
    t = side[k, cols] / (side[k, cols] - side[k + 1, cols])
    pr = right[k] + t[:, None] * (right[k + 1] - right[k])
    return rig.triangulate(left[cols], pr)


@kernel((F82, B11))
def _first_crossings(side: np.ndarray, close: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The columns of ``side`` (Nr, Nl) whose sign changes between rows k and k + 1 where ``close[k]``, and each k.

    k is the first such row; a zero or NaN on either row counts as a change (as ``np.sign`` compares).
    """
    rows, n = side.shape
    cols, first = np.empty(n, np.int64), np.empty(n, np.int64)
    count = 0
    for j in range(n):
        for k in range(rows - 1):
            if close[k] and _sign(side[k, j]) != _sign(side[k + 1, j]):
                cols[count], first[count] = j, k
                count += 1
                break
    return cols[:count], first[:count]


@kernel()
def _sign(x: float) -> float:
    """``np.sign`` of a float: 1, -1, 0 or NaN."""
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return x  # 0 or NaN


@kernel((F81, F81, F8))
def _edge_profile(d: np.ndarray, h: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance of points from a rounded edge and its derivatives by d and ρ.

    ``d`` is the distance beyond the flat face's boundary (in the plane), ``h`` the height above the face;
    the material is the region d ≤ 0, h ≤ 0 with its corner rounded to radius ρ.
    """
    sd, by_d, by_rho = np.empty(len(d)), np.empty(len(d)), np.empty(len(d))
    for i in range(len(d)):
        sd[i], by_d[i], by_rho[i] = _edge_distance(d[i], h[i], rho)
    return sd, by_d, by_rho


@kernel()
def _edge_distance(d: float, h: float, rho: float) -> tuple[float, float, float]:
    """:func:`_edge_profile` of one point."""
    dx, dz = max(d, 0.0), max(h + rho, 0.0)
    length = math.hypot(dx, dz)
    if length > 0:
        return length - rho, dx / length, dz / length - 1.0
    if d > h + rho:  # on the wall
        return d - rho, 1.0, -1.0
    return (h + rho) - rho, 0.0, 0.0


def _line_circle(point: np.ndarray, direction: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Crossings (0 or 2, 2) of a 2-D line with a circle."""
    w = point - centre
    b = direction @ w
    disc = b * b - (w @ w - radius**2)
    if disc < 0:
        return np.zeros((0, 2))
    return point + (-b + np.array([-1.0, 1.0]) * np.sqrt(disc))[:, None] * direction


@dataclass
class EdgePoints:
    """Stripe points near the face edge in the plane frame, all ends of both cameras.

    uv (N, 2) in the face plane, height h (N,) above it, ``outer`` (the face's edge, else the bore's),
    ``camera`` (0 left, 1 right on the light plane, 2 stereo-triangulated), ``end`` (the trace's index)
    and a base ``weight`` (the light-plane triangulation's conditioning).
    """

    uv: np.ndarray
    h: np.ndarray
    outer: np.ndarray
    camera: np.ndarray
    end: np.ndarray
    weight: np.ndarray

    def subset(self, mask: np.ndarray) -> "EdgePoints":
        """The points where ``mask`` holds."""
        return EdgePoints(self.uv[mask], self.h[mask], self.outer[mask], self.camera[mask], self.end[mask],
                          self.weight[mask])


@dataclass(frozen=True)
class Extent:
    """Where a stripe fades or its profile leaves the part (plane frame, m): on a sharp edge, the edge.

    ``margin`` (m) is how far beyond it the flat face may still end (a pixel's footprint), ``sigma`` (m)
    its uncertainty; ``camera`` and ``end`` as in EdgePoints.
    """

    uv: np.ndarray
    outer: bool
    margin: float
    sigma: float
    camera: int
    end: int


def _cut(h: np.ndarray, along: np.ndarray, jump_m: float, above_m: float, below_m: float) -> int:
    """How many samples of a profile (inside outward) stay on the part: up to a depth jump or off its surface.

    ``h``: heights above the face plane, ``along``: positions outward along the stripe (m). The profile
    leaves the part where it jumps in height (the background, another object), rises above the face,
    drops more than ``below_m`` or runs back inward.
    """
    bad = ~np.isfinite(h) | (h > above_m) | (h < -below_m)
    bad[1:] |= (np.abs(np.diff(h)) > jump_m) | (np.diff(along) < -jump_m)
    return int(np.argmax(bad)) if bad.any() else len(h)


def _kept(trace: Trace, inside: int, keep_fraction: float) -> int:
    """How many traced samples are the stripe: up to the first that falls below ``keep_fraction`` of its level.

    The level is the median peak height of the ``inside`` samples in the flat run.
    """
    s = trace.strength
    if len(s) == 0:
        return 0
    weak = np.flatnonzero(s[1:] < keep_fraction * median(s[: max(1, inside)])) + 1
    return int(weak[0]) if len(weak) else len(s)


def fades(traces: list[Trace], inside: int, step_px: float, floor_columns: int = 12,
          iterations: int = 10) -> list[tuple[np.ndarray, float] | None]:
    """Where each stripe fades along its track: the pixel and its σ (px); None if it does not fade in reach.

    The peak height along the track is fitted with a blurred step, B + L/2 erfc((s - s0) / (√2 w)), from
    the run's inside through its first sustained drop below half its level and ``floor_columns`` beyond,
    by robust Gauss-Newton; s0 (sub-pixel) is where it has faded to half. A stripe stopping at a sharp
    edge stops there; over a rounded edge it dims over the fillet (a bound on the flat face's end). All
    traces are fitted together, each stopping when its s0 settles.
    """
    out: list[tuple[np.ndarray, float] | None] = [None] * len(traces)
    rows = []  # (trace index, samples used, first low column, level)
    for i, trace in enumerate(traces):
        y = trace.track_height
        level = median(y[: max(1, inside)])
        low = y < 0.5 * level
        run = np.flatnonzero(low[:-2] & low[1:-1] & low[2:])
        run = run[run >= inside // 2]
        if not len(run) or level <= 0:
            continue
        j0 = int(run[0])
        n = min(len(y), j0 + floor_columns)
        if n - j0 >= 4:
            rows.append((i, n, j0, level))
    if not rows:
        return out
    count = np.array([n for _, n, _, _ in rows])
    y = np.zeros((len(rows), int(count.max())))
    for r, (i, n, _, _) in enumerate(rows):
        y[r, :n] = traces[i].track_height[:n]
    p, s0_var = _fade_fits(y, count, np.array([j0 for _, _, j0, _ in rows]),
                           np.array([lv for _, _, _, lv in rows], dtype=float), step_px, iterations)
    for r, (i, n, _, _) in enumerate(rows):
        if not 0.0 <= p[r, 2] <= (n - 1) * step_px or p[r, 1] <= 0:
            continue
        track = traces[i].track
        k = min(int(p[r, 2] / step_px), n - 2)
        t = p[r, 2] / step_px - k
        out[i] = track[k] + t * (track[k + 1] - track[k]), float(np.sqrt(max(s0_var[r], 0.0)))
    return out


def profile_points(rig: StereoRig, plane: FacePlane, basis: np.ndarray, traces: list[Trace],
                   light: list[LaserPlane | None], directions: list[np.ndarray], max_fillet: float,
                   inside: int, step_px: float, extent_margin_px: float = 1.0, jump_m: float = 0.003,
                   min_cos: float = 0.03, keep_fraction: float = 0.25) -> tuple[EdgePoints, list[Extent]]:
    """Each trace's pixels as 3-D points on its stripe's light plane (each camera alone), cut where they leave the part.

    ``light[i]`` is stripe i's light plane (None: not known); every end is also triangulated by stereo,
    its left and right traces matched along epipolar lines (camera 2). ``directions[i]`` is the 3-D
    direction of its face line. Only
    the samples that keep ``keep_fraction`` of the stripe's level in the run (its ``inside`` first samples)
    count (traced every ``step_px``). A ray within ``min_cos`` of the plane (the camera nearly in it) gives
    nothing; the others are weighted by how steeply they cross it. The profile is cut at a jump of
    ``jump_m`` (the stripe's continuation on the background, in line with it in the image), above the face
    or ``max_fillet`` + 4 mm below it. Where the stripe fades (:func:`fades`; on the light plane, else on the
    face plane) is the end's extent: the flat face ends there at the latest.
    """
    uv, h, outer, camera, end, weight = [], [], [], [], [], []
    extents: list[Extent] = []
    below = max_fillet + 0.004

    def add(points: np.ndarray, k: int, tr: Trace, cam: int, wts: np.ndarray) -> None:
        uv.append((points - plane.point) @ basis.T)
        h.append(plane.distance(points))
        outer.append(np.full(len(points), tr.spec.outer))
        camera.append(np.full(len(points), cam))
        end.append(np.full(len(points), k))
        weight.append(wts)

    trimmed = []
    faded_all = fades(traces, inside, step_px)
    for k, tr in enumerate(traces):
        n = _kept(tr, inside, keep_fraction)
        trimmed.append(replace(tr, pixels=tr.pixels[:n], strength=tr.strength[:n]))
        if n == 0:
            continue
        cam = SIDES.index(tr.side)
        lp = light[tr.stripe]
        faded = faded_all[k]
        fade_px = max(faded[1], 0.2) if faded is not None and len(tr.pixels) == n else 1.0
        origin, rays = rig.rays(tr.side, tr.pixels[:n] if faded is None else np.vstack([tr.pixels[:n], faded[0]]))
        X, cos = lp.intersect_rays(origin, rays) if lp is not None else (None, np.zeros(len(rays)))
        if median(cos[:n]) >= min_cos:  # this camera sees the stripe's light plane at an angle: its profile
            heights = np.where(cos >= min_cos, plane.distance(X), np.nan)
            outward = tr.spec.outward * directions[tr.stripe]
            with np.errstate(invalid="ignore"):
                m = _cut(heights[:n], (X @ outward)[:n], jump_m, 0.0015, below)
            if m == 0:
                continue
            add(X[:m], k, tr, cam, np.clip((cos[:m] / 0.15) ** 2, 0.05, 1.0))
            if m < n:  # the profile left the part before the stripe faded: it ends there
                rays, cos = rays[:m], cos[:m]
        # where the stripe ends: on its light plane when the camera sees that well, else on the face plane (a
        # stripe that stops at a sharp edge stops on it)
        if cos[-1] >= 0.15:
            last, cos_last = X[len(rays) - 1], float(cos[-1])
        else:
            last, cos_last = plane.intersect_rays(origin, rays[-1:])[0], 1.0
        footprint = float(np.linalg.norm(last - origin)) / float(rig.camera(tr.side).K[0, 0])
        across = footprint / max(float(cos_last), 0.1)
        extents.append(Extent((last - plane.point) @ basis.T, tr.spec.outer, extent_margin_px * across,
                              fade_px * across, cam, k))
    for left, right in _pair_ends(rig, plane, trimmed):
        X = _match(rig, left.pixels, right.pixels)
        if len(X):
            keep = (plane.distance(X) > -below) & (plane.distance(X) < 0.002)
            add(X[keep], trimmed.index(left), left, 2, np.ones(int(keep.sum())))
    if not uv:
        empty = np.zeros(0)
        return EdgePoints(np.zeros((0, 2)), empty, empty.astype(bool), empty.astype(int), empty.astype(int),
                          empty), extents
    return EdgePoints(np.concatenate(uv), np.concatenate(h), np.concatenate(outer), np.concatenate(camera),
                      np.concatenate(end), np.concatenate(weight)), extents


def fit_edges(pts: EdgePoints, extents: list[Extent], lines3: list, plane: FacePlane, basis: np.ndarray,
              centre: np.ndarray, flat_radius: float, bore_radius: float | None, max_fillet: float = 0.008,
              iterations: int = 12, correlation: float = 3.0, max_shift: float = 0.008,
              sharp_evidence: float = 2.0, min_points: int = 20) -> EdgeFit | None:
    """Fit centre, flat radius, fillet (and bore) to the edge points of all ends; None if too few points.

    ``centre`` (plane frame), ``flat_radius`` and ``bore_radius`` start the fit; a fit whose centre or flat
    radius ends more than ``max_shift`` from its start is None. The end of each kept profile bounds the flat
    radius (the bore radius) from above (below): the only information on a sharp edge. A sharp edge (no
    fillet) is taken when its robust cost exceeds the free fit's by less than ``sharp_evidence`` (in units
    of the residual variance, times ``correlation``): the fillet is then not observed. The centre
    covariance is the larger of the Gauss-Newton one (scaled by the residual variance and by
    ``correlation``: neighbouring samples share speckle) and the one the ends' own scatter gives (each
    end's edge offset fitted alone, :func:`end_offsets`). Each camera's points are fitted alone too (the
    fillet held): their centres' distance is the left-right check.
    """
    has_bore = bore_radius is not None and bool(np.any(~pts.outer))
    if np.count_nonzero(pts.outer) < min_points:
        return None
    pts = _stereo_weighted(pts, centre, flat_radius)
    start = np.array([centre[0], centre[1], flat_radius, 0.001, bore_radius or 0.0, 0.0])
    active = np.array([True, True, True, True, has_bore, has_bore])
    # a sharp edge (no fillet) where no two ends show the stripe falling over it, or where that explains the
    # ends as well: an unobserved fillet trades freely against the flat radius
    fillet_free = np.arange(6) != 3
    sharp_active = active & fillet_free
    sharp, sharp_weights, scale = _solve(start * fillet_free, sharp_active, pts, extents, has_bore, max_fillet,
                                         iterations)
    is_sharp = bent_ends(pts, start[:2], flat_radius) < 2
    if not is_sharp:
        params, weights, _ = _solve(start, active, pts, extents, has_bore, max_fillet, iterations, scale)
        if has_bore and params[5] >= max_fillet:  # the bore's bend is no rounded edge's (its wall): held sharp
            active = active & (np.arange(6) != 5)
            params, weights, _ = _solve(start, active, pts, extents, has_bore, max_fillet, iterations, scale)
        is_sharp = (params[3] >= max_fillet  # a fillet at its bound: the bend is no rounded edge's
                    or _cost(sharp, pts, extents, has_bore, scale) - _cost(params, pts, extents, has_bore, scale)
                    < sharp_evidence * correlation)
    if is_sharp:  # the stripes stop on the edge: where they fade is on it
        params, weights, active = sharp, sharp_weights, sharp_active
        circle = _extent_circle(extents, sharp, has_bore)
        if circle is not None:
            params = circle
    if np.linalg.norm(params[:2] - centre) > max_shift or abs(params[2] - flat_radius) > max_shift:
        return None  # wandered off its start: the traces do not describe one face edge
    cov, sigma2, fillet_var = _covariance(params, active, weights, pts, extents, has_bore, correlation, is_sharp)
    offsets = end_offsets(params, pts, extents, has_bore, weights[: len(pts.h)], sigma2 * correlation, is_sharp)
    scatter = _scatter_covariance(params[:2], offsets, has_bore)
    if scatter is not None and np.trace(scatter) > np.trace(cov):
        cov = scatter
    cameras = {}
    per_camera = active & (np.arange(6) != 3) & (np.arange(6) != 5)  # each camera's centre, the edge shape held
    for cam in (0, 1):
        mask = pts.camera == cam
        own = [e for e in extents if e.camera == cam]
        if np.count_nonzero(mask & pts.outer) >= min_points // 2:
            sub = pts.subset(mask)
            p_cam, w_cam, _ = _solve(params, per_camera, sub, own, has_bore, max_fillet, iterations, scale)
            c_cam, *_ = _covariance(p_cam, per_camera, w_cam, sub, own, has_bore, correlation, is_sharp)
            cameras[cam] = (p_cam[:2].copy(), float(np.sqrt(max(np.trace(c_cam), 0.0))))
    c = params[:2]
    ends = []
    for line in lines3:
        p2 = (line.point - plane.point) @ basis.T
        d2 = line.direction @ basis.T
        d2 = d2 / np.linalg.norm(d2)
        ends.append(_line_circle(p2, d2, c, params[2]))
        if has_bore:
            ends.append(_line_circle(p2, d2, c, params[4]))
    end_points = plane.point + np.concatenate(ends) @ basis if ends else np.zeros((0, 3))
    return EdgeFit(centre=c.copy(), flat_radius=float(params[2]), fillet=float(params[3]),
                   bore_radius=float(params[4]) if has_bore else None,
                   bore_fillet=float(params[5]) if has_bore else None, covariance=cov,
                   rms=float(np.sqrt(sigma2)), points=len(pts.h), end_points=end_points, sharp=bool(is_sharp),
                   cameras=cameras, offsets=offsets, fillet_sigma=float(np.sqrt(fillet_var)))


def _stereo_weighted(pts: EdgePoints, centre: np.ndarray, flat_radius: float, inside_m: float = 0.0005,
                     min_flat: int = 8, min_weight: float = 0.01) -> EdgePoints:
    """The points with the stereo-matched ones reweighted by how much noisier they are than a camera's.

    A source's noise (left camera, right camera, stereo) is the robust scatter of its heights where the
    face is surely flat (``inside_m`` within the outer edge); stereo points weigh (the quietest source's
    noise / theirs)², at least ``min_weight`` and at most 1. Without enough flat points (``min_flat``) of
    the stereo and one other source, nothing changes.
    """
    flat = (np.linalg.norm(pts.uv - centre, axis=1) < flat_radius - inside_m) & pts.outer
    noise = {}
    for cam in np.unique(pts.camera):
        h = pts.h[flat & (pts.camera == cam)]
        if len(h) >= min_flat:
            noise[int(cam)] = max(robust_scale(h), 1e-6)
    if len(noise) < 2 or 2 not in noise:
        return pts
    factor = min(max((min(noise.values()) / noise[2]) ** 2, min_weight), 1.0)
    return replace(pts, weight=np.where(pts.camera == 2, factor * pts.weight, pts.weight))


def _extent_circle(extents: list[Extent], params: np.ndarray, has_bore: bool, iterations: int = 12,
                   sigma_floor: float = 2e-4, bore_weight: float = 0.25) -> np.ndarray | None:
    """The circle (and the bore's, concentric) through the ends' fade points: robust weighted Gauss-Newton.

    ``params`` (cx, cy, a, ρ, b, ρ_b) start it; returns them with the centre, a (and b) refitted, or None
    with too few ends for a residual. Each end weighs by its σ (at least ``sigma_floor``); a bore's ends,
    where the stripe may run on down the bore's wall, by ``bore_weight`` more. Huber weights for the
    first half of the iterations, then Tukey's biweight, which drops an end that disagrees with the rest.
    """
    use = [e for e in extents if e.outer or has_bore]
    bore = has_bore and any(not e.outer for e in use)
    n_par = 4 if bore else 3
    if len(use) <= n_par:
        return None
    uv = np.array([e.uv for e in use])
    outer = np.array([e.outer for e in use])
    w0 = np.where(outer, 1.0, bore_weight) / np.maximum([e.sigma for e in use], sigma_floor) ** 2
    p = params.copy()
    for it in range(iterations):
        rel = uv - p[:2]
        r = np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
        res = r - np.where(outer, p[2], p[4])
        J = np.zeros((len(use), n_par))
        J[:, :2] = -rel / r[:, None]
        J[:, 2] = -outer.astype(float)
        if bore:
            J[:, 3] = -(~outer).astype(float)
        u = np.abs(res) * np.sqrt(w0)
        scale = max(1.4826 * median(u), 1.0)
        if it < iterations // 2:
            w = w0 * np.minimum(1.0, 2.0 * scale / np.maximum(u, 1e-12))
        else:
            w = w0 * np.clip(1.0 - (u / (4.685 * scale)) ** 2, 0.0, None) ** 2
        step = -np.linalg.solve(J.T @ (w[:, None] * J) + 1e-9 * np.eye(n_par), J.T @ (w * res))
        p[:3] += np.clip(step[:3], -0.002, 0.002)
        if bore:
            p[4] += np.clip(step[3], -0.002, 0.002)
    return p


def bent_ends(pts: EdgePoints, centre: np.ndarray, flat_radius: float, min_drop_m: float = 5e-4,
              noise_factor: float = 4.0) -> int:
    """How many outer ends' profiles show the stripe falling off the face (the fillet seen).

    An end shows it when its second-lowest point beyond the flat runs lies ``min_drop_m`` or
    ``noise_factor`` times the scatter of its points on the flat face below the face, whichever is more.
    """
    count = 0
    r = np.linalg.norm(pts.uv - centre, axis=1)
    for k in np.unique(pts.end[pts.outer]):
        m = pts.end == k
        flat, beyond = m & (r < flat_radius - 0.001), m & (r >= flat_radius - 0.001)
        if np.count_nonzero(beyond) < 2:
            continue
        noise = robust_scale(pts.h[flat]) if flat.sum() >= 3 else 0.0
        if np.sort(pts.h[beyond])[1] < -max(min_drop_m, noise_factor * noise):
            count += 1
    return count


def _covariance(params: np.ndarray, active: np.ndarray, weights: np.ndarray, pts: EdgePoints, extents: list[Extent],
                has_bore: bool, correlation: float, is_sharp: bool) -> tuple[np.ndarray, float, float]:
    """The centre's 2x2 Gauss-Newton covariance, the residual variance and the fillet's variance (m²).

    The fillet's variance is 0 when the fillet is held.
    """
    n_par = int(active.sum())
    res, jac = _residuals(params, pts, extents, has_bore)
    n_pts = len(pts.h)
    w = weights[:n_pts]
    sigma2 = float((w * res[:n_pts] ** 2).sum() / max(w.sum() - n_par, 1.0))
    J = jac[:, active]
    H = J.T @ (weights[:, None] * J) + 1e-12 * np.eye(n_par)
    full = np.linalg.inv(H) * sigma2 * correlation
    cov = full[:2, :2]
    fillet_var = float(full[int(active[:3].sum()), int(active[:3].sum())]) if active[3] else 0.0
    outer_ext = np.array([e.outer for e in extents], bool)
    if is_sharp and outer_ext.sum() > 3:  # where the traces end is on the edge too: that information added
        edge, edge_jac = _residuals(params, pts, extents, has_bore, sharp=True)
        ext, Je = edge[n_pts:][outer_ext], edge_jac[n_pts:][outer_ext][:, :3]
        spread = max(1.4826 * median(np.abs(ext)), 1e-6)  # robust: a trace may run on past the edge
        ends_cov = np.linalg.inv(Je.T @ Je + 1e-12 * np.eye(3))[:2, :2] * spread**2 * len(ext) / (len(ext) - 3)
        cov = np.linalg.inv(np.linalg.inv(cov) + np.linalg.inv(ends_cov))
    return cov, sigma2, fillet_var


@dataclass(frozen=True)
class EndOffset:
    """One profile's own edge: its unit direction from the centre (plane frame), offset (m) from the fit, σ (m)."""

    direction: np.ndarray
    offset: float
    sigma: float
    outer: bool
    camera: int
    end: int


def end_offsets(params: np.ndarray, pts: EdgePoints, extents: list[Extent], has_bore: bool, weights: np.ndarray,
                variance: float, is_sharp: bool) -> list[EndOffset]:
    """Each end's own edge with the centre and the edge shape held: its offset (m) from the fitted circle.

    On a sharp edge the stripe stops on it: each end's is where its stripe fades (its extent). On a
    fillet, the points on the bend fit the end's flat radius alone.
    """
    c, a, rho, b, rho_b = params[:2], params[2], params[3], params[4], params[5]
    out = []
    if is_sharp:
        for e in extents:
            if e.outer or has_bore:
                rel = e.uv - c
                r_e = float(np.linalg.norm(rel))
                out.append(EndOffset(rel / max(r_e, 1e-12), (r_e - a) if e.outer else (b - r_e), e.margin, e.outer,
                                     e.camera, e.end))
        return out
    ends, directions, deltas, infos, fitted = _end_offsets(pts.uv, pts.h, pts.outer, pts.end,
                                                           weights * pts.weight, c, a, b, rho, rho_b)
    for q in np.flatnonzero(fitted):
        first = np.flatnonzero(pts.end == ends[q])[0]
        out.append(EndOffset(directions[q], float(deltas[q]), float(np.sqrt(variance / infos[q])),
                             bool(pts.outer[first]), int(pts.camera[first]), int(ends[q])))
    return out


@kernel((F82, F81, B11, I81, F81, F81, F8, F8, F8, F8))
def _end_offsets(uv: np.ndarray, h: np.ndarray, outer: np.ndarray, end: np.ndarray, weights: np.ndarray,
                 centre: np.ndarray, a: float, b: float, rho: float, rho_b: float,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`end_offsets` on a fillet: per end (ascending), its direction, offset, information, whether fitted.

    Each end's offset δ of its flat radius (``a``, the bore's ``b``) by three Gauss-Newton steps of the
    rounded-edge distance; an end whose information stays below 1e-3 of its summed weight is not fitted.
    """
    ends = np.unique(end)
    directions, deltas, infos = np.zeros((len(ends), 2)), np.zeros(len(ends)), np.zeros(len(ends))
    fitted = np.zeros(len(ends), dtype=np.bool_)
    for q in range(len(ends)):
        idx = np.nonzero(end == ends[q])[0]
        n = len(idx)
        r, w, height = np.empty(n), weights[idx], h[idx]
        sx = sy = 0.0
        for i in range(n):
            x, y = uv[idx[i], 0] - centre[0], uv[idx[i], 1] - centre[1]
            r[i] = math.sqrt(x * x + y * y)
            sx, sy = sx + x, sy + y
        mx, my = sx / n, sy / n
        length = max(math.sqrt(mx * mx + my * my), 1e-12)
        directions[q, 0], directions[q, 1] = mx / length, my / length
        is_outer = outer[idx[0]]
        delta = info = 0.0
        floor = 1e-3 * max(pairwise_sum(w), 1e-12)
        for _ in range(3):
            d = r - (a + delta) if is_outer else (b + delta) - r
            sd, by_d, _ = _edge_profile(d, height, rho if is_outer else rho_b)
            g = by_d * (-1.0 if is_outer else 1.0)  # ∂sd/∂δ
            info = pairwise_sum(w * g * g)
            if info < floor:
                break
            delta -= pairwise_sum(w * g * sd) / info
        deltas[q], infos[q], fitted[q] = delta, info, info >= floor
    return ends, directions, deltas, infos, fitted


def _scatter_covariance(centre: np.ndarray, offsets: list[EndOffset], has_bore: bool) -> np.ndarray | None:
    """The centre covariance the ends' own offsets give: a circle (two with a bore) through the ends' edges.

    Each end's edge point lies at its offset from the fitted circle along its direction; the circle that
    fits them best moves the centre by little, and their residual scatter (a few points, so a t-like
    spread) is the uncertainty of each end, systematic errors between the ends included. None with too
    few ends for any residual.
    """
    n_par = 4 if has_bore and any(not o.outer for o in offsets) else 3
    if len(offsets) <= n_par:
        return None
    J = np.array([[-o.direction[0], -o.direction[1], float(o.outer), float(not o.outer)][:n_par] for o in offsets])
    y = np.array([o.offset for o in offsets])
    sol, *_ = np.linalg.lstsq(J, y, rcond=None)
    res = y - J @ sol
    s2 = float(res @ res) / (len(y) - n_par)
    return np.linalg.inv(J.T @ J + 1e-12 * np.eye(n_par))[:2, :2] * s2


def _solve(params: np.ndarray, active: np.ndarray, pts: EdgePoints, extents: list[Extent], has_bore: bool,
           max_fillet: float, iterations: int, scale: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Robust Gauss-Newton of the ``active`` parameters from ``params``: (params, weights, residual scale).

    Huber weights at 2.5 times the scale (from the first iterations' residuals unless given) times each
    point's base weight; active extent bounds weigh like ten samples; steps of at most 2 mm, fillets kept
    within [0, ``max_fillet``].
    """
    return _gauss_newton(params.astype(float), np.flatnonzero(active), pts.uv, pts.h, pts.outer, pts.weight,
                         *_extent_arrays(extents), has_bore, max_fillet, iterations,
                         1e-4 if scale is None else scale, scale is not None)


@kernel((F81, I81, F82, F81, B11, F81, F82, B11, F81, B1, F8, I8, F8, B1))
def _gauss_newton(params: np.ndarray, active: np.ndarray, uv: np.ndarray, h: np.ndarray, outer: np.ndarray,
                  weight: np.ndarray, ext_uv: np.ndarray, ext_outer: np.ndarray, ext_margin: np.ndarray,
                  has_bore: bool, max_fillet: float, iterations: int, scale: float, fixed_scale: bool,
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`_solve` on arrays; ``active`` holds the indices of the parameters fitted."""
    params = params.copy()
    n_pts, n_par = len(h), len(active)
    weights = np.zeros(0)
    for it in range(iterations):
        res, jac = _residual_rows(params, uv, h, outer, ext_uv, ext_outer, ext_margin, has_bore, False)
        if it < 3 and not fixed_scale:
            scale = max(robust_scale(res[:n_pts]), 2e-5)
        weights = np.minimum(1.0, 2.5 * scale / np.maximum(np.abs(res), 1e-15))
        weights[:n_pts] *= weight
        weights[n_pts:] = 10.0 * (np.abs(res[n_pts:]) > 0)
        J = np.ascontiguousarray(jac[:, active])
        H = J.T @ (weights.reshape(-1, 1) * J) + 1e-9 * np.eye(n_par)
        step = -np.linalg.solve(H, J.T @ (weights * res))
        for q in range(n_par):
            params[active[q]] += min(max(step[q], -0.002), 0.002)
        params[3] = min(max(params[3], 0.0), max_fillet)
        params[5] = min(max(params[5], 0.0), max_fillet)
        if np.abs(step).max() < 1e-6:  # a micrometre
            break
    return params, weights, scale


def _cost(params: np.ndarray, pts: EdgePoints, extents: list[Extent], has_bore: bool, scale: float) -> float:
    """Huber cost (2.5 ``scale``) of the points plus the extent bounds, in units of the residual variance."""
    res, _ = _residuals(params, pts, extents, has_bore)
    n_pts = len(pts.h)
    r = np.abs(res[:n_pts]) / scale
    huber = np.where(r <= 2.5, r * r, 5.0 * r - 6.25)
    return float((pts.weight * huber).sum() + 10.0 * ((res[n_pts:] / scale) ** 2).sum())


def _residuals(params: np.ndarray, pts: EdgePoints, extents: list[Extent], has_bore: bool,
               sharp: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Profile distances of the points, then the extent bounds; Jacobian by (cx, cy, a, ρ, b, ρ_b).

    ``sharp``: the outer edge has no fillet, so each outer trace's last sample lies on it (an equality).
    """
    return _residual_rows(params, pts.uv, pts.h, pts.outer, *_extent_arrays(extents), has_bore, sharp)


def _extent_arrays(extents: list[Extent]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The extents' points (M, 2), whether each is the outer edge's, and their margins (m)."""
    return (np.array([e.uv for e in extents], dtype=float).reshape(-1, 2), np.array([e.outer for e in extents], bool),
            np.array([e.margin for e in extents], dtype=float))


@kernel((F81, F82, F81, B11, F82, B11, F81, B1, B1))
def _residual_rows(params: np.ndarray, uv: np.ndarray, h: np.ndarray, outer: np.ndarray, ext_uv: np.ndarray,
                   ext_outer: np.ndarray, ext_margin: np.ndarray, has_bore: bool, sharp: bool,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_residuals` on arrays: the points (uv, h, outer), then the extents (uv, outer, margin)."""
    cx, cy, a, rho, b, rho_b = params[0], params[1], params[2], params[3], params[4], params[5]
    n, m = len(h), len(ext_outer)
    res, jac = np.empty(n + m), np.zeros((n + m, 6))
    for i in range(n):
        rx, ry = uv[i, 0] - cx, uv[i, 1] - cy
        r = max(math.sqrt(rx * rx + ry * ry), 1e-12)
        ex, ey = rx / r, ry / r
        if outer[i]:
            res[i], by_d, jac[i, 3] = _edge_distance(r - a, h[i], rho)
            jac[i, 0], jac[i, 1], jac[i, 2] = -by_d * ex, -by_d * ey, -by_d
        else:  # a bore's point on the bore's edge
            res[i], by_d, by_rho = _edge_distance(b - r, h[i], rho_b)
            jac[i, 0], jac[i, 1] = by_d * ex, by_d * ey
            if has_bore:
                jac[i, 4], jac[i, 5] = by_d, by_rho
    for j in range(m):
        rx, ry = ext_uv[j, 0] - cx, ext_uv[j, 1] - cy
        r_e = math.sqrt(rx * rx + ry * ry)
        ex, ey = rx / max(r_e, 1e-12), ry / max(r_e, 1e-12)
        row, bound = n + j, 0.0
        if ext_outer[j]:
            # a sharp edge ends the stripe (the trace's last sample is on it); else the flat face cannot end
            # beyond the trace's last sample: a <= r_e + margin
            bound = a - r_e if sharp else max(0.0, a - r_e - ext_margin[j])
            if bound > 0 or sharp:
                jac[row, 0], jac[row, 1], jac[row, 2] = ex, ey, 1.0
        elif has_bore:  # nor the bore's flat edge inside it: b >= r_e - margin
            bound = max(0.0, r_e - ext_margin[j] - b)
            if bound > 0:
                jac[row, 0], jac[row, 1], jac[row, 4] = -ex, -ey, -1.0
        res[row] = bound
    return res, jac


@kernel((F82, I81, I81, F81, F8, I8))
def _fade_fits(y: np.ndarray, count: np.ndarray, first_low: np.ndarray, level: np.ndarray, step_px: float,
               iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fades`' blurred steps: each row's (B, L, s0, w) and the variance of s0 (px²).

    Row r holds ``count[r]`` peak heights every ``step_px``; its fit starts at the median beyond its first
    low column, its run's ``level``, that column and 1.5 steps. Huber-like weights at twice the robust
    scale (at least a thousandth of the level); steps bounded by the level and two (one) steps.
    """
    p, s0_var = np.zeros((len(count), 4)), np.zeros(len(count))
    for r in range(len(count)):
        n, lv = count[r], level[r]
        h, s = y[r, :n], np.arange(n) * step_px
        p[r] = np.median(h[first_low[r]:]), lv, first_low[r] * step_px, 1.5 * step_px
        bound = np.array([lv, lv, 2 * step_px, step_px])
        H = np.eye(4)
        res, w = np.zeros(n), np.zeros(n)
        for _ in range(iterations):
            J = np.empty((n, 4))
            for i in range(n):
                z = (s[i] - p[r, 2]) / (math.sqrt(2.0) * p[r, 3])
                e = 0.5 * math.erfc(z)
                g = math.exp(-z * z) / math.sqrt(math.pi)  # -d erfc/dz / 2
                res[i] = h[i] - (p[r, 0] + p[r, 1] * e)
                J[i, 0], J[i, 1] = 1.0, e
                J[i, 2], J[i, 3] = p[r, 1] * g / (math.sqrt(2.0) * p[r, 3]), p[r, 1] * g * z / p[r, 3]
            ordered = np.sort(np.abs(res))
            scale = max(1.4826 * 0.5 * (ordered[(n - 1) // 2] + ordered[n // 2]), 1e-3 * lv)
            for i in range(n):
                w[i] = min(1.0, 2.0 * scale / max(abs(res[i]), 1e-12))
            H = J.T @ (w.reshape(-1, 1) * J) + 1e-9 * np.eye(4)
            step = np.linalg.solve(H, J.T @ (w * res))
            for q in range(4):
                p[r, q] += min(max(step[q], -bound[q]), bound[q])
            p[r, 3] = min(max(p[r, 3], 0.3), 20.0)
            if abs(step[2]) < 1e-3:
                break
        s0_var[r] = np.linalg.inv(H)[2, 2] * (w * res**2).sum() / max(w.sum() - 4, 1.0)
    return p, s0_var


def _pair_ends(rig: StereoRig, plane: FacePlane, traces: list[Trace]) -> list[tuple[Trace, Trace]]:
    """Left and right traces of the same stripe end: the right end nearest the left one on the face."""
    where: dict[int, np.ndarray] = {}  # each trace's first pixel on the face, by its index
    for side in SIDES:
        index = [i for i, tr in enumerate(traces) if tr.side == side and len(tr.pixels)]
        if index:
            origin, rays = rig.rays(side, np.array([traces[i].pixels[0] for i in index]))
            where.update(zip(index, plane.intersect_rays(origin, rays), strict=True))
    pairs = []
    for i, lt in enumerate(traces):
        if lt.side != SIDES[0] or i not in where:
            continue
        candidates = [(np.linalg.norm(where[i] - where[j]), rt) for j, rt in enumerate(traces) if j in where
                      and rt.side == SIDES[1] and rt.stripe == lt.stripe and rt.spec.outer == lt.spec.outer]
        if candidates:
            dist, rt = min(candidates, key=lambda x: x[0])
            if dist < 0.005:
                pairs.append((lt, rt))
    return pairs

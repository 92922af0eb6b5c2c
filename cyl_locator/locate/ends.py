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

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.locate.lines import Line2D
from cyl_locator.locate.spatial import FacePlane
from cyl_locator.locate.stripes import sample_along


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
    """The stripe centre followed across one end: pixels (N, 2) from inside the run outward, peak heights."""

    side: str
    stripe: int
    spec: EndSpec
    pixels: np.ndarray
    strength: np.ndarray


@dataclass(frozen=True)
class EdgeFit:
    """The rounded-edge fit of all stripe ends (metres, plane frame).

    Centre (2,), flat radius a, fillet ρ, bore b and its fillet (None without a bore), the 2x2 centre
    covariance, RMS residual, point count and the flat-end points (3-D, left optical frame).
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
               ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Follow the stripe from ``inside_px`` inside each end to ``reach_px`` beyond it; (pixels, heights) per end.

    ``ends`` pairs each end with its stripe's image line. Profiles across the line (±``half_window_px``)
    are sampled at every pixel along it; from the run's inside the centre is followed outward within
    ±``track_px`` of its linear prediction. A column counts when its peak is at least ``min_height_dn``
    and ``min_fraction`` of the run's median peak above the profile's floor; the trace stops after
    ``max_misses`` columns in a row that do not. All ends of one image are traced together.
    """
    cam = rig.camera(side)
    f = float(cam.K[0, 0])
    steps = np.arange(-inside_px, reach_px + 1e-9, step_px)
    n_col = len(steps)
    specs = [spec for _, spec in ends]
    pts, nrm = [], []
    for line, spec in ends:
        u = spec.u + spec.outward * steps / f
        px = cam.pixels(line.point + u[:, None] * line.direction)
        tangent = np.gradient(px, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        pts.append(px)
        nrm.append(np.stack([-tangent[:, 1], tangent[:, 0]], axis=1))
    pts_all, nrm_all = np.concatenate(pts), np.concatenate(nrm)
    profiles, offsets = sample_along(image, pts_all, nrm_all, half_window_px)
    profiles = profiles.reshape(len(specs), n_col, -1)
    profiles -= profiles.min(axis=2, keepdims=True)  # height above the profile's floor
    k = profiles.shape[2]
    index = np.arange(k, dtype=float)
    centre_index = (k - 1) / 2.0
    n_in = max(1, round(inside_px / step_px))
    run_level = np.median(profiles[:, :n_in].max(axis=2), axis=1)
    threshold = np.maximum(min_height_dn, min_fraction * run_level)
    position = np.full(len(specs), centre_index)  # predicted peak index of each trace
    slope = np.zeros(len(specs))
    misses = np.zeros(len(specs), dtype=int)
    found = np.full((len(specs), n_col), np.nan)
    height = np.zeros((len(specs), n_col))
    rows = np.arange(len(specs))
    for j in range(n_col):
        prof = profiles[:, j]
        near = np.abs(index[None, :] - (position + slope)[:, None]) <= track_px
        peak = np.argmax(np.where(near, prof, -1.0), axis=1)
        top = prof[rows, peak]
        window = np.clip(3.5 - np.abs(index[None, :] - peak[:, None]), 0.0, 1.0)
        weights = prof * window
        centroid = (weights @ index) / np.maximum(weights.sum(axis=1), 1e-12)
        ok = (top >= threshold) & (misses < max_misses) & (peak > 1) & (peak < k - 2)
        found[ok, j] = centroid[ok]
        height[ok, j] = top[ok]
        if j > 0:
            slope = np.where(ok, 0.5 * slope + 0.5 * (centroid - position), slope)
        position = np.where(ok, centroid, position + slope)
        misses = np.where(ok, 0, misses + 1)
    out = []
    step = offsets[1] - offsets[0]
    for e in range(len(specs)):
        cols = np.flatnonzero(np.isfinite(found[e]))
        if len(cols):  # the trace ends at the last column before the misses stopped it
            gaps = np.flatnonzero(np.diff(cols) > max_misses)  # columns, not pixels
            cols = cols[: gaps[0] + 1] if len(gaps) else cols
        off = offsets[0] + found[e, cols] * step
        out.append((pts[e][cols] + off[:, None] * nrm[e][cols], height[e, cols]))
    return out


def _match(rig: StereoRig, left: np.ndarray, right: np.ndarray, max_gap_px: float = 3.0) -> np.ndarray:
    """Triangulated points (M, 3) of left samples where their epipolar lines cross the right trace."""
    if len(left) < 2 or len(right) < 2:
        return np.zeros((0, 3))
    xl = rig.left.normalised(left)
    xr = rig.right.normalised(right)
    epipolar = np.concatenate([xl, np.ones((len(xl), 1))], axis=1) @ rig.essential_matrix().T
    side = np.concatenate([xr, np.ones((len(xr), 1))], axis=1) @ epipolar.T  # (Nr, Nl)
    close = np.linalg.norm(np.diff(right, axis=0), axis=1) <= max_gap_px
    crossing = (np.sign(side[:-1]) != np.sign(side[1:])) & close[:, None]
    cols = np.flatnonzero(crossing.any(axis=0))
    if not len(cols):
        return np.zeros((0, 3))
    k = np.argmax(crossing, axis=0)[cols]
    t = side[k, cols] / (side[k, cols] - side[k + 1, cols])
    pr = right[k] + t[:, None] * (right[k + 1] - right[k])
    return rig.triangulate(left[cols], pr)


def _edge_profile(d: np.ndarray, h: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance of points from a rounded edge and its derivatives by d and ρ.

    ``d`` is the distance beyond the flat face's boundary (in the plane), ``h`` the height above the face;
    the material is the region d ≤ 0, h ≤ 0 with its corner rounded to radius ρ.
    """
    dx, dz = np.maximum(d, 0.0), np.maximum(h + rho, 0.0)
    length = np.hypot(dx, dz)
    outside = length > 0
    safe = np.where(outside, length, 1.0)
    wall = d > h + rho
    sd = np.where(outside, length - rho, np.where(wall, d, h + rho) - rho)
    by_d = np.where(outside, dx / safe, wall.astype(float))
    by_rho = np.where(outside, dz / safe - 1.0, np.where(wall, -1.0, 0.0))
    return sd, by_d, by_rho


def _line_circle(point: np.ndarray, direction: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Crossings (0 or 2, 2) of a 2-D line with a circle."""
    w = point - centre
    b = direction @ w
    disc = b * b - (w @ w - radius**2)
    if disc < 0:
        return np.zeros((0, 2))
    return point + (-b + np.array([-1.0, 1.0]) * np.sqrt(disc))[:, None] * direction


@dataclass
class _Points:
    """Triangulated trace points in the plane frame: uv (N, 2), height h (N,), outer edge or bore (N,)."""

    uv: np.ndarray
    h: np.ndarray
    outer: np.ndarray


def fit_edges(rig: StereoRig, plane: FacePlane, basis: np.ndarray, traces: list[Trace],
              lines3: list, centre: np.ndarray, flat_radius: float, bore_radius: float | None,
              max_fillet: float = 0.008, extent_margin_px: float = 1.0, iterations: int = 12,
              correlation: float = 3.0, max_shift: float = 0.008, sharp_evidence: float = 2.0) -> EdgeFit | None:
    """Fit centre, flat radius, fillet (and bore) to the traced ends of both images; None if too few points.

    ``centre`` (plane frame), ``flat_radius`` and ``bore_radius`` start the fit. Points more than
    ``max_fillet`` + 4 mm below the face are ignored; a fit whose centre or flat radius ends more than
    ``max_shift`` from its start is None. The last sample of each trace (on the face plane, per camera)
    bounds the flat radius (the bore radius) from above (below) to within ``extent_margin_px``: the only
    information on a sharp edge. A sharp edge (no fillet) is taken when its robust cost exceeds the
    free fit's by less than ``sharp_evidence`` (in units of the residual variance, times ``correlation``):
    the fillet is then not observed. The centre covariance is the Gauss-Newton one scaled by the residual
    variance and by ``correlation`` (neighbouring samples share speckle, so the independent ones are
    fewer than the samples).
    """
    uv_all, h_all, outer_all = [], [], []
    extents: list[tuple[np.ndarray, bool, float]] = []
    for tr in traces:
        if len(tr.pixels):
            origin, ray = rig.rays(tr.side, tr.pixels[-1:])
            last = plane.intersect_rays(origin, ray)[0]
            footprint = float(np.linalg.norm(last - origin)) / float(rig.camera(tr.side).K[0, 0])
            extents.append(((last - plane.point) @ basis.T, tr.spec.outer, extent_margin_px * footprint))
    # the left and right traces of one end: the right end nearest the left end's image in the right camera
    pairs = _pair_ends(rig, plane, traces)
    for left, right in pairs:
        X = _match(rig, left.pixels, right.pixels)
        if len(X):
            uv_all.append((X - plane.point) @ basis.T)
            h_all.append((X - plane.point) @ plane.normal)
            outer_all.append(np.full(len(X), left.spec.outer))
    if not uv_all:
        return None
    pts = _Points(np.concatenate(uv_all), np.concatenate(h_all), np.concatenate(outer_all))
    has_bore = bore_radius is not None and bool(np.any(~pts.outer))
    keep = (pts.h > -(max_fillet + 0.004)) & (pts.h < 0.002)  # not the background, nor far off the face
    pts = _Points(pts.uv[keep], pts.h[keep], pts.outer[keep])
    if np.count_nonzero(pts.outer) < 20:
        return None
    start = np.array([centre[0], centre[1], flat_radius, 0.001, bore_radius or 0.0, 0.0])
    active = np.array([True, True, True, True, has_bore, has_bore])
    params, weights, scale = _solve(start, active, pts, extents, has_bore, max_fillet, iterations)
    # a sharp edge (no fillet) where it explains the ends as well: where no trace shows the stripe falling
    # the fillet is not observed and trades freely against the flat radius
    fillet_free = np.arange(6) != 3
    sharp_active = active & fillet_free
    sharp, sharp_weights, _ = _solve(start * fillet_free, sharp_active, pts, extents, has_bore, max_fillet,
                                     iterations, scale)
    is_sharp = (_cost(sharp, pts, extents, has_bore, scale) - _cost(params, pts, extents, has_bore, scale)
                < sharp_evidence * correlation)
    if is_sharp:
        params, weights, active = sharp, sharp_weights, sharp_active
    n_par = int(active.sum())
    if np.linalg.norm(params[:2] - centre) > max_shift or abs(params[2] - flat_radius) > max_shift:
        return None  # wandered off its start: the traces do not describe one face edge
    res, jac = _residuals(params, pts, extents, has_bore)
    n_pts = len(pts.h)
    w = weights[:n_pts]
    sigma2 = float((w * res[:n_pts] ** 2).sum() / max(w.sum() - n_par, 1.0))
    J = jac[:, active]
    H = J.T @ (np.concatenate([w, weights[n_pts:]])[:, None] * J) + 1e-12 * np.eye(n_par)
    cov = np.linalg.inv(H)[:2, :2] * sigma2 * correlation
    outer_ext = np.array([outer for _, outer, _ in extents], bool)
    if is_sharp and outer_ext.sum() > 3:  # where the traces end is on the edge too: that information added
        edge, edge_jac = _residuals(params, pts, extents, has_bore, sharp=True)
        ext, Je = edge[n_pts:][outer_ext], edge_jac[n_pts:][outer_ext][:, :3]
        spread = 1.4826 * float(np.median(np.abs(ext)))  # robust: a trace may run on past the edge
        ends_cov = np.linalg.inv(Je.T @ Je + 1e-12 * np.eye(3))[:2, :2] * spread**2 * len(ext) / (len(ext) - 3)
        cov = np.linalg.inv(np.linalg.inv(cov) + np.linalg.inv(ends_cov))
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
                   rms=float(np.sqrt(sigma2)), points=n_pts, end_points=end_points)


def _solve(params: np.ndarray, active: np.ndarray, pts: _Points, extents: list, has_bore: bool, max_fillet: float,
           iterations: int, scale: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Robust Gauss-Newton of the ``active`` parameters from ``params``: (params, weights, residual scale).

    Huber weights at 2.5 times the scale (from the first iterations' residuals unless given); active
    extent bounds weigh like ten samples; steps of at most 2 mm, fillets kept within [0, ``max_fillet``].
    """
    params = params.copy()
    n_par = int(active.sum())
    fixed_scale = scale is not None
    scale = scale if scale is not None else 1e-4
    weights = np.zeros(0)
    for it in range(iterations):
        res, jac = _residuals(params, pts, extents, has_bore)
        n_pts = len(pts.h)
        if it < 3 and not fixed_scale:
            scale = max(1.4826 * float(np.median(np.abs(res[:n_pts] - np.median(res[:n_pts])))), 2e-5)
        weights = np.minimum(1.0, 2.5 * scale / np.maximum(np.abs(res), 1e-15))
        weights[n_pts:] = 10.0 * (np.abs(res[n_pts:]) > 0)
        J = jac[:, active]
        H = J.T @ (weights[:, None] * J) + 1e-9 * np.eye(n_par)
        step = -np.linalg.solve(H, J.T @ (weights * res))
        params[active] += np.clip(step, -0.002, 0.002)
        params[3] = min(max(params[3], 0.0), max_fillet)
        params[5] = min(max(params[5], 0.0), max_fillet)
        if np.abs(step).max() < 1e-6:  # a micrometre
            break
    return params, weights, scale


def _cost(params: np.ndarray, pts: _Points, extents: list, has_bore: bool, scale: float) -> float:
    """Huber cost (2.5 ``scale``) of the points plus the extent bounds, in units of the residual variance."""
    res, _ = _residuals(params, pts, extents, has_bore)
    n_pts = len(pts.h)
    r = np.abs(res[:n_pts]) / scale
    huber = np.where(r <= 2.5, r * r, 5.0 * r - 6.25)
    return float(huber.sum() + 10.0 * ((res[n_pts:] / scale) ** 2).sum())


def _residuals(params: np.ndarray, pts: _Points, extents: list[tuple[np.ndarray, bool, float]],
               has_bore: bool, sharp: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Profile distances of the points, then the extent bounds; Jacobian by (cx, cy, a, ρ, b, ρ_b).

    ``sharp``: the outer edge has no fillet, so each outer trace's last sample lies on it (an equality).
    """
    c, a, rho, b, rho_b = params[:2], params[2], params[3], params[4], params[5]
    rel = pts.uv - c
    r = np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
    e_r = rel / r[:, None]
    outer = pts.outer
    d = np.where(outer, r - a, b - r)
    sd_o, dd_o, dr_o = _edge_profile(d, pts.h, rho)
    sd_i, dd_i, dr_i = _edge_profile(d, pts.h, rho_b)
    sd = np.where(outer, sd_o, sd_i)
    by_d = np.where(outer, dd_o, dd_i)
    sign = np.where(outer, 1.0, -1.0)  # ∂d/∂r
    jac = np.zeros((len(r) + len(extents), 6))
    jac[: len(r), :2] = -(by_d * sign)[:, None] * e_r
    jac[: len(r), 2] = np.where(outer, -by_d, 0.0)
    jac[: len(r), 3] = np.where(outer, dr_o, 0.0)
    if has_bore:
        jac[: len(r), 4] = np.where(outer, 0.0, by_d)
        jac[: len(r), 5] = np.where(outer, 0.0, dr_i)
    ext = np.zeros(len(extents))
    for k, (uv, is_outer, margin) in enumerate(extents):
        rel_e = uv - c
        r_e = float(np.linalg.norm(rel_e))
        e_e = rel_e / max(r_e, 1e-12)
        row = len(r) + k
        if is_outer and sharp:  # a sharp edge ends the stripe: the trace's last sample is on it
            ext[k] = a - r_e
            jac[row, :2], jac[row, 2] = e_e, 1.0
        elif is_outer:  # the flat face cannot end beyond the trace's last sample: a <= r_e + margin
            ext[k] = max(0.0, a - r_e - margin)
            if ext[k] > 0:
                jac[row, :2], jac[row, 2] = e_e, 1.0
        elif has_bore:  # nor the bore's flat edge inside it: b >= r_e - margin
            ext[k] = max(0.0, r_e - margin - b)
            if ext[k] > 0:
                jac[row, :2], jac[row, 4] = -e_e, -1.0
    return np.concatenate([sd, ext]), jac


def _pair_ends(rig: StereoRig, plane: FacePlane, traces: list[Trace]) -> list[tuple[Trace, Trace]]:
    """Left and right traces of the same stripe end: the right end nearest the left one on the face."""
    def on_face(tr: Trace) -> np.ndarray | None:
        if not len(tr.pixels):
            return None
        origin, ray = rig.rays(tr.side, tr.pixels[:1])
        return plane.intersect_rays(origin, ray)[0]

    lefts = [t for t in traces if t.side == SIDES[0]]
    rights = [t for t in traces if t.side == SIDES[1]]
    pairs = []
    for lt in lefts:
        a = on_face(lt)
        candidates = [(np.linalg.norm(a - b), rt) for rt in rights if rt.stripe == lt.stripe
                      and rt.spec.outer == lt.spec.outer and (b := on_face(rt)) is not None] if a is not None else []
        if candidates:
            dist, rt = min(candidates, key=lambda x: x[0])
            if dist < 0.005:
                pairs.append((lt, rt))
    return pairs

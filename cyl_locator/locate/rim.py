"""The face rim in both images: silhouette samples and the rounded-edge contour model.

Once the face plane is known, the outline of the face against the background is searched along radial
profiles in both images. Where the part's side surface faces away from a camera, the outline is the
contour of the rounded edge (a quarter torus of the fillet radius): a viewing ray d grazes the tube at
the angle φ from the face normal n with tan φ = -(d·n)/(d·e_ρ), i.e. at radius R - r_f + r_f sin φ and
height -r_f + r_f cos φ below the face. Each silhouette ray thus gives one point and one radius for a
circle fit of the face centre. Where the side surface is visible its outline is not the face's, and
those azimuths are skipped. Frames: left camera optical frame, metres.
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.locate.circle import CircleFit, consensus, consensus_free_radius, geometric_fit
from cyl_locator.locate.spatial import FacePlane
from cyl_locator.locate.stripes import sample_along


@dataclass(frozen=True)
class RimModel:
    """Outer radius R and fillet radius r_f (m) of the face edge; r_f = 0 for a sharp edge."""

    radius: float
    fillet: float


@dataclass
class RimSamples:
    """Silhouette samples of one camera: edge pixels (N, 2), their unit rays (N, 3) and edge contrast (DN)."""

    side: str
    pixels: np.ndarray
    rays: np.ndarray
    contrast: np.ndarray


def contour_points(plane: FacePlane, basis: np.ndarray, centre: np.ndarray, model: RimModel,
                   camera: np.ndarray, azimuths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted 3-D contour points (N, 3) at azimuths and whether each lies on the hidden-side rim."""
    e_rho = np.cos(azimuths)[:, None] * basis[0] + np.sin(azimuths)[:, None] * basis[1]
    origin = plane.point + centre[0] * basis[0] + centre[1] * basis[1]
    phi = np.full(len(azimuths), np.pi / 2)
    for _ in range(3):
        p = origin + ((model.radius - model.fillet + model.fillet * np.sin(phi))[:, None] * e_rho
                      + (model.fillet * (np.cos(phi) - 1))[:, None] * plane.normal)
        d = p - camera
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        outward = np.einsum("ij,ij->i", d, e_rho)
        phi = np.arctan2(-(d @ plane.normal), np.maximum(outward, 1e-9))
    return p, outward > 0.02


def find_rim(rig: StereoRig, images: dict[str, np.ndarray], plane: FacePlane, basis: np.ndarray,
             centre: np.ndarray, model: RimModel, half_width_px: float, exclude_azimuths: np.ndarray,
             n_azimuths: int = 240, exclude_halfwidth: float = np.deg2rad(4.0), min_contrast: float = 12.0,
             min_gradient: float = 6.0) -> list[RimSamples]:
    """Silhouette edge samples in both images around the predicted contour (sub-pixel, outermost step).

    ``images`` should have the laser stripes removed (a grey opening), so they are not taken for edges.
    """
    azimuths = np.linspace(0, 2 * np.pi, n_azimuths, endpoint=False)
    allowed = np.ones(n_azimuths, dtype=bool)
    if len(exclude_azimuths):
        diff = np.angle(np.exp(1j * (azimuths[:, None] - exclude_azimuths[None, :])))
        allowed = np.all(np.abs(diff) > exclude_halfwidth, axis=1)
    out = []
    for side in SIDES:
        image = images[side]
        cam = rig.camera(side)
        camera = rig.camera_centre(side)
        pts, usable = contour_points(plane, basis, centre, model, camera, azimuths)
        ring = rig.project(side, pts)
        tangent = (np.roll(ring, -1, axis=0) - np.roll(ring, 1, axis=0))[allowed]  # closed contour
        px, usable = ring[allowed], usable[allowed]
        centre_px = rig.project(side, (plane.point + centre @ basis)[None])[0]
        normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        normal *= np.sign(np.einsum("ij,ij->i", normal, px - centre_px))[:, None]
        inside = np.all((px > half_width_px + 2) & (px < [cam.width - half_width_px - 3,
                                                          cam.height - half_width_px - 3]), axis=1)
        keep = usable & inside
        if not np.any(keep):
            out.append(RimSamples(side, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0)))
            continue
        profiles, offsets = sample_along(image, px[keep], normal[keep], half_width_px, step=0.5)
        edge, contrast = _outermost_edge(profiles, offsets, min_gradient)
        good = np.isfinite(edge) & (contrast > min_contrast)
        pixels = px[keep][good] + edge[good, None] * normal[keep][good]
        _, rays = rig.rays(side, pixels)
        out.append(RimSamples(side, pixels, rays, contrast[good]))
    return out


def _outermost_edge(profiles: np.ndarray, offsets: np.ndarray, min_gradient: float,
                    relative: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel position of the outermost strong intensity step of each profile, and its contrast (DN).

    Either polarity: at the silhouette the grazing rounded edge may be darker or brighter than the
    background. A step counts when its gradient reaches ``min_gradient`` DN/px and ``relative`` of the
    profile's strongest step; the outermost one is the occluding contour, inner ones are shading.
    """
    k = profiles.shape[1]
    step = offsets[1] - offsets[0]
    smooth = profiles.copy()
    smooth[:, 1:-1] = 0.25 * profiles[:, :-2] + 0.5 * profiles[:, 1:-1] + 0.25 * profiles[:, 2:]
    g = np.empty_like(smooth)  # |central differences|, one-sided at the ends (np.gradient, without its overhead)
    g[:, 1:-1] = np.abs(smooth[:, 2:] - smooth[:, :-2]) / (2 * step)
    g[:, 0], g[:, -1] = np.abs(smooth[:, 1] - smooth[:, 0]) / step, np.abs(smooth[:, -1] - smooth[:, -2]) / step
    strong = g >= np.maximum(min_gradient, relative * g.max(axis=1, keepdims=True))
    peak = np.zeros_like(strong)
    peak[:, 1:-1] = (g[:, 1:-1] >= g[:, :-2]) & (g[:, 1:-1] > g[:, 2:])
    candidates = strong & peak
    has = candidates.any(axis=1)
    j = np.clip(k - 1 - np.argmax(candidates[:, ::-1], axis=1), 1, k - 2)
    rows = np.arange(len(profiles))
    a, b, c = g[rows, j - 1], g[rows, j], g[rows, j + 1]
    denom = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(np.abs(denom) > 1e-12, 0.5 * (a - c) / denom, 0.0)
    edge = offsets[j] + np.clip(frac, -0.5, 0.5) * step
    span = max(1, round(3.0 / step))
    lo, hi = np.clip(j - span, 0, k - 1), np.clip(j + span, 0, k - 1)
    contrast = np.abs(smooth[rows, hi] - smooth[rows, lo])
    valid = has & (j > 2) & (j < k - 3)
    return np.where(valid, edge, np.nan), contrast


def fit_rim(rig: StereoRig, samples: list[RimSamples], plane: FacePlane, basis: np.ndarray, centre: np.ndarray,
            model: RimModel, fit_radius: bool, outer_iterations: int = 2, consensus_threshold: float = 1e-4,
            outside_weight: float = 2.0, max_offset: float = np.inf) -> tuple[CircleFit, np.ndarray, np.ndarray]:
    """Face centre (plane frame) from silhouette rays of both cameras under the rounded-edge contour model.

    The samples that agree on one circle (within ``consensus_threshold`` m, samples outside it counting
    ``outside_weight`` against it: a silhouette never lies outside the outline) are found first; then the
    model is iterated on them; with ``fit_radius`` the radius is fitted too, at most ``max_offset`` from the
    model's (the consensus would otherwise prefer background texture outside the part). Returns the fit
    (``radius`` = fitted radius offset when ``fit_radius``), the 3-D contour points and the inlier mask.
    """
    origins = np.concatenate([np.tile(rig.camera_centre(s.side), (len(s.rays), 1)) for s in samples])
    rays = np.concatenate([s.rays for s in samples])
    c = np.asarray(centre, dtype=float)
    offset = 0.0
    fit = None
    inliers = None
    for _ in range(outer_iterations):
        # radial direction of each ray at the face plane, then its tangency angle on the tube
        t0 = ((plane.point - origins) @ plane.normal) / (rays @ plane.normal)
        q = origins + t0[:, None] * rays - plane.point
        uv = q @ basis.T - c
        e_rho = (uv / np.linalg.norm(uv, axis=1, keepdims=True)) @ basis
        phi = np.arctan2(-(rays @ plane.normal), np.maximum(np.einsum("ij,ij->i", rays, e_rho), 1e-9))
        height = model.fillet * (np.cos(phi) - 1)
        radii = model.radius + offset - model.fillet + model.fillet * np.sin(phi)
        t = ((plane.point + height[:, None] * plane.normal - origins) @ plane.normal) / (rays @ plane.normal)
        pts3 = origins + t[:, None] * rays
        pts2 = (pts3 - plane.point) @ basis.T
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
    result = CircleFit(centre=fit.centre, radius=offset, residuals=fit.residuals, weights=fit.weights,
                       covariance=fit.covariance)
    return result, pts3, inliers

"""The locator pipeline: a calibrated stereo pair of a laser-lit end face in, face centre and normal out.

Stages (one module each): stripe extraction (``stripes``) → robust 2-D lines on normalised coordinates
(``lines``) → spatial-line stereo matching and the face plane (``spatial``) → laser edge points and an
initial circle (``circle``) → the rim in both images under the rounded-edge model (``rim``).
Every failure returns ``ok=False`` with a reason; nothing raises for bad input.
All results are in the left camera optical frame, metres.
"""

import itertools
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from cyl_locator.calibration import CalibrationError, StereoRig
from cyl_locator.calibration.laser_planes import LaserPlane
from cyl_locator.calibration.rig import SIDES
from cyl_locator.compiled import I8, U22, compile_all, kernel
from cyl_locator.locate.circle import CircleFit, hyper_fit, plane_basis
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.cross import (
    LONE_STRIPE,
    Cross,
    Stripe,
    epipolar_angle_deg,
    find_cross,
    lone_stripe_depth,
    match_stripes,
    seen_by_both,
)
from cyl_locator.locate.ends import (
    EdgeFit,
    EdgePoints,
    EndSpec,
    Trace,
    fit_edges,
    profile_points,
    trace_ends,
)
from cyl_locator.locate.failure import LocateFailure
from cyl_locator.locate.light_planes import LightPlane, assign, background_planes
from cyl_locator.locate.quantiles import median
from cyl_locator.locate.rim import RimModel, find_rim, fit_rim
from cyl_locator.locate.spatial import FacePlane, Line3D

_STRIPE_REMOVAL = np.ones((7, 7), np.uint8)  # rectangular: separable, fast
FRAME_ID = "left_camera_optical_frame"


@dataclass
class LocateResult:
    """Outcome of one measurement; ``debug`` holds what the overlay draws, as far as the pipeline got."""

    ok: bool
    error: str = ""
    position: np.ndarray | None = None
    normal: np.ndarray | None = None
    radius: float | None = None
    part: str | None = None
    edge_points: np.ndarray | None = None
    quality: dict = field(default_factory=dict)
    time_ms: float = 0.0
    debug: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The ``cyl-locate`` JSON object (lists and floats only)."""
        if not self.ok:
            return {"ok": False, "error": self.error, "frame_id": FRAME_ID, "quality": self.quality,
                    "time_ms": round(self.time_ms, 3)}
        return {
            "ok": True,
            "frame_id": FRAME_ID,
            "position": [float(v) for v in self.position],
            "normal": [float(v) for v in self.normal],
            "radius": float(self.radius),
            "part": self.part,
            "edge_points": [[float(v) for v in p] for p in self.edge_points],
            "quality": self.quality,
            "time_ms": round(self.time_ms, 3),
        }


SENSOR_DEPTHS = (8, 10, 12, 14, 16)
BGR_INDEX = {"blue": 0, "green": 1, "red": 2}  # a colour image's channels, in OpenCV's order


def bit_depth(*images: np.ndarray) -> int:
    """Sensor bit depth of 16-bit images: the smallest of 8, 10, 12, 14, 16 bits holding their largest value.

    Cameras store 10-, 12- and 14-bit pixels in 16-bit words either at the bottom (0-4095 for 12 bits) or
    shifted to the top (the low bits zero); both come out at the right scale.
    """
    top = max((int(im.max()) for im in images if im is not None and im.size and im.dtype == np.uint16), default=0)
    return next(d for d in SENSOR_DEPTHS if top < 2**d)


def gray8(image: np.ndarray, name: str = "the", depth: int | None = None, channel: str = "gray") -> np.ndarray:
    """An 8-bit grey image of a mono or BGR, 8- or 16-bit image; LocateFailure if unusable.

    Of a BGR image ``channel`` keeps one colour ("red", "green", "blue"), or "gray" its luminance; a mono
    image is its only channel. 16-bit images are scaled from their sensor ``depth`` (bits; default:
    :func:`bit_depth` of the image) to 8 bits, rounding: a 12-bit image's 4095 is 255.
    """
    if image is None or image.size == 0:
        raise LocateFailure(f"{name} image is empty or unreadable")
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if channel == "gray" else \
            np.ascontiguousarray(image[..., BGR_INDEX[channel]])
    if image.dtype == np.uint16:
        image = _to_8_bits(np.ascontiguousarray(image), (depth or bit_depth(image)) - 8)
    if image.dtype != np.uint8:
        raise LocateFailure(f"{name} image has unsupported type {image.dtype}")
    return image


@kernel((U22, I8))
def _to_8_bits(image: np.ndarray, shift: int) -> np.ndarray:
    """Each pixel's (v + half) >> ``shift``, rounding, at most 255 (the top values clip to 255 either way)."""
    out = np.empty(image.shape, dtype=np.uint8)
    half = 1 << (shift - 1) if shift > 0 else 0
    for i in range(image.shape[0]):
        for j in range(image.shape[1]):
            out[i, j] = min((np.int64(image[i, j]) + half) >> shift, 255)
    return out


def _edge_points(rig: StereoRig, plane: FacePlane, left: list[Stripe], right: list[Stripe]) -> np.ndarray:
    """The flat runs' outer end points of each stripe, back-projected onto the plane, fused over both views."""
    points = []
    for i in range(2):
        ends = {}
        for side, stripe in (("left", left[i]), ("right", right[i])):
            origin, rays = rig.rays(side, stripe.ends)
            ends[side] = plane.intersect_rays(origin, rays)
        a, b = ends["left"], ends["right"]
        if np.linalg.norm(a[0] - b[0]) + np.linalg.norm(a[1] - b[1]) > np.linalg.norm(a[0] - b[1]) + np.linalg.norm(
                a[1] - b[0]):
            b = b[::-1]
        points.extend(0.5 * (a + b))
    return np.array(points)


def _without_stripes(rig: StereoRig, side: str, image: np.ndarray, plane: FacePlane, basis: np.ndarray,
                     centre: np.ndarray, reach: float) -> np.ndarray:
    """The image with thin bright lines (laser stripes) removed by a grey opening within ``reach`` of the centre."""
    a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    px = rig.project(side, plane.point + (centre + reach * np.stack([np.cos(a), np.sin(a)], axis=1)) @ basis)
    h, w = image.shape
    x0, y0 = np.clip(np.floor(px.min(axis=0)).astype(int) - 8, 0, [w, h])
    x1, y1 = np.clip(np.ceil(px.max(axis=0)).astype(int) + 8, 0, [w, h])
    out = image.copy()
    if x1 > x0 and y1 > y0:
        out[y0:y1, x0:x1] = cv2.morphologyEx(image[y0:y1, x0:x1], cv2.MORPH_OPEN, _STRIPE_REMOVAL)
    return out


def _end_specs(stripe: Stripe, bore_symmetry: float = 0.25) -> list[EndSpec]:
    """Both outer ends of a stripe's flat runs and, across a bore, the inner ends.

    A bore is concentric with the face, so the gap it leaves in a stripe is centred on the stripe's chord
    (its middle within ``bore_symmetry`` of its length from the chord's middle); another gap (a stripe
    lost on a label's print, a dark patch) ends no flat run.
    """
    spans = stripe.spans
    specs = [EndSpec(spans[0][0], -1, True), EndSpec(spans[-1][1], 1, True)]
    middle = 0.5 * (spans[0][0] + spans[-1][1])
    for a, b in itertools.pairwise(spans):
        if abs(0.5 * (a[1] + b[0]) - middle) <= bore_symmetry * (b[0] - a[1]):
            specs += [EndSpec(a[1], 1, False), EndSpec(b[0], -1, False)]
    return specs


def _run_end_points(rig: StereoRig, plane: FacePlane, basis: np.ndarray, stripes: dict[str, list[Stripe]],
                    outer: bool) -> np.ndarray:
    """Plane-frame points (N, 2) of the flat runs' outer (or inner) ends, both images."""
    points = []
    for side in SIDES:
        cam = rig.camera(side)
        for stripe in stripes[side]:
            u = [spec.u for spec in _end_specs(stripe) if spec.outer == outer]
            if u:
                px = cam.pixels(stripe.line.point + np.array(u)[:, None] * stripe.line.direction)
                origin, rays = rig.rays(side, px)
                points.append((plane.intersect_rays(origin, rays) - plane.point) @ basis.T)
    return np.concatenate(points) if points else np.zeros((0, 2))


@dataclass
class LaserCircle:
    """The laser-only face circle: centre (plane frame), radius, its edge fit (None: run ends only), σ (m)."""

    centre: np.ndarray
    radius: float
    sigma: float
    end_points: np.ndarray
    fit: EdgeFit | None
    traces: list[Trace]
    light: list[LightPlane | None]
    points: EdgePoints | None = None
    segments: list[np.ndarray] = field(default_factory=list)  # each stripe's face line: its run ends (2, 3)


def _face_segments(lines3: list[Line3D], edges: np.ndarray) -> list[np.ndarray]:
    """Each stripe's face line as its two run ends (2, 3), put on the 3-D line."""
    out = []
    for i, line in enumerate(lines3):
        s = (edges[2 * i : 2 * i + 2] - line.point) @ line.direction
        out.append(line.point + s[:, None] * line.direction)
    return out


def _light_planes(rig: StereoRig, cross: Cross, lines3: list[Line3D], plane: FacePlane, segments: list[np.ndarray],
                  online: tuple[LaserPlane, ...], cfg: LocatorConfig, quality: dict) -> list[LightPlane | None]:
    """Each stripe's light plane from the calibration, this frame's background lines or the online estimate.

    A calibrated plane the face line does not lie in (within ``light_plane_tolerance_m``) is flagged: the
    laser moved since it was calibrated. The online estimate only fills in where the frame shows no
    background continuation: a measurement depends on its own pair, not on the ones before, where it can.
    """
    def fill(out: list[LightPlane | None], found: list[LaserPlane | None], source: str) -> list[LightPlane | None]:
        return [p if p is not None else (LightPlane(f, source) if f is not None else None)
                for p, f in zip(out, found, strict=True)]

    out: list[LightPlane | None] = [None] * len(lines3)
    if rig.laser_planes:
        out = fill(out, assign(rig.laser_planes, segments, cfg.light_plane_tolerance_m), "calibration")
        if any(p is None for p in out):
            quality["light_plane_calibration_off"] = True
    if any(p is None for p in out):
        out = fill(out, background_planes(rig, cross.candidates, cross.chosen, lines3, plane,
                                          cfg.background_min_depth_m, cfg.light_plane_tolerance_m), "frame")
    if online and any(p is None for p in out):
        out = fill(out, assign(online, segments, cfg.light_plane_tolerance_m), "online")
    return out


def _laser_circle(rig: StereoRig, images: dict[str, np.ndarray], cross: Cross, stripes: dict[str, list[Stripe]],
                  lines3: list[Line3D], plane: FacePlane, basis: np.ndarray, online: tuple[LaserPlane, ...],
                  cfg: LocatorConfig, quality: dict) -> LaserCircle:
    """Centre and radius from the stripe ends alone: each end's profile on its light plane, fitted jointly.

    Each camera turns its traced stripe pixels into 3-D points on the stripe's light plane, cut where they
    leave the part, and every end is triangulated by stereo too. When nothing can be fitted, the flat
    runs' ends (fused over both views) give a free-radius circle whose uncertainty is
    ``unmodelled_sigma_m``: nothing says the runs end at the edge.
    """
    edges = _edge_points(rig, plane, stripes["left"], stripes["right"])
    edges2 = (edges - plane.point) @ basis.T
    centre, run_radius = hyper_fit(edges2)
    inner = _run_end_points(rig, plane, basis, stripes, outer=False)
    bore = median(np.linalg.norm(inner - centre, axis=1)) if len(inner) else None
    if bore is not None and bore > cfg.max_bore_fraction * run_radius:
        bore = None  # a gap nearly as wide as the face: the stripe lost on it (a dark centre), not a bore
    traces = []
    depth = float(plane.point[2])
    for side in SIDES:
        f = float(rig.camera(side).K[0, 0])
        ends, keys = [], []
        for i in range(2):
            stripe = stripes[side][i]
            for spec in _end_specs(stripe):
                if spec.outer or bore is not None:
                    ends.append((stripe.line, spec))
                    keys.append(i)
        found = trace_ends(images[side], rig, side, ends, cfg.end_reach_m * f / depth, inside_px=cfg.end_inside_px,
                           min_height_dn=0.5 * cfg.min_stripe_height_dn, step_px=cfg.end_step_px)
        traces += [Trace(side, k, spec, *traced) for k, (_, spec), traced in zip(keys, ends, found, strict=True)]
    segments = _face_segments(lines3, edges)
    light = _light_planes(rig, cross, lines3, plane, segments, online, cfg, quality)
    quality["light_planes"] = [p.source if p is not None else None for p in light]
    directions = [line.direction for line in lines3]
    pts, extents = profile_points(rig, plane, basis, traces, [p.plane if p else None for p in light], directions,
                                  cfg.max_fillet_m, round(cfg.end_inside_px / cfg.end_step_px), cfg.end_step_px)
    fit = fit_edges(pts, extents, lines3, plane, basis, centre, run_radius - cfg.end_start_inset_m, bore,
                    max_fillet=cfg.max_fillet_m)
    if fit is not None and np.all(np.isfinite(fit.centre)) and fit.flat_radius > 0:
        sigma = min(fit.sigma, fit.radius)  # an ill-conditioned fit: nothing known beyond the face itself
        return LaserCircle(fit.centre, fit.radius, sigma, fit.end_points, fit, traces, light, pts, segments)
    return LaserCircle(centre, run_radius, cfg.unmodelled_sigma_m, edges, None, traces, light, pts, segments)


def _match_part(cfg: LocatorConfig, part: str | None, radius: float) -> tuple[str | None, str]:
    """(part name or None, how it was found: "given", "table" or "none") for a measured radius."""
    if part is not None:
        if part not in cfg.parts:
            raise LocateFailure(f"unknown part {part!r}; the table has {', '.join(cfg.parts)}")
        return part, "given"
    if not cfg.parts:
        return None, "none"
    name, model = min(cfg.parts.items(), key=lambda kv: abs(kv[1].radius - radius))
    if abs(model.radius - radius) <= cfg.part_radius_tolerance * model.radius:
        return name, "table"
    return None, "none"


def _outline_sigma(laser: LaserCircle, cfg: LocatorConfig) -> float:
    """Radial σ (m) of the outline about the laser's circle.

    Its centre's, its fillet's (which trades against the flat radius) and the outline's own spread.
    """
    fillet_sigma = laser.fit.fillet_sigma if laser.fit is not None else 0.0
    return float(np.sqrt(laser.sigma**2 + fillet_sigma**2 + cfg.rim_search_sigma_m**2))


def _plausible_parts(cfg: LocatorConfig, laser: LaserCircle, sigmas: float = 2.0) -> list[RimModel]:
    """The table's parts whose radius is within ``sigmas`` of :func:`_outline_sigma`, nearest first."""
    spread = sigmas * _outline_sigma(laser, cfg)
    near = [m for m in cfg.parts.values() if abs(m.radius - laser.radius) <= spread]
    return sorted(near, key=lambda m: abs(m.radius - laser.radius))


def _each_camera_fits(samples: list, min_samples: int = 10) -> bool:
    """Whether each camera has rim samples enough for a centre of its own."""
    return all(len(s.pixels) >= min_samples for s in samples)


def _left_right_disagreement(rig: StereoRig, samples: list, plane: FacePlane, basis: np.ndarray,
                             centre: np.ndarray, model: RimModel,
                             inliers: list[np.ndarray] | None = None) -> float:
    """Distance (m) between the centres the left and the right camera's rim samples give on their own.

    A true outline gives the same centre in both views; an arc where a shading edge was taken for the
    outline is seen differently by the two cameras and pulls their centres apart. Each camera's fit uses
    its ``inliers`` (one mask per camera) where given, else the samples its own consensus finds.
    """
    if not _each_camera_fits(samples):
        return 0.0
    own = inliers or [None] * len(samples)
    centres = [fit_rim(rig, [s], plane, basis, centre, model, fit_radius=False, outer_iterations=1,
                       inliers=mask)[0].centre for s, mask in zip(samples, own, strict=True)]
    return float(np.linalg.norm(centres[0] - centres[1]))


@dataclass
class RimOutcome:
    """The rim refinement: its fit (or None), samples, 3-D contour points and inliers.

    ``refused`` says why it was not used ("" when it was).
    """

    fit: CircleFit | None = None
    samples: list = field(default_factory=list)
    points: np.ndarray | None = None
    inliers: np.ndarray | None = None
    left_right: float | None = None
    allowed: float = 0.0  # how far the rim centre may lie from the laser's (m)
    refused: str = ""
    missing: bool = False  # the first pass found too few samples: no outline where it searched


def _rim(rig: StereoRig, images: dict[str, np.ndarray], plane: FacePlane, basis: np.ndarray, laser: LaserCircle,
         model: RimModel, table: RimModel | None, cfg: LocatorConfig, quality: dict, stages: dict[str, float],
         start: float) -> RimOutcome:
    """Refine the centre on the face outline in both images; the outcome says whether its evidence holds.

    The outline is searched around ``model`` (the table's entry when the part has one, else the laser's
    circle) and its radius is fitted. Where the part table has the part (``table``) and the fitted radius
    agrees with the entry's (``rim_table_agreement_m``), or the entry explains nearly as many outline
    samples (``rim_table_support``), the centre is fitted with the entry's radius and fillet (a known
    radius holds a partly seen outline better); an entry the part does not match (a real part a few per
    cent off) is not used. Its own evidence: enough samples, a small residual, a fitted radius within
    ``max_rim_radius_offset_m`` of the laser circle's (or ``rim_table_tolerance_m`` of a table entry's), the
    left-only and right-only centres agreeing, and the rim centre within the laser circle's uncertainty of
    the laser's.
    """
    out = RimOutcome()
    centre = laser.centre
    edges2 = (laser.end_points - plane.point) @ basis.T
    exclude = np.arctan2(edges2[:, 1] - centre[1], edges2[:, 0] - centre[0])
    opened = {side: _without_stripes(rig, side, images[side], plane, basis, centre, model.radius + 0.01)
              for side in SIDES}
    quality["rim_radius_prior"] = "none"
    # the first pass searches around the laser's circle: its centre's and its radius's (the fillet's) σ
    expected = _outline_sigma(laser, cfg)
    for k, (half_width, azimuths) in enumerate(zip(cfg.rim_half_width_px, cfg.rim_azimuths, strict=True)):
        samples = find_rim(rig, opened, plane, basis, centre, model, half_width, exclude, expected,
                           n_azimuths=azimuths, min_contrast=cfg.min_rim_contrast_dn,
                           min_gradient=cfg.min_rim_gradient_dn,
                           match_m=max(cfg.rim_match_m, cfg.rim_match_fraction * expected), unpaired=k > 0)
        out.samples = samples
        count = sum(len(s.pixels) for s in samples)
        quality["rim_samples"] = int(count)
        quality["rim_paired_samples"] = sum(int(s.paired.sum()) for s in samples)
        # the first pass's samples are all paired (agreed by both images): half as many suffice to go on
        if count < (cfg.min_rim_samples // 2 if k == 0 else cfg.min_rim_samples):
            out.refused = f"edge points missing: only {count} rim samples found in both images"
            out.missing = k == 0
            return out
        last = k == len(cfg.rim_azimuths) - 1  # earlier passes bring the centre and the radius closer
        free = quality["rim_radius_prior"] == "none"
        fit, points, inliers = fit_rim(rig, samples, plane, basis, centre, model, fit_radius=free,
                                       outer_iterations=2 if last else 1, max_offset=cfg.max_rim_radius_offset_m)
        model = RimModel(radius=model.radius + (fit.radius if free else 0.0), fillet=model.fillet)
        if k == 0 and table is None:  # the fillet the two cameras' outlines agree on best, for the later passes
            model, fit, points = _fillet_by_agreement(rig, samples, plane, basis, (fit, points), model, inliers,
                                                      free, _fillet_uncertainty(laser, model, table, cfg),
                                                      cfg.max_fillet_m)
        centre = fit.centre
        # the next pass around this fit (the first one's: paired edges only, maybe on a short arc)
        expected = np.hypot(min(np.sqrt(np.trace(fit.covariance[:2, :2])), laser.sigma), cfg.rim_search_sigma_m)
        if free:
            quality["rim_radius_m"] = model.radius  # the outline's fitted radius, whatever the table says
            if table is not None and abs(model.radius - table.radius) <= cfg.rim_table_tolerance_m:
                agrees = abs(model.radius - table.radius) <= cfg.rim_table_agreement_m
                if not agrees:  # the fit may have caught a wrong circle: does the entry explain the outline too?
                    with_table = fit_rim(rig, samples, plane, basis, centre, table, fit_radius=False,
                                         outer_iterations=1)
                    agrees = with_table[2].sum() >= cfg.rim_table_support * inliers.sum()
                if agrees:
                    model = table  # search and fit the rest with the entry
                    quality["rim_radius_prior"] = "table"
    quality["rim_fillet_m"] = model.fillet
    out.fit, out.points, out.inliers = fit, points, inliers
    stages["rim"] = _lap(start, stages)
    drift = quality["rim_radius_m"] - laser.radius
    if quality["rim_radius_prior"] == "none" and abs(drift) > cfg.max_rim_radius_offset_m and not any(
            abs(quality["rim_radius_m"] - p.radius) <= cfg.rim_table_tolerance_m for p in cfg.parts.values()):
        # each pass may move the radius that far: the passes together have followed another circle
        out.refused = (f"rim radius {1000 * quality['rim_radius_m']:.2f} mm is {1000 * abs(drift):.2f} mm off the "
                       f"laser circle's (allowed {1000 * cfg.max_rim_radius_offset_m:.1f} mm) and no part's")
        return out
    quality.update({
        "rim_inlier_fraction": float(inliers.mean()),
        "rim_rms_m": fit.rms,
        "laser_vs_rim_m": float(np.linalg.norm(laser.centre - fit.centre)),
        "rim_sigma_m": float(np.sqrt(np.trace(fit.covariance[:2, :2]))),
        "rim_model_sigma_m": _fillet_sensitivity(rig, samples, plane, basis, fit, model, inliers, free,
                                                 _fillet_uncertainty(laser, model, table, cfg)),
    })
    if not np.isfinite(quality["rim_sigma_m"]):
        out.refused = "rim seen on too short an arc: its centre is not determined"
        return out
    if fit.rms > cfg.max_rim_rms_m:
        out.refused = f"rim not found reliably: residual {1000 * fit.rms:.2f} mm RMS"
        return out
    out.left_right = _left_right_disagreement(rig, samples, plane, basis, fit.centre, model)
    quality["rim_left_right_m"] = out.left_right
    stages["rim_check"] = _lap(start, stages)
    # the centre's σ: its arcs' scatter, the edge model's fillet, half the cameras' disagreement
    quality["rim_sigma_m"] = float(np.sqrt(quality["rim_sigma_m"] ** 2 + quality["rim_model_sigma_m"] ** 2
                                           + (out.left_right / 2) ** 2))
    if out.left_right > cfg.max_rim_left_right_m:
        out.refused = (f"rim inconsistent between the cameras: their centres differ by {1000 * out.left_right:.2f} mm "
                       "(part of the face outline is not visible)")
        return out
    partial = quality["rim_inlier_fraction"] < cfg.min_rim_consistent_fraction  # it must agree the more closely
    if partial and not _laser_confirms(laser, cfg):
        out.refused = (f"rim partly inconsistent ({100 * quality['rim_inlier_fraction']:.0f}% of its samples agree) "
                       "and the laser centre too uncertain to confirm it")
        return out
    sigmas = cfg.partial_rim_agreement_sigmas if partial else cfg.rim_agreement_sigmas
    allowed = sigmas * np.hypot(laser.sigma, quality["rim_sigma_m"]) + cfg.rim_agreement_floor_m
    out.allowed = float(allowed)
    if quality["laser_vs_rim_m"] > allowed:
        out.refused = (f"rim and laser disagree: centres {1000 * quality['laser_vs_rim_m']:.2f} mm apart "
                       f"(allowed {1000 * allowed:.2f} mm)")
    return out


def _fillet_uncertainty(laser: LaserCircle, model: RimModel, table: RimModel | None, cfg: LocatorConfig) -> float:
    """σ (m) of the fillet the outline's edge model assumes: the laser fit's where the stripes showed it.

    A sharp fit says the stripes did not show a fillet, not that there is none: ``rim_fillet_uncertainty_m``
    then, and for a table entry's fillet too (a real part's edge varies).
    """
    if model is table or laser.fit is None or laser.fit.sharp:
        return cfg.rim_fillet_uncertainty_m
    return max(laser.fit.fillet_sigma, cfg.min_fillet_sigma_m)


def _fillet_by_agreement(rig: StereoRig, samples: list, plane: FacePlane, basis: np.ndarray,
                         fitted: tuple[CircleFit, np.ndarray], model: RimModel, inliers: np.ndarray,
                         fit_radius: bool, uncertainty: float, max_fillet: float, span: float = 2.0,
                         count: int = 7) -> tuple[RimModel, CircleFit, np.ndarray]:
    """The edge model whose fillet (within ``span`` σ of the model's) makes the cameras' outlines agree best.

    The two cameras see the rounded edge's contour from different angles: with the wrong fillet, their
    own centres part. Their distance is evaluated at ``count`` fillets across the span and its minimum
    refined by a parabola. ``fitted`` is the fit with the model's fillet and its 3-D contour points.
    Returns the model (its radius refitted with ``fit_radius``), the fit and the points.
    """
    fit, points = fitted
    lo, hi = max(model.fillet - span * uncertainty, 0.0), min(model.fillet + span * uncertainty, max_fillet)
    if hi - lo < 1e-5:
        return model, fit, points
    fillets = np.linspace(lo, hi, count)
    # each camera's samples chosen once, with the model's fillet: the scores then differ by the fillet alone
    # (a consensus searched again at each fillet picks other samples, and its noise would choose the fillet)
    own = [fit_rim(rig, [s], plane, basis, fit.centre, model, fit_radius=False, outer_iterations=1)[2]
           for s in samples] if _each_camera_fits(samples) else None
    scores = np.array([_left_right_disagreement(rig, samples, plane, basis, fit.centre, RimModel(model.radius, f),
                                                own) for f in fillets])
    k = int(np.clip(np.argmin(scores), 1, count - 2))
    a, b, c = scores[k - 1 : k + 2]
    curvature = a - 2 * b + c
    shift = 0.5 * (a - c) / curvature if curvature > 0 else float(np.argmin(scores) - k)
    best = float(np.interp(k + np.clip(shift, -1.0, 1.0), np.arange(count), fillets))
    chosen = RimModel(model.radius, best)
    refit, points, _ = fit_rim(rig, samples, plane, basis, fit.centre, chosen, fit_radius=fit_radius,
                               outer_iterations=2, inliers=inliers)
    return RimModel(model.radius + (refit.radius if fit_radius else 0.0), best), refit, points


def _fillet_sensitivity(rig: StereoRig, samples: list, plane: FacePlane, basis: np.ndarray, fit: CircleFit,
                        model: RimModel, inliers: np.ndarray, fit_radius: bool, uncertainty: float) -> float:
    """How far (m) the rim centre moves when the edge model's fillet is ``uncertainty`` off (its σ).

    The outline is the rounded edge's contour, seen at a height below the face that the fillet sets and a
    camera's viewing angle varies around the rim: a wrong fillet moves the centre.
    """
    low, high = max(model.fillet - uncertainty, 0.0), model.fillet + uncertainty
    centres = [fit_rim(rig, samples, plane, basis, fit.centre, RimModel(model.radius, f), fit_radius=fit_radius,
                       outer_iterations=1, inliers=inliers)[0].centre for f in (low, high)]
    return float(np.linalg.norm(centres[1] - centres[0]) * uncertainty / (high - low))


def _laser_confirms(laser: LaserCircle, cfg: LocatorConfig) -> bool:
    """Whether the laser centre is certain enough to confirm an outline (its score above 0)."""
    return laser.sigma < cfg.max_laser_sigma_m


def _flags(quality: dict, stripes: dict[str, list[Stripe]], laser: LaserCircle, cfg: LocatorConfig) -> list[str]:
    """Warnings about a result that is still given: a caller may ask for a second look."""
    flags = []
    if quality["method"] == "laser+rim" and quality["rim_inlier_fraction"] < cfg.min_rim_consistent_fraction:
        flags.append("rim_partly_inconsistent")  # a large arc of the outline disagreed with the rest
    if quality["rim_status"].startswith("rim and laser disagree"):
        flags.append("laser_rim_disagree")
    if laser.fit is None:
        flags.append("laser_ends_unmodelled")  # the ends could not be traced in both images
    if (laser.sigma > 0.5 * cfg.max_laser_sigma_m if quality["method"] == "laser" else not _laser_confirms(laser, cfg)):
        flags.append("laser_centre_uncertain")  # under a rim: too uncertain to confirm the outline
    if max(s.saturated_fraction for side in SIDES for s in stripes[side]) > 0.5:
        flags.append("stripe_saturated")
    if quality["skew_gap_m"] > 2e-4:
        flags.append("check_stereo_calibration")  # lines 0.2 mm or more apart: extrinsics may have drifted
    if quality["part_match"] == "given" and quality.get("part_radius_m") and abs(
            quality["part_radius_m"] - quality["radius_m"]) > cfg.part_radius_tolerance * quality["part_radius_m"]:
        flags.append("part_size_mismatch")
    return flags


def _lap(start: float, stages: dict[str, float] | None = None) -> float:
    """Milliseconds since ``start`` minus the stages already booked."""
    return 1000 * (time.perf_counter() - start) - (sum(stages.values()) if stages else 0.0)


def prepare_images(rig: StereoRig, left: np.ndarray, right: np.ndarray, cfg: LocatorConfig,
                   quality: dict) -> dict[str, np.ndarray]:
    """8-bit images of the laser's channel, the right size, saturated at most ``max_saturated_fraction``."""
    depth = bit_depth(left, right)
    quality["image_bits"] = depth
    images = {side: gray8(image, side, depth, cfg.laser_channel) for side, image in zip(SIDES, (left, right),
                                                                                          strict=True)}
    for side in SIDES:
        try:
            rig.check_image_size(side, images[side].shape, image=f"the {side} image")
        except CalibrationError as err:
            raise LocateFailure(f"images not matching the calibration size: {err}") from None
        saturated = np.count_nonzero(images[side] == 255) / images[side].size
        quality[f"saturated_fraction_{side}"] = saturated
        if saturated > cfg.max_saturated_fraction:
            raise LocateFailure(f"saturated image: {100 * saturated:.0f}% of the {side} image at 255")
    return images


def warm_up() -> float:
    """Compile (or load from numba's cache) the locator's kernels before its first pair; the seconds it took.

    Some tens of seconds after an install or an edit of the locator, a fraction of a second after that.
    """
    return compile_all()


def locate(rig: StereoRig, left: np.ndarray, right: np.ndarray, config: LocatorConfig | None = None,
           part: str | None = None, light_planes: tuple[LaserPlane, ...] = ()) -> LocateResult:
    """Measure the end face in a stereo pair; ``part`` names the expected part-table entry.

    ``light_planes`` are the laser's planes refined online (:class:`OnlineLightPlanes`); the rig's
    calibrated ones (``rig.laser_planes``) and this pair's own come first.

    Without ``part`` the part is the table entry nearest the measured radius, or none. The laser alone
    gives the plane, the normal and a face circle; the rim refines the centre only when its own evidence
    holds (``quality.method``: ``"laser"`` or ``"laser+rim"``).
    """
    cfg = config or LocatorConfig()
    start = time.perf_counter()
    debug: dict = {}
    quality: dict = {}
    stages: dict[str, float] = {}
    debug["stage_ms"] = quality["stage_ms"] = stages
    try:
        images = prepare_images(rig, left, right, cfg, quality)
        stages["checks"] = _lap(start)
        cross = find_cross(rig, images, cfg)
        stripes = cross.stripes
        debug["stripes"] = stripes
        stages["stripes"] = _lap(start, stages)
        lines3, plane = match_stripes(rig, stripes["left"], stripes["right"])
        stripes = seen_by_both(rig, stripes, lines3, cfg.run_overlap_tolerance_m,
                               cfg.stripe_end_trim_px / float(rig.left.K[0, 0]))
        lines3, plane = match_stripes(rig, stripes["left"], stripes["right"])
        debug["stripes"], debug["lines3"] = stripes, lines3
        quality.update({
            "skew_gap_m": plane.skew_gap,
            "plane_angles_deg": [line.plane_angle_deg for line in lines3],
            "epipolar_angles_deg": [epipolar_angle_deg(rig, s) for s in stripes["left"]],
            "stripe_rms_px": [s.rms_px for side in SIDES for s in stripes[side]],
            "stripe_samples": [len(s.pixels) for side in SIDES for s in stripes[side]],
        })
        if min(quality["epipolar_angles_deg"]) < cfg.min_epipolar_angle_deg:
            raise LocateFailure(f"degenerate stripe: a stripe lies within {min(quality['epipolar_angles_deg']):.1f}° "
                                "of the epipolar direction; turn the laser cross (about 45° to the baseline)")
        if plane.skew_gap > cfg.max_skew_gap_m:
            raise LocateFailure(f"lines not coplanar: the two stripe lines pass {1000 * plane.skew_gap:.2f} mm apart")
        debug["plane"] = plane
        basis = plane_basis(plane.normal)
        laser = _laser_circle(rig, images, cross, stripes, lines3, plane, basis, light_planes, cfg, quality)
        debug["laser"], debug["edge_points"] = laser, laser.end_points
        debug["traces"] = laser.traces
        laser_position = plane.point + laser.centre @ basis
        debug["laser_position"] = laser_position
        if not cfg.min_radius_m <= laser.radius <= cfg.max_radius_m:
            if lone_stripe_depth(rig, cross.candidates, cfg) < laser_position[2] - cfg.same_surface_depth_m:
                raise LocateFailure(LONE_STRIPE)
            raise LocateFailure(f"no part under the laser: the stripes' ends lie on a circle of radius "
                                f"{1000 * laser.radius:.1f} mm, outside {1000 * cfg.min_radius_m:.0f}-"
                                f"{1000 * cfg.max_radius_m:.0f} mm")
        if not cfg.min_distance_m <= laser_position[2] <= cfg.max_distance_m:
            raise LocateFailure(f"outside detection range: face at {laser_position[2]:.3f} m, range "
                                f"{cfg.min_distance_m}-{cfg.max_distance_m} m")
        tilt = float(np.degrees(np.arccos(np.clip(-plane.normal @ rig.viewing_axis(), -1.0, 1.0))))
        if tilt > cfg.max_tilt_deg:
            raise LocateFailure(f"outside detection range: face tilted {tilt:.1f}° (limit {cfg.max_tilt_deg}°)")
        name, match = _match_part(cfg, part, laser.radius)
        fillet = laser.fit.fillet if laser.fit is not None else 0.0
        quality.update({
            "tilt_deg": tilt,
            "laser_sigma_m": laser.sigma,
            "laser_radius_m": laser.radius,
            "fillet_m": fillet,
            "bore_radius_m": laser.fit.bore_radius if laser.fit is not None else None,
            "edge_fit_points": laser.fit.points if laser.fit is not None else 0,
            "laser_circle_rms_m": laser.fit.rms if laser.fit is not None else None,
            "part_match": match,
            "part_radius_m": cfg.parts[name].radius if name else None,
            "rim_samples": 0, "rim_inlier_fraction": None, "rim_rms_m": None, "laser_vs_rim_m": None,
            "rim_sigma_m": None, "rim_left_right_m": None,
        })
        stages["plane"] = _lap(start, stages)
        table = cfg.parts[name] if name else None
        rim = _rim(rig, images, plane, basis, laser, table or RimModel(radius=laser.radius, fillet=fillet), table,
                   cfg, quality, stages, start)
        if rim.missing and table is None:  # an unobserved fillet can leave the laser's radius millimetres off:
            first = dict(quality)  # the outline may lie at a part's radius within its σ
            for entry in _plausible_parts(cfg, laser):
                again = _rim(rig, images, plane, basis, laser, entry, entry, cfg, quality, stages, start)
                if not again.missing:
                    rim = again
                    break
            else:  # nowhere: the answer says what the laser's circle found
                quality.update(first)
        debug["rim"] = rim.samples
        if rim.fit is not None:
            debug["rim_points"], debug["rim_inliers"] = rim.points, rim.inliers
        if rim.refused or rim.fit is None:
            quality["method"], quality["rim_status"] = "laser", rim.refused
            centre, radius, sigma = laser.centre, laser.radius, laser.sigma
            score = float(np.clip(1.0 - laser.sigma / cfg.max_laser_sigma_m, 0.0, 1.0)) * cfg.laser_only_score
        else:
            quality["method"], quality["rim_status"] = "laser+rim", "used"
            centre, sigma, radius = rim.fit.centre, quality["rim_sigma_m"], quality["rim_radius_m"]
            # its σ holds the residual, the edge model and the cameras' disagreement
            score = float(np.clip(1.0 - sigma / cfg.max_laser_sigma_m, 0.0, 1.0)
                          * np.clip(1.0 - (quality["laser_vs_rim_m"] / rim.allowed) ** 2, 0.0, 1.0))
            # an outline neither the laser nor the two cameras' agreement confirms: a caller should look again
            if not _laser_confirms(laser, cfg) and quality["rim_paired_samples"] < cfg.min_rim_samples:
                score = min(score, cfg.unconfirmed_rim_score)
            if match == "none":  # the outline's radius is the better measure of which part this is
                name, match = _match_part(cfg, part, radius)
                quality["part_match"] = match
                quality["part_radius_m"] = cfg.parts[name].radius if name else None
        quality.update({"radius_m": radius, "centre_sigma_m": sigma})
        quality["flags"] = _flags(quality, stripes, laser, cfg)
        quality["score"] = score
        result = LocateResult(ok=True, position=plane.point + centre @ basis, normal=plane.normal, radius=radius,
                              part=name, edge_points=laser.end_points, quality=quality, debug=debug)
    except LocateFailure as err:
        reason = str(err)
        worst = max(quality.get("saturated_fraction_left", 0.0), quality.get("saturated_fraction_right", 0.0))
        if worst > cfg.saturation_hint_fraction:
            reason += f" ({100 * worst:.1f}% of the pixels are saturated: reduce the exposure)"
        result = LocateResult(ok=False, error=reason, quality=quality, debug=debug)
    result.time_ms = 1000 * (time.perf_counter() - start)
    return result

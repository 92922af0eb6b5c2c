"""The locator pipeline: a calibrated stereo pair of a laser-lit end face in, face centre and normal out.

Stages (one module each): stripe extraction (``stripes``) → robust 2-D lines on normalised coordinates
(``lines``) → spatial-line stereo matching and the face plane (``spatial``) → laser edge points and an
initial circle (``circle``) → the rim in both images under the rounded-edge model (``rim``).
Every failure returns ``ok=False`` with a reason; nothing raises for bad input.
All results are in the left camera optical frame, metres.
"""

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from cyl_locator.calibration import CalibrationError, StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.locate.circle import geometric_fit, hyper_fit, plane_basis
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.lines import Line2D, face_segments, ransac_line, refine
from cyl_locator.locate.rim import RimModel, find_rim, fit_rim
from cyl_locator.locate.spatial import FacePlane, Line3D, backprojected_plane, face_plane, intersect_planes
from cyl_locator.locate.stripes import clip_to_image, coarse_lines, stripe_samples

_STRIPE_REMOVAL = np.ones((7, 7), np.uint8)  # rectangular: separable, fast
FRAME_ID = "left_camera_optical_frame"


class LocateFailure(Exception):  # noqa: N818 (a failure is an outcome, not an error)
    """A measurement that cannot be trusted; the message says why."""


@dataclass
class Stripe:
    """One laser stripe in one image: its flat-face samples, line (normalised coords) and end pixels."""

    pixels: np.ndarray
    line: Line2D
    ends: np.ndarray
    rms_px: float
    saturated_fraction: float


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


def gray8(image: np.ndarray, name: str = "the") -> np.ndarray:
    """An 8-bit grey image of a mono or BGR, 8- or 16-bit image (16-bit: the high byte); LocateFailure if unusable."""
    if image is None or image.size == 0:
        raise LocateFailure(f"{name} image is empty or unreadable")
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8:
        raise LocateFailure(f"{name} image has unsupported type {image.dtype}")
    return image


def _extract_stripe(rig: StereoRig, side: str, image: np.ndarray,
                    coarse: tuple[np.ndarray, np.ndarray], junction: np.ndarray | None,
                    cfg: LocatorConfig) -> Stripe:
    """Two passes along one coarse line: pixel-space line, then the fitted line through the distortion."""
    cam = rig.camera(side)
    f = float(cam.K[0, 0])
    point, direction = coarse
    s0, s1 = clip_to_image(point, direction, cam.width, cam.height, margin=cfg.stripe_half_width_px + 4)
    if s1 <= s0:
        raise LocateFailure(f"{side} image: a laser line lies outside the image")
    s = np.arange(s0, s1, cfg.coarse_step_px)
    pts = point + s[:, None] * direction
    normal = np.tile([-direction[1], direction[0]], (len(pts), 1))
    if junction is not None:
        far = np.linalg.norm(pts - junction, axis=1) > cfg.junction_exclusion_px
        pts, normal = pts[far], normal[far]
    first = stripe_samples(image, pts, normal, cfg.stripe_half_width_px + 4, cfg.min_stripe_height_dn)
    if len(first.pixels) < cfg.min_stripe_samples * cfg.sample_step_px / cfg.coarse_step_px:
        raise LocateFailure(f"{side} image: laser line too weak ({len(first.pixels)} stripe samples)")
    xy = cam.normalised(first.pixels)
    threshold = cfg.line_threshold_px / f
    inl = ransac_line(xy, first.strength, threshold)
    line, inl = refine(xy, first.strength, inl, threshold)
    coarse_run = face_segments(line.position(xy), inl, cfg.max_gap_px / f,
                               max(2, round(cfg.min_segment_samples * cfg.sample_step_px / cfg.coarse_step_px)))
    if not coarse_run.any():
        raise LocateFailure(f"{side} image: no straight stripe segment on the laser line")

    # second pass: follow the fitted line through the lens distortion, over the face segment found
    pos = line.position(xy[coarse_run])
    margin = (cfg.coarse_step_px + cfg.stripe_extent_margin_px) / f
    u = np.arange(pos.min() - margin, pos.max() + margin, cfg.sample_step_px / f)
    on_line = line.point + u[:, None] * line.direction
    px = cam.pixels(on_line)
    tangent = np.gradient(px, axis=0)  # samples are dense: neighbour differences follow the distortion
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    inside = np.all((px >= cfg.stripe_half_width_px + 2) & (px <= [cam.width - cfg.stripe_half_width_px - 3,
                                                                    cam.height - cfg.stripe_half_width_px - 3]), axis=1)
    if junction is not None:
        inside &= np.linalg.norm(px - junction, axis=1) > cfg.junction_exclusion_px
    fine = stripe_samples(image, px[inside], normal[inside], cfg.stripe_half_width_px, cfg.min_stripe_height_dn)
    xy = cam.normalised(fine.pixels)
    line, inl = refine(xy, fine.strength, np.abs(line.distance(xy)) < threshold, threshold)
    run, core = face_segments(line.position(xy), inl, cfg.max_gap_px / f, cfg.min_segment_samples,
                              trim=cfg.stripe_end_trim_px / f)
    if core.sum() < cfg.min_stripe_samples:
        raise LocateFailure(f"{side} image: no straight flat-face stripe segment ({int(core.sum())} samples)")
    line, _ = refine(xy[core], fine.strength[core], np.ones(int(core.sum()), bool), threshold, rounds=0)
    pos = line.position(xy[run])
    ends_xy = line.point + np.array([pos.min(), pos.max()])[:, None] * line.direction
    rms = float(np.sqrt(np.mean(line.distance(xy[core]) ** 2)) * f)
    return Stripe(pixels=fine.pixels[run], line=line, ends=cam.pixels(ends_xy), rms_px=rms,
                  saturated_fraction=float(fine.saturated[core].mean()))


def _crossing(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
    """Pixel where two coarse lines cross (None when parallel)."""
    A = np.stack([a[1], -b[1]], axis=1)
    if abs(np.linalg.det(A)) < 1e-9:
        return None
    s = np.linalg.solve(A, b[0] - a[0])
    return a[0] + s[0] * a[1]


def _stripes(rig: StereoRig, side: str, image: np.ndarray, cfg: LocatorConfig) -> list[Stripe]:
    lines = coarse_lines(image)
    if not lines:
        raise LocateFailure(f"no laser found in the {side} image")
    if len(lines) < 2:
        raise LocateFailure(f"one laser line only in the {side} image: the cross needs both lines")
    junction = _crossing(lines[0], lines[1])
    found, reasons = [], []
    for coarse in lines:
        try:
            found.append(_extract_stripe(rig, side, image, coarse, junction, cfg))
        except LocateFailure as err:
            reasons.append(str(err))
    if not found:
        raise LocateFailure(f"no laser found in the {side} image ({reasons[0]})")
    if len(found) < 2:
        raise LocateFailure(f"one laser line only in the {side} image ({reasons[0]})")
    return found


def _match(rig: StereoRig, left: list[Stripe], right: list[Stripe]) -> tuple[list[Line3D], FacePlane, list[int]]:
    """Pair left and right stripes by their image directions, then make the 3-D lines and the face plane.

    (Both pairings meet at the cross junction, so coplanarity cannot tell them apart; the directions of
    one stripe in the two images differ by a few degrees, the two stripes by about 90°.)
    """
    def alignment(order: list[int]) -> float:
        return sum(abs(left[i].line.direction @ right[order[i]].line.direction) for i in range(2))

    order = max(([0, 1], [1, 0]), key=alignment)
    lines3 = [intersect_planes(backprojected_plane(rig, "left", left[i].line.homogeneous),
                               backprojected_plane(rig, "right", right[order[i]].line.homogeneous))
              for i in range(2)]
    if not all(np.all(np.isfinite(x.point)) for x in lines3):
        raise LocateFailure("degenerate stripe: a stripe's left and right planes coincide (stripe along the "
                            "epipolar lines); turn the laser cross about 45° to the baseline")
    return lines3, face_plane(lines3[0], lines3[1]), order


def _edge_points(rig: StereoRig, plane: FacePlane, left: list[Stripe], right: list[Stripe],
                 order: list[int]) -> np.ndarray:
    """Flat-face end points of each stripe, back-projected onto the plane and fused over both views."""
    points = []
    for i in range(2):
        ends = {}
        for side, stripe in (("left", left[i]), ("right", right[order[i]])):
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


def _choose_part(cfg: LocatorConfig, part: str | None, laser_radius: float) -> tuple[str | None, RimModel]:
    if part is not None:
        if part not in cfg.parts:
            raise LocateFailure(f"unknown part {part!r}; the table has {', '.join(cfg.parts)}")
        return part, cfg.parts[part]
    name, model = min(cfg.parts.items(), key=lambda kv: abs(kv[1].radius - kv[1].fillet / 2 - laser_radius))
    if abs(model.radius - model.fillet / 2 - laser_radius) > cfg.part_radius_tolerance * model.radius:
        radii = ", ".join(f"{1000 * m.radius:.0f}" for m in cfg.parts.values())
        raise LocateFailure(f"no part under the laser: the stripes' extent (radius {1000 * laser_radius:.1f} mm) "
                            f"matches no part in the table ({radii} mm)")
    return name, model


def _left_right_disagreement(rig: StereoRig, samples: list, plane: FacePlane, basis: np.ndarray,
                             centre: np.ndarray, model: RimModel) -> float:
    """Distance (m) between the centres the left and the right camera's rim samples give on their own.

    A true outline gives the same centre in both views; an arc where a shading edge was taken for the
    outline is seen differently by the two cameras and pulls their centres apart.
    """
    if any(len(s.pixels) < 10 for s in samples):
        return 0.0
    centres = [fit_rim(rig, [s], plane, basis, centre, model, fit_radius=False, outer_iterations=1)[0].centre
               for s in samples]
    return float(np.linalg.norm(centres[0] - centres[1]))


def _flags(quality: dict, stripes: dict[str, list[Stripe]]) -> list[str]:
    """Warnings about a result that is still given: a caller may ask for a second look."""
    flags = []
    if quality["rim_inlier_fraction"] < 0.4:
        flags.append("rim_partly_inconsistent")  # a large arc of the outline disagreed with the rest
    if quality["laser_vs_rim_m"] > 0.0015:
        flags.append("laser_rim_disagree")
    if max(s.saturated_fraction for side in SIDES for s in stripes[side]) > 0.5:
        flags.append("stripe_saturated")
    if quality["skew_gap_m"] > 2e-4:
        flags.append("check_stereo_calibration")  # lines 0.2 mm or more apart: extrinsics may have drifted
    return flags


def _lap(start: float, stages: dict[str, float] | None = None) -> float:
    """Milliseconds since ``start`` minus the stages already booked."""
    return 1000 * (time.perf_counter() - start) - (sum(stages.values()) if stages else 0.0)


def locate(rig: StereoRig, left: np.ndarray, right: np.ndarray, config: LocatorConfig | None = None,
           part: str | None = None) -> LocateResult:
    """Measure the end face in a stereo pair; ``part`` fixes the part-table entry (else by radius)."""
    cfg = config or LocatorConfig()
    start = time.perf_counter()
    debug: dict = {}
    quality: dict = {}
    stages: dict[str, float] = {}
    debug["stage_ms"] = quality["stage_ms"] = stages
    try:
        images = {"left": gray8(left, "left"), "right": gray8(right, "right")}
        for side in SIDES:
            try:
                rig.check_image_size(side, images[side].shape, image=f"the {side} image")
            except CalibrationError as err:
                raise LocateFailure(f"images not matching the calibration size: {err}") from None
            saturated = np.count_nonzero(images[side] == 255) / images[side].size
            quality[f"saturated_fraction_{side}"] = saturated
            if saturated > cfg.max_saturated_fraction:
                raise LocateFailure(f"saturated image: {100 * saturated:.0f}% of the {side} image at 255")
        stages["checks"] = _lap(start)
        stripes = {side: _stripes(rig, side, images[side], cfg) for side in SIDES}
        debug["stripes"] = stripes
        stages["stripes"] = _lap(start, stages)
        lines3, plane, order = _match(rig, stripes["left"], stripes["right"])
        quality.update({
            "skew_gap_m": plane.skew_gap,
            "plane_angles_deg": [line.plane_angle_deg for line in lines3],
            "stripe_rms_px": [s.rms_px for side in SIDES for s in stripes[side]],
            "stripe_samples": [len(s.pixels) for side in SIDES for s in stripes[side]],
        })
        if min(quality["plane_angles_deg"]) < cfg.min_plane_angle_deg:
            raise LocateFailure(f"degenerate stripe: a stripe lies within {min(quality['plane_angles_deg']):.1f}° "
                                "of the epipolar direction; turn the laser cross (about 45° to the baseline)")
        if plane.skew_gap > cfg.max_skew_gap_m:
            raise LocateFailure(f"lines not coplanar: the two stripe lines pass {1000 * plane.skew_gap:.2f} mm apart")
        debug["plane"] = plane
        basis = plane_basis(plane.normal)
        edges = _edge_points(rig, plane, stripes["left"], stripes["right"], order)
        debug["edge_points"] = edges
        edges2 = (edges - plane.point) @ basis.T
        laser_centre, laser_radius = hyper_fit(edges2)
        name, model = _choose_part(cfg, part, laser_radius)
        laser_fit = geometric_fit(edges2, laser_centre, model.radius - model.fillet / 2, fit_radius=False,
                                  huber=np.inf, iterations=5)
        centre = laser_fit.centre
        laser_position = plane.point + centre @ basis
        if not cfg.min_distance_m <= laser_position[2] <= cfg.max_distance_m:
            raise LocateFailure(f"outside detection range: face at {laser_position[2]:.3f} m, range "
                                f"{cfg.min_distance_m}-{cfg.max_distance_m} m")
        tilt = float(np.degrees(np.arccos(np.clip(-plane.normal @ rig.viewing_axis(), -1.0, 1.0))))
        if tilt > cfg.max_tilt_deg:
            raise LocateFailure(f"outside detection range: face tilted {tilt:.1f}° (limit {cfg.max_tilt_deg}°)")
        stages["plane"] = _lap(start, stages)
        exclude = np.arctan2(edges2[:, 1] - centre[1], edges2[:, 0] - centre[0])
        reach = model.radius + 0.01
        opened = {side: _without_stripes(rig, side, images[side], plane, basis, centre, reach) for side in SIDES}
        fit = None
        for k, (half_width, azimuths) in enumerate(zip(cfg.rim_half_width_px, cfg.rim_azimuths, strict=True)):
            samples = find_rim(rig, opened, plane, basis, centre, model, half_width, exclude,
                               n_azimuths=azimuths, min_contrast=cfg.min_rim_contrast_dn,
                               min_gradient=cfg.min_rim_gradient_dn)
            count = sum(len(s.pixels) for s in samples)
            if count < cfg.min_rim_samples:
                raise LocateFailure(f"edge points missing: only {count} rim samples found in both images")
            last = k == len(cfg.rim_azimuths) - 1  # earlier passes only bring the centre closer
            fit, rim3, rim_inliers = fit_rim(rig, samples, plane, basis, centre, model, fit_radius=False,
                                             outer_iterations=2 if last else 1)
            centre = fit.centre
        debug["rim"] = samples
        stages["rim"] = _lap(start, stages)
        debug["rim_points"] = rim3
        debug["rim_inliers"] = rim_inliers
        quality.update({
            "rim_samples": int(sum(len(s.pixels) for s in samples)),
            "rim_inlier_fraction": float(rim_inliers.mean()),
            "rim_rms_m": fit.rms,
            "laser_circle_rms_m": laser_fit.rms,
            "laser_vs_rim_m": float(np.linalg.norm(laser_fit.centre - fit.centre)),
            "centre_sigma_m": float(np.sqrt(np.trace(fit.covariance[:2, :2]))),
            "tilt_deg": tilt,
        })
        if fit.rms > cfg.max_rim_rms_m:
            raise LocateFailure(f"rim not found reliably: residual {1000 * fit.rms:.2f} mm RMS")
        split = _left_right_disagreement(rig, samples, plane, basis, fit.centre, model)
        quality["rim_left_right_m"] = split
        stages["rim_check"] = _lap(start, stages)
        if split > cfg.max_rim_left_right_m:
            raise LocateFailure(f"rim inconsistent between the cameras: their centres differ by {1000 * split:.2f} mm "
                                "(part of the face outline is not visible; light the rim more evenly)")
        position = plane.point + fit.centre @ basis
        quality["flags"] = _flags(quality, stripes)
        quality["score"] = float(np.clip(1.0 - fit.rms / cfg.max_rim_rms_m, 0.0, 1.0)
                                 * np.clip(1.0 - split / cfg.max_rim_left_right_m, 0.0, 1.0))
        result = LocateResult(ok=True, position=position, normal=plane.normal, radius=model.radius, part=name,
                              edge_points=edges, quality=quality, debug=debug)
    except LocateFailure as err:
        reason = str(err)
        worst = max(quality.get("saturated_fraction_left", 0.0), quality.get("saturated_fraction_right", 0.0))
        if worst > cfg.saturation_hint_fraction:
            reason += f" ({100 * worst:.1f}% of the pixels are saturated: reduce the exposure)"
        result = LocateResult(ok=False, error=reason, quality=quality, debug=debug)
    result.time_ms = 1000 * (time.perf_counter() - start)
    return result

"""Locator settings (pixels, DN, metres, degrees as named) and the part table it matches against."""

from dataclasses import dataclass, field
from pathlib import Path

from cyl_locator.locate.rim import RimModel
from cyl_locator.parts import load_parts

LASER_CHANNELS = ("gray", "red", "green", "blue")  # laser_channel's choices


def load_part_models(path: str | Path | None = None) -> dict[str, RimModel]:
    """Rim models (outer radius, fillet radius) of the parts in the part table (``config/parts.yaml``)."""
    return {name: RimModel(radius=p.radius, fillet=p.fillet_radius) for name, p in load_parts(path).items()}


@dataclass
class LocatorConfig:
    """Thresholds of the pipeline stages; the defaults suit a 1280x960 rig at 0.25-0.48 m."""

    laser_channel: str = "gray"             # of a colour image, what the stripes are measured on: its grey
                                            # (luminance) or the laser's own colour channel; mono: as it is
    min_stripe_height_dn: float = 18.0      # stripe peak above the local background
    min_relative_stripe_height: float = 0.3  # ... and at least this share of the stripe's typical (upper
                                            # quartile) height on the face: fainter ridges along it are texture
    stripe_half_width_px: float = 6.0       # half width of the profiles across a stripe (fine pass)
    sample_step_px: float = 1.0             # spacing of profiles along a stripe (fine pass)
    coarse_step_px: float = 6.0             # spacing in the first pass along the coarse line
    stripe_extent_margin_px: float = 30.0   # the fine pass reaches this far beyond the coarse face segment
    stripe_end_trim_px: float = 10.0        # line fits leave out this much at each end of a face segment
    line_threshold_px: float = 0.7          # inlier distance from a stripe's line (line fits)
    run_threshold_px: float = 1.5           # ... (the flat runs: where the stripe leaves the face)
    junction_exclusion_px: float = 14.0     # ignore stripe samples this close to the cross junction
    run_overlap_tolerance_m: float = 0.0015  # flat runs are cut to what both cameras see, this much beyond
    max_gap_px: float = 40.0                # longest gap inside one flat-face stripe segment
    min_stripe_samples: int = 30            # samples a flat-face stripe needs in all
    min_segment_samples: int = 8            # samples a run of a stripe needs to count as on the face
    min_cross_angle_deg: float = 20.0       # the cross's two lines differ at least this much in direction
    max_coarse_gap_m: float = 0.003         # candidate 3-D lines of the cross this close count as one face
    min_candidate_samples: int = 16         # a laser line has at least this many samples coarse_step_px apart
    candidate_separation_px: float = 2.0    # a second line along a coarse line lies this far from the first
    min_stripe_overlap: float = 0.4         # left and right samples of a stripe cover the same stretch (IoU)
    junction_margin_px: float = 20.0        # both stripes of the cross reach (nearly) to where they cross
    min_cross_strength: float = 0.25        # the cross: nearest coplanar pair this bright per sample (of the best)
    same_surface_depth_m: float = 0.005     # ... of the crosses this much farther, the strongest (one face)
    min_epipolar_angle_deg: float = 8.0     # a stripe this close to the epipolar lines (left image): degenerate
    max_skew_gap_m: float = 0.002           # 3-D stripe lines farther apart than this are not one face
    min_distance_m: float = 0.25            # detection range: face centre depth (left optical z)
    max_distance_m: float = 0.48
    max_tilt_deg: float = 20.0              # face normal vs the rig's viewing axis
    max_saturated_fraction: float = 0.15    # of all pixels at 255 in either image: refuse
    saturation_hint_fraction: float = 0.02  # above this, failures say the image is overexposed
    rim_half_width_px: tuple[float, ...] = (16.0, 16.0, 5.0)  # profile half widths of the rim passes
    rim_azimuths: tuple[int, ...] = (120, 120, 240)  # profiles around the rim in each pass
    rim_search_sigma_m: float = 0.0005     # the outline's radial spread about the circle a pass searches
    # around (the laser's, then the previous pass's fit), beyond that circle's σ
    rim_match_m: float = 0.0003             # a left and a right edge are the same outline within this radius,
    rim_match_fraction: float = 0.25        # or this share of the searched circle's σ (a rough circle maps the
    # outline to different radii in the two cameras)
    rim_fillet_uncertainty_m: float = 0.001  # σ of the outline model's fillet where the stripes did not show it
    min_fillet_sigma_m: float = 0.0002      # ... and at least this where they did
    min_rim_contrast_dn: float = 6.0        # step across a rim sample
    min_rim_gradient_dn: float = 3.0        # DN per pixel at a rim sample
    min_rim_samples: int = 40
    max_rim_rms_m: float = 0.0004
    max_rim_left_right_m: float = 0.0006    # left-only and right-only rim centres farther apart: rim not used
    min_radius_m: float = 0.015             # a face circle outside this range is no part under the laser
    max_radius_m: float = 0.12              # (the cross on the background gives the fan's extent)
    end_inside_px: float = 16.0             # stripe ends are traced from this far inside the flat run
    end_reach_m: float = 0.010              # ... to this far beyond it (on the face)
    end_step_px: float = 1.0                # spacing of the traced profiles
    max_bore_fraction: float = 0.8          # inner run ends farther out (of the flat runs' radius) are no bore
    end_start_inset_m: float = 0.002        # the flat radius starts this far inside the flat runs' ends
    max_fillet_m: float = 0.008             # largest rounded-edge radius fitted
    light_plane_tolerance_m: float = 0.0005  # a face line lies in a light plane: its ends this close (RMS)
    background_min_depth_m: float = 0.005   # a stripe's continuation this far behind the face is on the background
    unmodelled_sigma_m: float = 0.005       # centre uncertainty where the ends cannot be traced (the runs may
                                            # stop anywhere: a label, a dark patch; measured 2-26 mm off)
    min_rim_consistent_fraction: float = 0.4  # fewer rim samples agreeing: partly inconsistent (used only
                                            # when the laser confirms it)
    unconfirmed_rim_score: float = 0.4      # a rim answer's score at most when the laser's σ is max_laser_sigma_m
    # (and fewer than min_rim_samples of its samples agreed between the cameras)
    max_laser_sigma_m: float = 0.0008       # centre uncertainty at which a score reaches 0
    laser_only_score: float = 0.8           # the score of a perfect laser-only result (the rim's: up to 1)
    rim_agreement_sigmas: float = 3.0       # the rim is used when its centre is within this many sigmas
    rim_agreement_floor_m: float = 0.0001   # ... plus this of the laser centre
    partial_rim_agreement_sigmas: float = 1.0  # a partly inconsistent rim: this many sigmas
    max_rim_radius_offset_m: float = 0.002  # the outline's radius within this of the laser's (or
    # rim_table_tolerance_m of a table part's)
    rim_table_tolerance_m: float = 0.002    # the table's radius is tried when the rim's fit is this close to it
    rim_table_agreement_m: float = 0.0003   # ... and used when the fit is this close to it
    rim_table_support: float = 0.8          # ... or it explains this share of the fit's samples
    part_radius_tolerance: float = 0.06     # relative: a measured radius this close to a table entry is that part
    parts: dict[str, RimModel] = field(default_factory=load_part_models)

    def __post_init__(self) -> None:
        if self.laser_channel not in LASER_CHANNELS:
            raise ValueError(f"laser_channel must be one of {', '.join(LASER_CHANNELS)}, got {self.laser_channel!r}")

"""Locator settings (pixels, DN, metres, degrees as named) and the part table it matches against."""

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import yaml

from cyl_locator.locate.rim import RimModel
from cyl_locator.paths import config_file


def load_part_models(path: str | Path | None = None) -> dict[str, RimModel]:
    """Rim models (outer radius, fillet radius) of the parts in ``parts.yaml``."""
    return dict(_part_models(str(path or config_file("parts.yaml"))))


@lru_cache(maxsize=8)
def _part_models(path: str) -> tuple[tuple[str, RimModel], ...]:
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    return tuple((name, RimModel(radius=float(spec["radius"]), fillet=float(spec.get("fillet_radius", 0.0))))
                 for name, spec in doc["parts"].items())


@dataclass
class LocatorConfig:
    """Thresholds of the pipeline stages; the defaults suit a 1280x960 rig at 0.25-0.48 m."""

    min_stripe_height_dn: float = 18.0      # stripe peak above the local background
    stripe_half_width_px: float = 6.0       # half width of the profiles across a stripe (fine pass)
    sample_step_px: float = 1.0             # spacing of profiles along a stripe (fine pass)
    coarse_step_px: float = 6.0             # spacing in the first pass along the coarse line
    stripe_extent_margin_px: float = 30.0   # the fine pass reaches this far beyond the coarse face segment
    stripe_end_trim_px: float = 10.0        # line fits leave out this much at each end of a face segment
    line_threshold_px: float = 0.7          # inlier distance from a stripe's line
    junction_exclusion_px: float = 14.0     # ignore stripe samples this close to the cross junction
    max_gap_px: float = 40.0                # longest gap inside one flat-face stripe segment
    min_stripe_samples: int = 30            # samples a flat-face stripe needs in all
    min_segment_samples: int = 8            # samples a run of a stripe needs to count as on the face
    min_plane_angle_deg: float = 3.0        # left/right back-projected planes closer than this: degenerate
    max_skew_gap_m: float = 0.002           # 3-D stripe lines farther apart than this are not one face
    min_distance_m: float = 0.25            # detection range: face centre depth (left optical z)
    max_distance_m: float = 0.48
    max_tilt_deg: float = 20.0              # face normal vs the rig's viewing axis
    max_saturated_fraction: float = 0.15    # of all pixels at 255 in either image: refuse
    saturation_hint_fraction: float = 0.02  # above this, failures say the image is overexposed
    rim_half_width_px: tuple[float, ...] = (16.0, 5.0)  # profile half widths of the rim passes
    rim_azimuths: tuple[int, ...] = (120, 240)  # profiles around the rim in each pass
    min_rim_contrast_dn: float = 6.0        # step across a rim sample
    min_rim_gradient_dn: float = 3.0        # DN per pixel at a rim sample
    min_rim_samples: int = 40
    max_rim_rms_m: float = 0.0004
    max_rim_left_right_m: float = 0.00025   # left-only and right-only rim centres farther apart: refuse
    part_radius_tolerance: float = 0.15     # relative, when the part is recognised by its radius
    parts: dict[str, RimModel] = field(default_factory=load_part_models)

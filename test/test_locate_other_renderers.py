"""The locator on stereo pairs no part of this package rendered, one failure class per test.

``test/data/mitsuba``: path-traced by Mitsuba 3 (bench/mitsuba_family.py: projector laser, rough plastic,
bores, the rig's distortion, speckle and noise applied afterwards). ``test/data/field``: three pairs of an
independent ray-marching renderer (its own light, speckle, lens and texture models, each family its own rig;
copied from the shared field pairs with their truth). Bounds: what the locator reaches on them with headroom
(bench/results/locator.md scores the whole families).
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate

DATA = Path(__file__).parent / "data"


def run(folder: Path):
    """The locator's answer on one pair and its errors: (result, plane (m), radial (m), normal (deg), truth)."""
    calib = folder / "stereo.yaml" if (folder / "stereo.yaml").exists() else folder.parent / "stereo.yaml"
    truth = json.loads((folder / "truth.json").read_text())
    left, right = (cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED) for side in ("left", "right"))
    result = locate(load_stereo_yaml(calib), left, right, LocatorConfig())
    if not result.ok:
        return result, None, None, None, truth
    c, n = np.array(truth.get("centre", truth.get("center"))), np.array(truth["normal"])
    e = result.position - c
    along = float(e @ n)
    angle = float(np.degrees(np.arccos(np.clip(result.normal @ n, -1.0, 1.0))))
    return result, abs(along), float(np.linalg.norm(e - along * n)), angle, truth


@pytest.mark.parametrize(("scene", "condition"), [("scene_000", "a bore, a nearly sharp edge (0.4 mm)"),
                                                  ("scene_002", "bright ambient light (0.74 of the laser), 31° cross"),
                                                  ("scene_003", "a bore over a periodic background texture"),
                                                  ("scene_005", "a bore, 28° cross, large fillet")])
def test_mitsuba_pairs_are_located_with_an_honest_sigma(scene, condition):
    result, plane, radial, angle, _ = run(DATA / "mitsuba" / scene)
    assert result.ok, (condition, result.error)
    assert plane < 0.05e-3 and angle < 0.25, (condition, plane, angle)
    sigma = result.quality["centre_sigma_m"]
    # every answer better than the published method's edge error (0.956 mm), as the families' laser-only bound
    assert radial < 0.8e-3 and radial <= 2 * sigma, (condition, radial, sigma)


def test_bright_ambient_light_leaves_the_outline_usable():
    """Mitsuba scene 002: room light at 0.74 of the laser; the outline is found and agrees with the laser."""
    result, _, radial, _, truth = run(DATA / "mitsuba" / "scene_002")
    assert result.quality["method"] == "laser+rim" and result.quality["rim_paired_samples"] >= 40, result.quality
    assert radial < 0.1e-3 and abs(result.radius - truth["radius"]) < 0.3e-3, (radial, result.radius)


def test_a_small_part_darker_than_its_background():
    """Mitsuba scene 001: a 24 mm part, its short stripes on the dark face far fainter in sum than the long
    ones on the background; the cross is the nearest coplanar pair whose stripes are bright per sample."""
    result, plane, radial, angle, truth = run(DATA / "mitsuba" / "scene_001")
    assert result.ok, result.error
    # short stripes: the normal is less sure than on a large face
    assert plane < 0.1e-3 and angle < 0.5 and radial < 0.1e-3 and radial <= 2 * result.quality["centre_sigma_m"]
    assert abs(result.radius - truth["radius"]) < 0.3e-3


def test_a_face_only_one_laser_line_meets_is_refused_as_such():
    """field_a/good_014: the cross's centre on the rim, its other line on the part's side; no cross on the face
    (the background's is farther than the stripe on the face), so no answer, and the reason says what to do."""
    result, *_ = run(DATA / "field" / "field_a" / "good_014")
    assert not result.ok and "one laser line only found on the face" in result.error, result.error


@pytest.mark.xfail(strict=True, reason="issue 28, not met yet: a dark face on a high-contrast checker background, "
                   "whose diagonals take the coarse lines: one face stripe of the right image is no candidate")
def test_a_dark_face_on_a_checker_background():
    result, *_ = run(DATA / "mitsuba" / "scene_004")
    assert result.ok, result.error


def test_a_stripe_running_on_along_the_background_texture_does_not_grow_the_circle():
    """field_b/good_002: a periodic background texture in line with one stripe past the face edge once made
    the laser circle 7.4 mm too large; its samples are far fainter than the stripe's."""
    result, plane, radial, _, truth = run(DATA / "field" / "field_b" / "good_002")
    assert result.ok, result.error
    assert abs(result.quality["laser_radius_m"] - truth["radius"]) < 1.5e-3, result.quality["laser_radius_m"]
    assert plane < 0.05e-3 and radial < 0.3e-3, (plane, radial)


def test_a_crisp_outline_over_a_periodic_background_texture_is_used():
    """field_b/good_002: edges both images agree on, the face's outline among the texture's (72.3 mm for the
    68.3 mm face on CPUs whose sort ranked equal gradients otherwise), right within its σ."""
    result, plane, radial, _, truth = run(DATA / "field" / "field_b" / "good_002")
    assert result.quality["method"] == "laser+rim" and result.quality["rim_paired_samples"] >= 40, result.quality
    assert plane < 0.05e-3 and radial < 0.3e-3 and radial <= 2 * result.quality["centre_sigma_m"], (plane, radial)
    assert abs(result.radius - truth["radius"]) < 0.5e-3


def test_a_textured_face_with_a_bore_from_another_renderer():
    """field_a/good_004: wound rings on the face, textured background, a bore."""
    result, plane, radial, _, truth = run(DATA / "field" / "field_a" / "good_004")
    assert result.ok, result.error
    assert plane < 0.05e-3 and radial < 0.3e-3 and radial <= 2 * result.quality["centre_sigma_m"], (plane, radial)
    assert abs(result.radius - truth["radius"]) < 0.5e-3

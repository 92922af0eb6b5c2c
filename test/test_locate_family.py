"""The locator on the randomised scene family: a cell, part, light and sensor it was not tuned on.

One condition per test, each a variant of a seeded randomised scene with that one thing changed, so a
failure names what the pipeline cannot cope with. Bounds are those of the benchmark's randomised family
(bench/results/locator.md) with headroom.
"""

from dataclasses import replace

import numpy as np
import pytest

from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import gray8, locate
from cyl_locator.parts import load_parts
from cyl_locator.sim.family import randomized_scene
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scene import Lighting
from cyl_locator.sim.truth import ground_truth

LASER_RADIAL = 0.8e-3  # every answer better than the published method's edge error (0.956 mm)
RIM_RADIAL = 0.35e-3
PLANE = 0.06e-3
NORMAL_DEG = 0.25


@pytest.fixture(scope="module")
def cell():
    """A seeded randomised scene (its rig, renderer and scene) of a mid-size part without a bore."""
    rng = np.random.default_rng(151)
    while True:
        drawn = randomized_scene(rng, seed=151)
        part = drawn.scene.part
        if 0.04 < part.radius < 0.075 and part.bore_radius == 0 and part.fillet_radius > 0.001:
            break
    scene = drawn.scene.with_(lighting=Lighting(ambient=0.6, direction=np.array([0.2, -0.6, -0.8]) / 1.02,
                                                diffuse_fraction=0.4),
                              sensor=replace(drawn.scene.sensor, bits=8, msb_aligned=False))
    part = replace(scene.part, albedo=0.7, side_albedo=0.6, label_radius=0.0)
    background = replace(scene.background, albedo=0.3)
    scene = scene.with_(part=part, background=background,
                        laser=replace(scene.laser, peak_irradiance=3.0 * 0.6),
                        sensor=replace(scene.sensor, exposure=160.0 / (255 * 0.7 * 3.0 * 0.6)))
    return drawn.rig, Renderer(drawn.rig, 2), scene


def run(cell, scene, cfg: LocatorConfig | None = None):
    rig, renderer, _ = cell
    left, right = expose_pair(renderer.render(scene), scene)
    return locate(rig, left, right, cfg or LocatorConfig()), ground_truth(scene, rig), (left, right)


def check(result, truth, radius_bound: float | None = None):
    """The pose against the truth; the bounds by the method the answer came from."""
    assert result.ok, result.error
    c, n = np.array(truth["centre"]), np.array(truth["normal"])
    e = result.position - c
    along = e @ n
    radial = np.linalg.norm(e - along * n)
    method = result.quality["method"]
    assert method in ("laser", "laser+rim")
    assert radial < (RIM_RADIAL if method == "laser+rim" else LASER_RADIAL), (method, radial)
    assert abs(along) < PLANE
    assert np.degrees(np.arccos(np.clip(result.normal @ n, -1, 1))) < NORMAL_DEG
    bound = radius_bound or (0.3e-3 if method == "laser+rim" else 3e-3)  # the laser's: R = a + fillet, both fitted
    assert abs(result.radius - truth["radius"]) < bound, (method, result.radius, truth["radius"])
    assert 0.0 < result.quality["score"] <= 1.0 and result.quality["centre_sigma_m"] > 0
    return method


def test_the_cell_as_drawn(cell):
    result, truth, _ = run(cell, cell[2])
    check(result, truth)
    assert result.part is None or result.quality["part_match"] == "table"


def test_no_ambient_light_gives_the_laser_only_answer(cell):
    """A band-pass filter: only the laser is seen, the face outline not at all."""
    scene = cell[2]
    dark = scene.with_(lighting=replace(scene.lighting, ambient=0.0),
                       laser=replace(scene.laser, peak_irradiance=1.0),
                       sensor=replace(scene.sensor, exposure=160.0 / (255 * scene.part.albedo)))
    result, truth, _ = run(cell, dark)
    assert check(result, truth) == "laser"
    assert result.quality["rim_status"].startswith("edge points missing")
    assert "laser_centre_uncertain" not in result.quality["flags"] or result.quality["score"] < 0.5


@pytest.mark.xfail(strict=True, reason="issue 15, not met yet: the cross is found but the stripe ends on the dark "
                                       "face are not traced (laser_ends_unmodelled, score 0, 28 mm off)")
def test_a_face_darker_than_its_background(cell):
    """Dark fabric on a bright fixture, dim room light, the exposure set for the stripe on the face: the
    stripes' continuations on the background are far brighter than the cross on the face."""
    scene = cell[2]
    exposure = 120.0 / (255 * 0.08 * (1.8 + 0.15))
    dim = scene.with_(part=replace(scene.part, albedo=0.08, side_albedo=0.07),
                      background=replace(scene.background, albedo=0.8, texture_contrast=0.8),
                      lighting=replace(scene.lighting, ambient=0.15), laser=replace(scene.laser, peak_irradiance=1.8),
                      sensor=replace(scene.sensor, exposure=exposure))
    result, truth, _ = run(cell, dim)
    check(result, truth)


def test_a_part_not_in_the_table_is_measured_with_part_null(cell):
    scene = cell[2]
    table = load_parts()
    radius = 0.047  # 15 % from any entry (35, 55, 70 mm)
    assert all(abs(p.radius - radius) > 0.1 * p.radius for p in table.values())
    other = scene.with_(part=replace(scene.part, radius=radius, fillet_radius=0.0025))
    result, truth, _ = run(cell, other)
    check(result, truth)
    assert result.part is None and result.quality["part_match"] == "none"
    assert result.to_json()["part"] is None


@pytest.mark.xfail(strict=True, reason="not met yet: the laser's edge fit takes the 3.9 mm fillet for 7.2 mm (its σ "
                   "0.9 mm), so its radius is 3.6 mm off the entry, no match; the outline, searched about the laser "
                   "circle, is not found")
def test_a_table_part_a_few_percent_off_is_still_right(cell):
    """A cloth roll as it comes: 2 % larger and a softer edge than its table entry."""
    scene = cell[2]
    entry = load_parts()["cloth_roll"]
    real = scene.with_(part=replace(scene.part, radius=entry.radius * 1.02, fillet_radius=entry.fillet_radius * 1.3))
    result, truth, _ = run(cell, real)
    check(result, truth)
    assert result.part == "cloth_roll" and result.quality["part_match"] == "table"
    assert result.quality.get("rim_radius_prior") != "table"  # 1.1 mm off its entry: the entry is not used


def test_a_bore_adds_the_inner_ends(cell):
    scene = cell[2]
    bored = scene.with_(part=replace(scene.part, bore_radius=0.012))
    result, truth, _ = run(cell, bored)
    check(result, truth)
    assert len(result.edge_points) > 4  # the ends at the bore
    assert abs(result.quality["bore_radius_m"] - 0.012) < 1.5e-3


def test_a_12_bit_image_gives_the_8_bit_answer(cell):
    scene = cell[2]
    result8, truth, _ = run(cell, scene)
    for msb in (False, True):
        deep = scene.with_(sensor=replace(scene.sensor, bits=12, msb_aligned=msb))
        result, _, (left, _) = run(cell, deep)
        assert left.dtype == np.uint16 and left.max() > 255
        assert result.quality["image_bits"] == (16 if msb else 12)
        check(result, truth)
        assert np.linalg.norm(result.position - result8.position) < 0.1e-3


@pytest.mark.parametrize("bits", [10, 12, 14, 16])
def test_deep_pixels_are_rounded_to_8_bits(bits):
    """Every value of a 10- to 16-bit sensor, at the bottom of its word or shifted to the top."""
    values = np.arange(2**bits, dtype=np.uint32)
    want = np.minimum(np.floor(values / 2 ** (bits - 8) + 0.5), 255).astype(np.uint8)
    assert np.array_equal(gray8(values.astype(np.uint16)[None], depth=bits)[0], want)
    top = (values << (16 - bits)).astype(np.uint16)[None]
    assert np.array_equal(gray8(top, depth=16)[0], np.minimum(np.floor(top[0] / 256 + 0.5), 255).astype(np.uint8))


@pytest.mark.parametrize("seed", [1, 2, 4, 7, 10, 12, 18, 20])
def test_randomised_scenes(seed):
    """Scenes as the family draws them, everything at once."""
    drawn = randomized_scene(np.random.default_rng(seed), seed=seed, table=load_parts())
    left, right = expose_pair(Renderer(drawn.rig, 2).render(drawn.scene), drawn.scene)
    result = locate(drawn.rig, left, right, LocatorConfig())
    check(result, ground_truth(drawn.scene, drawn.rig))


NOT_YET = {8: "a dark face with a bore: a laser-only answer 0.5 mm off, its σ 1.9 mm and its score 0",
           3: "saturated wide stripe, strong speckle: plane 0.2 mm off", 5: "a small part's face tilted 5° off",
           9: "the cross on the background chosen", 15: "a laser-only answer 10 mm off (dark face, large fillet)"}


@pytest.mark.xfail(strict=True, reason="issue 15, not met yet (see NOT_YET)")
@pytest.mark.parametrize("seed", sorted(NOT_YET))
def test_randomised_scenes_not_yet_met(seed):
    test_randomised_scenes(seed)


def test_a_sharp_edge_is_found_sharp_by_the_laser_alone(cell):
    """No fillet and no outline to see: where no stripe falls over an edge, the edge is taken as sharp."""
    scene = cell[2]
    sharp = scene.with_(part=replace(scene.part, fillet_radius=0.0),
                        lighting=replace(scene.lighting, ambient=0.0), laser=replace(scene.laser, peak_irradiance=1.0),
                        sensor=replace(scene.sensor, exposure=160.0 / (255 * scene.part.albedo)))
    result, truth, _ = run(cell, sharp)
    assert check(result, truth, radius_bound=0.5e-3) == "laser"
    assert result.quality["fillet_m"] < 0.5e-3


def test_the_outline_radius_is_held_to_the_laser_circle(cell):
    """Without a table entry, an outline whose fitted radius left the laser circle's is another circle."""
    result, truth, _ = run(cell, cell[2], LocatorConfig(parts={}))
    assert check(result, truth) == "laser+rim" and result.quality["rim_radius_prior"] == "none"
    drift = abs(result.quality["rim_radius_m"] - result.quality["laser_radius_m"])
    held, _, _ = run(cell, cell[2], LocatorConfig(parts={}, max_rim_radius_offset_m=0.5 * drift))
    assert held.quality["method"] == "laser"
    assert "off the laser circle's" in held.quality["rim_status"], held.quality["rim_status"]

"""The locator pipeline on rendered scenes with ground truth: accuracy, formats, self-checks, failures."""

import re
from dataclasses import replace

import cv2
import numpy as np
import pytest
from conftest import scaled_rig

from cyl_locator.calibration import StereoRig, load_camera_info_pair, save_camera_info_pair
from cyl_locator.locate import pipeline
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.render import Renderer, expose, expose_pair
from cyl_locator.sim.scenarios import BAD_CASES, bad_scene, random_scene
from cyl_locator.sim.scene import load_sim_config
from cyl_locator.sim.truth import ground_truth


@pytest.fixture(scope="module")
def cfg():
    return LocatorConfig()


@pytest.fixture(scope="module")
def scenes(sim_config, renderer):
    """Six fixed in-range scenes (two per part) rendered with noise, blur and speckle."""
    rng = np.random.default_rng(77)
    out = []
    for k, part in enumerate(["unwinding_disk", "cloth_roll", "bobbin"] * 2):
        scene = random_scene(sim_config, rng, seed=500 + k, part=part)
        left, right = expose_pair(renderer.render(scene), scene)
        out.append((scene, left, right, ground_truth(scene, sim_config.rig)))
    return out


def pose_errors(result, truth):
    c, n = np.array(truth["centre"]), np.array(truth["normal"])
    e = result.position - c
    along = e @ n
    return abs(along), np.linalg.norm(e - along * n), np.degrees(np.arccos(np.clip(result.normal @ n, -1, 1)))


def test_in_range_scenes_are_located_accurately(scenes, sim_config, cfg):
    for scene, left, right, truth in scenes:
        result = locate(sim_config.rig, left, right, cfg)
        assert result.ok, result.error
        plane, radial, angle = pose_errors(result, truth)
        # bounds from the benchmark's distribution with headroom (bench/results/locator.md); the bobbin's
        # short stripes set the plane and normal bounds, the bored bobbin's the radial one (its laser fit
        # over-estimates the fillet, so the outline's edge model starts off)
        assert plane < 0.08e-3 and radial < 0.2e-3 and angle < 0.3, (scene.part.name, plane, radial, angle)
        # the radius is measured: the outline's fit, or the stripe ends' rounded-edge fit without the rim
        radius_bound = 0.3e-3 if result.quality["method"] == "laser+rim" else 1.6e-3
        assert result.part == scene.part.name and abs(result.radius - scene.part.radius) < radius_bound
        assert result.normal @ np.array([0, 0, 1.0]) < 0  # outward: toward the cameras
        # four ends, and two more for each stripe across a bore
        assert len(result.edge_points) in ((4, 6, 8) if scene.part.bore_radius else (4,))
        assert result.quality["skew_gap_m"] < 1e-4


def test_an_outline_the_laser_circle_misses_is_searched_at_a_part_within_its_sigma(sim_config, renderer, cfg,
                                                                                    monkeypatch):
    """A laser circle millimetres off the outline, with a σ to say so: the outline is searched at a part within it.

    The case arises where the stripes hardly show a fillet (a bobbin under speckle: a laser radius 2.4-4.4 mm
    off, its fillet's σ 2.8-4.3 mm); here it is made so, whatever the stripes show: the laser's radius 6 mm
    long, its fillet's σ 3.5 mm. The first search, about the laser's circle, finds no outline; the part
    table's bobbin lies within 2σ.
    """
    rng = np.random.default_rng(20261212)
    scene = [random_scene(sim_config, rng, seed=k + 1, max_offset=0.035, max_tilt_deg=10) for k in range(5)][-1]
    measured = pipeline._laser_circle

    def off_by_6_mm(*args, **kwargs):
        laser = measured(*args, **kwargs)
        return replace(laser, radius=scene.part.radius + 6e-3, fit=replace(laser.fit, fillet_sigma=3.5e-3))

    searched, rim = [], pipeline._rim

    def logged(*args):  # the radius each search is made about
        searched.append(args[5].radius)
        return rim(*args)

    monkeypatch.setattr(pipeline, "_laser_circle", off_by_6_mm)
    monkeypatch.setattr(pipeline, "_rim", logged)
    left, right = expose_pair(renderer.render(scene), scene)
    result = locate(sim_config.rig, left, right, cfg)
    assert scene.part.name == "bobbin" and result.ok, result.error
    assert searched == [scene.part.radius + 6e-3, cfg.parts["bobbin"].radius], result.quality["rim_status"]
    assert result.quality["method"] == "laser+rim", result.quality["rim_status"]
    assert result.quality["rim_radius_prior"] == "table" and result.part == "bobbin"
    _, radial, _ = pose_errors(result, ground_truth(scene, sim_config.rig))
    assert radial < 0.1e-3 and abs(result.radius - scene.part.radius) < 0.3e-3


def test_camera_info_pair_gives_the_same_pose(scenes, sim_config, cfg, tmp_path):
    save_camera_info_pair(sim_config.rig, tmp_path / "l.yaml", tmp_path / "r.yaml")
    other = load_camera_info_pair(tmp_path / "l.yaml", tmp_path / "r.yaml")
    _, left, right, _ = scenes[0]
    a, b = locate(sim_config.rig, left, right, cfg), locate(other, left, right, cfg)
    assert np.linalg.norm(a.position - b.position) < 1e-6


def test_skew_gap_reports_extrinsic_drift(scenes, sim_config, cfg):
    rig = sim_config.rig
    _, left, right, _ = scenes[1]
    base = locate(rig, left, right, cfg).quality["skew_gap_m"]
    angle = np.deg2rad(0.05)  # 0.05° error in the stereo rotation about the optical axis
    drift = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    drifted = StereoRig(rig.left, rig.right, drift @ rig.R, rig.T)
    result = locate(drifted, left, right, cfg)
    gap = result.quality["skew_gap_m"] if result.ok or "skew_gap_m" in result.quality else None
    assert gap is not None and gap > base + 2e-4


@pytest.fixture(scope="module")
def bad(sim_config, renderer):
    rng = np.random.default_rng(78)
    out = {}
    for k, case in enumerate(BAD_CASES):
        scene = bad_scene(sim_config, case, rng, seed=600 + k)
        out[case] = (scene, *expose_pair(renderer.render(scene), scene))
    return out


@pytest.mark.parametrize(("case", "reason"), [
    ("laser_off", "no laser found"),
    ("one_line", "one laser line only"),
    ("no_part", "no part"),
    ("overexposed", "saturated image: "),  # the exposure to fix, not a pose from clipped stripes
    ("outside_laser_cross", "one laser line only found on the face"),
])
def test_bad_cases_that_must_fail(bad, sim_config, cfg, case, reason):
    _, left, right = bad[case]
    result = locate(sim_config.rig, left, right, cfg)
    assert not result.ok and reason in result.error, result.error


def test_a_face_tilted_beyond_the_detection_range_is_refused_with_its_measured_tilt(bad, sim_config, cfg):
    scene, left, right = bad["too_tilted"]
    tilt = ground_truth(scene, sim_config.rig)["tilt_deg"]
    assert tilt > cfg.max_tilt_deg + 5
    result = locate(sim_config.rig, left, right, cfg)
    assert not result.ok
    refused = re.fullmatch(rf"outside detection range: face tilted ([0-9.]+)° \(limit {cfg.max_tilt_deg}°\)",
                           result.error)
    assert refused and abs(float(refused[1]) - tilt) < 1.0, (result.error, tilt)  # measured, not just refused


def test_a_face_partly_out_of_view_is_located_as_accurately_as_one_in_view(bad, sim_config, cfg):
    scene, left, right = bad["partly_out_of_view"]
    truth = ground_truth(scene, sim_config.rig)
    assert not truth["in_view"]["left"]  # the rim leaves the left image; the laser cross stays on the face
    result = locate(sim_config.rig, left, right, cfg)
    assert result.ok, result.error
    plane, radial, angle = pose_errors(result, truth)
    assert plane < 0.08e-3 and radial < 0.2e-3 and angle < 0.3, (plane, radial, angle)  # the in-range bounds
    assert result.part == scene.part.name


def test_degenerate_stripe_along_the_baseline_is_refused(sim_config, renderer, cfg):
    scene = sim_config.scene("unwinding_disk", seed=3)
    scene = scene.with_(laser=replace(scene.laser, cross_angle_deg=0.0))
    left, right = expose_pair(renderer.render(scene), scene)
    result = locate(sim_config.rig, left, right, cfg)
    assert not result.ok and "degenerate" in result.error, result.error


def test_wrong_image_size_and_empty_images(sim_config, cfg):
    rig = sim_config.rig
    small = np.zeros((480, 640), np.uint8)
    result = locate(rig, small, small, cfg)
    assert not result.ok and "calibration size" in result.error and "640x480" in result.error
    result = locate(rig, np.zeros((0, 0), np.uint8), small, cfg)
    assert not result.ok and "empty" in result.error
    flat = np.full((960, 1280), 40, np.uint8)
    result = locate(rig, flat, flat, cfg)
    assert not result.ok and "no laser found" in result.error


def test_colour_and_16_bit_images_are_accepted(scenes, sim_config, cfg):
    _, left, right, truth = scenes[0]
    colour = [cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) for im in (left, right)]
    deep = [im.astype(np.uint16) * 257 for im in (left, right)]
    for pair in (colour, deep):
        result = locate(sim_config.rig, *pair, cfg)
        assert result.ok and pose_errors(result, truth)[1] < 0.12e-3



def green_grid(shape: tuple[int, int], amplitude: float) -> np.ndarray:
    """Thin bright lines 45 px apart at 30° and 120°: laser-like light of another colour."""
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    grid = np.zeros(shape)
    for angle in np.radians([30.0, 120.0]):
        d = (u * np.cos(angle) + v * np.sin(angle)) % 45.0
        grid += np.exp(-0.5 * (np.minimum(d, 45.0 - d) / 1.5) ** 2)
    return amplitude * grid


@pytest.fixture(scope="module")
def red_laser_pair(sim_config):
    """A colour (BGR) pair of a 640 x 480 rig: the red laser in red only, the room light and the parts' texture
    in all three channels, a green grid (weaker than the laser) in green."""
    config = load_sim_config(rig=scaled_rig(sim_config.rig, 0.5))
    scene = random_scene(config, np.random.default_rng(77), seed=500, part="cloth_roll")
    rendered = Renderer(config.rig, 2).render(scene)
    dark = scene.with_(laser=replace(scene.laser, on=False))
    pair = []
    for k, side in enumerate(("left", "right")):
        red = expose(rendered[side], scene, np.random.default_rng([scene.seed, k, 0]))
        blue, green = (expose(rendered[side], dark, np.random.default_rng([scene.seed, k, c])) for c in (1, 2))
        green = np.clip(green + green_grid(green.shape, 60.0), 0, 255).astype(np.uint8)
        pair.append(np.dstack([blue, green, red]))
    return config.rig, scene, pair


def test_a_red_laser_is_measured_on_its_own_channel(red_laser_pair):
    rig, scene, pair = red_laser_pair
    truth = ground_truth(scene, rig)
    result = locate(rig, *pair, LocatorConfig(laser_channel="red"))
    assert result.ok, result.error
    plane, radial, angle = pose_errors(result, truth)
    assert plane < 0.08e-3 and radial < 0.2e-3 and angle < 0.3, (plane, radial, angle)
    for channel in ("gray", "green", "blue"):  # the grid outshines the red laser in grey; green and blue lack it
        wrong = locate(rig, *pair, LocatorConfig(laser_channel=channel))
        assert not wrong.ok or np.linalg.norm(wrong.position - scene.pose.centre) > 1e-3, channel
    mono = [im[..., 2].copy() for im in pair]  # a mono image is its only channel, whatever laser_channel says
    assert locate(rig, *mono, LocatorConfig(laser_channel="green")).position == pytest.approx(result.position)
    with pytest.raises(ValueError, match="laser_channel must be one of gray, red, green, blue"):
        LocatorConfig(laser_channel="infrared")

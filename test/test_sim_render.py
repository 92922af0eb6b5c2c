"""The renderer against analytic geometry: stripe positions, disparity, laser state, noise."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from cyl_locator.sim.geometry import BACKGROUND, FACE, Hits
from cyl_locator.sim.laser import plane_trace
from cyl_locator.sim.render import camera_speckle, expose_pair, shade, speckle
from cyl_locator.sim.scenarios import BAD_CASES, bad_scene
from cyl_locator.sim.truth import ground_truth


def trace_samples(scene, line, fractions):
    """3-D points on the analytic trace of a light plane on the face, at fractions of the flat radius."""
    point, direction = plane_trace(scene.laser, line, scene.pose.centre, scene.pose.normal)
    point = point + direction * (direction @ (scene.pose.centre - point))
    s = np.concatenate([fractions, -fractions]) * scene.part.flat_radius
    return point + s[:, None] * direction, direction


def profile_offsets(image, rig, side, points, direction, half_width=6.0):
    """Signed centroid offset (px) of the stripe across its projected analytic position."""
    px = rig.project(side, points)
    ahead = rig.project(side, points + 1e-4 * direction)
    tangent = (ahead - px) / np.linalg.norm(ahead - px, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    k = np.arange(-half_width, half_width + 1e-9, 0.25)
    coords = px[:, None, :] + k[None, :, None] * normal[:, None, :]
    values = map_coordinates(image, [coords[..., 1].ravel(), coords[..., 0].ravel()], order=1).reshape(coords.shape[:2])
    return (values * k).sum(axis=1) / values.sum(axis=1), values


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("line", [0, 1])
def test_stripe_centre_is_the_projected_plane_intersection(clean_scene, clean_render, sim_config, side, line):
    points, direction = trace_samples(clean_scene, line, np.linspace(0.2, 0.85, 14))
    offsets, values = profile_offsets(clean_render[side].laser[line], sim_config.rig, side, points, direction)
    assert values.max(axis=1).min() > 0.5  # the stripe is really there at every sample
    assert np.abs(offsets).max() < 0.2, offsets
    assert np.median(np.abs(offsets)) < 0.05


def test_disparity_matches_depth(clean_scene, renderer, sim_config):
    rig = sim_config.rig
    scene = clean_scene.with_(laser=replace(clean_scene.laser, on=False))
    pair = renderer.render(scene)
    R1, R2, P1, P2 = rig.rectification()
    size = (rig.left.width, rig.left.height)
    rect = {}
    for side, Rr, P in (("left", R1, P1), ("right", R2, P2)):
        cam = rig.camera(side)
        mx, my = cv2.initUndistortRectifyMap(cam.K, cam.dist, Rr, P, size, cv2.CV_32FC1)
        rect[side] = cv2.remap(pair[side].ambient.astype(np.float32), mx, my, cv2.INTER_CUBIC)
    centre = (P1[:, :3] @ (R1 @ scene.pose.centre))
    cx, cy = centre[:2] / centre[2]
    n, p0 = scene.pose.normal, scene.pose.centre
    errors = []
    half = 15
    for dx, dy in [(-120, -60), (90, -100), (-40, 110), (130, 70), (0, -150), (-150, 20), (60, 0)]:
        xi, yi = round(cx + dx), round(cy + dy)
        ray = R1.T @ np.linalg.solve(P1[:, :3], [xi, yi, 1.0])
        X = ray * (n @ p0) / (n @ ray)
        expected = P1[0, 0] * rig.baseline / (R1 @ X)[2]
        patch = rect["left"][yi - half : yi + half + 1, xi - half : xi + half + 1]
        x0 = round(xi - expected) - 8
        strip = rect["right"][yi - half : yi + half + 1, x0 - half : x0 + 16 + half + 1]
        score = cv2.matchTemplate(strip, patch, cv2.TM_CCOEFF_NORMED)[0]
        j = int(np.argmax(score))
        a, b, c = score[j - 1], score[j], score[j + 1]
        found = x0 + j + 0.5 * (a - c) / (a - 2 * b + c)
        errors.append((xi - found) - expected)
    assert np.abs(errors).max() < 0.1, errors


@pytest.fixture(scope="module")
def small_scene(small_config):
    return small_config.scene("unwinding_disk", seed=11)


@pytest.fixture(scope="module")
def small_pair(small_renderer, small_scene):
    return small_renderer.render(small_scene)


def stripe_contrast(image, rig, scene, line):
    """Mean brightness on a trace minus 5 px beside it (DN)."""
    points, direction = trace_samples(scene, line, np.linspace(0.25, 0.8, 10))
    _, values = profile_offsets(image.astype(float), rig, "left", points, direction, half_width=5.0)
    return float(values[:, values.shape[1] // 2].mean() - 0.5 * (values[:, 0] + values[:, -1]).mean())


def test_laser_state_controls_the_stripes(small_config, small_pair, small_scene):
    rig = small_config.rig
    on_left, _ = expose_pair(small_pair, small_scene)
    assert stripe_contrast(on_left, rig, small_scene, 0) > 40
    assert stripe_contrast(on_left, rig, small_scene, 1) > 40
    off = small_scene.with_(laser=replace(small_scene.laser, on=False))
    off_left, _ = expose_pair(small_pair, off)
    assert abs(stripe_contrast(off_left, rig, off, 0)) < 8
    assert abs(stripe_contrast(off_left, rig, off, 1)) < 8
    one = small_scene.with_(laser=replace(small_scene.laser, lines=(True, False)))
    one_left, _ = expose_pair(small_pair, one)
    assert stripe_contrast(one_left, rig, one, 0) > 40
    assert abs(stripe_contrast(one_left, rig, one, 1)) < 8


def test_rendering_is_deterministic_and_noise_varies_per_frame(small_renderer, small_scene, small_pair):
    again = small_renderer.render(small_scene)
    np.testing.assert_array_equal(again["left"].laser, small_pair["left"].laser)
    a, b = expose_pair(small_pair, small_scene, frame=0), expose_pair(small_pair, small_scene, frame=0)
    np.testing.assert_array_equal(a[0], b[0])
    c = expose_pair(small_pair, small_scene, frame=1)
    assert np.any(a[0] != c[0])
    noise = a[0].astype(float) - c[0].astype(float)
    assert 0.5 < noise.std() < 5.0  # shot + read noise of two frames, DN
    assert abs(noise.mean()) < 0.1


def test_speckle_statistics_and_independence():
    rng = np.random.default_rng(5)
    a = speckle((240, 320), 0.35, 1.0, rng)
    b = speckle((240, 320), 0.35, 1.0, rng)
    assert a.mean() == pytest.approx(1.0)
    assert a.std() == pytest.approx(0.35, rel=0.15)
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.05
    np.testing.assert_array_equal(speckle((10, 10), 0.0, 1.0, rng), 1.0)


def test_each_camera_sees_its_own_speckle(small_renderer, small_scene, small_pair):
    shape = small_pair["left"].ambient.shape
    grains = [camera_speckle(small_scene, k, shape) for k in (0, 1)]
    assert abs(np.corrcoef(grains[0].ravel(), grains[1].ravel())[0, 1]) < 0.05
    smooth = small_renderer.render(small_scene.with_(laser=replace(small_scene.laser, speckle_contrast=0.0)))
    for k, side in enumerate(("left", "right")):
        np.testing.assert_allclose(small_pair[side].laser[0], smooth[side].laser[0] * grains[k], atol=1e-12)


def test_part_shadows_the_laser_on_the_background(sim_config):
    scene = sim_config.scene("cloth_roll")
    laser = scene.laser
    points, _ = trace_samples(scene, 0, np.array([0.3]))
    ray = points[0] - laser.position
    ray /= np.linalg.norm(ray)
    n, d = scene.background.plane()
    q = laser.position + ray * (d - n @ laser.position) / (n @ ray)  # behind the face, along the light plane
    hits = Hits(t=np.array([np.linalg.norm(q)]), surface=np.array([BACKGROUND], dtype=np.int8), point=q[None],
                normal=n[None], local=np.zeros((1, 3)))
    view = (q / np.linalg.norm(q))[None]
    shadowed = shade(scene, hits, view, 1650.0)[1]
    lit = shade(scene.with_(part=None), hits, view, 1650.0)[1]
    assert shadowed[0, 0] == 0.0
    assert lit[0, 0] > 0.1


def test_overexposure_saturates_the_face(small_config, small_renderer):
    scene = bad_scene(small_config, "overexposed", np.random.default_rng(3), 1)
    nominal = scene.with_(sensor=small_config.template.sensor)
    cam = small_config.rig.left
    uu, vv = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    face = small_renderer.cast_pixels(scene, "left", np.stack([uu.ravel(), vv.ravel()], axis=1)).surface == FACE
    face = cv2.erode(face.reshape(cam.height, cam.width).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    normal_left, _ = expose_pair(small_renderer.render(nominal), nominal)
    over_left, _ = expose_pair(small_renderer.render(scene), scene)
    assert (normal_left[face] == 255).mean() < 0.05
    assert (over_left[face] == 255).mean() > 0.9
    assert (over_left[~face] == 255).mean() < 0.5


def test_truth_edge_points_are_on_the_light_planes_and_flat_rim(sim_config, clean_scene):
    truth = ground_truth(clean_scene, sim_config.rig)
    assert truth["frame_id"] == "left_camera_optical_frame"
    edges = np.array(truth["edge_points"])
    assert edges.shape == (4, 3)
    centre, normal = np.array(truth["centre"]), np.array(truth["normal"])
    np.testing.assert_allclose((edges - centre) @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(edges - centre, axis=1), truth["flat_radius"], atol=1e-12)
    planes = np.array(truth["laser"]["plane_normals"])
    offsets = (edges - clean_scene.laser.position) @ planes.T
    assert np.all(np.min(np.abs(offsets), axis=1) < 1e-12)
    assert normal[2] < 0  # faces the cameras
    assert truth["in_view"] == {"left": True, "right": True}


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_cases(small_config, small_renderer, case):
    scene = bad_scene(small_config, case, np.random.default_rng(8), 8)
    left, right = expose_pair(small_renderer.render(scene), scene)
    truth = ground_truth(scene, small_config.rig)
    assert truth["case"] == case and left.shape == (240, 320) and right.dtype == np.uint8
    if case == "no_part":
        assert truth["part"] is None and "centre" not in truth
    if case == "laser_off":
        assert truth["laser_on"] is False and truth["edge_points"] == []
    if case == "one_line":
        assert len(truth["edge_points"]) == 2
    if case == "too_tilted":
        assert truth["tilt_deg"] > 20
    if case == "partly_out_of_view":
        assert truth["in_view"]["left"] is False
    if case == "overexposed":
        assert truth["exposure"] > 3 * small_config.template.sensor.exposure

"""Recognition from simulated stereo pairs of tabletop scenes: dense cloud, face plane, silhouette, fusion."""

import cv2
import numpy as np
import pytest

from cyl_locator.parts import load_parts
from cyl_locator.recognition.contours import face_ellipse, outline_points, silhouettes
from cyl_locator.recognition.face_plane import face_pixels, refine_face_plane
from cyl_locator.recognition.image_window import smoothed_window
from cyl_locator.recognition.part_views import part_recognizer
from cyl_locator.recognition.silhouette_fit import Cylinder, closest_approach, fit_silhouette, ray_miss
from cyl_locator.recognition.stereo_cloud import DenseStereo
from cyl_locator.robot.poses import rotation_matrix
from cyl_locator.sim.tabletop import random_scene
from cyl_locator.sim.tabletop_render import render_tabletop

PARTS = load_parts()


@pytest.fixture(scope="module")
def scenes(sim_config):
    out = []
    for seed in (0, 4, 5):
        rng = np.random.default_rng(seed)
        scene, names = random_scene(PARTS, rng, spread=0.14)
        out.append((scene, names, *render_tabletop(sim_config.rig, scene, rng)))
    return out


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def test_dense_cloud_of_a_fronto_parallel_table_is_unbiased(sim_config):
    rng = np.random.default_rng(1)
    scene, _ = random_scene(PARTS, rng, n_parts=0, n_clutter=0, view_tilt_deg=0.0)
    left, right = render_tabletop(sim_config.rig, scene, rng)
    stereo = DenseStereo(sim_config.rig, (0.45, 1.1), 0.5)
    cloud = stereo.cloud(left, right)
    distance = cloud @ scene.table_normal - scene.table_d
    # SGBM alone leaves the first minDisparity + numDisparities columns (at half scale) empty; padding fills them
    band = sim_config.rig.project("left", cloud)[:, 0] < 2 * (stereo.d_min + stereo.matcher.getNumDisparities())
    # one point per 2 x 2 block of the 640 x 480 disparity image: nearly every block of the table is matched
    assert band.sum() > 7_500 and (~band).sum() > 50_000 and len(cloud) > 0.9 * 320 * 240
    assert abs(np.median(distance[~band])) < 2e-4 and abs(np.median(distance[band])) < 8e-4  # 0.13 px there
    assert np.median(np.abs(distance - np.median(distance))) < 1.2e-3  # measured 0.93 mm: 0.1 px at half scale


def test_a_smoothed_window_equals_the_smoothed_image_inside_its_margin():
    image = np.random.default_rng(2).integers(0, 256, (120, 160)).astype(np.uint8)
    whole = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.5)
    inside_image, at_border = np.array([[40.3, 50.0], [70.0, 61.7]]), np.array([[2.0, 3.0], [150.0, 30.0]])
    for points in (inside_image, at_border):
        window, corner = smoothed_window(image, points, 1.5, margin_px=5)
        lo = np.maximum(np.floor(points.min(axis=0)).astype(int) - 5, 0)
        hi = np.ceil(points.max(axis=0)).astype(int) + 5
        inside = window[lo[1] - corner[1]:hi[1] - corner[1] + 1, lo[0] - corner[0]:hi[0] - corner[0] + 1]
        expected = whole[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
        assert inside.shape == expected.shape
        assert np.abs(inside - expected).max() < 1e-3  # at the image border both reflect the same pixels


def test_photometric_face_plane_recovers_the_truth_from_a_biased_start(sim_config, scenes):
    scene, _, left, right = scenes[0]
    rig = sim_config.rig
    for placed in scene.parts:
        part, truth = placed.part, placed.pose
        start_n = rotation_matrix([0.008, -0.006, 0.0]) @ truth.normal  # 0.6° off
        start_c = truth.centre + 0.001 * truth.normal  # 1 mm off, like the dense cloud on a slanted face
        pixels = face_pixels(rig, start_c, start_n, part.radius - part.fillet_radius - 0.004,
                             part.bore_radius + 0.003 if part.bore_radius else 0.0, np.random.default_rng(0))
        plane = refine_face_plane(rig, left, right, pixels, start_n, float(start_n @ start_c))
        # measured: 0.005-0.025 mm; 0.02-0.04° on the roll's full face, 0.1-0.2° on a bobbin's narrow annulus
        assert abs(plane.d - plane.normal @ truth.centre) < 1e-4 and angle_deg(plane.normal, truth.normal) < 0.3


def test_silhouette_rays_graze_the_true_part_and_locate_it_in_its_plane(sim_config, scenes):
    scene, _, left, _ = scenes[0]
    rig = sim_config.rig
    outlines = silhouettes(left)
    for placed in scene.parts:
        shape = Cylinder(placed.part.radius, placed.part.fillet_radius, placed.part.length)
        centre_px = rig.project("left", placed.pose.centre[None])[0]
        outline = min(outlines, key=lambda o: np.linalg.norm(o.mean(axis=0) - centre_px))
        origin, rays = rig.rays("left", outline_points(left, outline))
        miss = ray_miss(origin, rays, placed.pose.centre, placed.pose.normal, shape)
        assert abs(np.median(miss)) < 5e-4  # within about a pixel of grazing
        n, c = placed.pose.normal, placed.pose.centre
        fit = fit_silhouette(origin, rays, shape, c + np.cross(n, [1.0, 0.0, 0.0]) * 0.003, n, float(n @ c))
        assert np.linalg.norm(fit.centre - c) < 6e-4  # measured 0.01-0.31 mm from 3 mm off


def test_a_warm_started_closest_approach_equals_a_fresh_search():
    shape = Cylinder(0.055, 0.003, 0.25)
    centre, normal = np.array([0.02, -0.01, 0.6]), np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    aims = centre - normal * 0.1 + np.random.default_rng(8).normal(size=(300, 3)) * 0.06  # misses of every size
    rays = aims / np.linalg.norm(aims, axis=1, keepdims=True)
    origin = np.zeros(3)
    _, guess = closest_approach(origin, rays, centre, normal, shape)
    for shift in (0.002, 0.03):  # a fit's step, and one far enough to lose many rays' minima
        moved = centre + np.array([shift, 0.0, 0.0])
        fresh, _ = closest_approach(origin, rays, moved, normal, shape)
        warm, _ = closest_approach(origin, rays, moved, normal, shape, guess)
        grazing = np.abs(fresh) < 0.005  # the rays a silhouette fit weighs (its robust scale is 0.5 mm)
        assert grazing.sum() > 20 and np.abs(warm - fresh)[grazing].max() < 2e-5  # measured <= 10 µm


def test_the_face_ellipse_is_found_at_the_face_end(sim_config, scenes):
    scene, _, left, _ = scenes[0]
    rig = sim_config.rig
    outlines = silhouettes(left)
    for placed in scene.parts:
        centre_px = rig.project("left", placed.pose.centre[None])[0]
        outline = min(outlines, key=lambda o: np.linalg.norm(o.mean(axis=0) - centre_px))
        ellipse = face_ellipse(left, outline)
        # the far end's ellipse would be 60-300 px away; measured here 2-16 px (2-D alone is coarse)
        assert ellipse is not None and np.linalg.norm(ellipse.centre - centre_px) < 25.0


def test_fused_recognition_beats_each_branch(sim_config, scenes):
    recognizer = part_recognizer(sim_config.rig, PARTS)
    errors = {"fused": [], "3d": []}
    for scene, names, left, right in scenes:
        result = recognizer.recognize(left, right)
        assert len(result.objects) == len(scene.parts)
        for obj in result.objects:
            k = int(np.argmin([np.linalg.norm(p.pose.centre - obj.fused.centre) for p in scene.parts]))
            truth = scene.parts[k].pose
            assert obj.name == names[k]
            for key, est in (("fused", obj.fused), ("3d", obj.branch_3d)):
                error_mm = np.linalg.norm(est.centre - truth.centre) * 1000
                errors[key].append((error_mm, angle_deg(est.normal, truth.normal)))
    fused, only_3d = np.median(errors["fused"], axis=0), np.median(errors["3d"], axis=0)
    # measured on these scenes: fused 0.23 mm / 0.09°, 3-D alone 0.70 mm / 0.39° (median)
    assert fused[0] < 0.4 and fused[1] < 0.3 and fused[0] < only_3d[0] and fused[1] < only_3d[1]

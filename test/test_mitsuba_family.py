"""The Mitsuba family's frames agree with the rig (bench/mitsuba_family.py): a small lit sphere appears where
``rig.project`` puts its centre, principal-point offset and distortion included; the laser planes written to
truth.json hold the stripes Mitsuba's projector draws, and the windowed laser render (only the tiles near a
stripe) loses none of its light; a drawn scene's truth is consistent. Skipped where mitsuba is not installed
(bench/requirements-mitsuba.txt); the shipped pairs are checked without it by test_mitsuba_pairs."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from cyl_locator.calibration import CameraModel, StereoRig

pytest.importorskip("mitsuba")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import mitsuba_family as mf
from test_mitsuba_pairs import check_truth


def small_rig() -> StereoRig:
    """A 160 x 120 rig with off-centre principal points, strong barrel distortion and a toed-in right camera."""
    def camera(cx: float, cy: float, k1: float) -> CameraModel:
        K = np.array([[200.0, 0.0, cx], [0.0, 201.0, cy], [0.0, 0.0, 1.0]])
        return CameraModel(K=K, dist=np.array([k1, -0.4 * k1, 3e-4, -2e-4, 0.005]), width=160, height=120)

    R = mf.rotation(np.array([0.0, 1.0, 0.0]), math.radians(8.0)) @ mf.rotation(np.array([1.0, 2.0, 0.5]),
                                                                                 math.radians(0.7))
    return StereoRig(camera(86.0, 55.0, -0.2), camera(75.0, 63.0, -0.15), R, -R @ np.array([0.1, 0.0, 0.0]))


def test_a_lit_sphere_appears_where_the_rig_projects_it():
    rig = small_rig()
    points = np.array([[0.05, 0.0, 0.35], [-0.08, -0.07, 0.40], [0.14, 0.09, 0.38], [0.02, 0.08, 0.30]])
    scene = {"type": "scene", "integrator": {"type": "direct"}}
    for k, p in enumerate(points):
        scene[f"ball_{k}"] = {"type": "sphere", "center": p.tolist(), "radius": 0.0025,
                              "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}}}
    images = mf.render_views(scene, rig, spp=64, seed=0)
    for side, image in images.items():
        predicted = rig.project(side, points)
        vv, uu = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
        for (u, v), p in zip(predicted, points, strict=True):
            near = (np.abs(uu - u) < 6) & (np.abs(vv - v) < 6)
            w = image * near
            centroid = np.array([(w * uu).sum(), (w * vv).sum()]) / w.sum()
            assert np.linalg.norm(centroid - [u, v]) < 0.2, (side, p, centroid, (u, v))


def stripe_errors(rig: StereoRig, side: str, image: np.ndarray, laser: mf.Laser, wall: tuple[np.ndarray, float],
                  ) -> np.ndarray:
    """Distances (m) from each laser plane of the stripe pixels, measured across the stripe in the image and
    back-projected onto the wall (n·X = d)."""
    planes = laser.planes()
    wall_n, wall_d = wall
    crossing = np.linalg.solve(np.stack([wall_n, planes[0][0], planes[1][0]]), [wall_d, planes[0][1], planes[1][1]])
    cam = rig.camera(side)
    out = []
    for n, d in planes:
        direction = mf.unit(np.cross(wall_n, n))
        pts = crossing + np.linspace(-0.15, 0.15, 121)[:, None] * direction
        pts = pts[np.linalg.norm(pts - crossing, axis=1) > 0.015]
        px = rig.project(side, pts)
        tangent = rig.project(side, pts + 1e-4 * direction) - px
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        across = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        inside = np.all((px > 8) & (px < [cam.width - 9, cam.height - 9]), axis=1)
        offsets = np.arange(-5.0, 5.01, 0.25)
        samples = px[inside, None, :] + offsets[None, :, None] * across[inside, None, :]
        values = map_coordinates(image, [samples[..., 1].ravel(), samples[..., 0].ravel()], order=1)
        values = values.reshape(samples.shape[:2])
        values = np.clip(values - 0.2 * values.max(axis=1, keepdims=True), 0, None)
        measured = px[inside] + ((values * offsets).sum(axis=1) / values.sum(axis=1))[:, None] * across[inside]
        origin, rays = rig.rays(side, measured)
        hits = origin + ((wall_d - wall_n @ origin) / (rays @ wall_n))[:, None] * rays
        out.append(hits @ n - d)
    return np.concatenate(out)


def test_the_laser_planes_hold_the_projected_stripes():
    design = mf.draw_design(3)
    rig, laser = design.rig, design.laser
    normal = mf.tilted(-rig.viewing_axis(), math.radians(12.0), 1.0)
    point = design.part.centre
    wall = {"wall": {"type": "rectangle", "to_world": mf.transform(mf.frame(normal, np.array([1.0, 0.0, 0.0])),
                                                                    point, (1.0, 1.0, 1.0)),
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.8}}}}
    scene = {"type": "scene", "integrator": mf.LASER_INTEGRATOR, "laser": mf.projector(laser, 1.0), **wall}
    pinhole = mf.render_pinhole(scene, rig, spp=4, seed=0)
    for side, image in pinhole.items():
        distorted = mf.distort_image(image, mf.pinhole_view(rig.camera(side)), rig.camera(side))
        errors = stripe_errors(rig, side, distorted, laser, (normal, float(normal @ point)))
        assert len(errors) > 100
        assert np.abs(errors).max() < 1e-4, (side, np.abs(errors).max())
    # the windowed render: all the light of the whole render falls in its windows, and as much of it
    points = mf.surface_points({"type": "scene", **wall}, rig)
    masks = {side: laser.band(p) for side, p in points.items()}
    windowed = mf.render_windows(scene, rig, 4, 1, masks)
    for side, image in pinhole.items():
        covered = mf.tile_mask(masks[side])
        assert covered.mean() < 0.25
        assert image[~covered].max() == 0.0
        assert windowed[side][~covered].max() == 0.0
        assert windowed[side].sum() == pytest.approx(image.sum(), rel=0.01)


def test_a_drawn_scene_is_in_range_and_its_truth_consistent():
    for seed in range(8):
        design = mf.draw_design(seed)
        record = mf.truth(design)
        assert record == mf.truth(mf.draw_design(seed))  # the seed alone fixes the scene
        assert mf.rim_in_view(design.rig, design.part)
        assert min(record["drawn"]["chord_fractions"]) >= record["drawn"]["min_chord_fraction"]
        check_truth({**record, "render": {}}, design.rig)
        assert 0.0 <= record["ambient"] <= 0.8
        # the projector's planes are the lines of its texture: the line directions lie in them, the aim too
        for (n, _), u in zip(design.laser.planes(), design.laser.line_directions(), strict=True):
            assert abs(n @ u) < 1e-12 and abs(n @ design.laser.direction) < 1e-12

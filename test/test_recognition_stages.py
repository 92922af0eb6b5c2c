"""Stages of the 3-D recognition branch, each against a known answer."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cyl_locator.parts import load_parts
from cyl_locator.recognition.cloud_filters import (
    CloudError,
    dominant_plane,
    estimate_normals,
    smallest_eigenvectors,
    statistical_inliers,
    voxel_downsample,
)
from cyl_locator.recognition.clusters import euclidean_clusters
from cyl_locator.recognition.icp import icp
from cyl_locator.recognition.part_views import DepthCamera, part_views
from cyl_locator.recognition.recognize import (
    Settings,
    _by_face,
    _by_signature,
    coarse_align,
    coverage,
    face_on,
    face_start,
    recognize,
    register,
)
from cyl_locator.recognition.templates import Template, TemplateDatabase, make_template
from cyl_locator.recognition.vfh import SIZE, hellinger, vfh
from cyl_locator.robot.poses import angle_between, rotation_matrix, transform
from cyl_locator.sim.scene import Pose, unit
from cyl_locator.sim.tabletop import TABLE, Placed, Sphere, Tabletop, depth_cloud

PARTS = load_parts()
CAMERA = DepthCamera()


@pytest.fixture(scope="module")
def bobbin_view():
    (points, camera_T_part), = part_views(PARTS["bobbin"], CAMERA, [30.0])
    return voxel_downsample(points, 0.003), camera_T_part


def test_voxel_grid_keeps_one_centroid_per_cell():
    cell = np.array([[0.001, 0.001, 0.001], [0.003, 0.001, 0.002], [0.012, 0.0, 0.0]])
    out = voxel_downsample(cell, 0.005)
    assert len(out) == 2
    assert np.allclose(sorted(out[:, 0]), [0.002, 0.012])


def test_statistical_outliers_are_removed():
    rng = np.random.default_rng(0)
    points = np.vstack([rng.uniform(0, 0.1, (2000, 3)), [[1.0, 1.0, 1.0], [-0.5, 0.2, 0.3]]])
    keep = statistical_inliers(points, 16, 2.0)
    assert not keep[-2:].any() and keep[:-2].mean() > 0.97


def test_dominant_plane_is_found_under_objects():
    rng = np.random.default_rng(1)
    normal = rotation_matrix([0.3, -0.2, 0.0]) @ np.array([0.0, 0.0, -1.0])
    e1 = np.cross(normal, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    table = rng.uniform(-0.3, 0.3, (6000, 2)) @ np.stack([e1, e2]) + 0.7 * np.array([0, 0, 1.0])
    table += rng.normal(0, 0.0005, (len(table), 1)) * normal
    objects = rng.uniform(-0.05, 0.05, (3000, 3)) + np.array([0.0, 0.0, 0.6])
    plane, inliers = dominant_plane(np.vstack([table, objects]), 0.003, rng=rng)
    assert np.degrees(np.arccos(abs(plane.normal @ normal))) < 0.1
    assert inliers[:6000].mean() > 0.99 and inliers[6000:].mean() < 0.1
    with pytest.raises(CloudError, match="at least 3"):
        dominant_plane(np.zeros((2, 3)), 0.01)


def test_normals_of_a_sphere_point_out_towards_the_viewpoint():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] < 0]  # the half facing a viewpoint at the origin
    centre = np.array([0.0, 0.0, 0.5])
    points = centre + 0.05 * d
    normals = estimate_normals(points, 16)
    error = np.degrees(np.arccos(np.clip(np.sum(normals * d, axis=1), -1, 1)))
    # on the silhouette (normal across the line of sight) the orientation is a coin toss; elsewhere it is not
    facing = np.sum(-d * points, axis=1) / np.linalg.norm(points, axis=1) > 0.2
    assert error[facing].max() < 5.0 and facing.mean() > 0.7


def test_closed_form_smallest_eigenvectors_match_lapack():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3000, 3, 3))
    cov = a @ a.transpose(0, 2, 1)  # random symmetric positive semi-definite
    flat = rng.normal(size=(1000, 16, 3)) * [0.003, 0.002, 1e-6] @ np.linalg.qr(rng.normal(size=(1000, 3, 3)))[0]
    flat -= flat.mean(axis=1, keepdims=True)
    cov[:1000] = flat.transpose(0, 2, 1) @ flat  # nearly planar neighbourhoods, turned every way
    cov[1000:1100] = np.diag([1.0, 2.0, 1e-12])
    found = smallest_eigenvectors(*(cov[:, i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))))
    reference = np.linalg.eigh(cov)[1][:, :, 0]
    assert np.allclose(np.linalg.norm(found, axis=1), 1.0)
    assert np.degrees(np.arccos(np.clip(np.abs(np.sum(found * reference, axis=1)), 0, 1))).max() < 1e-3


def test_clusters_three_cm_apart_are_separated_and_join_when_closer_than_the_tolerance():
    grid = np.stack(np.meshgrid(*[np.arange(0, 0.05, 0.004)] * 3), axis=-1).reshape(-1, 3)
    a, b = grid, grid + np.array([0.05 + 0.03, 0.0, 0.0])  # 3 cm gap
    clusters = euclidean_clusters(np.vstack([a, b, [[1.0, 1.0, 1.0]]]), 0.01, min_size=10)
    assert [c.size for c in clusters] == [len(a), len(b)]
    assert {round(c.centroid[0], 3) for c in clusters} == {round(a[:, 0].mean(), 3), round(b[:, 0].mean(), 3)}
    assert np.allclose(clusters[0].bbox_max - clusters[0].bbox_min, grid.max(axis=0) - grid.min(axis=0))
    assert len(euclidean_clusters(np.vstack([a, b]), 0.035, min_size=10)) == 1


def test_vfh_is_invariant_to_roll_about_the_view_axis_and_tells_views_apart(bobbin_view):
    points, _ = bobbin_view
    normals = estimate_normals(points, 16)
    signature = vfh(points, normals)
    assert signature.shape == (SIZE,) and np.isclose(signature.sum(), 5.0)
    for roll in (0.4, 1.3, 2.9):
        r = rotation_matrix([0.0, 0.0, roll])  # the optical axis through the viewpoint
        turned = vfh(points @ r.T, estimate_normals(points @ r.T, 16))
        assert hellinger(signature, turned) < 0.02
    (flat, _), = part_views(PARTS["bobbin"], CAMERA, [0.0])
    flat = voxel_downsample(flat, 0.003)
    assert hellinger(signature, vfh(flat, estimate_normals(flat, 16))) > 0.3
    (disk, _), = part_views(PARTS["unwinding_disk"], CAMERA, [30.0])
    disk = voxel_downsample(disk, 0.003)
    assert hellinger(signature, vfh(disk, estimate_normals(disk, 16))) > 0.3


@pytest.fixture(scope="module")
def group_view():
    """Two parts and a ball: a cloud without symmetry, so every degree of freedom of a transform shows."""
    up = np.array([0.0, 0.0, -1.0])
    parts = [Placed(PARTS["bobbin"], Pose(np.array([-0.04, 0.0, 0.6]), unit([0.2, 0.1, -1.0]))),
             Placed(PARTS["unwinding_disk"], Pose(np.array([0.07, 0.03, 0.64]), up))]
    scene = Tabletop(parts, [Sphere(np.array([0.0, -0.08, 0.62]), 0.02)], up, -100.0)
    points, label = depth_cloud(scene, DepthCamera(noise_at_1m=0.0), np.random.default_rng(0))
    return voxel_downsample(points[label != TABLE], 0.003)


@pytest.mark.parametrize("method", ["point", "plane"])
def test_icp_recovers_a_known_transform(group_view, method):
    target = group_view
    c = target.mean(axis=0)  # 3-4° about the part's centroid, 8 mm off
    r = rotation_matrix(np.deg2rad([3.0, -2.0, 4.0]))
    truth = transform(r, c - r @ c + [0.006, -0.004, 0.005])
    source = (target - truth[:3, 3]) @ truth[:3, :3]  # truth maps source onto target
    result = icp(source, target, max_corr=0.02, iterations=60, method=method,
                 target_normals=estimate_normals(target, 16))
    assert result.converged and result.fitness == 1.0 and result.rmse < 1e-5
    assert np.linalg.norm(result.transform[:3, 3] - truth[:3, 3]) < 1e-5
    assert np.degrees(angle_between(result.transform, truth)) < 1e-3


def test_point_to_plane_on_a_flat_disk_falls_back_and_stays_put():
    rng = np.random.default_rng(3)
    r, a = 0.05 * np.sqrt(rng.uniform(size=3000)), rng.uniform(0, 2 * np.pi, 3000)
    disk = np.stack([r * np.cos(a), r * np.sin(a), np.full(3000, 0.5)], axis=1)
    normals = np.tile([0.0, 0.0, -1.0], (3000, 1))
    result = icp(disk + np.array([0.0, 0.0, 0.002]), disk, max_corr=0.01, method="plane", target_normals=normals)
    assert np.isfinite(result.transform).all() and result.rmse < 5e-4
    assert abs(result.transform[2, 3] + 0.002) < 1e-4


def test_template_database_round_trip_and_nearest(tmp_path):
    templates = [make_template(name, points, 0.003, pose) for name in ("bobbin", "unwinding_disk")
                 for points, pose in part_views(PARTS[name], CAMERA, [0.0, 20.0, 40.0])]
    db = TemplateDatabase(templates, 0.003)
    db.save(tmp_path / "db.npz")
    loaded = TemplateDatabase.load(tmp_path / "db.npz")
    assert [t.name for t in loaded.templates] == [t.name for t in templates] and loaded.voxel == 0.003
    assert all(np.array_equal(a.points, b.points) and np.array_equal(a.sensor_T_part, b.sensor_T_part)
               for a, b in zip(loaded.templates, templates, strict=True))
    near = loaded.nearest_per_name(templates[4].signature)
    assert near[0] == (4, 0.0) and {loaded.templates[i].name for i, _ in near} == {"bobbin", "unwinding_disk"}
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(CloudError, match="not a template database"):
        TemplateDatabase.load(tmp_path / "bad.npz")


def test_a_face_on_roll_is_not_taken_for_the_larger_disk():
    """Face-on, a roll is a flat disc that fits on the disk's larger face: coverage tells them apart."""
    database = TemplateDatabase([make_template(name, points, 0.003, pose) for name in ("cloth_roll", "unwinding_disk")
                                 for points, pose in part_views(PARTS[name], CAMERA, [0.0, 10.0])], 0.003)
    (roll, _), = part_views(PARTS["cloth_roll"], CAMERA, [5.0], rng=np.random.default_rng(4))
    disk_face = next(t for t in database.templates if t.name == "unwinding_disk")
    _, matches = recognize(roll, database, Settings(remove_plane=False))
    assert [m.name for m in matches] == ["cloth_roll"] and matches[0].coverage > 0.8
    # the disk explains the roll's points as well as the roll does, but the roll covers only about
    # ((55 + 8) / 70)^2 of it (8 mm correspondences)
    tree, rng = cKDTree(disk_face.points), np.random.default_rng(0)
    start = coarse_align(roll, estimate_normals(roll, 16), disk_face.points, disk_face.normals, tree, Settings(), rng)
    on_disk = register(roll, disk_face.points, disk_face.normals, start.transform, tree, Settings(), rng)
    covered = coverage(cKDTree(roll), disk_face.points, np.linalg.inv(on_disk.transform), 0.008)
    assert on_disk.fitness > 0.95 and covered < 0.82 and covered < matches[0].coverage - 0.1


def _face_on_bobbin(tilt_deg: float, side_kept: float) -> tuple[np.ndarray, np.ndarray]:
    """A noisy bobbin view with only ``side_kept`` of its side points (dense stereo misses a grazing side)."""
    (points, camera_T_part), = part_views(PARTS["bobbin"], CAMERA, [tilt_deg], rng=np.random.default_rng(3))
    local_z = (points - camera_T_part[:3, 3]) @ camera_T_part[:3, 2]
    keep = (local_z > -0.003) | (np.random.default_rng(1).random(len(points)) < side_kept)
    return points[keep], camera_T_part


def test_a_face_on_part_showing_little_side_is_recognised_from_its_face():
    database = TemplateDatabase([make_template(name, points, 0.003, pose) for name in PARTS
                                 for points, pose in part_views(PARTS[name], CAMERA, [0.0, 10.0, 20.0, 30.0])],
                                0.003)
    cluster, truth = _face_on_bobbin(12.0, 0.3)
    points = voxel_downsample(cluster, 0.003)
    # the premise: no view is near by signature (measured 1.40 for the nearest, a roll's)
    nearest = database.nearest_per_name(vfh(points, estimate_normals(points, 16)))[0][1]
    assert nearest > Settings().max_signature_distance
    centre, normal, radius = face_on(points, 0.004, np.zeros(3))
    assert np.linalg.norm(centre - truth[:3, 3]) < 0.002 and np.degrees(np.arccos(normal @ truth[:3, 2])) < 1.0
    assert 0.035 < radius < 0.040  # an annulus of 35 and 11 mm spreads like a 36.7 mm disk
    _, matches = recognize(cluster, database, Settings(remove_plane=False))
    assert [m.name for m in matches] == ["bobbin"]
    assert np.linalg.norm(matches[0].scene_T_part[:3, 3] - truth[:3, 3]) < 0.001  # measured 0.08 mm


def test_face_on_needs_most_of_the_cluster_in_one_plane():
    directions = np.random.default_rng(0).normal(size=(4000, 3))
    ball = np.array([0.0, 0.0, 0.7]) + 0.025 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    assert face_on(voxel_downsample(ball[ball[:, 2] < 0.7], 0.003), 0.004, np.zeros(3)) is None  # the seen cap
    (side_on, _), = part_views(PARTS["bobbin"], CAMERA, [50.0])
    assert face_on(voxel_downsample(side_on, 0.003), 0.004, np.zeros(3)) is None


def test_no_part_is_tried_on_a_face_less_than_half_its_radius():
    directions = np.random.default_rng(0).normal(size=(4000, 3))
    ball = np.array([0.0, 0.0, 0.7]) + 0.015 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    cap = voxel_downsample(ball[ball[:, 2] < 0.7], 0.003)  # a small ball's seen cap is nearly flat
    face = face_on(cap, 0.004, np.zeros(3))
    assert face is not None and face[2] < 0.5 * min(p.radius for p in PARTS.values())
    database = TemplateDatabase([make_template(name, points, 0.003, pose) for name in PARTS
                                 for points, pose in part_views(PARTS[name], CAMERA, [0.0, 20.0])], 0.003)
    assert database.radius("bobbin") == pytest.approx(PARTS["bobbin"].radius, abs=0.002)
    assert _by_face(cap, vfh(cap, estimate_normals(cap, 16)), database, Settings(), np.zeros(3)) == {}
    cluster, _ = _face_on_bobbin(12.0, 0.3)
    bobbin = voxel_downsample(cluster, 0.003)
    tries = _by_face(bobbin, vfh(bobbin, estimate_normals(bobbin, 16)), database, Settings(), np.zeros(3))
    assert sorted(database.templates[i].name for i in tries) == sorted(PARTS)  # a bobbin's face: the disk's is 2x


def test_the_signature_route_tries_no_view_past_the_signature_gate():
    def signature(distance: float) -> np.ndarray:
        """A signature at this Hellinger distance from the one with all its weight in bin 0."""
        w = 1.0 - (1.0 - distance**2 / 2) ** 2
        out = np.zeros(SIZE)
        out[:2] = 1.0 - w, w
        return out

    empty = np.zeros((1, 3))
    database = TemplateDatabase([Template(name, empty, empty, signature(d), np.eye(4))
                                 for name, d in (("near", 0.9), ("within", 1.2), ("past", 1.4))], 0.003)
    settings = Settings()
    assert settings.max_signature_distance < 1.4 < 0.9 + settings.signature_margin
    tries = _by_signature(signature(0.0), database, settings)
    assert sorted(database.templates[i].name for i in tries) == ["near", "within"]
    assert _by_signature(signature(0.0), TemplateDatabase(database.templates[2:], 0.003), settings) == {}


def test_a_face_start_puts_a_view_on_its_own_face_unmoved():
    (_, camera_T_part), = part_views(PARTS["bobbin"], CAMERA, [20.0])
    start = face_start(camera_T_part, camera_T_part[:3, 3], camera_T_part[:3, 2], np.zeros(3))
    np.testing.assert_allclose(start, np.eye(4), atol=1e-9)
    # turned about the viewing axis, the part's face and the side it shows turn with it
    turn = transform(rotation_matrix(unit(camera_T_part[:3, 3]) * 0.7), np.zeros(3))
    moved = turn @ camera_T_part
    np.testing.assert_allclose(face_start(camera_T_part, moved[:3, 3], moved[:3, 2], np.zeros(3)), turn, atol=1e-9)


def test_repeated_points_cluster_as_one_without_quadratic_memory():
    """A depth camera writes (0, 0, 0) for every invalid pixel: 20 000 repeats used to need ~10 GB of pairs."""
    rng = np.random.default_rng(5)
    blobs = [rng.normal(size=(1500, 3)) * 0.004 + centre for centre in ([0.1, 0, 0.6], [-0.1, 0, 0.6])]
    plain = euclidean_clusters(np.vstack(blobs), 0.01, 10)
    with_zeros = euclidean_clusters(np.vstack([blobs[0], np.zeros((20_000, 3)), blobs[1]]), 0.01, 10)
    assert [c.size for c in with_zeros] == [20_000, *[c.size for c in plain]]
    assert np.all(with_zeros[0].index == np.arange(1500, 21_500)) and np.allclose(with_zeros[0].centroid, 0.0)
    assert all(np.allclose(a.centroid, b.centroid) for a, b in zip(with_zeros[1:], plain, strict=True))

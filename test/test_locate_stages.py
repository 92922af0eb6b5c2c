"""Unit tests of the locator's stages on synthetic data with known answers."""

import cv2
import numpy as np
import pytest

from cyl_locator.calibration.distortion import unit_rays
from cyl_locator.locate import cross, rim, stripes
from cyl_locator.locate.circle import consensus, geometric_fit, hyper_fit, plane_basis
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.lines import Line2D, face_segments, fit_tls, ransac_line
from cyl_locator.locate.rim import RimModel, contour_points
from cyl_locator.locate.spatial import FacePlane, Line3D, backprojected_plane, face_plane, intersect_planes
from cyl_locator.locate.stripes import clip_to_image, coarse_lines, hough_lines, line_paths, profile_centres


def gaussian_profiles(centres, sigma=1.3, peak=180.0, background=60.0, clip=None):
    k = np.arange(-6.0, 6.01, 1.0)
    prof = background + peak * np.exp(-0.5 * ((k[None, :] - np.asarray(centres)[:, None]) / sigma) ** 2)
    return (np.minimum(prof, clip) if clip else prof), k


def test_profile_centres_are_unbiased_also_when_saturated():
    truth = np.linspace(-1.5, 1.5, 31)
    for clip in (None, 200.0):
        prof, k = gaussian_profiles(truth, clip=clip)
        offset, height, saturated = profile_centres(prof, k, saturation=199.5 if clip else 254.0)
        assert np.abs(offset - truth).max() < 0.03
        assert saturated.all() == (clip is not None)
        assert np.all(height > 100)


def test_ransac_then_tls_ignores_outliers():
    rng = np.random.default_rng(0)
    s = np.linspace(-1, 1, 300)
    pts = np.stack([s, 0.3 * s + 0.1], axis=1) + rng.normal(0, 1e-4, (300, 2))
    pts[::7] += rng.uniform(-0.2, 0.2, (len(pts[::7]), 2))  # 14 % gross outliers
    inl = ransac_line(pts, np.ones(300), 5e-4)
    line = fit_tls(pts[inl], np.ones(inl.sum()))
    np.testing.assert_allclose(abs(line.direction @ np.array([1, 0.3]) / np.hypot(1, 0.3)), 1.0, atol=1e-6)
    assert abs(line.distance(np.array([[0.0, 0.1]]))[0]) < 2e-5


def test_face_segments_keep_both_sides_of_a_bore_and_drop_specks():
    pos = np.concatenate([np.arange(0, 50), np.arange(80, 130), [200, 201]]).astype(float)
    mask = face_segments(pos, np.ones(len(pos), bool), max_gap=5, min_samples=8)
    assert mask[:100].all() and not mask[100:].any()


def test_plane_intersection_recovers_a_3d_line(sim_config):
    rig = sim_config.rig
    point, direction = np.array([0.03, -0.01, 0.36]), np.array([0.7, 0.7, -0.1]) / np.linalg.norm([0.7, 0.7, -0.1])
    planes = []
    for side in ("left", "right"):
        X = rig.to_camera_frame(side, np.stack([point, point + 0.05 * direction]))
        xy = X[:, :2] / X[:, 2:3]
        d = xy[1] - xy[0]
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        planes.append(backprojected_plane(rig, side, np.array([n[0], n[1], -n @ xy[0]])))
    line = intersect_planes(*planes)
    assert abs(abs(line.direction @ direction) - 1) < 1e-12
    rel = point - line.point
    assert np.linalg.norm(rel - (rel @ line.direction) * line.direction) < 1e-12
    assert 5 < line.plane_angle_deg < 30


def test_face_plane_of_skew_lines():
    a = Line3D(np.array([0.0, 0.0, 0.35]), np.array([1.0, 0.0, 0.0]), 10.0)
    b = Line3D(np.array([0.0, 0.0, 0.35002]), np.array([0.0, 1.0, 0.0]), 10.0)
    plane = face_plane(a, b)
    np.testing.assert_allclose(plane.point, [0, 0, 0.35001], atol=1e-12)
    np.testing.assert_allclose(plane.normal, [0, 0, -1], atol=1e-12)  # toward the camera
    assert plane.skew_gap == pytest.approx(2e-5)


def test_hyper_and_geometric_circle_fits():
    rng = np.random.default_rng(1)
    a = rng.uniform(0.3, 2.2, 200)  # a partial arc
    pts = np.array([0.01, -0.02]) + 0.055 * np.stack([np.cos(a), np.sin(a)], axis=1)
    c, r = hyper_fit(pts)
    np.testing.assert_allclose(c, [0.01, -0.02], atol=1e-12)
    assert r == pytest.approx(0.055)
    noisy = pts + rng.normal(0, 2e-5, pts.shape)
    fit = geometric_fit(noisy, c + 0.001, 0.055, fit_radius=False)
    assert np.linalg.norm(fit.centre - [0.01, -0.02]) < 1e-5


@pytest.mark.parametrize("fit_radius", [False, True])
def test_points_that_do_not_determine_a_circle_leave_it_undetermined(fit_radius):
    """All at one place (a degenerate rim pass): no error and no NaN, the start and an infinite covariance."""
    start = np.array([1e-3, -2e-3])
    fit = geometric_fit(np.tile([0.05, 0.0], (12, 1)), start, 0.05, fit_radius=fit_radius, reject=3.0)
    assert np.array_equal(fit.centre, start) and np.isinf(fit.covariance).all()


def test_consensus_rejects_a_biased_arc():
    a = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    radii = np.full(240, 0.05)
    pts = 0.05 * np.stack([np.cos(a), np.sin(a)], axis=1)
    biased = (a > np.pi) & (a < 1.8 * np.pi)  # 40 % of the rim seen 0.5 mm inside (a shading edge)
    pts[biased] *= 1 - 0.0005 / 0.05
    inliers = consensus(pts, radii, np.array([0.0003, 0.0]), 1e-4)
    assert np.array_equal(inliers, ~biased)
    fit = geometric_fit(pts[inliers], np.zeros(2) + 2e-4, radii[inliers], fit_radius=False)
    assert np.linalg.norm(fit.centre) < 1e-9


def test_contour_rays_graze_the_rounded_edge():
    normal = np.array([0.05, -0.03, -1.0]) / np.linalg.norm([0.05, -0.03, -1.0])
    plane = FacePlane(point=np.array([0.04, 0.0, 0.35]), normal=normal, skew_gap=0.0, crossing_angle_deg=90.0)
    basis = plane_basis(normal)
    model = RimModel(radius=0.055, fillet=0.003)
    az = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    pts, usable = contour_points(plane, basis, np.zeros(2), model, np.zeros(3), az)
    assert 0.3 < usable.mean() < 1.0
    # tube normal at the contour point is perpendicular to the viewing ray
    e_rho = np.cos(az)[:, None] * basis[0] + np.sin(az)[:, None] * basis[1]
    rel = pts - plane.point
    rho = rel @ e_rho.T
    rho = np.diag(rho)
    h = rel @ normal
    tube = np.stack([rho - (model.radius - model.fillet), h + model.fillet], axis=1)
    np.testing.assert_allclose(np.linalg.norm(tube, axis=1), model.fillet, atol=1e-12)
    n_tube = (tube[:, :1] * e_rho + tube[:, 1:] * normal) / model.fillet
    view = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", n_tube, view)[usable]).max() < 1e-3


def test_clip_to_image():
    s0, s1 = clip_to_image(np.array([640.0, 480.0]), np.array([1.0, 0.0]), 1280, 960, margin=0)
    assert (s0, s1) == (-640.0, 639.0)
    assert clip_to_image(np.array([-5.0, 480.0]), np.array([0.0, 1.0]), 1280, 960)[1] < 0


def test_line_paths_are_np_arange_along_each_line_to_the_last_bit():
    rng = np.random.default_rng(3)
    points = rng.uniform(-200, 1400, (300, 2))
    angles = rng.uniform(0, 2 * np.pi, 300)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    directions[:10] = [1.0, 0.0]  # along the rows and the columns too
    directions[10:20] = [0.0, -1.0]
    step = 6.0 + rng.uniform(0, 1e-3)
    px, normals, counts = line_paths(points, directions, 1280, 960, 10.0, step)
    expected = []
    for p, d in zip(points, directions, strict=True):
        s0, s1 = clip_to_image(p, d, 1280, 960, 10.0)
        expected.append(p + np.arange(s0, s1, step)[:, None] * d if s1 > s0 else np.zeros((0, 2)))
    assert list(counts) == [len(e) for e in expected] and 0 in counts and counts.max() > 100
    assert np.array_equal(px, np.concatenate(expected))
    assert np.array_equal(normals, np.repeat(np.stack([-directions[:, 1], directions[:, 0]], axis=1), counts, axis=0))


def _candidate_of(rig, side: str, points: np.ndarray):
    """A stereo candidate line through the projections of 3-D points (left optical frame, m)."""
    cam = rig.camera(side)
    xy = cam.normalised(rig.project(side, points))
    line = fit_tls(xy)
    pos = line.position(xy)
    return cross.Candidate(line, xy, np.full(len(xy), 50.0), unit_rays(xy) @ rig.rotation_to_left(side).T,
                           backprojected_plane(rig, side, line.homogeneous), (float(pos.min()), float(pos.max())))


def test_stereo_overlap_is_not_spoilt_by_stray_samples_and_tells_unrelated_stretches(sim_config):
    """One stripe seen by both cameras covers the same stretch of its 3-D line, stray samples or not; the
    samples' depth is the line's."""
    rig = sim_config.rig
    point, direction = np.array([0.01, -0.005, 0.36]), np.array([0.6, 0.8, 0.0])
    stretch = point + np.linspace(-0.03, 0.03, 40)[:, None] * direction
    stray = point + np.array([0.15, 0.2, -0.17])[:, None] * direction  # three specks far along the line
    left = _candidate_of(rig, "left", np.vstack([stretch, stray]))
    right = _candidate_of(rig, "right", stretch)
    line = Line3D(point, direction, 0.0)

    def overlap(lc, rc) -> float:
        planes = (backprojected_plane(rig, "right", rc.line.homogeneous),
                  backprojected_plane(rig, "left", lc.line.homogeneous))
        centres = (rig.camera_centre("left"), rig.camera_centre("right"))
        iou, depth = cross._overlap((lc, rc), planes, centres, line, 12.0 / rig.left.K[0, 0])
        assert abs(depth - point[2]) < 1e-4  # the line runs at one depth
        return iou

    assert overlap(left, right) > 0.8
    elsewhere = _candidate_of(rig, "right", stretch + 0.05 * direction)  # the same line, a stretch further on
    assert overlap(left, elsewhere) < 0.5


def test_each_run_of_a_stripe_in_line_with_its_continuation_is_a_candidate(sim_config):
    """A face stripe and, past a gap, its continuation on the background nearly in line with it."""
    rig = sim_config.rig
    cam = rig.camera("left")
    image = np.full((cam.height, cam.width), 20, np.uint8)
    cv2.line(image, (300, 300), (560, 450), 200, 3)   # on the face
    cv2.line(image, (720, 543), (1100, 762), 200, 3)  # on the background, 1 px off the face's line
    cv2.line(image, (400, 700), (700, 180), 200, 3)   # the other line of the cross
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    found = cross.candidates(rig, "left", image, LocatorConfig())
    along = [c for c in found if abs(c.line.direction[1] / c.line.direction[0] - 0.577) < 0.05]
    extents = [np.ptp(cam.pixels(c.xy)[:, 0]) for c in along]
    assert any(200 < e < 300 for e in extents), extents  # the face's run alone
    assert any(e > 700 for e in extents), extents  # both runs together


def test_a_stripe_cut_to_a_stretch_keeps_its_ends_where_the_stretch_ends(sim_config):
    """Cut and refitted, a stripe's end pixels and spans still name the same points of the image."""
    cam = sim_config.rig.left
    direction = np.array([0.8, 0.6])
    start = np.array([-0.12, -0.05])  # the line's reference point, well off the samples' centre
    u = np.linspace(0.0, 0.2, 400)
    xy = start + u[:, None] * direction + 2e-5 * np.sin(40 * u)[:, None] * np.array([-0.6, 0.8])
    stripe = cross.Stripe(pixels=cam.pixels(xy), line=Line2D(start, direction), ends=cam.pixels(xy[[0, -1]]),
                          rms_px=0.1, saturated_fraction=0.0, spans=[(0.0, 0.2)])
    cut = cross._cut(cam, stripe, [(0.05, 0.15)], trim=0.005)
    assert cut.line.point @ direction != pytest.approx(start @ direction)  # refitted: another reference point
    expected = cam.pixels(start + np.array([0.05, 0.15])[:, None] * direction)
    assert np.abs(cut.ends - expected).max() < 0.1  # pixels
    a, b = cut.spans[0]
    assert np.abs(cam.pixels(cut.line.point + np.array([a, b])[:, None] * cut.line.direction) - expected).max() < 0.1


def test_coarse_lines_do_not_depend_on_the_sign_their_fit_gives(monkeypatch):
    """Each coarse line's direction has a fixed sign, whatever sign its axis fit gives: every build samples alike."""
    image = np.zeros((240, 320), np.uint8)
    for (x0, y0), (x1, y1) in (((10, 200), (300, 40)), ((20, 30), (290, 220)), ((150, 5), (170, 235))):
        cv2.line(image, (x0, y0), (x1, y1), 200, 3)
    found = coarse_lines(image)
    assert len(found) >= 3
    assert all(d[0] > 0 or (d[0] == 0 and d[1] > 0) for _, d, _ in found)
    support = stripes._hough_support

    def flipped(*args):
        votes, score, centres, axes = support(*args)
        return votes, score, centres, -axes

    monkeypatch.setattr(stripes, "_hough_support", flipped)
    for (p, d, score), (q, e, other) in zip(found, coarse_lines(image), strict=True):
        assert np.array_equal(p, q) and np.array_equal(d, e) and score == other


def test_equal_outline_edges_rank_in_their_order_along_the_profile():
    """Of equally strong steps the first along the profile ranks first, whatever order a CPU's sort gives ties."""
    offsets = np.arange(-10.0, 10.01, 0.5)
    levels = np.array([60.0, 140.0, 60.0])  # two 80 DN steps of one profile, up then down
    edges = np.array([-2.25, 2.75])
    profile = levels[np.searchsorted(edges, offsets)]
    profiles = np.stack([profile, profile[::-1]])
    found, gradient, _ = rim._edges(profiles, offsets, min_gradient=6.0, count=2)
    assert gradient[0, 0] == gradient[0, 1] > 0  # a tie
    np.testing.assert_allclose(found[0], [-2.25, 2.75], atol=0.05)
    np.testing.assert_allclose(found[1], [-2.75, 2.25], atol=0.05)


def test_hough_lines_are_opencvs_to_the_last_bit():
    rng = np.random.default_rng(11)
    compared = 0
    for k in range(40):
        h, w = (240, 320) if k < 10 else tuple(int(v) for v in rng.integers(20, 260, 2))
        mask = (rng.random((h, w)) < rng.uniform(0.002, 0.03)).astype(np.uint8)
        for _ in range(int(rng.integers(1, 5))):  # lines at every angle, some crossing the image
            a, b = rng.uniform([0, 0], [w, h]), rng.uniform([0, 0], [w, h])
            cv2.line(mask, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, int(rng.integers(1, 3)))
        found = cv2.HoughLines(mask, 1, np.pi / 180, 25)
        pts = np.argwhere(mask)[:, ::-1].astype(float)  # (x, y), row by row as the accumulator counts them
        rho, theta = hough_lines(pts, w, h, 25, 10**6)
        if found is None:
            assert len(rho) == 0
            continue
        assert rho.dtype == theta.dtype == np.float32
        assert np.array_equal(rho, found[:, 0, 0]) and np.array_equal(theta, found[:, 0, 1])
        compared += len(rho)
    assert compared > 1000

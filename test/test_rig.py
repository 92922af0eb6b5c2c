import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.paths import config_file


@pytest.fixture(scope="module")
def rig():
    return load_stereo_yaml(config_file("stereo.yaml"))


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(4)
    return np.column_stack([rng.uniform(-0.05, 0.12, 300), rng.uniform(-0.08, 0.08, 300), rng.uniform(0.3, 0.5, 300)])


def test_right_camera_centre_maps_to_origin(rig):
    centre = rig.camera_centre("right")
    np.testing.assert_allclose(rig.to_camera_frame("right", centre), 0.0, atol=1e-15)
    assert np.linalg.norm(centre) == pytest.approx(rig.baseline)


def test_fundamental_matrix_epipolar_constraint(rig, points):
    def undistorted_pixels(side):
        X = rig.to_camera_frame(side, points)
        uv = rig.camera(side).K @ (X / X[:, 2:3]).T
        return uv.T

    ul, ur = undistorted_pixels("left"), undistorted_pixels("right")
    F = rig.fundamental_matrix()
    residual = np.einsum("ij,jk,ik->i", ur, F, ul)
    # distance of the right point to its epipolar line, pixels
    lines = ul @ F.T
    dist = np.abs(residual) / np.hypot(lines[:, 0], lines[:, 1])
    assert dist.max() < 1e-9
    # and a wrong correspondence is far from it
    wrong = np.abs(np.einsum("ij,jk,ik->i", ur[::-1], F, ul)) / np.hypot(lines[:, 0], lines[:, 1])
    assert np.median(wrong) > 1.0


def test_rays_pass_through_the_points(rig, points):
    for side in ("left", "right"):
        origin, dirs = rig.rays(side, rig.project(side, points))
        rel = points - origin
        along = np.einsum("ij,ij->i", rel, dirs)
        off_ray = np.linalg.norm(rel - along[:, None] * dirs, axis=1)
        assert off_ray.max() < 1e-10


def test_rectification_aligns_rows(rig, points):
    R1, R2, P1, P2 = rig.rectification()

    def rectified(R_rect, P, X):
        h = (P[:, :3] @ (R_rect @ X.T)).T + P[:, 3]
        return h[:, :2] / h[:, 2:3]

    left = rectified(R1, P1, points)
    # P2 projects points of the rectified left frame; R2 takes right-frame points to the rectified right frame
    right = rectified(R1, P2, points)
    via_right = rectified(R2, np.hstack([P2[:, :3], np.zeros((3, 1))]), rig.to_camera_frame("right", points))
    np.testing.assert_allclose(via_right, right, atol=1e-8)
    np.testing.assert_allclose(left[:, 1], right[:, 1], atol=1e-8)
    depth = (R1 @ points.T)[2]
    np.testing.assert_allclose(left[:, 0] - right[:, 0], P1[0, 0] * rig.baseline / depth, rtol=1e-9)


def test_to_camera_info_makes_a_ros_message(rig):
    for side in ("left", "right"):
        msg = CameraInfo(**rig.to_camera_info(side))
        assert (msg.width, msg.height) == (1280, 960)
        assert msg.distortion_model == "plumb_bob" and len(msg.d) == 5
        np.testing.assert_array_equal(np.reshape(msg.k, (3, 3)), rig.camera(side).K)
    right = CameraInfo(**rig.to_camera_info("right"))
    assert right.p[3] == pytest.approx(-right.p[0] * rig.baseline, rel=1e-12)

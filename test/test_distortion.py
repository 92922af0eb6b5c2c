import cv2
import numpy as np
import pytest

from cyl_locator.calibration.distortion import distort, undistort
from cyl_locator.calibration.rig import CameraModel

MODELS = {
    "plumb_bob": np.array([-0.072, 0.094, 0.0004, -0.0003, -0.021]),
    "rational_polynomial": np.array([0.31, -0.12, 0.0007, -0.0004, 0.02, 0.55, -0.09, 0.04]),
}


@pytest.fixture
def points():
    return np.random.default_rng(1).uniform([-0.45, -0.35], [0.45, 0.35], (2000, 2))


@pytest.mark.parametrize("model", MODELS)
def test_distort_matches_opencv(model, points):
    K = np.array([[1650.0, 0.0, 640.0], [0, 1651.0, 480.0], [0, 0, 1]])
    obj = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, MODELS[model])
    cam = CameraModel(K, MODELS[model], 1280, 960, model)
    np.testing.assert_allclose(cam.project(obj), ref.reshape(-1, 2), atol=1e-8)


@pytest.mark.parametrize("model", MODELS)
def test_undistort_inverts_distort(model, points):
    back = undistort(distort(points, MODELS[model]), MODELS[model])
    assert np.abs(back - points).max() < 1e-13


def test_camera_rays_point_through_pixels():
    cam = CameraModel(np.array([[1600.0, 0, 630.0], [0, 1602.0, 470.0], [0, 0, 1]]), MODELS["plumb_bob"], 1280, 960)
    px = np.random.default_rng(2).uniform([0, 0], [1279, 959], (500, 2))
    rays = cam.rays(px)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
    np.testing.assert_allclose(cam.project(rays * 0.4), px, atol=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_undistort_is_opencvs_iteration(model, points):
    """The compiled undistortion is OpenCV's undistortPointsIter (1e-14 or 50 iterations) to the last bit; far
    out, where the model folds back, too."""
    wide = np.vstack([points, 1.6 * points])
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-14)
    ref = cv2.undistortPointsIter(wide.reshape(-1, 1, 2), np.eye(3), MODELS[model], None, None, criteria)
    assert np.array_equal(undistort(wide, MODELS[model]), ref.reshape(-1, 2))

"""A simulated cell's hidden truth: deviations within the tolerances, the arm's errors, the grasp budget."""

from dataclasses import replace

import numpy as np
import pytest

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import face_transform, from_pose_vector, transform
from cyl_locator.sim.cell_truth import Tolerances, draw, handeye_error, load_truth, save_truth, stereo_error
from cyl_locator.sim.grasp_budget import split
from cyl_locator.sim.ursim.arm_motion import ROBOT_MODE, RUNTIME_PLAYING, SimArm

TCP = from_pose_vector([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
NOMINAL_RIG = load_rig(config_file("stereo.yaml"))
NOMINAL_X, _ = load_handeye(config_file("handeye.yaml"))


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_every_cell_differs_from_the_nominal_files_within_the_tolerances(seed):
    truth = draw(seed, parts=("bobbin",))
    tol = Tolerances()
    stereo = stereo_error(truth, NOMINAL_RIG)  # what using the nominal file would cost
    assert 0.01 < stereo["focal_pct"] <= 100 * tol.focal_fraction + 0.02
    assert 0.5 < stereo["principal_point_px"] <= np.hypot(10, 10)
    assert stereo["baseline_mm"] <= 1000 * tol.baseline_m + 1e-9
    assert 0.0 < stereo["rotation_deg"] <= 0.5 + 1e-9
    mount = handeye_error(truth, NOMINAL_X)
    assert 0.3 < mount["translation_mm"] <= np.sqrt(3) * 5 and 0.0 < mount["rotation_deg"] <= 2.0 + 1e-9
    assert abs(truth.table_z_m) <= tol.table_height_m and abs(truth.part_length_m["bobbin"]) <= tol.part_length_m
    assert stereo_error(truth, truth.rig) == pytest.approx(dict.fromkeys(stereo, 0.0), abs=1e-9)


def test_cells_are_seeded():
    assert np.array_equal(draw(3).tcp_T_camera, draw(3).tcp_T_camera)
    assert not np.array_equal(draw(3).tcp_T_camera, draw(4).tcp_T_camera)


def test_the_arm_reports_its_calibrated_pose_a_few_tenths_of_a_millimetre_off():
    rng = np.random.default_rng(0)
    errors = []
    for seed in range(1, 6):
        truth = draw(seed)
        physical, reported = replace(truth.arm, tool0_T_tcp=TCP), replace(truth.controller_arm, tool0_T_tcp=TCP)
        for q in np.radians([0, -90, 90, -90, -90, 0]) + rng.uniform(-0.4, 0.4, (10, 6)):
            errors.append(1000 * np.linalg.norm(physical.tcp(q)[:3, 3] - reported.tcp(q)[:3, 3]))
    assert np.min(errors) > 0.02 and 0.1 < np.median(errors) < 0.35 and np.max(errors) < 0.6


def test_the_simulated_arm_moves_truly_and_reports_what_its_controller_believes():
    truth = draw(2)
    arm = SimArm(truth.controller_arm, physical=truth.arm, repeatability_sigma_m=truth.repeatability_sigma_m, seed=2)
    arm.set_tcp(TCP)
    arm.robot_mode, arm.runtime_state = ROBOT_MODE["running"], RUNTIME_PLAYING
    stops = []
    for k in range(2):
        target = arm.tcp_pose() + np.array([0.03, -0.02, 0.01 * k, 0, 0, 0])
        assert arm.command("movel", target, 0.25, 1.2) == ""
        for _ in range(1000):
            arm.step(0.002)
        assert not arm.moving
        assert np.allclose(arm.tcp_pose(), target, atol=1e-6)  # the controller reports it reached the target
        stops.append(arm.true_tcp()[:3, 3] - from_pose_vector(target)[:3, 3])
    assert all(3e-5 < np.linalg.norm(s) < 8e-4 for s in stops)  # where it really is: off by the arm's error
    assert 0.0 < np.linalg.norm(stops[1] - stops[0]) < 3e-4  # and not the same error at every stop
    exact = SimArm()
    assert np.allclose(exact.true_tcp(), exact.arm.tcp(exact.q))  # without a truth the arm is exact


def test_the_truth_file_round_trips(tmp_path):
    truth = draw(7, parts=("bobbin", "cloth_roll"))
    back = load_truth(save_truth(truth, tmp_path))
    assert np.allclose(back.tcp_T_camera, truth.tcp_T_camera)
    assert (back.arm.a, back.arm.theta, back.controller_arm.d) == (truth.arm.a, truth.arm.theta, truth.controller_arm.d)
    assert np.allclose(back.rig.R, truth.rig.R) and np.allclose(back.rig.left.K, truth.rig.left.K)
    assert back.part_length_m == pytest.approx(truth.part_length_m) and back.table_z_m == truth.table_z_m
    (tmp_path / "broken.json").write_text('{"seed": 1}')
    with pytest.raises(ValueError, match="not a cell truth file"):
        load_truth(tmp_path / "broken.json")


def test_the_grasp_error_splits_into_measurement_calibration_and_execution():
    face = from_pose_vector([-0.45, -0.25, 0.12, 0.02, -0.03, 0.4])
    n, x_axis, y_axis = face[:3, 2], face[:3, 0], face[:3, 1]
    view_camera = from_pose_vector([-0.46, -0.24, 0.47, np.pi, 0.05, 0.1])  # V X: the camera as believed
    true_position = (np.linalg.inv(view_camera) @ np.append(face[:3, 3] + 2e-4 * x_axis, 1.0))[:3]  # calib: 0.2 mm
    measured_position = true_position + view_camera[:3, :3].T @ (1e-4 * y_axis + 5e-4 * n)  # 0.1 mm across, 0.5 along
    measured_normal = view_camera[:3, :3].T @ n
    measured_face = view_camera @ face_transform(measured_position, measured_normal)
    tcp = transform(face[:3, :3], face[:3, 3] - 0.01 * n + 2e-4 * x_axis + 1e-4 * y_axis + 3e-5 * x_axis)
    parts = split(face, measured_face, measured_position, measured_normal, true_position, tcp)
    assert parts["calibration_error_mm"] == pytest.approx(0.2, abs=1e-6)
    assert parts["measurement_error_mm"] == pytest.approx(0.1, abs=1e-6)  # the 0.5 mm along the axis is no error
    assert parts["execution_error_mm"] == pytest.approx(0.03, abs=1e-6)

"""A simulated cell's hidden truth: deviations within the tolerances, the arm's errors, the grasp budget."""

from dataclasses import replace

import numpy as np
import pytest

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.pick import PickSettings, plan, target_frame, tcp_seeing
from cyl_locator.robot.poses import (
    face_transform,
    from_pose_vector,
    inverse,
    rotation_matrix,
    to_pose_vector,
    transform,
)
from cyl_locator.sim.cell_truth import Tolerances, draw, handeye_error, load_truth, save_truth, stereo_error
from cyl_locator.sim.grasp_budget import lateral, parts, split
from cyl_locator.sim.ursim.arm_motion import ROBOT_MODE, RUNTIME_PLAYING, SimArm
from cyl_locator.sim.ursim.controller import Controller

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
    reported = transform(face[:3, :3], measured_face[:3, 3] - 0.01 * n)  # sent 10 mm deep along the normal
    tcp = transform(face[:3, :3], reported[:3, 3] + 3e-5 * x_axis)  # the arm 0.03 mm off where it says it is
    budget = split(face, measured_face, measured_position, measured_normal, true_position, tcp, reported)
    assert budget["calibration_error_mm"] == pytest.approx(0.2, abs=1e-6)
    assert budget["measurement_error_mm"] == pytest.approx(0.1, abs=1e-6)  # the 0.5 mm along the axis is no error
    assert budget["execution_error_mm"] == pytest.approx(0.03, abs=1e-6)


def settle(arm: SimArm, pose: np.ndarray) -> None:
    """Move the simulated arm linearly to a base_T_tcp and wait until it stops."""
    assert arm.command("movel", to_pose_vector(pose), 0.25, 1.2) == ""
    while arm.moving:
        arm.step(0.002)


def test_the_budget_parts_are_their_causes_and_add_up_to_what_the_gripper_measures():
    """One grasp on the simulated controller, arm and gripper; each part against its own cause, their sum
    against the gripper's lateral error (which nothing in the budget computes)."""
    truth = draw(4, parts=("bobbin",))
    controller = Controller(robot_mode="running", tcp=to_pose_vector(TCP), truth=truth)
    arm = controller.arm
    arm.runtime_state = RUNTIME_PLAYING
    face = from_pose_vector([-0.447, -0.253, 0.12, 0.01, -0.02, 0.3])  # the true face
    mount = transform(rotation_matrix(np.radians([0.01, -0.01, 0.0])), [3e-4, -2e-4, 1e-4])
    handeye = truth.tcp_T_camera @ mount  # calibrated: 0.37 mm and 0.014° off the true mount
    view = tcp_seeing(NOMINAL_RIG, handeye, target_frame(face[:3, 3], np.array([0.0, 0.0, 1.0])), 0.35)
    settle(arm, view)
    reported_view, camera = from_pose_vector(arm.tcp_pose()), arm.true_tcp() @ truth.tcp_T_camera
    true_position = (inverse(camera) @ face)[:3, 3]
    locator_error = np.array([2e-4, -1e-4, 5e-4])  # in the left optical frame
    measured_position, measured_normal = true_position + locator_error, camera[:3, :3].T @ face[:3, 2]
    measured_face = reported_view @ handeye @ face_transform(measured_position, measured_normal)  # B = V X M
    settings = PickSettings(expected_position=face[:3, 3], expected_normal=np.array([0.0, 0.0, 1.0]))
    settle(arm, plan(measured_face, view, settings)["grasp"])
    controller.set_part("bobbin", to_pose_vector(face).tolist())
    controller.set_digital_out(controller.gripper.channel, True)
    grasp = controller.gripper.last_grasp
    assert grasp["success"], grasp
    true_tcp, reported_tcp = from_pose_vector(grasp["true_tcp_pose"]), from_pose_vector(grasp["tcp_pose"])
    vectors = parts(face, measured_face, measured_position, measured_normal, true_position, true_tcp, reported_tcp)

    n = face[:3, 2]
    believed_camera = reported_view @ handeye
    causes = {  # each from where it arises in the simulation
        "measurement": lateral(believed_camera[:3, :3] @ locator_error, n),
        "calibration": lateral(((believed_camera - camera) @ np.append(true_position, 1.0))[:3], n),
        "execution": lateral(arm.true_tcp()[:3, 3] - from_pose_vector(arm.tcp_pose())[:3, 3], n)  # the arm
        + lateral(-settings.grasp_depth * measured_face[:3, 2], n),  # sent grasp_depth along the measured normal
    }
    for name, cause in causes.items():
        assert np.linalg.norm(cause) > 2e-5, name  # every part is there to be seen (> 0.02 mm)
        assert np.linalg.norm(vectors[name] - cause) < 1e-7, (name, vectors[name], cause)
    # the gripper measures across its own axis, the budget across the part's: they differ by at most twice
    # the TCP's distance from the face times the angle between the axes
    reach = float(np.linalg.norm(face[:3, 3] - true_tcp[:3, 3]))
    tolerance = 2 * reach * np.radians(grasp["angle_deg"]) + 1e-7
    assert 1000 * tolerance < 0.02  # 0.02 mm: well below each part
    assert abs(np.linalg.norm(sum(vectors.values())) - grasp["lateral_error_m"]) < tolerance
    assert split(face, measured_face, measured_position, measured_normal, true_position, true_tcp,
                 reported_tcp) == {f"{k}_error_mm": 1000 * np.linalg.norm(v) for k, v in vectors.items()}

"""Hand-eye calibration end to end in the simulated cell: collect over RTDE + ROS, then calibrate."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cyl_locator.calibration.handeye_file import load_handeye, save_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import angle_between, from_pose_vector, to_pose_vector, transform
from cyl_locator.sim.cell import Cell
from cyl_locator.sim.cell_processes import sim_parameters

BIN = Path(sys.executable).parent
TRUE_X = from_pose_vector([-0.035, 0.075, -0.09, 0.0, 0.0, 0.0])  # camera_driver's default sim.tcp_T_camera


def test_collect_then_calibrate_recovers_the_true_hand_eye(tmp_path):
    corner = from_pose_vector([-0.57, -0.30, 0.0, np.pi, 0.0, 0.2])  # board face up on the table
    centre = corner @ transform(np.eye(3), [5 * 0.025, 3.5 * 0.025, 0.0])
    guess = TRUE_X @ from_pose_vector([0.004, -0.003, 0.005, 0.01, -0.015, 0.02])  # a rough hand-eye
    save_handeye(guess, tmp_path / "guess.yaml")
    with Cell(tmp_path / "cell", domain_id=int(os.environ["ROS_DOMAIN_ID"]), robot_host="127.0.0.8") as cell:
        cell.robot(cmd="set_part", name="bobbin", face_pose=None)
        cell.robot(cmd="set_board", board={"pose": to_pose_vector(corner).tolist(), "cols": 9, "rows": 6,
                                           "square": 0.025})
        collect = subprocess.run(
            [BIN / "cyl-calibrate", "collect", "--robot-host", "127.0.0.8", "--board-centre",
             *map(str, to_pose_vector(centre)), "--handeye-guess", str(tmp_path / "guess.yaml"), "--views", "6",
             "--allow-motion", "--grasp-params", str(config_file("grasp.yaml")),
             "--watchdog-hz", str(sim_parameters("grasp")["watchdog_hz"]),
             "--out", str(tmp_path / "views")],
            env=cell.env, capture_output=True, text=True, timeout=300)
    assert collect.stdout.strip(), collect.stderr
    summary = json.loads(collect.stdout.strip().splitlines()[-1])
    assert collect.returncode == 0 and summary["views"] == 6, collect.stdout + collect.stderr
    solve = subprocess.run(
        [BIN / "cyl-calibrate", "handeye", "--images", str(tmp_path / "views"), "--robot-poses",
         str(tmp_path / "views" / "poses.yaml"), "--calib", str(config_file("stereo.yaml")), "--pattern", "9x6",
         "--square-size", "0.025", "--refine", "--out", str(tmp_path / "out")], capture_output=True, text=True,
        timeout=300)
    assert solve.stdout.strip(), solve.stderr
    result = json.loads(solve.stdout.strip().splitlines()[-1])
    assert solve.returncode == 0 and result["ok"], solve.stdout + solve.stderr
    x, _ = load_handeye(tmp_path / "out" / "handeye.yaml")
    assert np.linalg.norm(x[:3, 3] - TRUE_X[:3, 3]) < 5e-4  # the simulated arm is exact: corner noise only
    assert np.degrees(angle_between(x, TRUE_X)) < 0.1

"""Hand-eye calibration on synthetic views with a known X and realistic noise."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from cyl_locator.calibration.boards import Charuco, Chessboard
from cyl_locator.calibration.handeye import HandEyeError, best, consistency, refine, repeated_views, solve
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import angle_between, from_pose_vector, inverse, rotation_matrix, to_pose_vector, transform
from cyl_locator.sim.board import render_board

TRUE_X = from_pose_vector([-0.035, 0.075, -0.09, 0.01, -0.02, 0.03])   # tcp_T_camera
BASE_T_TARGET = from_pose_vector([-0.45, -0.25, 0.0, 0.0, 0.0, 0.4])   # the board on the table


def noisy(t: np.ndarray, rng: np.random.Generator, mm: float, deg: float) -> np.ndarray:
    r = rotation_matrix(np.deg2rad(deg) * rng.normal(size=3) / np.sqrt(3))
    return transform(t[:3, :3] @ r, t[:3, 3] + mm / 1000 * rng.normal(size=3) / np.sqrt(3))


def views(n: int, rng: np.random.Generator, robot=(0.1, 0.05), camera=(0.05, 0.02)):
    """Robot poses around the board (tilted up to 25°), the board seen by the camera, with noise."""
    robots, boards = [], []
    for _ in range(n):
        tilt = np.deg2rad(25) * rng.uniform(0.3, 1.0)
        axis = rng.normal(size=3)
        axis[2] = 0.0
        look = rotation_matrix([np.pi, 0, 0]) @ rotation_matrix(tilt * axis / np.linalg.norm(axis)) @ \
            rotation_matrix([0, 0, rng.uniform(-0.8, 0.8)])
        # camera 0.35 m above the board centre, looking at it, then the TCP from the true X
        cam = transform(look, BASE_T_TARGET[:3, 3] - 0.35 * look[:, 2] + rng.uniform(-0.03, 0.03, 3))
        base_T_tcp = cam @ inverse(TRUE_X)
        cam_T_target = inverse(cam) @ BASE_T_TARGET
        robots.append(noisy(base_T_tcp, rng, *robot))
        boards.append(noisy(cam_T_target, rng, *camera))
    return robots, boards


def test_every_method_recovers_x_and_the_best_is_within_half_a_millimetre():
    rng = np.random.default_rng(4)
    robots, boards = views(15, rng)
    results = solve(robots, boards)
    assert set(results) == {"tsai", "park", "horaud", "andreff", "daniilidis"}
    chosen = best(results)
    assert np.linalg.norm(chosen.tcp_T_camera[:3, 3] - TRUE_X[:3, 3]) < 5e-4
    assert np.degrees(angle_between(chosen.tcp_T_camera, TRUE_X)) < 0.1
    assert chosen.consistency.translation_rms_mm < 1.0 and chosen.consistency.rotation_rms_deg < 0.2
    refined = refine(robots, boards, chosen)
    assert np.linalg.norm(refined.tcp_T_camera[:3, 3] - TRUE_X[:3, 3]) < 5e-4
    assert refined.consistency.score <= chosen.consistency.score + 1e-6


def test_a_wrong_x_is_visibly_inconsistent():
    rng = np.random.default_rng(5)
    robots, boards = views(12, rng, robot=(0, 0), camera=(0, 0))
    good = solve(robots, boards)["park"].consistency
    bad = consistency(robots, boards, TRUE_X @ from_pose_vector([0.005, 0, 0, 0, 0, 0.01]))
    assert good.translation_rms_mm < 0.01 and bad.translation_rms_mm > 2.0


def test_degenerate_inputs_are_refused():
    rng = np.random.default_rng(6)
    robots, boards = views(6, rng)
    with pytest.raises(HandEyeError, match="at least 3"):
        solve(robots[:2], boards[:2])
    with pytest.raises(HandEyeError, match="6 robot poses but 5 board poses"):
        solve(robots, boards[:5])
    same = [robots[0] @ transform(np.eye(3), [0.01 * k, 0, 0]) for k in range(6)]  # translations only
    with pytest.raises(HandEyeError, match="fewer than two distinct axes"):
        solve(same, boards)


def test_copies_of_one_view_are_one_view():
    rng = np.random.default_rng(7)
    robots, boards = views(6, rng)
    with pytest.raises(HandEyeError, match=r"1 different views \(5 repeat an earlier view's robot and board pose\)"):
        solve([robots[0]] * 6, [boards[0]] * 6)
    assert repeated_views([*robots, robots[2]], [*boards, boards[2]]) == [6]
    assert repeated_views(robots, [boards[0]] * 6) == []  # the same board pose from different robot poses counts


def run_cli(*args: str) -> tuple[int, dict]:
    exe = Path(sys.executable).parent / "cyl-calibrate"
    proc = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout + proc.stderr
    return proc.returncode, json.loads(lines[0])


def test_cli_writes_the_file_the_grasp_node_loads(tmp_path):
    rng = np.random.default_rng(8)
    robots, boards = views(14, rng)
    pairs = [{"base_T_tcp": to_pose_vector(b).tolist(), "cam_T_target": to_pose_vector(c).tolist()}
             for b, c in zip(robots, boards, strict=True)]
    (tmp_path / "pairs.yaml").write_text(yaml.safe_dump({"tcp": [0.0, 0.01, 0.2, 0.0, 0.0, 0.1], "pairs": pairs}))
    code, summary = run_cli("handeye", "--pairs", str(tmp_path / "pairs.yaml"), "--out", str(tmp_path / "out"),
                            "--refine")
    assert code == 0 and summary["ok"] and summary["pairs_used"] == 14
    assert set(summary["methods"]) >= {"tsai", "park", "horaud", "andreff", "daniilidis"}
    x, meta = load_handeye(tmp_path / "out" / "handeye.yaml")
    assert np.linalg.norm(x[:3, 3] - TRUE_X[:3, 3]) < 5e-4 and meta["method"] == summary["method"]
    assert np.allclose(summary["tcp_T_camera"]["translation"], x[:3, 3])
    assert meta["residuals"] == summary["methods"][summary["method"]]
    assert meta["tcp"] == [0.0, 0.01, 0.2, 0.0, 0.0, 0.1]  # the TCP the poses were reported with
    assert (tmp_path / "out" / "report.png").stat().st_size > 10_000


@pytest.mark.parametrize(("body", "code", "words"), [
    ("pairs: []", 1, "at least 3"),
    ("pairs: [" + ", ".join(["{base_T_tcp: [0.1, 0, 0.3, 3.1, 0, 0], cam_T_target: [0, 0, 0.4, 0, 0, 0]}"] * 6) + "]",
     1, "1 different views (5 repeat"),
    ("pairs: [{base_T_tcp: [0, 0, 0]}]", 1, "pair 0: needs base_T_tcp and cam_T_target"),
    ("nothing: 1", 1, "'pairs' list"),
])
def test_cli_bad_input_is_a_clear_error(tmp_path, body, code, words):
    (tmp_path / "pairs.yaml").write_text(body)
    status, summary = run_cli("handeye", "--pairs", str(tmp_path / "pairs.yaml"), "--out", str(tmp_path / "o"))
    assert status == code and not summary["ok"] and words in summary["error"]
    status, summary = run_cli("handeye", "--pairs", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o"))
    assert status == 2 and "missing.yaml" in summary["error"]


@pytest.mark.parametrize(("tcp", "options", "words"), [
    (None, [], "does not say which TCP the robot poses were reported with: give --tcp"),
    ([0.0, 0.0, "x", 0.0, 0.0, 0.0], [], "tcp must be 6 finite numbers"),
    (None, ["--tcp", "0", "0", "nan", "0", "0", "0"], "--tcp must be 6 finite numbers"),
])
def test_cli_needs_the_tcp_the_poses_were_taken_with(tmp_path, tcp, options, words):
    robots, boards = views(8, np.random.default_rng(5))
    doc = {"pairs": [{"base_T_tcp": to_pose_vector(b).tolist(), "cam_T_target": to_pose_vector(c).tolist()}
                     for b, c in zip(robots, boards, strict=True)], **({"tcp": tcp} if tcp else {})}
    (tmp_path / "pairs.yaml").write_text(yaml.safe_dump(doc))
    status, summary = run_cli("handeye", "--pairs", str(tmp_path / "pairs.yaml"), *options, "--out", str(tmp_path))
    assert status == 1 and not summary["ok"] and words in summary["error"], summary
    assert not (tmp_path / "handeye.yaml").exists()


def write_views(folder: Path, rig: object, board: object, count: int, rng: np.random.Generator) -> None:
    """Left board images rendered from robot poses around the board (known hand-eye, 0.1 mm / 0.05° robot noise)."""
    centre = np.array([board.squares[0] * board.square / 2, board.squares[1] * board.square / 2, 0.0])
    base_T_board = from_pose_vector([-0.45, -0.25, 0.0, np.pi, 0.0, 0.2])  # face up: board z points down
    poses = []
    for k in range(count):
        tilt = np.deg2rad(20) * rng.uniform(0.3, 1.0)
        axis = rng.normal(size=3)
        axis[2] = 0
        look = rotation_matrix(tilt * axis / np.linalg.norm(axis)) @ rotation_matrix([0, 0, rng.uniform(-0.5, 0.5)])
        # the left camera looks along its z at the board centre from 0.45 m, board z = camera z direction
        centre_base = base_T_board[:3, :3] @ centre + base_T_board[:3, 3]
        r = base_T_board[:3, :3] @ look
        cam = transform(r, centre_base - 0.45 * r[:, 2] - r @ np.array([0.037, 0.0, 0.0]))
        base_T_tcp = cam @ inverse(TRUE_X)
        left, _ = render_board(rig, board, inverse(cam) @ base_T_board, rng)
        cv2.imwrite(str(folder / f"left_{k:02d}.png"), left)
        poses.append(to_pose_vector(noisy(base_T_tcp, rng, 0.1, 0.05)).tolist())
    (folder / "poses.yaml").write_text(yaml.safe_dump({"poses": poses}))


@pytest.mark.parametrize(("board", "options"), [
    (Chessboard(cols=9, rows=6, square=0.025), ["--pattern", "9x6"]),
    (Charuco(cols=11, rows=8, square=0.025, marker=0.018, dictionary="DICT_4X4_50"),
     ["--board", "charuco", "--pattern", "11x8", "--marker-size", "0.018", "--dictionary", "DICT_4X4_50"]),
])
def test_cli_from_rendered_board_images_with_reprojection_refinement(tmp_path, sim_config, board, options):
    """Board images rendered from robot poses with a known hand-eye, 0.1 mm / 0.05° robot noise."""
    write_views(tmp_path, sim_config.rig, board, 12, np.random.default_rng(12))
    code, summary = run_cli("handeye", "--images", str(tmp_path), "--robot-poses", str(tmp_path / "poses.yaml"),
                            "--calib", str(config_file("stereo.yaml")), *options, "--square-size", "0.025",
                            "--refine", "--tcp", "0", "0", "0.15", "0", "0", "0", "--out", str(tmp_path / "out"))
    assert code == 0 and summary["ok"], summary
    assert summary["pairs_used"] >= 10 and summary["pairs_used"] + len(summary["images_skipped"]) == 12
    x, _ = load_handeye(tmp_path / "out" / "handeye.yaml")
    assert np.linalg.norm(x[:3, 3] - TRUE_X[:3, 3]) < 5e-4
    assert np.degrees(angle_between(x, TRUE_X)) < 0.1
    assert summary["reprojection_rms_px"] is not None and summary["reprojection_rms_px"] < 1.0


def test_cli_refuses_a_board_seen_too_small(tmp_path, sim_config):
    write_views(tmp_path, sim_config.rig, Chessboard(cols=4, rows=3, square=0.006), 4, np.random.default_rng(3))
    code, summary = run_cli("handeye", "--images", str(tmp_path), "--robot-poses", str(tmp_path / "poses.yaml"),
                            "--calib", str(config_file("stereo.yaml")), "--pattern", "4x3", "--square-size", "0.006",
                            "--out", str(tmp_path / "out"))
    assert code == 1 and "the board is seen too small" in summary["error"], summary
    assert not (tmp_path / "out").exists()

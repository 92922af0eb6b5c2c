"""Stereo calibration on simulator-rendered chessboard and ChArUco views of the known default rig."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.boards import Charuco, Chessboard
from cyl_locator.calibration.stereo_calibration import StereoCalibrationError, calibrate
from cyl_locator.robot.poses import angle_between, transform
from cyl_locator.sim.board import board_pose, render_board

BOARD = Chessboard(cols=9, rows=6, square=0.025)
# (distance m, tilt about x deg, tilt about y deg, centre offset m): spread over depth, tilt and the image
POSES = [(0.45, 0, 0, (0.04, 0.0)), (0.5, 20, 0, (0.03, -0.03)), (0.5, -20, 5, (0.06, 0.03)),
         (0.5, 5, 25, (0.03, 0.0)), (0.55, -5, -25, (0.06, 0.0)), (0.6, 15, 15, (0.01, -0.05)),
         (0.6, -15, -15, (0.08, 0.05)), (0.45, 10, -10, (0.05, 0.02)), (0.65, -25, 10, (0.02, 0.06)),
         (0.55, 25, -20, (0.07, -0.05))]
CHARUCO = Charuco(cols=11, rows=8, square=0.025, marker=0.018, dictionary="DICT_5X5_100")
# six whole views, then four with the board half out of the image (a chessboard would be lost there)
CHARUCO_POSES = [(0.5, 0, 0, (0.04, 0.0)), (0.5, 20, 0, (0.03, -0.03)), (0.55, -20, 5, (0.06, 0.03)),
                 (0.55, 5, 25, (0.03, 0.0)), (0.6, -5, -25, (0.06, 0.0)), (0.6, 15, 15, (0.01, -0.05)),
                 (0.45, -10, 10, (0.20, 0.08)), (0.45, 10, -10, (-0.12, -0.10)), (0.5, -25, 10, (0.16, -0.12)),
                 (0.5, 25, -20, (-0.10, 0.12))]


@pytest.fixture(scope="module")
def views(sim_config):
    rng = np.random.default_rng(2)
    return [render_board(sim_config.rig, BOARD, board_pose(d, tx, ty, BOARD, off), rng) for d, tx, ty, off in POSES]


@pytest.fixture(scope="module")
def charuco_views(sim_config):
    rng = np.random.default_rng(3)
    return [render_board(sim_config.rig, CHARUCO, board_pose(d, tx, ty, CHARUCO, off), rng)
            for d, tx, ty, off in CHARUCO_POSES]


@pytest.mark.parametrize(("board", "poses", "fixture", "view"), [(BOARD, POSES, "views", 1),
                                                                 (CHARUCO, CHARUCO_POSES, "charuco_views", 1),
                                                                 (CHARUCO, CHARUCO_POSES, "charuco_views", 6)])
def test_rendered_corners_are_where_the_rig_projects_them(request, sim_config, board, poses, fixture, view):
    pose = board_pose(*poses[view][:3], board, poses[view][3])
    found = board.detect(request.getfixturevalue(fixture)[view][0])
    truth = sim_config.rig.project("left", (pose[:3, :3] @ board.corners()[found.ids].T).T + pose[:3, 3])
    err = np.linalg.norm(found.points - truth, axis=1)
    # measured: median 0.04-0.05 px, max 0.09 px
    assert np.median(err) < 0.08 and err.max() < 0.25


def assert_rig_close(rig, true_rig, focal_rel: float, rotation_deg: float) -> None:
    """Focal lengths within ``focal_rel``, principal points within 1 px, baseline within 0.05 mm, rotation."""
    for side in ("left", "right"):
        k, k0 = rig.camera(side).K, true_rig.camera(side).K
        assert abs(k[0, 0] - k0[0, 0]) / k0[0, 0] < focal_rel and abs(k[1, 1] - k0[1, 1]) / k0[1, 1] < focal_rel
        assert np.linalg.norm(k[:2, 2] - k0[:2, 2]) < 1.0
    assert abs(np.linalg.norm(rig.T) - np.linalg.norm(true_rig.T)) < 5e-5
    assert np.degrees(angle_between(transform(rig.R, rig.T), transform(true_rig.R, true_rig.T))) < rotation_deg


def test_the_known_rig_is_recovered(sim_config, views):
    result = calibrate(views, BOARD)
    assert result.used == list(range(len(POSES))) and result.skipped == []
    assert result.rms < 0.15 and np.median(result.epipolar_errors) < 0.1
    # measured: focal lengths within 0.004 %, principal points within 0.25 px, baseline within 0.007 mm,
    # rotation within 0.007°
    assert_rig_close(result.rig, sim_config.rig, 3e-4, 0.03)


def test_charuco_partial_views_count_and_recover_the_rig(sim_config, charuco_views):
    found = [(CHARUCO.detect(left), CHARUCO.detect(right)) for left, right in charuco_views]
    counts = [(len(a.ids), len(b.ids), len(a.common(b)[0].ids)) for a, b in found]
    assert all(c == (70, 70, 70) for c in counts[:6]) and all(8 <= min(c) < 40 for c in counts[6:])
    result = calibrate(charuco_views, CHARUCO)
    assert result.used == list(range(10)) and result.skipped == [] and result.outliers == []
    assert result.rms < 0.15 and np.median(result.epipolar_errors) < 0.1
    assert [len(c) for c in result.corners_left] == [c[2] for c in counts]  # the corners both cameras saw
    # measured: focal lengths within 0.013 %, principal points within 0.4 px, baseline within 0.013 mm,
    # rotation within 0.022°
    assert_rig_close(result.rig, sim_config.rig, 5e-4, 0.04)


def test_an_outlier_view_is_reported_and_dropped_on_request(views):
    # the right image of view 3 replaced by the right image of view 4: corners found but inconsistent
    spoiled = [*views[:3], (views[3][0], views[4][1]), *views[4:]]
    kept = calibrate(spoiled, BOARD)
    assert kept.outliers == [3] and 3 in kept.used
    dropped = calibrate(spoiled, BOARD, drop_outliers=True)
    assert dropped.outliers == [3] and 3 not in dropped.used and dropped.skipped == []
    assert dropped.rms < 0.15 < kept.rms


def test_too_few_views_and_no_board_are_clear_errors(views):
    with pytest.raises(StereoCalibrationError, match="found in both images of 4 pairs"):
        calibrate(views[:4], BOARD)
    blank = np.full_like(views[0][0], 128)
    with pytest.raises(StereoCalibrationError, match="found in both images of 0 pairs"):
        calibrate([(blank, blank)] * 6, BOARD)
    with pytest.raises(StereoCalibrationError, match="differs from"):
        calibrate([views[0], (views[1][0][:100], views[1][1])], BOARD)


def run_cli(*args: str) -> tuple[int, dict, str]:
    exe = Path(sys.executable).parent / "cyl-calibrate"
    proc = subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout + proc.stderr
    return proc.returncode, json.loads(lines[0]), proc.stderr


def test_cli_writes_both_formats_and_a_consistent_report(tmp_path, views, sim_config):
    folder = tmp_path / "views"
    folder.mkdir()
    for k, (left, right) in enumerate(views):
        cv2.imwrite(str(folder / f"left_{k:02d}.png"), left)
        cv2.imwrite(str(folder / f"right_{k:02d}.png"), right)
    blank = np.full_like(views[0][0], 128)
    cv2.imwrite(str(folder / "left_99.png"), blank)
    cv2.imwrite(str(folder / "right_99.png"), blank)
    code, summary, stderr = run_cli("stereo", "--pairs", str(folder), "--pattern", "9x6", "--square-size", "0.025",
                                    "--out", str(tmp_path / "out"))
    assert code == 0 and summary["ok"] and summary["pairs_used"] == 10 and summary["pairs_skipped"] == ["left_99.png"]
    assert "reading 11/11" in stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["rms"] == summary["rms"] and report["epipolar_error_px"]["median"] == summary["epipolar_error"]
    assert abs(summary["baseline"] - np.linalg.norm(sim_config.rig.T)) < 5e-5
    a = load_rig(tmp_path / "out" / "stereo.yaml")
    b = load_rig(tmp_path / "out" / "left.yaml", tmp_path / "out" / "right.yaml")
    assert np.allclose(a.T, b.T, atol=1e-9) and np.allclose(a.left.K, b.left.K)
    assert (tmp_path / "out" / "report.png").stat().st_size > 20_000
    assert summary["pairs_repeated"] == [] and all("tilt_deg" in v and "area" in v for v in report["per_view"])
    # the left images given for both cameras: refused with the reason, nothing written
    code, summary, _ = run_cli("stereo", "--left", str(folder / "left_*.png"), "--right", str(folder / "left_*.png"),
                               "--pattern", "9x6", "--square-size", "0.025", "--out", str(tmp_path / "same"))
    assert code == 1 and not summary["ok"] and "same pixels" in summary["error"] and not (tmp_path / "same").exists()


def test_cli_charuco_board(tmp_path, charuco_views, sim_config):
    for k, (left, right) in enumerate(charuco_views):
        cv2.imwrite(str(tmp_path / f"left_{k:02d}.png"), left)
        cv2.imwrite(str(tmp_path / f"right_{k:02d}.png"), right)
    code, summary, _ = run_cli("stereo", "--left", str(tmp_path / "left_*.png"),
                               "--right", str(tmp_path / "right_*.png"), "--board", "charuco", "--pattern", "11x8",
                               "--square-size", "0.025", "--marker-size", "0.018", "--dictionary", "DICT_5X5_100",
                               "--out", str(tmp_path / "out"))
    assert code == 0 and summary["ok"] and summary["pairs_used"] == 10 and summary["outlier_views"] == []
    assert abs(summary["baseline"] - np.linalg.norm(sim_config.rig.T)) < 5e-5
    assert "11x8 ChArUco" in (tmp_path / "out" / "stereo.yaml").read_text()


@pytest.mark.parametrize(("args", "words"), [
    (["--pairs", "/nonexistent"], "no such folder"),
    (["--pairs", ".", "--board", "charuco", "--dictionary", "DICT_9X9_1"], "unknown ArUco dictionary"),
    (["--pairs", ".", "--board", "charuco", "--square-size", "0.02", "--marker-size", "0.03"],
     "smaller than the square"),
    (["--pairs", ".", "--board", "charuco", "--pattern", "12x12", "--dictionary", "DICT_4X4_50"], "need 72 markers"),
    (["--left", "/nonexistent/*.png", "--right", "/nonexistent/*.png"], "no images found"),
    (["--pairs", ".", "--pattern", "nine"], "COLSxROWS"),
])
def test_cli_bad_input(tmp_path, args, words):
    code, summary, _ = run_cli("stereo", *args, "--out", str(tmp_path / "o"))
    assert code != 0 and not summary["ok"] and words in summary["error"]


def test_fixed_intrinsics_are_kept_and_the_extrinsics_solved(sim_config, views):
    true_rig = sim_config.rig
    result = calibrate(views, BOARD, fixed=(true_rig.left, true_rig.right))
    assert np.array_equal(result.rig.left.K, true_rig.left.K) and np.array_equal(result.rig.right.K, true_rig.right.K)
    assert abs(np.linalg.norm(result.rig.T) - np.linalg.norm(true_rig.T)) < 5e-5
    assert np.degrees(angle_between(transform(result.rig.R, result.rig.T), transform(true_rig.R, true_rig.T))) < 0.03


def test_view_sets_that_cannot_calibrate_are_refused_with_the_reason(sim_config, views):
    """Copies of one view, the same images for both cameras, a board far away, no tilt: refused, each why."""
    with pytest.raises(StereoCalibrationError, match="only 1 different views: 5 pairs show the board where"):
        calibrate([views[1]] * 6, BOARD)
    with pytest.raises(StereoCalibrationError, match="left and right images show the board at the same pixels"):
        calibrate([(left, left) for left, _ in views], BOARD)
    rng = np.random.default_rng(4)
    far = [render_board(sim_config.rig, BOARD, board_pose(2.2, tx, ty, BOARD, (0.05, 0.0)), rng)
           for tx, ty in [(0, 0), (20, 0), (-20, 5), (5, 25), (-5, -25), (15, 15)]]
    with pytest.raises(StereoCalibrationError, match="the board is seen too small: at most 1"):
        calibrate(far, BOARD)
    flat = [render_board(sim_config.rig, BOARD, board_pose(d, 0, 0, BOARD, off), rng)
            for d, off in [(0.45, (0.04, 0.0)), (0.5, (0.03, -0.03)), (0.55, (0.06, 0.03)), (0.6, (0.01, -0.05)),
                           (0.5, (0.08, 0.05)), (0.65, (0.02, 0.06))]]
    with pytest.raises(StereoCalibrationError, match="too little tilt"):
        calibrate(flat, BOARD)


def test_the_report_covers_each_view(views):
    result = calibrate(views, BOARD)
    assert result.repeated == [] and sorted(result.coverage) == result.used
    tilts = [c["tilt_deg"] for c in result.coverage.values()]
    assert min(tilts) < 3 and max(tilts) > 25  # the poses' tilts: 0 to about 30° (both axes)
    assert all(0.05 < c["area"] < 0.6 and all(0 < x < 1 for x in c["centre"]) for c in result.coverage.values())

"""Calibration boards: descriptions, printable images, detection on them."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cyl_locator.calibration.boards import (
    BoardError,
    Charuco,
    Chessboard,
    Corners,
    board_from_spec,
    board_image,
    make_board,
)


@pytest.mark.parametrize("board", [Chessboard(cols=9, rows=6, square=0.03), Charuco(cols=11, rows=8, square=0.03,
                                                                                     marker=0.022)])
def test_the_printable_image_is_detected_at_its_true_corners(board):
    px_per_m = 5000.0  # 150 px squares
    image = board_image(board, px_per_m)
    found = board.detect(image)
    assert found is not None and np.array_equal(found.ids, np.arange(len(board.corners())))
    border = round(board.border * 150)
    # pixel centres at integers: a corner between pixels 149 and 150 of the board is at 149.5
    expected = board.corners()[:, :2] * px_per_m + border - 0.5
    assert np.abs(found.points - expected).max() < 0.05


def test_a_charuco_board_is_found_in_part():
    board = Charuco(cols=11, rows=8, square=0.03, marker=0.022)
    image = board_image(board, 3000.0)
    found = board.detect(image[:, : image.shape[1] // 2])  # the left half of the board
    assert found is not None and 20 <= len(found.ids) < 40
    assert set(found.ids % 10) <= set(range(5))  # corners of the left columns only (10 per row)
    assert Chessboard(cols=10, rows=7, square=0.03).detect(image[:, : image.shape[1] // 2]) is None


def test_common_corners_keep_the_pairing():
    a = Corners(np.array([1, 2, 5, 7]), np.array([[1.0, 1], [2, 2], [5, 5], [7, 7]]))
    b = Corners(np.array([0, 2, 7]), np.array([[0.0, 10], [2, 12], [7, 17]]))
    ca, cb = a.common(b)
    assert ca.ids.tolist() == cb.ids.tolist() == [2, 7]
    assert ca.points[:, 0].tolist() == cb.points[:, 0].tolist() == [2, 7]


@pytest.mark.parametrize(("args", "words"), [
    (("chessboard", "9by6", 0.03), "COLSxROWS"),
    (("chessboard", "1x6", 0.03), "at least 2x2"),
    (("chessboard", "9x6", -0.03), "positive"),
    (("charuco", "2x8", 0.03), "at least 3x3"),
    (("hexagons", "9x6", 0.03), "chessboard or charuco"),
])
def test_bad_descriptions_are_clear_errors(args, words):
    with pytest.raises(BoardError, match=words):
        make_board(*args)


def test_cli_writes_a_board_at_true_size(tmp_path):
    exe = Path(sys.executable).parent / "cyl-calibrate"
    out = tmp_path / "board.png"
    proc = subprocess.run([exe, "board", "--board", "charuco", "--pattern", "11x8", "--square-size", "0.03",
                           "--marker-size", "0.022", "--dpi", "300", "--out", str(out)],
                          capture_output=True, text=True, timeout=60)
    summary = json.loads(proc.stdout)
    assert proc.returncode == 0 and summary["ok"] and summary["square_px"] == pytest.approx(0.03 * 300 / 0.0254)
    image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert [image.shape[1], image.shape[0]] == summary["pixels"]
    assert summary["size_m"][0] == pytest.approx(12 * 0.03, rel=0.01)  # 11 squares and two half-square borders
    found = Charuco(cols=11, rows=8, square=0.03, marker=0.022).detect(image)
    assert found is not None and len(found.ids) == 70


def test_world_file_board_specs():
    assert board_from_spec({"cols": 9, "rows": 6, "square": 0.025}) == Chessboard(cols=9, rows=6, square=0.025)
    spec = {"type": "charuco", "cols": 11, "rows": 8, "square": 0.025, "marker": 0.018, "dictionary": "DICT_4X4_50"}
    assert board_from_spec(spec) == Charuco(cols=11, rows=8, square=0.025, marker=0.018, dictionary="DICT_4X4_50")

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from cyl_locator.calibration import load_rig
from cyl_locator.cli import sim as sim_cli
from cyl_locator.sim.scenarios import BAD_CASES

BIN = Path(sys.executable).parent


def test_help_explains_every_option():
    out = subprocess.run([BIN / "cyl-sim", "--help"], capture_output=True, text=True, timeout=60, check=True).stdout
    for action in sim_cli.build_parser()._actions:
        for option in action.option_strings:
            assert option in out
        assert action.help and action.help in " ".join(out.split())


def run_cli(*args):
    return subprocess.run([BIN / "cyl-sim", *map(str, args)], capture_output=True, text=True, timeout=300)


def test_writes_calibration_and_scenes(tmp_path, small_calib):
    result = run_cli("--out", tmp_path / "out", "--n", 3, "--seed", 4, "--calib", small_calib)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["scenes"] == ["scene_000", "scene_001", "scene_002"]
    out = tmp_path / "out"
    a = load_rig(out / "stereo.yaml")
    b = load_rig(out / "left.yaml", out / "right.yaml")
    np.testing.assert_allclose(a.T, b.T, atol=1e-12)
    for name in summary["scenes"]:
        left = cv2.imread(str(out / name / "left.png"), cv2.IMREAD_UNCHANGED)
        right = cv2.imread(str(out / name / "right.png"), cv2.IMREAD_UNCHANGED)
        assert left.shape == right.shape == (240, 320) and left.dtype == np.uint8
        truth = json.loads((out / name / "truth.json").read_text())
        assert truth["frame_id"] == "left_camera_optical_frame" and truth["case"] == "nominal"
        assert truth["in_view"] == {"left": True, "right": True} and truth["tilt_deg"] <= 10.0
        assert len(truth["edge_points"]) == 4 and abs(np.linalg.norm(truth["normal"]) - 1) < 1e-12
    # the same seed reproduces the same files; another seed does not
    again = run_cli("--out", tmp_path / "again", "--n", 1, "--seed", 4, "--calib", small_calib)
    assert again.returncode == 0
    assert (out / "scene_000" / "left.png").read_bytes() == (tmp_path / "again" / "scene_000" / "left.png").read_bytes()
    assert run_cli("--out", tmp_path / "other", "--n", 1, "--seed", 5, "--calib", small_calib).returncode == 0
    first = (out / "scene_000" / "truth.json").read_text()
    assert first != (tmp_path / "other" / "scene_000" / "truth.json").read_text()


def test_bad_cases_are_written_with_their_names(tmp_path, small_calib):
    assert sim_cli.main(["--out", str(tmp_path), "--n", str(len(BAD_CASES)), "--seed", "1", "--bad",
                         "--calib", str(small_calib)]) == 0
    for i, case in enumerate(BAD_CASES):
        truth = json.loads((tmp_path / f"scene_{i:03d}_{case}" / "truth.json").read_text())
        assert truth["case"] == case


def test_bad_arguments_fail_cleanly(tmp_path):
    result = run_cli("--out", tmp_path, "--part", "teapot")
    assert result.returncode == 2 and "unknown part 'teapot'" in result.stderr and "Traceback" not in result.stderr
    (tmp_path / "broken.yaml").write_text("image_width: 10\n")
    result = run_cli("--out", tmp_path, "--calib", tmp_path / "broken.yaml")
    assert result.returncode == 2 and "broken.yaml" in result.stderr and "Traceback" not in result.stderr

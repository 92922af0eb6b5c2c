"""The cyl-locate command-line contract."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

BIN = Path(sys.executable).parent


def run(*args):
    return subprocess.run([BIN / "cyl-locate", *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    subprocess.run([BIN / "cyl-sim", "--out", out, "--n", "2", "--seed", "9"], check=True, capture_output=True,
                   timeout=300)
    subprocess.run([BIN / "cyl-sim", "--out", out / "bad", "--n", "1", "--seed", "9", "--bad"], check=True,
                   capture_output=True, timeout=300)
    (out / "bad" / "scene_000_laser_off").rename(out / "scene_009_laser_off")
    return out


def test_one_pair_prints_one_json_object(data, tmp_path):
    result = run("--calib", data / "stereo.yaml", "--left", data / "scene_000" / "left.png",
                 "--right", data / "scene_000" / "right.png", "--debug-image", tmp_path / "overlay.png")
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert list(out)[:4] == ["ok", "frame_id", "position", "normal"]
    assert out["ok"] is True and out["frame_id"] == "left_camera_optical_frame"
    for key in ("position", "normal", "radius", "edge_points", "quality", "time_ms"):
        assert key in out
    truth = json.loads((data / "scene_000" / "truth.json").read_text())
    assert np.linalg.norm(np.subtract(out["position"], truth["centre"])) < 2e-4
    assert np.dot(out["normal"], truth["normal"]) > np.cos(np.deg2rad(0.3))
    assert out["time_ms"] > 0
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    assert overlay.shape == (960, 2560, 3)


def test_camera_info_pair_and_directory_mode(data):
    result = run("--camera-info", data / "left.yaml", data / "right.yaml", "--dir", data)
    assert result.returncode == 1  # one scene (laser off) fails
    records = [json.loads(line) for line in result.stdout.strip().splitlines()]
    assert [r["scene"] for r in records] == ["scene_000", "scene_001", "scene_009_laser_off"]
    assert records[0]["ok"] and records[1]["ok"]
    assert not records[2]["ok"] and "no laser found" in records[2]["error"]


def test_failures_are_json_with_a_reason_and_no_traceback(data, tmp_path):
    result = run("--calib", data / "stereo.yaml", "--left", data / "scene_009_laser_off" / "left.png",
                 "--right", data / "scene_009_laser_off" / "right.png")
    out = json.loads(result.stdout)
    assert result.returncode == 1 and out["ok"] is False and "no laser found" in out["error"]
    missing = run("--calib", data / "stereo.yaml", "--left", tmp_path / "nope.png", "--right", tmp_path / "nope.png")
    assert missing.returncode == 1 and "cannot read image" in json.loads(missing.stdout)["error"]
    (tmp_path / "bad.yaml").write_text("image_width: 1280\n")
    broken = run("--calib", tmp_path / "bad.yaml", "--dir", data)
    assert broken.returncode == 2 and "bad.yaml" in json.loads(broken.stdout)["error"]
    for result in (missing, broken):
        assert "Traceback" not in result.stderr
    usage = run("--calib", data / "stereo.yaml")
    assert usage.returncode == 2

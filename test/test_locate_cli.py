"""The cyl-locate command-line contract."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import raising_once

from cyl_locator.cli import locate as cli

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


def test_a_defect_inside_one_pair_fails_that_pair_and_the_batch_goes_on(data, monkeypatch, capsys):
    """In this process, so that the defect can be injected."""
    monkeypatch.setattr(cli, "locate", raising_once(cli.locate, IndexError("index 0 is out of bounds for axis 0 "
                                                                            "with size 0")))
    assert cli.main(["--calib", str(data / "stereo.yaml"), "--dir", str(data)]) == 1
    records = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert [r["scene"] for r in records] == ["scene_000", "scene_001", "scene_009_laser_off"]
    assert not records[0]["ok"] and "internal error: IndexError" in records[0]["error"]
    assert records[1]["ok"] and not records[2]["ok"] and "no laser found" in records[2]["error"]


def test_an_overlay_that_cannot_be_written_never_costs_the_measurement(data, tmp_path):
    pair = ("--left", data / "scene_000" / "left.png", "--right", data / "scene_000" / "right.png")
    for overlay, words in ((tmp_path / "overlay.xyz", "OpenCV refused it"),
                           (tmp_path / "missing" / "overlay.png", "could not write it")):
        result = run("--calib", data / "stereo.yaml", *pair, "--debug-image", overlay)
        out = json.loads(result.stdout)
        assert result.returncode == 0 and out["ok"] and words in out["debug_image_error"], result.stdout
    fifo = tmp_path / "left.png"
    os.mkfifo(fifo)  # cv2.imread would block on it for ever
    out = json.loads(run("--calib", data / "stereo.yaml", "--left", fifo, "--right", pair[3]).stdout)
    assert not out["ok"] and "not a regular file" in out["error"]
    batch = run("--calib", data / "stereo.yaml", "--dir", data, "--debug-image", "/proc/no/such/folder")
    assert batch.returncode == 2 and "cannot create the folder" in json.loads(batch.stdout)["error"]


def test_randomized_family_scenes_carry_their_own_rig(tmp_path):
    out = tmp_path / "family"
    subprocess.run([BIN / "cyl-sim", "--out", out, "--n", "1", "--seed", "4", "--family", "randomized"], check=True,
                   capture_output=True, timeout=300)
    scene = out / "scene_000"
    assert not (out / "stereo.yaml").exists()
    assert all((scene / name).is_file() for name in ("stereo.yaml", "left.yaml", "right.yaml", "left.png"))
    truth = json.loads((scene / "truth.json").read_text())
    assert truth["family"] == "randomized" and isinstance(truth["conditions"], list)
    assert {"baseline_m", "focal_px", "toe_in_deg", "k1"} <= set(truth["drawn"]["rig"])
    image = cv2.imread(str(scene / "left.png"), cv2.IMREAD_UNCHANGED)
    assert image.dtype == (np.uint16 if truth["sensor_bits"] == 12 else np.uint8)
    result = run("--dir", out)  # no --calib: the scene's own stereo.yaml
    record = json.loads(result.stdout)
    assert record["scene"] == "scene_000" and "Traceback" not in result.stderr
    if record["ok"]:
        assert np.linalg.norm(np.subtract(record["position"], truth["centre"])) < 1e-3
    (scene / "stereo.yaml").unlink()
    result = run("--dir", out)
    assert result.returncode == 1 and "no stereo.yaml" in json.loads(result.stdout)["error"]
    usage = subprocess.run([BIN / "cyl-sim", "--out", tmp_path / "x", "--family", "randomized", "--bad"],
                           capture_output=True, text=True, timeout=60)
    assert usage.returncode == 2 and "takes no --bad" in usage.stderr

"""The cross laser's light planes from views of a flat surface (``cyl-calibrate laser``), against the
simulator's laser; the locator then takes its stripes' planes from the calibration."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cyl_locator.calibration import load_stereo_yaml, save_stereo_yaml
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.laser_calibration import LaserCalibrationError, fit_laser_planes, view_lines
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.camera import SimCamera, SimSettings

SURFACES = ((0.30, 0.0, 0.0), (0.36, 0.1, -0.05), (0.42, -0.08, 0.1))  # distance (m), tilt of the surface normal


@pytest.fixture(scope="module")
def captures(sim_config):
    """Laser-on pairs of a flat surface at three distances and tilts, and the truth of the last."""
    out = []
    for k, (distance, nx, ny) in enumerate(SURFACES):
        normal = np.array([nx, ny, -1.0]) / np.linalg.norm([nx, ny, -1.0])
        out.append(SimCamera(sim_config, SimSettings(no_part=True, background=(*normal, distance), seed=k))
                   .capture(True))
    return out


def plane_errors(plane, truth: dict) -> tuple[float, float]:
    """Angle (deg) to the nearest true light plane and the laser's position off the plane (m)."""
    normals = np.array(truth["laser"]["plane_normals"])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    angle = float(np.degrees(np.arccos(min(1.0, np.abs(normals @ plane.normal).max()))))
    return angle, abs(float(plane.signed_distance(np.array([truth["laser"]["position"]]))[0]))


def test_the_planes_are_the_lasers(captures, sim_config):
    views = [view_lines(sim_config.rig, c.left, c.right) for c in captures]
    assert [round(v.depth, 2) for v in views] == [0.30, 0.36, 0.42]
    planes = fit_laser_planes(views)
    truth = captures[-1].truth
    for plane in planes:
        angle, offset = plane_errors(plane, truth)
        assert angle < 0.02 and offset < 5e-5 and plane.residual_m < 1e-4, (angle, offset, plane)
    assert abs(planes[0].normal @ planes[1].normal) < np.cos(np.radians(30))  # one plane per laser line


def test_views_that_do_not_fix_the_planes_are_refused(captures, sim_config):
    views = [view_lines(sim_config.rig, c.left, c.right) for c in captures]
    with pytest.raises(LaserCalibrationError, match="at least two"):
        fit_laser_planes(views[:1])
    with pytest.raises(LaserCalibrationError, match="span 0 mm of depth"):
        fit_laser_planes([views[0], views[0]])


def run_cli(*args: str) -> tuple[int, dict]:
    exe = Path(sys.executable).parent / "cyl-calibrate"
    proc = subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stdout + proc.stderr
    return proc.returncode, json.loads(lines[0])


def test_the_cli_writes_the_planes_the_locator_then_uses(captures, sim_config, tmp_path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for k, c in enumerate(captures):
        cv2.imwrite(str(pairs / f"left_{k:02d}.png"), c.left)
        cv2.imwrite(str(pairs / f"right_{k:02d}.png"), c.right)
    dark = SimCamera(sim_config, SimSettings(no_part=True, background=(0.0, 0.0, -1.0, 0.33))).capture(False)
    cv2.imwrite(str(pairs / "left_99.png"), dark.left)  # the laser off: no cross, skipped with its reason
    cv2.imwrite(str(pairs / "right_99.png"), dark.right)
    save_stereo_yaml(sim_config.rig, tmp_path / "stereo.yaml")
    code, reply = run_cli("laser", "--pairs", str(pairs), "--calib", str(tmp_path / "stereo.yaml"),
                          "--out", str(tmp_path / "out"))
    assert code == 0 and reply["ok"] and reply["pairs_used"] == 3, reply
    assert [s["pair"] for s in reply["pairs_skipped"]] == ["left_99.png"] and reply["pairs_skipped"][0]["reason"]
    rig = load_stereo_yaml(tmp_path / "out" / "stereo.yaml")
    assert len(rig.laser_planes) == 2 and np.allclose(rig.R, sim_config.rig.R) and np.allclose(rig.T, sim_config.rig.T)
    for plane in rig.laser_planes:
        assert plane_errors(plane, captures[-1].truth)[0] < 0.02
    part = SimCamera(sim_config, SimSettings(part="cloth_roll")).capture(True)
    result = locate(rig, part.left, part.right, LocatorConfig())
    assert result.ok and result.quality["light_planes"] == ["calibration", "calibration"], result.quality
    assert "light_plane_calibration_off" not in result.quality
    assert np.linalg.norm(result.position - part.truth["centre"]) < 2e-4


def test_the_cli_says_why_it_cannot_calibrate(captures, sim_config, tmp_path):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    cv2.imwrite(str(pairs / "left_0.png"), captures[0].left)
    cv2.imwrite(str(pairs / "right_0.png"), captures[0].right)
    save_stereo_yaml(sim_config.rig, tmp_path / "stereo.yaml")
    code, reply = run_cli("laser", "--pairs", str(pairs), "--calib", str(tmp_path / "stereo.yaml"),
                          "--out", str(tmp_path / "out"))
    assert code == 1 and not reply["ok"] and "at least two" in reply["error"], reply
    code, reply = run_cli("laser", "--pairs", str(pairs), "--calib", str(tmp_path / "missing.yaml"),
                          "--out", str(tmp_path / "out"))
    assert code == 1 and not reply["ok"] and "missing.yaml" in reply["error"], reply
    assert not (tmp_path / "out" / "stereo.yaml").exists()

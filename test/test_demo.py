"""cyl-demo end to end: a cell off its nominal files is calibrated with cyl-calibrate, then picks with those files.

About a minute and a half: 10 board views are rendered and collected over RTDE, then two pick cycles.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.sim.cell_truth import handeye_error, load_truth, stereo_error

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    done = subprocess.run([str(BIN / "cyl-demo"), "--cycles", "2", "--views", "10", "--cell-seed", "3", "--out",
                           str(out), "--domain-id", os.environ["ROS_DOMAIN_ID"], "--robot-host", "127.0.0.11"],
                          check=False, capture_output=True, text=True, timeout=600)
    return out, done


def test_the_demo_calibrates_then_picks_and_says_so_in_one_line(demo):
    _, done = demo
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = done.stdout.strip().splitlines()[-1]
    assert summary.startswith("demo: 2/2 picks succeeded, median grasp position error ")
    assert summary.endswith(" s") and "median cycle" in summary


def test_the_report_is_the_calibration_budget_and_the_cycles(demo):
    out, _ = demo
    report = json.loads((out / "report.json").read_text())
    calibration = report["calibration"]
    assert set(calibration["stereo_error"]) == {"focal_pct", "principal_point_px", "baseline_mm", "rotation_deg"}
    assert set(calibration["handeye_error"]) == {"translation_mm", "rotation_deg"}
    assert 0.01 < calibration["robot_error_mm"] < 0.6
    truth = load_truth(out / "truth" / "cell_truth.json")
    nominal = stereo_error(truth, load_rig(config_file("stereo.yaml")))
    for key, value in calibration["stereo_error"].items():  # the calibration beats the nominal file
        assert value < nominal[key], key
    assert calibration["handeye_error"]["translation_mm"] < 0.5 and calibration["handeye_error"]["rotation_deg"] < 0.1
    written, _ = load_handeye(calibration["files"]["handeye"])
    assert calibration["handeye_error"] == pytest.approx(handeye_error(truth, written))
    assert handeye_error(truth, load_handeye(config_file("handeye.yaml"))[0])["translation_mm"] > 0.5
    for cycle in report["cycles"]:
        assert cycle["ok"] and cycle["grasped"], cycle
        assert cycle["grasp_error_mm"] < 1.0 and cycle["grasp_error_deg"] < 0.2
        parts = [cycle[k] for k in ("measurement_error_mm", "calibration_error_mm", "execution_error_mm")]
        # a bound only (the triangle inequality); each part against its cause and their vector sum against the
        # gripper: test_cell_truth.test_the_budget_parts_are_their_causes_and_add_up_to_what_the_gripper_measures
        assert cycle["grasp_error_mm"] <= sum(parts) + 0.01
    assert (out / "report.png").stat().st_size > 10_000 and (out / "report.md").exists()


def test_the_product_got_only_the_calibrated_files(demo):
    out, _ = demo
    report = json.loads((out / "report.json").read_text())
    files = report["calibration"]["files"]
    assert Path(files["stereo"]).is_relative_to(out / "calibration")
    grasp_log = (out / "processes" / "grasp.log").read_text()
    locator_log = (out / "processes" / "locator.log").read_text()
    assert files["handeye"] in grasp_log and files["stereo"] in locator_log
    assert "cell_truth" not in grasp_log + locator_log

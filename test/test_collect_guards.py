"""cyl-calibrate collect moves the arm only under the grasp node's rules: asked to (--allow-motion), in remote
control, never powering on unasked, every view inside the workspace box; checked before anything moves."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_ursim import Sim

from cyl_locator.paths import config_file

BIN = Path(sys.executable).parent
BOARD = ["-0.445", "-0.2125", "0.0", "3.14159", "0.0", "0.2"]  # face up on the table, under the home pose


def collect(sim: Sim, tmp_path: Path, *extra: str) -> tuple[int, dict]:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    run = subprocess.run([BIN / "cyl-calibrate", "collect", "--robot-host", sim.host, "--board-centre", *BOARD,
                          "--views", "3", "--out", str(tmp_path / "views"), *extra],
                         env=env, capture_output=True, text=True, timeout=120)
    assert run.stdout.strip(), run.stderr
    return run.returncode, json.loads(run.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(("mode", "args", "code", "words"), [
    ("running", [], 2, "pass --allow-motion once the cell is clear (nothing was moved)"),
    ("running", ["--allow-motion"], 2, "collect needs the workspace box: --workspace or --grasp-params"),
    ("local", ["--allow-motion", "--grasp-params", "GRASP"], 1, "in local control"),
    ("power_off", ["--allow-motion", "--grasp-params", "GRASP"], 1, "the robot is not running"),
    ("running", ["--allow-motion", "--workspace", "-0.8", "-0.8", "0.01", "0.8", "0.8", "0.3"], 1,
     "the TCP would leave the workspace box"),
])
def test_collect_is_refused_before_any_motion(tmp_path, mode, args, code, words):
    sim = Sim(tmp_path, "--robot-mode", "power_off" if mode == "power_off" else "running",
              *(["--local-control"] if mode == "local" else []))
    try:
        before = sim.send(cmd="state")
        args = [str(config_file("grasp.yaml")) if a == "GRASP" else a for a in args]
        returncode, reply = collect(sim, tmp_path, *args)
        assert returncode == code and not reply["ok"] and words in reply["error"], reply
        after = sim.send(cmd="state")
        assert after["tcp_pose"] == before["tcp_pose"] and after["robot_mode"] == before["robot_mode"]
    finally:
        sim.close()

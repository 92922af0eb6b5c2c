"""The engineer's calibration of a simulated cell, scripted as the README tells it: collect, stereo, hand-eye.

A chessboard lies on the table where the parts stand; ``cyl-calibrate collect`` moves the arm around it
over RTDE and captures a pair per view, ``cyl-calibrate stereo`` calibrates the rig from those pairs and
``cyl-calibrate handeye`` the camera mount from the same views and the TCP poses the controller reported.
The tools get only what an engineer has: the board's nominal place, the nominal hand-eye drawing to aim
with, the images and the reported poses. Each tool's JSON summary is kept.
"""

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cyl_locator.paths import config_file
from cyl_locator.robot.poses import from_pose_vector, to_pose_vector, transform
from cyl_locator.sim.cell import Cell
from cyl_locator.sim.cell_processes import sim_parameters
from cyl_locator.sim.cell_truth import CellTruth

BIN = Path(sys.executable).parent
PATTERN, SQUARE = (9, 6), 0.025  # inner corners, m


@dataclass(frozen=True)
class CellCalibration:
    """The calibration files a cell got, and each tool's summary."""

    stereo: Path
    handeye: Path
    summaries: dict


def _run(step: str, args: list[str], env: dict | None, timeout: float) -> dict:
    """Run one cyl-calibrate step; its JSON summary, or RuntimeError with the tool's own reason."""
    done = subprocess.run([str(BIN / "cyl-calibrate"), *args], check=False, env=env, capture_output=True, text=True,
                          timeout=timeout)
    lines = done.stdout.strip().splitlines()
    summary = json.loads(lines[-1]) if lines else {"ok": False, "error": done.stderr.strip()[-500:]}
    if done.returncode != 0 or not summary.get("ok"):
        raise RuntimeError(f"cyl-calibrate {step} failed: {summary.get('error', 'no reason given')}")
    return summary


def calibrate_cell(work: Path, truth_file: Path, truth: CellTruth, board_xy: tuple[float, float], domain_id: int,
                   robot_host: str, views: int = 20, distance: float = 0.55) -> CellCalibration:
    """Calibrate the cell of ``truth`` (started here without the pickers) into ``work``."""
    pattern = ["--pattern", f"{PATTERN[0]}x{PATTERN[1]}", "--square-size", str(SQUARE)]
    centre = from_pose_vector([*board_xy, 0.0, np.pi, 0.0, 0.2])  # face up on the table, as the engineer lays it
    corner = centre @ transform(np.eye(3), [-(PATTERN[0] - 1) / 2 * SQUARE, -(PATTERN[1] - 1) / 2 * SQUARE, 0.0])
    corner[2, 3] = truth.table_z_m  # where it really lies
    board = {"pose": to_pose_vector(corner).tolist(), "cols": PATTERN[0], "rows": PATTERN[1], "square": SQUARE}
    summaries = {}
    with Cell(work / "processes", domain_id=domain_id, robot_host=robot_host, truth=truth_file, pickers=False) as cell:
        cell.robot(cmd="set_part", name="", face_pose=None)
        cell.robot(cmd="set_board", board=board)
        summaries["collect"] = _run("collect", ["collect", "--robot-host", robot_host, "--board-centre",
                                                *map(str, to_pose_vector(centre)), "--views", str(views),
                                                "--distance", str(distance), "--allow-motion",  # the cell is clear
                                                "--grasp-params", str(config_file("grasp.yaml")),
                                                "--watchdog-hz", str(sim_parameters("grasp")["watchdog_hz"]),
                                                "--out", str(work / "views")],
                                    cell.env, 60.0 + 10.0 * views)
        cell.robot(cmd="set_board", board=None)
    summaries["stereo"] = _run("stereo", ["stereo", "--pairs", str(work / "views"), *pattern,
                                          "--out", str(work / "stereo")], None, 600.0)
    summaries["handeye"] = _run("handeye", ["handeye", "--images", str(work / "views"), "--robot-poses",
                                            str(work / "views" / "poses.yaml"), "--calib",
                                            str(work / "stereo" / "stereo.yaml"), *pattern, "--refine",
                                            "--out", str(work / "handeye")], None, 600.0)
    return CellCalibration(work / "stereo" / "stereo.yaml", work / "handeye" / "handeye.yaml", summaries)

"""The product never enters the simulator: the lint rule that says so, and what a cell PC's nodes and tools load."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
RUFF = Path(sys.executable).parent / "ruff"
PRODUCT = ("locate", "recognition", "calibration", "robot", "capture", "nodes")


def _lint(path: str, source: str) -> subprocess.CompletedProcess:
    return subprocess.run([RUFF, "check", "--select", "TID251", "--stdin-filename", path, "-"], cwd=REPO,
                          input=source, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("package", PRODUCT)
@pytest.mark.parametrize("statement", ["from cyl_locator.sim.scene import Pose", "import cyl_locator.sim.render",
                                       "from cyl_locator import sim", "from ..sim import scene"])
def test_lint_refuses_a_simulator_import_in_the_product(package, statement):
    result = _lint(f"cyl_locator/{package}/probe.py", f"{statement}\n")
    assert result.returncode == 1 and "TID251" in result.stdout, result.stdout + result.stderr


@pytest.mark.parametrize("path", ["cyl_locator/sim/probe.py", "cyl_locator/cli/demo.py", "bench/probe.py",
                                  "test/test_probe.py"])
def test_lint_lets_the_simulator_its_tools_and_the_tests_use_it(path):
    assert _lint(path, "from cyl_locator.sim.scene import Pose\n").returncode == 0


def test_the_cell_pc_nodes_and_tools_load_no_simulator_module(tmp_path):
    """Importing every node and tool, building every node's parameters and opening a files source loads the
    simulated source's parameter description, nothing of the simulator itself."""
    pair = tmp_path / "pair"
    pair.mkdir()
    for side in ("left", "right"):
        cv2.imwrite(str(pair / f"{side}.png"), np.zeros((1, 1), np.uint8))
    code = ("import sys\n"
            "import cyl_locator.nodes.locator, cyl_locator.nodes.recognizer, cyl_locator.nodes.grasp\n"
            "import cyl_locator.nodes.camera_driver, cyl_locator.cli.locate, cyl_locator.cli.cloud\n"
            "import cyl_locator.cli.calibrate\n"
            "from cyl_locator.capture.sources import open_source\n"
            "for node in (cyl_locator.nodes.locator, cyl_locator.nodes.recognizer, cyl_locator.nodes.grasp,\n"
            "             cyl_locator.nodes.camera_driver):\n"
            "    values = {p.name: p.default for p in node.parameter_table()}\n"
            f"values.update(files_dir={str(tmp_path)!r})\n"
            "source = open_source('files', values, None, print)\n"
            "assert source.capture(lambda: 0).left.shape == (1, 1)\n"
            "print(sorted(m for m in sys.modules if m.startswith('cyl_locator.sim')))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "['cyl_locator.sim', 'cyl_locator.sim.camera_parameters']"

"""The package builds with colcon as on the cell PC, and its installed executables start."""

import ast
import os
import shutil
import subprocess
import sys
from importlib.metadata import distribution
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__", "*.egg-info",
                              ".pytest_cache", ".ruff_cache", "demo_output", "bench")


def console_scripts() -> list[str]:
    return sorted(ep.name for ep in distribution("cyl_locator").entry_points if ep.group == "console_scripts")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(REPO, ws / "src" / "cyl_locator", ignore=SKIP)
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run([BIN / "colcon", "build", "--base-paths", "src"], cwd=ws, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws


def test_colcon_installs_the_ament_package(workspace):
    share = workspace / "install" / "cyl_locator" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "cyl_locator").is_file()
    assert (share / "cyl_locator" / "package.xml").is_file()
    for name in ("stereo.yaml", "parts.yaml", "sim.yaml", "camera_driver.yaml", "locator.yaml", "recognizer.yaml",
                 "fastdds_large_images.xml", "fastdds_localhost.xml"):
        assert (share / "cyl_locator" / "config" / name).is_file()
    assert (share / "cyl_locator" / "launch" / "cyl_locator.launch.py").is_file()


def test_launch_file_starts_the_installed_nodes_with_the_shipped_parameters():
    """launch/launch_ros are not installable here: check the file's structure instead of running it."""
    tree = ast.parse((REPO / "launch" / "cyl_locator.launch.py").read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"]
    executables = {kw.value.value for c in calls for kw in c.keywords if kw.arg == "executable"}
    assert executables == {"camera_driver", "locator", "recognizer"} <= set(console_scripts())
    defaults = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and str(n.value).endswith(".yaml")]
    assert set(defaults) == {"camera_driver.yaml", "locator.yaml", "recognizer.yaml"}
    assert all((REPO / "config" / name).is_file() for name in defaults)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)


def test_installed_executables_start(workspace):
    prefix = workspace / "install" / "cyl_locator"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    scripts = console_scripts()
    assert "cyl-sim" in scripts
    for name in scripts:
        exe = prefix / "lib" / "cyl_locator" / name
        assert exe.is_file(), f"{name} not installed under lib/cyl_locator"
        result = subprocess.run([exe, "--help"], env=env, cwd=workspace, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0 and "usage" in result.stdout.lower(), result.stderr
        if name in ("camera_driver", "locator", "recognizer"):  # nodes list their parameters
            assert f"ros2 run cyl_locator {name}" in result.stdout and "calibration_file = ''" in result.stdout
    # the installed copy finds its configuration in share/, not in the source tree
    probe = "import cyl_locator, cyl_locator.paths as p; print(cyl_locator.__file__); print(p.config_dir())"
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=workspace, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    assert out[0].startswith(str(site))
    assert Path(out[1]) == prefix / "share" / "cyl_locator" / "config"

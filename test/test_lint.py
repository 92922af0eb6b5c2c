"""The lint rules hold (``make lint`` runs the same check; this makes ``colcon test`` run it too)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUFF = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")


@pytest.mark.skipif(RUFF is None, reason="ruff is not installed (pip install ruff)")
def test_ruff_finds_nothing():
    result = subprocess.run([RUFF, "check", "--no-cache", str(REPO)], cwd=REPO, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr

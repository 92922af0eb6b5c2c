"""A sample of the fuzz harness (bench/fuzz.py, `make fuzz` runs all of it): every case ends cleanly."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_sampled_hostile_input_ends_cleanly():
    result = subprocess.run([sys.executable, str(REPO / "bench" / "fuzz.py"), "--sample", "24"], capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "passed.**" in result.stdout and " 0 of " not in result.stdout

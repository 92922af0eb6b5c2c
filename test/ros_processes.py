"""Helpers for multi-process ROS tests: nodes as subprocesses, and an in-process client with timeouts.

Subprocesses inherit this run's ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (conftest).
Every wait is bounded and names what it waited for.
"""

import os
import signal
import subprocess
import sys
from pathlib import Path

from cyl_locator.nodes.ros_client import RosClient as Client  # noqa: F401 (the tests' client)

BIN = Path(sys.executable).parent


def spawn(executable: str, namespace: str, *params: str, log: Path, params_file: Path | None = None
          ) -> subprocess.Popen:
    """Start a console script with ``--ros-args -r __ns:=<namespace> [--params-file F] -p <param> ...``."""
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    args = [str(BIN / executable), "--ros-args", "-r", f"__ns:={namespace}"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for p in params:
        args += ["-p", p]
    with log.open("w") as handle:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(args, stdout=handle, stderr=subprocess.STDOUT, env=dict(os.environ))


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then SIGKILL after ``timeout``; the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)
    return proc.returncode

"""Helpers for multi-process ROS tests: nodes as subprocesses, and an in-process client with timeouts.

Subprocesses inherit this run's ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (conftest).
Every wait is bounded and names what it waited for.
"""

import os
import signal
import subprocess
import sys
from pathlib import Path

from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from cyl_locator.nodes.ros_client import RosClient as Client
from cyl_locator.parameter_spec import Unset

BIN = Path(sys.executable).parent
CALIBRATED_NODES = ("camera_driver", "locator", "recognizer", "grasp")  # refuse to start without calibration files


def spawn(executable: str, namespace: str, *params: str, log: Path, params_file: Path | None = None,
          name: str | None = None) -> subprocess.Popen:
    """Start a console script with ``--ros-args [-r __node:=<name>] -r __ns:=<namespace> [--params-file F] -p ...``.

    The nodes that need calibration files run on the simulated rig's design values where no file is given
    (``use_design_calibration:=true``), unless ``params`` set ``use_design_calibration`` themselves.
    """
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    args = [str(BIN / executable), "--ros-args", *(["-r", f"__node:={name}"] if name else []),
            "-r", f"__ns:={namespace}"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    if executable in CALIBRATED_NODES and not any(p.startswith("use_design_calibration:=") for p in params):
        params = (*params, "use_design_calibration:=true")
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


def run_time_parameters(client: Client, node: str, table: tuple) -> dict:
    """The values of ``node``'s parameters that may change at run time (not read-only), by name.

    Optional ones (declared unset) are left out: their empty array would be set back as a byte array.
    """
    names = [p.name for p in table if not p.read_only and not isinstance(p.default, Unset)]
    reply = client.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
    values = {name: parameter_value_to_python(v) for name, v in zip(names, reply.values, strict=True)}
    return values


def restore_parameters(client: Client, node: str, values: dict) -> None:
    """Set ``node``'s parameters back to ``values`` (from :func:`run_time_parameters`)."""
    results = client.set_parameters(node, **{k.replace(".", "__"): v for k, v in values.items()})
    assert all(r.successful for r in results), [r.reason for r in results if not r.successful]

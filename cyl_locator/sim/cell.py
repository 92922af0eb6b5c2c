"""The whole simulated cell as processes: cyl-ursim, cyl-laser-sim, camera_driver (world mode), locator, grasp.

With ``recognizer`` the recognizer runs too and the grasp node searches coarse to fine; without, it does not.
With ``truth`` (a cell_truth.json) the arm and the cameras are that cell's true ones, and the product's nodes
get only the given ``stereo`` and ``handeye`` files (default: the package's design values, through
``use_design_calibration``). Without ``pickers`` only the simulators and the camera driver run (for
collecting calibration views). The gripper's part sensor is on tool digital input 0 (SIM_GRIP_SENSOR),
and the grasp node reads it there.

Every ROS process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the given ROS_DOMAIN_ID and the loopback
Fast DDS profile; the robot listens on its own loopback address. ``close`` stops everything it started.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from cyl_locator.paths import config_file

BIN = Path(sys.executable).parent
SIM_WATCHDOG_HZ = 2.0  # the grasp node's watchdog_hz here; grasp_params may set another
SIM_GRIP_SENSOR = ("tool_digital_input", 0)  # the gripper's part sensor, wired in cyl-ursim and set in the grasp node
# the camera's exposure, set as a cell engineer sets it: the stripes unsaturated on the part at the view pose. At
# the source's default 0.45 they saturate there (stripe_saturated), and one pair in six scores below 0.5
SIM_EXPOSURE = 0.3


class Cell:
    """Start the simulated cell in ``work`` (logs, world and laser files); use as a context manager."""

    def __init__(self, work: Path, domain_id: int, robot_host: str = "127.0.0.3", part: str = "bobbin",
                 grasp_params: tuple[str, ...] = (), max_runtime_s: float = 1800.0, recognizer: bool = False,
                 truth: Path | None = None, stereo: Path | None = None, handeye: Path | None = None,
                 pickers: bool = True) -> None:
        self.work = Path(work)
        self.work.mkdir(parents=True, exist_ok=True)
        self.robot_host = robot_host
        self.env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id),
                    "FASTRTPS_DEFAULT_PROFILES_FILE": str(config_file("fastdds_localhost.xml"))}
        self.env.pop("ROS_STATIC_PEERS", None)
        self.procs: dict[str, subprocess.Popen] = {}
        self.world_file = self.work / "world.json"
        self.laser_link = self.work / "ttyLASER"
        runtime = str(max_runtime_s)
        try:
            cell_truth = ["--cell-truth", str(truth)] if truth else []
            # the arm as the cell's operator left it at the teach pendant: powered on, brakes released
            ursim = self._start("ursim", ["cyl-ursim", "--host", robot_host, "--world-file", str(self.world_file),
                                          "--robot-mode", "running", "--unlock-delay", "1", "--max-runtime", runtime,
                                          "--grip-sensor", f"{SIM_GRIP_SENSOR[0]}:{SIM_GRIP_SENSOR[1]}", *cell_truth],
                                ready_line=True)
            self.robot_ports = json.loads(ursim)
            laser = self._start("laser", ["cyl-laser-sim", "--link", str(self.laser_link), "--state-file",
                                          str(self.work / "laser.json"), "--max-runtime", runtime], ready_line=True)
            self.laser_ports = json.loads(laser)
            self._control = socket.create_connection((robot_host, self.robot_ports["control"]), timeout=10)
            self._control_stream = self._control.makefile("rw")
            # without cyl-calibrate's files, the simulated cell's design values, said so (a real cell refuses)
            ros = ["--ros-args", "-r", "__ns:=/stereo", "-p",
                   f"calibration_file:={stereo}" if stereo else "use_design_calibration:=true"]
            self._start("driver", ["camera_driver", *ros, "-p", "trigger:=on_demand", "-p",
                                   f"sim.robot_host:={robot_host}", "-p", f"sim.world_file:={self.world_file}",
                                   "-p", f"sim.laser_state_file:={self.work / 'laser.json'}",
                                   "-p", f"sim.part:={part}", "-p", f"sim.exposure:={SIM_EXPOSURE}",
                                   *(["-p", f"sim.cell_truth:={truth}"] if truth else [])])
            if not pickers:
                return
            self._start("locator", ["locator", *ros, "-p", "mode:=on_demand", "-p", "measure_timeout_s:=30.0"])
            if recognizer:
                self._start("recognizer", ["recognizer", *ros, "-p", "mode:=on_demand"])
            coarse = "stereo/recognizer/recognize" if recognizer else "''"
            grasp = ["grasp", "--ros-args", "-p", "motion_enabled:=true",  # the simulated cell is ready to move
                     # a watchdog that a shared, busy machine's stalls do not run out (a cell PC: 10 Hz)
                     "-p", f"watchdog_hz:={SIM_WATCHDOG_HZ}", "-p", f"robot_host:={robot_host}",
                     "-p", f"laser_port:={self.laser_link}", "-p", f"recognizer_service:={coarse}",
                     "-p", f"grip_sensor:={SIM_GRIP_SENSOR[0]}", "-p", f"grip_sensor_input:={SIM_GRIP_SENSOR[1]}",
                     *(["-p", f"calibration_file:={stereo}"] if stereo else []),
                     *(["-p", f"handeye_file:={handeye}"] if handeye else []),
                     *(["-p", "use_design_calibration:=true"] if not (stereo and handeye) else [])]
            for p in grasp_params:
                grasp += ["-p", p]
            self._start("grasp", grasp)
        except Exception:
            self.close()
            raise

    def _start(self, name: str, args: list[str], ready_line: bool = False) -> str:
        with (self.work / f"{name}.log").open("w") as log:  # the child keeps its own copy of the descriptor
            proc = subprocess.Popen([str(BIN / args[0]), *args[1:]], env=self.env, text=True,
                                    stdout=subprocess.PIPE if ready_line else log, stderr=log)
        self.procs[name] = proc
        if not ready_line:
            return ""
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{name} did not start: see {self.work / f'{name}.log'}")
        return line

    def robot(self, **request: object) -> dict:
        """A request on cyl-ursim's control channel (state, set_part, fault, clear)."""
        self._control_stream.write(json.dumps(request) + "\n")
        self._control_stream.flush()
        return json.loads(self._control_stream.readline())

    def laser_fault(self, name: str) -> None:
        """Inject a fault into the laser controller (none, no_reply, garbage, slow, closed)."""
        with socket.create_connection(("127.0.0.1", self.laser_ports["control_port"]), timeout=5) as s:
            stream = s.makefile("rw")
            stream.write(f"fault {name}\n")
            stream.flush()
            if stream.readline().strip() != "OK":
                raise RuntimeError(f"laser fault {name!r} refused")

    def alive(self) -> dict[str, bool]:
        """Which processes are still running."""
        return {name: proc.poll() is None for name, proc in self.procs.items()}

    def close(self) -> None:
        """SIGINT the nodes and SIGTERM the simulators, then kill what is left after 10 s."""
        if hasattr(self, "_control"):
            self._control.close()
        for name, proc in reversed(list(self.procs.items())):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM if name in ("ursim", "laser") else signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
            if proc.stdout is not None:
                proc.stdout.close()

    def __enter__(self) -> "Cell":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

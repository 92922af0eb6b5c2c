"""The whole simulated cell as processes: cyl-ursim, cyl-laser-sim, camera_driver (world mode), locator, grasp.

The processes and their parameters are :func:`~cyl_locator.sim.cell_processes.sim_cell`'s, as
``sim_cell.launch.py`` starts them. With ``recognizer`` the recognizer runs too and the grasp node searches
coarse to fine; without, it does not. With ``truth`` (a cell_truth.json) the arm and the cameras are that
cell's true ones, and the product's nodes get only the given ``stereo`` and ``handeye`` files (where one is
not given: the package's design values, through ``use_design_calibration``). Without ``pickers`` only
the simulators and the camera driver run (for collecting calibration views).

Every ROS process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the given ROS_DOMAIN_ID and the loopback
Fast DDS profile; the robot listens on its own loopback address. The cell is up once every node offers
its service (:data:`READY_SERVICES`; a node offers it once it can answer): a pick asked of a cell still
starting would wait on nodes that are not there yet, and compete with their start-up work (the
recognizer builds its templates). ``close`` stops everything it started.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from std_srvs.srv import Trigger

from cyl_locator.nodes.ros_client import RosClient
from cyl_locator.paths import config_file
from cyl_locator.sim.cell_processes import sim_cell

BIN = Path(sys.executable).parent
READY_SERVICES = {"camera_driver": "capture", "locator": "measure", "recognizer": "recognize", "grasp": "pick"}


class Cell:
    """Start the simulated cell in ``work`` (logs, world and laser files); use as a context manager.

    ``grasp_params``: more ``name:=value`` parameters of the grasp node, after the cell's own. Returns once
    every node is up (RuntimeError if one is not within ``ready_timeout_s``).
    """

    def __init__(self, work: Path, domain_id: int, robot_host: str = "127.0.0.3", part: str = "bobbin",
                 grasp_params: tuple[str, ...] = (), max_runtime_s: float = 1800.0, recognizer: bool = False,
                 truth: Path | None = None, stereo: Path | None = None, handeye: Path | None = None,
                 pickers: bool = True, ready_timeout_s: float = 180.0) -> None:
        self.work = Path(work)
        self.work.mkdir(parents=True, exist_ok=True)
        self.robot_host = robot_host
        self.env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id),
                    "FASTRTPS_DEFAULT_PROFILES_FILE": str(config_file("fastdds_localhost.xml"))}
        self.env.pop("ROS_STATIC_PEERS", None)
        self.procs: dict[str, subprocess.Popen] = {}
        ready: dict[str, dict] = {}
        services = {}
        try:
            for process in sim_cell(self.work, robot_host=robot_host, part=part, recognizer=recognizer,
                                    pickers=pickers, truth=truth, stereo=stereo, handeye=handeye,
                                    max_runtime_s=max_runtime_s):
                extra = [a for p in grasp_params for a in ("-p", p)] if process.name == "grasp" else []
                line = self._start(process.name, [process.executable, *process.command_line(), *extra],
                                   ready_line=process.namespace is None)
                if process.namespace is None:  # the simulators print their ports
                    ready[process.name] = json.loads(line)
                else:
                    services[process.name] = "/".join((process.namespace.rstrip("/"), process.name,
                                                       READY_SERVICES[process.name]))
                if process.name == "laser":  # the robot is listening by now: its control channel
                    self._control = socket.create_connection((robot_host, ready["ursim"]["control"]), timeout=10)
                    self._control_stream = self._control.makefile("rw")
            self.robot_ports, self.laser_ports = ready["ursim"], ready["laser"]
            self._wait_up(services, domain_id, ready_timeout_s)
        except Exception:
            self.close()
            raise

    def _wait_up(self, services: dict[str, str], domain_id: int, timeout_s: float) -> None:
        """Return once each node offers its service (node name -> service name); RuntimeError if one does not."""
        client = RosClient("cyl_cell_startup", domain_id=domain_id)
        try:
            pending = {name: client.node.create_client(Trigger, service) for name, service in services.items()}
            deadline = time.monotonic() + timeout_s
            while pending:
                for name in [n for n, c in pending.items() if c.service_is_ready()]:
                    del pending[name]
                exited = [n for n in pending if self.procs[n].poll() is not None]
                if exited or time.monotonic() > deadline:
                    logs = ", ".join(str(self.work / f"{n}.log") for n in exited or pending)
                    raise RuntimeError(f"the cell did not come up: {', '.join(exited or pending)} "
                                       f"{'exited' if exited else f'not ready after {timeout_s:.0f} s'} (see {logs})")
                client.executor.spin_once(timeout_sec=0.1)
        finally:
            client.close()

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

"""The UR arm through ur_rtde, kept in a supervised worker process, every motion under the RTDE watchdog.

The ur_rtde client can crash (segfault) or block for minutes after connection faults, and its
constructors hold the GIL. So its interfaces live in a child process (started with ``spawn``, so no ROS
state is inherited); every call goes over a pipe with a timeout of our own. A timeout or a dead child
raises :class:`URError`; the child is then killed and the next ``connect`` builds every interface anew.

Once the control script runs, the controller's RTDE watchdog stops it (and so the arm) unless this
process kicks it at ``watchdog_hz``: a thread here kicks it while the link is up, so a crash, SIGKILL or
SIGSTOP of this process, a hung worker or a cut network stops the arm without us. Before a faulty link
is dropped, the arm is stopped: the dashboard's ``stop`` over a fresh connection, then ``stopL`` if the
worker still answers; the error says which stop was used.
"""

import contextlib
import itertools
import multiprocessing as mp
import socket
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from cyl_locator.robot.rtde_outputs import read_outputs

DASHBOARD_PORT = 29999
STOP_TIMEOUT_S = 1.0  # for each stop after a fault (the dashboard's, then stopL; both answer in milliseconds)
BLOCKING_MOTIONS = ("moveL", "moveJ")  # made asynchronous and waited for by the client
MOTION_POLL_S = 0.02
KICK_S = 0.02  # watchdog kicks at least this often
TOOL_ANALOG_FIELDS = ("tool_analog_input0", "tool_analog_input1")


class URError(RuntimeError):
    """The arm did not do what was asked, or the link to it failed; the message says which call and why."""


@dataclass(frozen=True)
class RobotState:
    """What the worker reads from RTDE receive (base frame, metres, radians)."""

    tcp_pose: list[float]
    q: list[float]
    robot_mode: int
    safety_mode: int
    protective_stopped: bool
    emergency_stopped: bool
    runtime_state: int
    digital_out: list[bool]
    digital_in_bits: int  # actual_digital_input_bits: standard 0-7, configurable 8-15, tool 16-17
    standard_analog_in: list[float]  # standard analog inputs 0 and 1 (V or mA, as each is configured)
    program_running: bool
    link_ok: bool  # every interface's socket is up (ur_rtde's own reconnects are not trusted)
    timestamp: float  # the controller's time (s since it started): how long its motions have had


def _state(rx: Any, ctl: Any, io_bits: int = 8) -> dict:
    return {"tcp_pose": list(rx.getActualTCPPose()), "q": list(rx.getActualQ()), "robot_mode": rx.getRobotMode(),
            "safety_mode": rx.getSafetyMode(), "protective_stopped": rx.isProtectiveStopped(),
            "emergency_stopped": rx.isEmergencyStopped(), "runtime_state": rx.getRuntimeState(),
            "digital_out": [bool(rx.getDigitalOutState(i)) for i in range(io_bits)],
            "digital_in_bits": int(rx.getActualDigitalInputBits()),
            "standard_analog_in": [rx.getStandardAnalogInput0(), rx.getStandardAnalogInput1()],
            "program_running": bool(ctl.isProgramRunning()) if ctl is not None else False,
            "link_ok": bool(rx.isConnected()) and (ctl is None or bool(ctl.isConnected())),
            "timestamp": float(rx.getTimestamp())}


def _worker(conn: Connection) -> None:  # pragma: no cover - runs in the child process
    """Serve calls on ur_rtde interfaces until 'close' or the pipe ends."""
    import dashboard_client  # noqa: PLC0415 (only the child imports the client)
    import rtde_control  # noqa: PLC0415
    import rtde_io  # noqa: PLC0415
    import rtde_receive  # noqa: PLC0415

    rx = ctl = io = dash = None
    while True:
        try:
            ident, name, args = conn.recv()
        except EOFError:
            return
        try:
            if name == "connect":
                host, receive_only, upper, frequency, fields = args
                if not receive_only:
                    dash = dashboard_client.DashboardClient(host)
                    dash.connect()
                rx = rtde_receive.RTDEReceiveInterface(host, frequency, list(fields),
                                                       use_upper_range_registers=upper)
                if not rx.isConnected():
                    raise ConnectionError(f"RTDE receive interface got no data from {host}")
                if not receive_only:
                    io = rtde_io.RTDEIOInterface(host, use_upper_range_registers=upper)
                result = True
            elif name == "start_control":
                host, upper = args
                flags = rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT
                if upper:
                    flags |= rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS
                ctl = rtde_control.RTDEControlInterface(host, flags=flags)
                result = True
            elif name == "state":
                result = _state(rx, ctl)
            elif name == "tcp_pose":
                result = list(rx.getActualTCPPose())
            elif name == "tcp_pose_stamped":
                result = (list(rx.getActualTCPPose()), float(rx.getTimestamp()))
            elif name == "dashboard":
                result = getattr(dash, args[0])(*args[1:])
            elif name == "io":
                result = getattr(io, args[0])(*args[1:])
            elif name == "control":
                result = getattr(ctl, args[0])(*args[1:])
            elif name == "close":
                for obj in (ctl, io, rx):
                    if obj is not None:
                        obj.disconnect()
                if dash is not None:
                    dash.disconnect()
                conn.send((ident, "ok", True))
                return
            else:
                raise ValueError(f"unknown worker call {name!r}")
            conn.send((ident, "ok", result))
        except Exception as err:
            conn.send((ident, "error", f"{type(err).__name__}: {err}"))


def dashboard_stop(host: str, timeout: float = STOP_TIMEOUT_S) -> str:
    """The dashboard server's ``stop`` (the running program stops, the arm with it) over a fresh connection.

    Its reply ("Stopped" or "Failed to execute: stop"); OSError when the dashboard does not answer in time.
    """
    with socket.create_connection((host, DASHBOARD_PORT), timeout=timeout) as conn:
        stream = conn.makefile("rw", encoding="utf-8", errors="replace", newline="\n")
        stream.readline()  # the greeting
        stream.write("stop\n")
        stream.flush()
        reply = stream.readline().strip()
    if not reply:
        raise OSError("the dashboard closed the connection")
    return reply


class URClient:
    """Parent side: ``connect``, then ``call``s; every call bounded by ``timeout`` seconds.

    ``watchdog_hz``: the minimum rate of the watchdog kicks the controller expects once the control script
    runs (it stops the script, and the arm, when they stop).
    """

    def __init__(self, host: str, timeout: float = 5.0, connect_timeout: float = 15.0,
                 upper_range_registers: bool = False, watchdog_hz: float = 10.0) -> None:
        if not watchdog_hz > 0:
            raise ValueError(f"watchdog_hz must be > 0, got {watchdog_hz}")
        self.host = host
        self.upper_range_registers = upper_range_registers  # ur_rtde's registers 24-47 instead of 0-23
        self.timeout = timeout
        self.connect_timeout = connect_timeout
        self.watchdog_hz = watchdog_hz
        self._proc: mp.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._lock = threading.RLock()  # one request on the pipe at a time (cycle, kicker and diagnostics threads)
        self._ids = itertools.count()
        self._control = False  # our control script was started on this link (the arm may move)
        self._kicks = 0  # generation of the kicker thread: a new script's kicker ends the old one
        self._last_fault = ""  # why the link was last dropped (told to calls that find it down)

    @property
    def connected(self) -> bool:
        """Whether a worker is up (not whether the robot answers)."""
        return self._proc is not None and self._proc.is_alive()

    def connect(self, control: bool = True, receive_only: bool = False, frequency: float = -1.0,
                fields: tuple[str, ...] = ()) -> None:
        """Start a fresh worker and connect dashboard, receive, IO (and control) to the robot.

        ``receive_only`` connects only the receive interface (a reader of the arm's state), with ``fields``
        (RTDE output names; empty: all ur_rtde reads) at ``frequency`` (Hz; -1: the robot's maximum).
        """
        with self._lock:
            self.kill()
            self._last_fault = ""
            ctx = mp.get_context("spawn")
            parent, child = ctx.Pipe()
            self._proc = ctx.Process(target=_worker, args=(child,), name="ur-rtde-worker", daemon=True)
            self._proc.start()
            child.close()
            self._conn = parent
            self._request("connect", (self.host, receive_only, self.upper_range_registers, frequency, fields),
                          self.connect_timeout)
            if control and not receive_only:
                self.start_control()

    def start_control(self) -> None:
        """Connect the control interface (uploads the control script; the robot must be running).

        The script's watchdog is set at once and kicked from here on (:meth:`kill` stops the kicks).
        """
        with self._lock:
            self._stop_kicking()
            self._request("start_control", (self.host, self.upper_range_registers), self.connect_timeout)
            self._arm_watchdog()

    def _arm_watchdog(self) -> None:
        """Set the watchdog of a (re)started control script once it runs, and start kicking it."""
        self._control = True
        deadline = time.monotonic() + self.connect_timeout
        while not self._request("control", ("isProgramRunning",), self.timeout) and time.monotonic() < deadline:
            time.sleep(MOTION_POLL_S)
        if not self._request("control", ("setWatchdog", float(self.watchdog_hz)), self.timeout):
            raise URError(f"setWatchdog: the robot at {self.host} refused the watchdog (control script not running)")
        self._kicks += 1
        threading.Thread(target=self._kick, args=(self._kicks,), daemon=True, name="ur-watchdog").start()

    def _kick(self, generation: int) -> None:
        """Kick the watchdog every KICK_S (or three times its minimum rate) while this control script runs.

        Often, so that one late kick on a busy machine does not let the watchdog run out.
        """
        period = min(KICK_S, 1.0 / (3.0 * self.watchdog_hz))
        while self._kicks == generation:
            try:
                if not self._request("control", ("kickWatchdog",), self.timeout):
                    return  # the script stopped (a stop, a fault, the watchdog): restarting it kicks again
            except URError:
                return  # the link is down (and the arm stopped): the controller's watchdog holds it
            time.sleep(period)

    def _stop_kicking(self) -> None:
        self._kicks += 1

    def _request(self, name: str, args: tuple, timeout: float) -> Any:
        with self._lock:
            return self._request_locked(name, args, timeout)

    def _request_locked(self, name: str, args: tuple, timeout: float) -> Any:
        if not self.connected:
            cause = f" (the link was dropped: {self._last_fault})" if self._last_fault else ""
            raise URError(f"{name}: not connected to the robot at {self.host}{cause}")
        ident = next(self._ids)
        try:
            self._conn.send((ident, name, args))
            answer = self._answer(ident, timeout)
        except (EOFError, OSError, BrokenPipeError) as err:
            raise self._fault(f"{name}: the ur_rtde worker is gone ({err})", worker_alive=False) from None
        if answer is None:
            if not self._proc.is_alive():
                raise self._fault(f"{name}: the ur_rtde worker died (exit code {self._proc.exitcode})",
                                  worker_alive=False)
            raise self._fault(f"{name}: no answer from the robot at {self.host} within {timeout} s")
        status, value = answer
        if status != "ok":
            raise URError(f"{name}: {self._explain(value)}")
        return value

    def _answer(self, ident: int, timeout: float) -> tuple[str, Any] | None:
        """The worker's answer to request ``ident`` within ``timeout`` (older, late answers are dropped)."""
        deadline = time.monotonic() + timeout
        while self._proc.is_alive() or self._conn.poll(0):
            if self._conn.poll(min(0.05, max(deadline - time.monotonic(), 0.0))):
                got, status, value = self._conn.recv()
                if got == ident:
                    return status, value
            elif time.monotonic() > deadline:
                return None
        return None

    def _fault(self, message: str, worker_alive: bool = True) -> URError:
        """After a link fault: stop the arm if our script may be moving it, drop the link; the error to raise."""
        stops = self._halt(worker_alive) if self._control else ""
        self._kill()
        self._last_fault = f"{message}; {stops + '; ' if stops else ''}the link was reset, reconnect"
        return URError(self._last_fault)

    def _halt(self, worker_alive: bool) -> str:
        """Stop the arm before the link is dropped: the dashboard's stop, then stopL if the worker answers.

        Says which stops were used (or why none could be).
        """
        self._stop_kicking()
        done, failed = [], []
        try:
            reply = dashboard_stop(self.host)
            (done if reply.startswith("Stopped") else failed).append(f"the dashboard's stop ({reply})")
        except OSError as err:
            failed.append(f"the dashboard's stop failed ({err})")
        if worker_alive and self._proc is not None and self._proc.is_alive():
            ident = next(self._ids)
            try:
                self._conn.send((ident, "control", ("stopL", 2.0)))
                answer = self._answer(ident, STOP_TIMEOUT_S)
            except (EOFError, OSError, BrokenPipeError):
                answer = None
            if answer is not None and answer[0] == "ok":
                done.append("stopL")
            else:
                failed.append("stopL had no answer")
        if not done:
            return (f"the arm could not be stopped from here ({'; '.join(failed)}): the controller's watchdog "
                    f"({self.watchdog_hz:g} Hz) stops it")
        return "the arm was stopped by " + " and ".join(done)

    def _explain(self, error: str) -> str:
        """ur_rtde's error, with the remedy when the controller answered IN_USE for an input register."""
        if "already in use" not in error:
            return error
        if not self.upper_range_registers:
            return ("the robot's RTDE input registers 0-23 are in use (by a fieldbus adapter: EtherNet/IP, PROFINET "
                    "or MODBUS, or another RTDE client): disable the fieldbus adapter or move to the upper register "
                    "range (grasp node parameter rtde_upper_range_registers: true)")
        return ("RTDE inputs are in use even in the upper register range (24-47): an EtherNet/IP or PROFINET "
                "adapter also holds the digital outputs and the speed slider, or another RTDE client holds the "
                "registers: disable the fieldbus adapter or stop the other client")

    def state(self) -> RobotState:
        """The robot's state now."""
        return RobotState(**self._request("state", (), self.timeout))

    def tool_analog_in(self) -> list[float]:
        """The tool's analog inputs 0 and 1 (V or mA), read over a connection of their own (ur_rtde has no getter).

        Needs no worker: the one-shot reader is bounded by ``timeout`` itself.
        """
        try:
            values = read_outputs(self.host, TOOL_ANALOG_FIELDS, self.timeout)
        except OSError as err:
            raise URError(f"tool analog inputs: {err}") from None
        return [float(values[name]) for name in TOOL_ANALOG_FIELDS]

    def tcp_pose(self) -> list[float]:
        """The actual TCP pose vector in base (works with ``receive_only``)."""
        return self._request("tcp_pose", (), self.timeout)

    def tcp_pose_stamped(self) -> tuple[list[float], float]:
        """The actual TCP pose vector in base and the controller's time of it (s since it started)."""
        return tuple(self._request("tcp_pose_stamped", (), self.timeout))

    def dashboard(self, method: str, *args: Any, timeout: float | None = None) -> Any:
        """A DashboardClient call (e.g. 'powerOn', 'brakeRelease', 'unlockProtectiveStop', 'robotmode')."""
        return self._request("dashboard", (method, *args), timeout or self.timeout)

    def io(self, method: str, *args: Any) -> Any:
        """An RTDEIOInterface call (e.g. 'setStandardDigitalOut')."""
        return self._request("io", (method, *args), self.timeout)

    def control(self, method: str, *args: Any, timeout: float | None = None) -> Any:
        """An RTDEControlInterface call (e.g. 'moveL' with asynchronous=True, 'stopL', 'stopScript').

        A blocking 'moveL' or 'moveJ' (``asynchronous`` false) is made asynchronous and waited for here, up
        to ``timeout``, so that the watchdog's kicks go on; it answers as ur_rtde's would (False when
        refused or stopped). A 'reuploadScript' sets the new script's watchdog.
        """
        timeout = timeout or self.timeout
        if method in BLOCKING_MOTIONS and not (len(args) > 3 and args[3]):
            return self._wait_for_motion(method, args[:3], timeout)
        result = self._request("control", (method, *args), timeout)
        if method == "reuploadScript":
            with self._lock:
                self._stop_kicking()
                self._arm_watchdog()
        return result

    def _wait_for_motion(self, method: str, args: tuple, timeout: float) -> bool:
        """An asynchronous move, polled until it ended: True when it finished with the script running.

        The whole wait, the command included, is bounded by ``timeout``.
        """
        deadline = time.monotonic() + timeout

        def left() -> float:
            return max(min(self.timeout, deadline - time.monotonic()), MOTION_POLL_S)

        if not self._request("control", (method, *args, True), left()):
            return False
        while True:
            time.sleep(MOTION_POLL_S)
            if not self._request("control", ("isProgramRunning",), left()):
                return False  # stopped: a protective stop, a fault or the watchdog
            if self._request("control", ("getAsyncOperationProgress",), left()) < 0:
                return True
            if time.monotonic() > deadline:
                with self._lock:
                    raise self._fault(f"{method}: the move did not finish within {timeout} s")

    def close(self) -> None:
        """Disconnect politely (bounded), then make sure the worker is gone."""
        self._stop_kicking()
        if self.connected:
            with contextlib.suppress(URError):
                self._request("close", (), self.timeout)
        self.kill()

    def kill(self) -> None:
        """Terminate the worker at once (after a fault, or to rebuild the link; nothing is stopped)."""
        with self._lock:
            self._kill()

    def _kill(self) -> None:
        self._stop_kicking()
        self._control = False
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.kill()
            self._proc.join(timeout=5.0)
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None

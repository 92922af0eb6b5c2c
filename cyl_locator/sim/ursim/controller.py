"""The simulated controller: arm, registers, the emulated rtde_control script, gripper and part, faults.

One lock guards everything; the clock thread calls ``tick`` at 500 Hz. The RTDE, dashboard and script
servers only read snapshots and call the small command methods here.

Script emulation follows ur_rtde's control script: ``output_int_register_0`` is 1 ("ready") while idle;
a non-zero command in ``input_int_register_0`` is executed once, then 2 ("done") is written (a synchronous
move only when it has finished); the client's clear (0) makes it ready again. Asynchronous moves report
on ``output_int_register_2``.
"""

import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cyl_locator.calibration.boards import board_from_spec
from cyl_locator.robot.poses import from_pose_vector, inverse, to_pose_vector
from cyl_locator.sim.cell_truth import CellTruth
from cyl_locator.sim.ursim.arm_motion import (
    ROBOT_MODE,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_MODE,
    SimArm,
)
from cyl_locator.sim.ursim.rtde_types import REGISTERS

CMD_MOVEJ, CMD_MOVEL, CMD_SET_TCP, CMD_PROTECTIVE_STOP = 1, 3, 29, 31
CMD_STOPL, CMD_STOPJ, CMD_STOP_SCRIPT = 33, 34, 255
REALTIME_COMMANDS = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
READY, DONE = 1, 2
SAFETY_BITS = {"normal": 1 << 0, "protective_stop": (1 << 2) | (1 << 10),
               "robot_emergency_stop": (1 << 6) | (1 << 7) | (1 << 10)}
MODE_NAMES = {v: k.upper() for k, v in ROBOT_MODE.items()}
SAFETY_NAMES = {v: k.upper() for k, v in SAFETY_MODE.items()}


@dataclass
class Gripper:
    """A parallel gripper on standard digital output ``channel`` (high = closed) and the part it may hold.

    Closing succeeds when the TCP is on the part's axis within ``lateral_tolerance`` (m), at a depth of
    0..``max_depth`` below the face, and pointing into the face within ``angle_tolerance_deg``.
    """

    channel: int = 0
    lateral_tolerance: float = 0.003
    max_depth: float = 0.03
    angle_tolerance_deg: float = 5.0
    closed: bool = False
    holding: bool = False
    tcp_T_face: np.ndarray | None = None
    last_grasp: dict = field(default_factory=dict)


class Controller:
    """Shared state of the simulated controller."""

    def __init__(self, version: tuple[int, int, int, int] = (5, 15, 0, 0), robot_mode: str = "power_off",
                 tcp: np.ndarray | None = None, world_file: str | Path | None = None,
                 unlock_delay_s: float = 5.0, truth: CellTruth | None = None) -> None:
        self.version = version
        self.lock = threading.RLock()
        self.arm = SimArm() if truth is None else SimArm(truth.controller_arm, physical=truth.arm,
                                                         repeatability_sigma_m=truth.repeatability_sigma_m,
                                                         seed=truth.seed)
        if tcp is not None:
            self.arm.set_tcp(from_pose_vector(tcp))
        self.arm.robot_mode = ROBOT_MODE[robot_mode]
        self.out_int = [0] * REGISTERS
        self.out_double = [0.0] * REGISTERS
        self.in_int = [0] * REGISTERS
        self.in_double = [0.0] * REGISTERS
        self.digital_out = 0
        self.executing = False
        self.sync_motion = False
        self.async_running = False
        self._async_op = 0
        self._async_writes = 0
        self.protective_stop_time = 0.0
        self.unlock_delay_s = unlock_delay_s
        self.gripper = Gripper()
        self.part_name = ""
        self.base_T_face: np.ndarray | None = None
        self.board: dict | None = None
        self.world_file = Path(world_file) if world_file else None
        self.start_time = time.monotonic()
        self.faults = {"freeze_until": 0.0, "refuse": False}
        self._at_rest = True
        self.drop_generation = 0  # servers close their connections when this changes
        self._version = 0
        self._outputs: dict | None = None
        self._outputs_version = -1
        self.log: list[str] = []
        self.write_world()

    # ---- derived state ----------------------------------------------------------------------------------
    @property
    def runtime_state(self) -> int:
        """RTDE runtime_state (2 playing, 1 stopped)."""
        return self.arm.runtime_state

    def safety_status_bits(self) -> int:
        """RTDE safety_status_bits of the current safety mode."""
        mode = self.arm.safety_mode
        if mode == SAFETY_MODE["protective_stop"]:
            return SAFETY_BITS["protective_stop"]
        if mode in (SAFETY_MODE["robot_emergency_stop"], SAFETY_MODE["system_emergency_stop"]):
            return SAFETY_BITS["robot_emergency_stop"]
        return SAFETY_BITS["normal"]

    def robot_status_bits(self) -> int:
        """Bit 0 power on, bit 1 program running."""
        powered = self.arm.robot_mode in (ROBOT_MODE["power_on"], ROBOT_MODE["idle"], ROBOT_MODE["running"])
        return int(powered) | (int(self.runtime_state == RUNTIME_PLAYING) << 1)

    def outputs(self) -> dict:
        """Snapshot of every output variable the servers may stream (values as RTDE packs them).

        Computed at most once per clock tick and shared by every stream (they run at the tick rate).
        """
        with self.lock:
            if self._outputs is None or self._outputs_version != self._version:
                self._outputs = self._compute_outputs()
                self._outputs_version = self._version
            return self._outputs

    def _compute_outputs(self) -> dict:
        with self.lock:
            arm = self.arm
            pose = list(arm.tcp_pose())
            q = list(arm.q)
            speed = [0.0] * 6
            if arm.moving:
                jac = arm.arm.jacobian(arm.q)
                speed = list(jac @ arm.qd)
            values = {
                "timestamp": time.monotonic() - self.start_time, "actual_q": q, "target_q": q,
                "actual_qd": list(arm.qd), "target_qd": list(arm.qd), "actual_TCP_pose": pose,
                "target_TCP_pose": pose, "actual_TCP_speed": speed, "target_TCP_speed": speed,
                "robot_mode": arm.robot_mode, "safety_mode": arm.safety_mode, "safety_status": arm.safety_mode,
                "safety_status_bits": self.safety_status_bits(), "robot_status_bits": self.robot_status_bits(),
                "runtime_state": self.runtime_state, "actual_digital_output_bits": self.digital_out,
                "joint_mode": [253 if arm.robot_mode == ROBOT_MODE["running"] else 236] * 6,
                "speed_scaling": 1.0, "target_speed_fraction": 1.0, "joint_temperatures": [30.0] * 6,
                "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0, "actual_joint_voltage": [48.0] * 6,
                "payload": 1.0 + (1.0 if self.gripper.holding else 0.0), "elbow_position": [0.0, 0.0, 0.5],
            }
            for i in range(REGISTERS):
                values[f"output_int_register_{i}"] = self.out_int[i]
                values[f"output_double_register_{i}"] = self.out_double[i]
            return values

    # ---- inputs -----------------------------------------------------------------------------------------
    def apply_inputs(self, values: dict) -> None:
        """Apply one RTDE input package (variable name -> value)."""
        with self.lock:
            self._version += 1
            for name, value in values.items():
                if name.startswith("input_int_register_"):
                    self.in_int[int(name.rsplit("_", 1)[1])] = value
                elif name.startswith("input_double_register_"):
                    self.in_double[int(name.rsplit("_", 1)[1])] = value
            for prefix, shift, width in (("standard", 0, 8), ("configurable", 8, 8), ("tool", 16, 2)):
                mask_name, value_name = f"{prefix}_digital_output_mask", f"{prefix}_digital_output"
                if mask_name in values and value_name in values:
                    mask = (values[mask_name] & ((1 << width) - 1)) << shift
                    new = (values[value_name] << shift) & mask
                    self._set_digital_out((self.digital_out & ~mask) | new)

    def _set_digital_out(self, bits: int) -> None:
        before = bool(self.digital_out >> self.gripper.channel & 1)
        self.digital_out = bits
        after = bool(bits >> self.gripper.channel & 1)
        if after and not before:
            self._close_gripper()
        elif before and not after:
            self._open_gripper()

    # ---- the emulated control script --------------------------------------------------------------------
    def start_script(self) -> None:
        """A `def rtde_control():` script arrived: the program plays, ready for commands."""
        with self.lock:
            if self.arm.robot_mode != ROBOT_MODE["running"]:
                self.log.append("script refused: robot not running")
                return
            self.arm.stop()
            self.arm.runtime_state = RUNTIME_PLAYING
            self.executing = self.sync_motion = self.async_running = False
            self._async_writes = 1
            self.out_int[2] = self._async_word()
            self.out_int[0] = READY

    def stop_program(self, reason: str = "") -> None:
        """The program stops (stopScript, dashboard stop, a fault or a script error)."""
        with self.lock:
            self.arm.stop()
            self.arm.runtime_state = RUNTIME_STOPPED
            self.sync_motion = False
            if self.async_running:
                self._async_finish()
            if reason:
                self.log.append(reason)

    def _async_word(self) -> int:
        running = 0x8000 if self.async_running else 0
        return (self._async_op & 0x7F) << 24 | (self._async_writes & 0x7F) << 16 | running

    def _async_start(self) -> None:
        self._async_op += 1
        self._async_writes += 1
        self.async_running = True
        self.out_int[2] = self._async_word()

    def _async_finish(self) -> None:
        self._async_writes += 1
        self.async_running = False
        self.out_int[2] = self._async_word()

    def _execute(self, cmd: int) -> None:
        d = self.in_double
        if cmd in (CMD_MOVEJ, CMD_MOVEL):
            kind = "movej" if cmd == CMD_MOVEJ else "movel"
            reason = self.arm.command(kind, np.array(d[:6]), d[6], d[7])
            if reason:  # a real controller stops the program with a popup on an impossible move
                self.stop_program(f"{kind} refused: {reason}")
                return
            if self.in_int[1]:
                self._async_start()
                self.out_int[0] = DONE
            else:
                self.sync_motion = True
        elif cmd in (CMD_STOPL, CMD_STOPJ):
            self.arm.stop()
            if self.async_running:
                self._async_finish()
            self.out_int[0] = DONE
        elif cmd == CMD_STOP_SCRIPT:
            self.stop_program()
        elif cmd == CMD_PROTECTIVE_STOP:
            self.protective_stop()
        elif cmd == CMD_SET_TCP:
            self.arm.set_tcp(from_pose_vector(d[:6]))
            self.out_int[0] = DONE
        else:
            self.out_int[0] = DONE  # accepted, not simulated

    def tick(self, dt: float) -> None:
        """Advance the arm and the script by dt seconds."""
        with self.lock:
            self._version += 1  # registers and modes may change anywhere below: a fresh snapshot next time
            was_moving = self.arm.moving
            self.arm.step(dt)
            if not self.arm.moving and not self._at_rest:  # came to rest (or was stopped): for the simulated camera
                self.write_world()
            self._at_rest = not self.arm.moving
            if was_moving and not self.arm.moving:
                if self.arm.last_error:
                    self.stop_program(self.arm.last_error)
                    self.arm.last_error = ""
                elif self.sync_motion:
                    self.sync_motion = False
                    self.out_int[0] = DONE
                elif self.async_running:
                    self._async_finish()
            if self.gripper.holding:
                self.base_T_face = self.arm.true_tcp() @ self.gripper.tcp_T_face
            if self.runtime_state != RUNTIME_PLAYING or self.sync_motion:
                return
            cmd = self.in_int[0]
            if cmd in REALTIME_COMMANDS:
                self.out_int[0] = READY
            elif cmd == 0:
                self.executing = False
                self.out_int[0] = READY
            elif not self.executing:
                self.executing = True
                self._execute(cmd)

    # ---- safety and faults ------------------------------------------------------------------------------
    def protective_stop(self) -> None:
        """Protective stop: motion halts, the program stops, unlocking is possible after the delay."""
        with self.lock:
            self.arm.protective_stop()
            self.protective_stop_time = time.monotonic()
            self.stop_program("protective stop")

    def emergency_stop(self) -> None:
        """Emergency stop: motion halts, power off, the program stops."""
        with self.lock:
            self.stop_program("emergency stop")
            self.arm.emergency_stop()

    def clear_faults(self) -> None:
        """Release emergency stops and stream faults (the protective stop needs the dashboard unlock)."""
        with self.lock:
            if self.arm.safety_mode != SAFETY_MODE["protective_stop"]:
                self.arm.safety_mode = SAFETY_MODE["normal"]
            self.faults.update(freeze_until=0.0, refuse=False)

    # ---- dashboard --------------------------------------------------------------------------------------
    def dashboard(self, line: str) -> str | None:
        """The reply to one dashboard command line (None: close the connection)."""
        cmd = line.strip()
        with self.lock:
            arm = self.arm
            if cmd == "power on":
                if arm.safety_mode == SAFETY_MODE["normal"] and arm.robot_mode == ROBOT_MODE["power_off"]:
                    arm.robot_mode = ROBOT_MODE["idle"]
                return "Powering on"
            if cmd == "power off":
                self.stop_program()
                arm.robot_mode = ROBOT_MODE["power_off"]
                return "Powering off"
            if cmd == "brake release":
                if arm.robot_mode in (ROBOT_MODE["idle"], ROBOT_MODE["power_on"]):
                    arm.robot_mode = ROBOT_MODE["running"]
                return "Brake releasing"
            if cmd == "unlock protective stop":
                if arm.safety_mode != SAFETY_MODE["protective_stop"]:
                    return "Protective stop releasing"
                if time.monotonic() - self.protective_stop_time < self.unlock_delay_s:
                    return ("Cannot unlock protective stop until 5s after occurrence. Always inspect cause of "
                            "protective stop before unlocking")
                arm.safety_mode = SAFETY_MODE["normal"]
                return "Protective stop releasing"
            replies = {
                "close safety popup": "closing safety popup", "close popup": "closing popup",
                "robotmode": f"Robotmode: {MODE_NAMES[arm.robot_mode]}",
                "safetymode": f"Safetymode: {SAFETY_NAMES[arm.safety_mode]}",
                "safetystatus": f"Safetystatus: {SAFETY_NAMES[arm.safety_mode]}",
                "PolyscopeVersion": "URSoftware {}.{}.{}.{} (Feb 01 2024)".format(*self.version),
                "get serial number": "20185500001", "is in remote control": "true", "get robot model": "UR5",
                "running": f"Program running: {str(self.runtime_state == RUNTIME_PLAYING).lower()}",
                "programState": ("PLAYING rtde_control" if self.runtime_state == RUNTIME_PLAYING
                                 else "STOPPED <unnamed>"),
                "play": "Failed to execute: play", "pause": "Failed to execute: pause",
            }
            if cmd == "stop":
                self.stop_program()
                return "Stopped"
            if cmd in ("quit", "shutdown"):
                return None
            return replies.get(cmd, f"could not understand: '{cmd}'")

    # ---- gripper and part -------------------------------------------------------------------------------
    def set_part(self, name: str, face_pose: list[float] | None) -> None:
        """Place a part with its face at a pose vector in base (None: no part)."""
        with self.lock:
            self.part_name = name
            self.base_T_face = from_pose_vector(face_pose) if face_pose is not None else None
            self.gripper.holding = False
            self.write_world()

    def set_board(self, board: dict | None) -> None:
        """Put a calibration board in the world, or None.

        {"pose": base pose vector, "cols", "rows", "square"} (a chessboard's inner corners), or with
        "type": "charuco", "marker", "dictionary" (cols x rows squares). ValueError when it is not a board.
        """
        if board is not None:
            if not isinstance(board, dict):
                raise ValueError(f"a board is an object, got {board!r}")
            board_from_spec(board)
            from_pose_vector(board.get("pose"))
        with self.lock:
            self.board = board
            self.write_world()

    def _close_gripper(self) -> None:
        g = self.gripper
        g.closed = True
        if self.base_T_face is None:
            g.last_grasp = {"success": False, "reason": "no part"}
            return
        tcp_T_face = inverse(self.arm.true_tcp()) @ self.base_T_face
        # the face in TCP coordinates: its centre should lie on the TCP z axis, ahead by -depth
        lateral = float(np.linalg.norm(tcp_T_face[:2, 3]))
        depth = float(-tcp_T_face[2, 3])
        angle = float(np.degrees(np.arccos(np.clip(-tcp_T_face[2, 2], -1.0, 1.0))))
        ok = lateral <= g.lateral_tolerance and 0.0 <= depth <= g.max_depth and angle <= g.angle_tolerance_deg
        g.last_grasp = {"success": ok, "lateral_error_m": lateral, "depth_m": depth, "angle_deg": angle,
                        "tcp_pose": self.arm.tcp_pose().tolist(),
                        "true_tcp_pose": to_pose_vector(self.arm.true_tcp()).tolist()}
        if ok:
            g.holding, g.tcp_T_face = True, tcp_T_face
        self.write_world()

    def _open_gripper(self) -> None:
        self.gripper.closed = False
        self.gripper.holding = False
        self.write_world()

    def world(self) -> dict:
        """The world state (part pose in base, gripper) as JSON-ready data."""
        with self.lock:
            return {"part": self.part_name, "board": self.board,
                    "face_pose": to_pose_vector(self.base_T_face).tolist() if self.base_T_face is not None else None,
                    "gripper_closed": self.gripper.closed, "holding": self.gripper.holding,
                    "last_grasp": self.gripper.last_grasp, "tcp_pose": self.arm.tcp_pose().tolist(),
                    "true_tcp_pose": to_pose_vector(self.arm.true_tcp()).tolist(),
                    "q": self.arm.q.tolist(), "robot_mode": self.arm.robot_mode, "safety_mode": self.arm.safety_mode,
                    "runtime_state": self.runtime_state, "time": time.time()}

    def write_world(self) -> None:
        """Write the world state to the world file (atomically), if there is one."""
        if self.world_file:
            with self.lock:
                data = json.dumps(self.world())
                tmp = self.world_file.with_name(f"{self.world_file.name}.{threading.get_ident()}.tmp")
                tmp.write_text(data)
                tmp.replace(self.world_file)

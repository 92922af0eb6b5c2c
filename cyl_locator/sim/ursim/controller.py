"""The simulated controller: arm, registers, programs, the emulated rtde_control script, gripper and part, faults.

One lock guards everything; the clock thread calls ``tick`` once per 2 ms of controller time. The RTDE,
dashboard and script servers only read snapshots and call the small command methods here.

Script emulation follows ur_rtde's control script: ``output_int_register_0`` is 1 ("ready") while idle;
a non-zero command in ``input_int_register_0`` is executed once, then 2 ("done") is written (a synchronous
move only when it has finished); the client's clear (0) makes it ready again. Asynchronous moves report
on ``output_int_register_2``. With ur_rtde's upper-range option the script uses registers 24 up.

Any other URScript (a program played from the dashboard, or text sent to 30001-30003) runs in the
:mod:`urscript` interpreter, one step per tick.
"""

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cyl_locator.calibration.boards import board_from_spec
from cyl_locator.robot.grip_sensor import TOOL_DIGITAL_BIT
from cyl_locator.robot.poses import from_pose_vector, inverse, to_pose_vector
from cyl_locator.sim.cell_truth import CellTruth
from cyl_locator.sim.ursim import telemetry
from cyl_locator.sim.ursim.arm_motion import (
    ROBOT_MODE,
    RUNTIME_PAUSED,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_MODE,
    SimArm,
)
from cyl_locator.sim.ursim.programs import ControllerHost
from cyl_locator.sim.ursim.rtde_types import BIT_WORDS, REGISTERS, register, set_bit
from cyl_locator.sim.ursim.urscript import Program, ScriptError

CMD_MOVEJ, CMD_MOVEL, CMD_SET_TCP, CMD_PROTECTIVE_STOP = 1, 3, 29, 31
CMD_STOPL, CMD_STOPJ, CMD_SET_WATCHDOG, CMD_STOP_SCRIPT = 33, 34, 35, 255
REALTIME_COMMANDS = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
READY, DONE = 1, 2
SAFETY_BITS = {"normal": 1 << 0, "protective_stop": (1 << 2) | (1 << 10),
               "robot_emergency_stop": (1 << 6) | (1 << 7) | (1 << 10)}
UPPER_RANGE = 24  # first register of ur_rtde's upper range
PAYLOAD_KG, HELD_PART_KG = 1.0, 1.0  # the gripper, and a part it holds
PAYLOAD_COG = np.array([0.0, 0.0, 0.06])  # m in tool0
MESSAGES = 100  # program messages (textmsg, popups, errors) kept
SENSOR_OPEN_V, SENSOR_EMPTY_V, SENSOR_HOLDING_V = 0.5, 2.5, 5.0  # analog grip sensor: open, closed empty, on a part
SLIP_RISE_M = 0.005  # a part set to slip on the lift falls once the TCP rose this far above where it was gripped


@dataclass
class Gripper:
    """A parallel gripper on standard digital output ``channel`` (high = closed) and the part it may hold.

    Closing succeeds when the TCP is on the part's axis within ``lateral_tolerance`` (m), at a depth of
    0..``max_depth`` below the face, and pointing into the face within ``angle_tolerance_deg``. A part
    sensor may be wired to one input (``sensor``): a digital one is high while holding, an analog one
    reads SENSOR_OPEN_V open, SENSOR_EMPTY_V closed on nothing, SENSOR_HOLDING_V on a part.
    """

    channel: int = 0
    lateral_tolerance: float = 0.003
    max_depth: float = 0.03
    angle_tolerance_deg: float = 5.0
    closed: bool = False
    holding: bool = False
    tcp_T_face: np.ndarray | None = None
    base_T_gripped: np.ndarray | None = None  # the face where it was gripped (a slipping part falls back there)
    gripped_z: float = 0.0  # true TCP height (m, base) where it was gripped, or the slip was armed
    last_grasp: dict = field(default_factory=dict)
    sensor: tuple[str, int] | None = None  # the input wired to the part sensor (kind, number), or none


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
        self.rng = np.random.default_rng(truth.seed if truth is not None else 0)
        self.registers = {f"{d}_{k}": [0] * REGISTERS if k == "int" else [0.0] * REGISTERS
                          for d in ("input", "output") for k in ("int", "double")}
        self.registers.update(input_bits=0, output_bits=0)
        self.out_int, self.out_double = self.registers["output_int"], self.registers["output_double"]
        self.in_int, self.in_double = self.registers["input_int"], self.registers["input_double"]
        self.digital_out = 0
        self.analog_out = [0.0, 0.0]
        self.analog_types = 0
        self.speed_fraction = 1.0
        self.remote_control = True  # the teach pendant's choice (cyl-ursim --local-control)
        self.input_ticks: dict[str, int] = {}  # input field -> tick of its last update (for watchdogs)
        self.watchdogs: dict[str, tuple[float, str, int]] = {}  # field -> (min Hz, action, tick set)
        self.ticks = 0
        self.inputs_in_flight: set[object] = set()  # connections reading or applying an input package now
        self.inputs_pending: Callable[[], bool] = lambda: False  # unread RTDE input waits (set by the servers)
        self.history: deque[tuple[np.ndarray, np.ndarray]] = deque(
            [(self.arm.q.copy(), self.arm.qd.copy())] * (telemetry.LAG_TICKS + 1), maxlen=telemetry.LAG_TICKS + 1)
        self.emulating = False  # ur_rtde's rtde_control script runs (emulated)
        self.offset = 0  # its first register (UPPER_RANGE with ur_rtde's upper-range option)
        self.program: Program | None = None  # the running or paused URScript program
        self.program_name = ""
        self._runner: Iterator[None] | None = None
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
        self.faults = {"freeze_until": 0.0, "stall_until": 0.0, "refuse": False, "slip_on_lift": False}
        self._at_rest = True
        self.drop_generation = 0  # servers close their connections when this changes
        self._outputs: dict | None = None
        self._outputs_tick = -1
        self._tcp_offset: tuple[np.ndarray | None, list[float]] = (None, [])
        self.log: deque[str] = deque(maxlen=MESSAGES)
        self.write_world()

    # ---- derived state ----------------------------------------------------------------------------------
    @property
    def runtime_state(self) -> int:
        """RTDE runtime_state (1 stopped, 2 playing, 4 paused)."""
        return self.arm.runtime_state

    def safety_status_bits(self) -> int:
        """RTDE safety_status_bits of the current safety mode."""
        mode = self.arm.safety_mode
        if mode == SAFETY_MODE["protective_stop"]:
            return SAFETY_BITS["protective_stop"]
        if mode in (SAFETY_MODE["robot_emergency_stop"], SAFETY_MODE["system_emergency_stop"]):
            return SAFETY_BITS["robot_emergency_stop"]
        return SAFETY_BITS["normal"]

    def powered(self) -> bool:
        """Whether the arm has power (brakes released or not)."""
        return self.arm.robot_mode in (ROBOT_MODE["power_on"], ROBOT_MODE["idle"], ROBOT_MODE["running"])

    def robot_status_bits(self) -> int:
        """Bit 0 power on, bit 1 program running."""
        return int(self.powered()) | (int(self.runtime_state == RUNTIME_PLAYING) << 1)

    def payload(self) -> tuple[float, np.ndarray]:
        """Payload mass (kg) and centre of mass in tool0 (m): the gripper, and the part it holds."""
        return PAYLOAD_KG + (HELD_PART_KG if self.gripper.holding else 0.0), PAYLOAD_COG

    def digital_input_bits(self) -> int:
        """RTDE actual_digital_input_bits: only a digital grip sensor is wired (high while holding a part)."""
        g = self.gripper
        if g.sensor is None or not g.holding or g.sensor[0].endswith("analog_input"):
            return 0
        kind, n = g.sensor
        return 1 << (n + (TOOL_DIGITAL_BIT if kind == "tool_digital_input" else 0))

    def analog_inputs(self, where: str) -> list[float]:
        """The "standard" or "tool" analog inputs 0 and 1 (V): an analog grip sensor's, else 0 (nothing wired)."""
        values = [0.0, 0.0]
        g = self.gripper
        if g.sensor is not None and g.sensor[0] == f"{where}_analog_input":
            values[g.sensor[1]] = SENSOR_HOLDING_V if g.holding else SENSOR_EMPTY_V if g.closed else SENSOR_OPEN_V
        return values

    def tcp_offset(self) -> list[float]:
        """The TCP on the flange as a pose vector (m, rad), as RTDE's tcp_offset reports it."""
        tool0_T_tcp = self.arm.arm.tool0_T_tcp
        if self._tcp_offset[0] is not tool0_T_tcp:  # set_tcp replaces the transform
            self._tcp_offset = (tool0_T_tcp, list(to_pose_vector(tool0_T_tcp)))
        return self._tcp_offset[1]

    def script_line(self) -> int:
        """The line the running program is at (0 when none runs)."""
        program = self.program
        return program.line if program is not None and self.runtime_state != RUNTIME_STOPPED else 0

    def outputs(self) -> dict:
        """Every output field's value for the current tick (computed once per tick, shared by all streams)."""
        with self.lock:
            if self._outputs is None or self._outputs_tick != self.ticks:
                self._outputs = telemetry.outputs(self)
                self._outputs_tick = self.ticks
            return self._outputs

    # ---- inputs -----------------------------------------------------------------------------------------
    def apply_inputs(self, values: dict) -> None:
        """Apply one RTDE input package (field name -> value)."""
        with self.lock:
            regs = self.registers
            for name, value in values.items():
                self.input_ticks[name] = self.ticks
                reg = register(name)  # an input recipe holds input registers only
                if reg is not None and reg[1] == "bit":
                    regs["input_bits"] = set_bit(regs["input_bits"], reg[2], value)
                elif reg is not None:
                    regs[f"input_{reg[1]}"][reg[2]] = value
            for word, shift in BIT_WORDS.items():
                if (value := values.get(f"input_{word}")) is not None:
                    regs["input_bits"] = regs["input_bits"] & ~(0xFFFFFFFF << shift) | (value << shift)
            if values.get("speed_slider_mask", 0) & 1 and math.isfinite(values.get("speed_slider_fraction", math.nan)):
                self.speed_fraction = min(max(values["speed_slider_fraction"], 0.0), 1.0)
            mask, types = values.get("standard_analog_output_mask", 0), values.get("standard_analog_output_type", 0)
            for i in range(2):
                value = values.get(f"standard_analog_output_{i}", math.nan)
                if mask >> i & 1 and math.isfinite(value):
                    self.analog_out[i] = min(max(value, 0.0), 1.0)
                    self.analog_types = self.analog_types & ~(1 << i) | (types & (1 << i))
            for prefix, shift, width in (("standard", 0, 8), ("configurable", 8, 8), ("tool", 16, 2)):
                mask_name, value_name = f"{prefix}_digital_output_mask", f"{prefix}_digital_output"
                if mask_name in values and value_name in values:
                    mask = (values[mask_name] & ((1 << width) - 1)) << shift
                    new = (values[value_name] << shift) & mask
                    self._set_digital_out((self.digital_out & ~mask) | new)

    def set_digital_out(self, channel: int, on: bool) -> None:
        """Set one standard digital output (0..7)."""
        with self.lock:
            self._set_digital_out(set_bit(self.digital_out, channel, on))

    def _set_digital_out(self, bits: int) -> None:
        before = bool(self.digital_out >> self.gripper.channel & 1)
        self.digital_out = bits
        after = bool(bits >> self.gripper.channel & 1)
        if after and not before:
            self._close_gripper()
        elif before and not after:
            self._open_gripper()

    # ---- programs ---------------------------------------------------------------------------------------
    def start_script(self, upper_range: bool = False) -> None:
        """ur_rtde's `def rtde_control():` script arrived: the program plays, ready for commands."""
        with self.lock:
            if self.arm.robot_mode != ROBOT_MODE["running"]:
                self.log.append("script refused: robot not running")
                return
            self.stop_program()
            self.emulating, self.offset = True, UPPER_RANGE if upper_range else 0
            self.program_name = "rtde_control"
            self.arm.runtime_state = RUNTIME_PLAYING
            self.executing = False  # stop_program ended any sync or async move
            self._async_writes = 1
            self.out_int[2 + self.offset] = self._async_word()
            self.out_int[0 + self.offset] = READY

    def run_program(self, program: Program) -> str:
        """Start a compiled URScript program (stopping any other); '' when it runs, else why not."""
        with self.lock:
            if self.arm.robot_mode != ROBOT_MODE["running"]:
                return "robot not running (power on and release the brakes)"
            if self.arm.safety_mode != SAFETY_MODE["normal"]:
                return "safety stop active"
            self.stop_program()
            self.program, self.program_name = program, program.name
            self._runner = program.run(ControllerHost(self))  # stop_program cleared the watchdogs
            self.arm.runtime_state = RUNTIME_PLAYING
            self.log.append(f"program {program.name} started")
            return ""

    def pause_program(self, reason: str = "") -> bool:
        """Pause the running program (motion halts); False when nothing plays."""
        with self.lock:
            if self.runtime_state != RUNTIME_PLAYING or self.emulating:
                return False
            self.arm.runtime_state = RUNTIME_PAUSED
            if reason:
                self.log.append(reason)
            return True

    def resume_program(self) -> bool:
        """Resume a paused program; False when none is paused or the arm may not move."""
        with self.lock:
            arm = self.arm
            if (self.runtime_state != RUNTIME_PAUSED or arm.robot_mode != ROBOT_MODE["running"]
                    or arm.safety_mode != SAFETY_MODE["normal"]):
                return False
            self.arm.runtime_state = RUNTIME_PLAYING
            for name, (hz, action, _) in self.watchdogs.items():
                self.watchdogs[name] = (hz, action, self.ticks)
            return True

    def stop_program(self, reason: str = "") -> None:
        """The program stops (stopScript, dashboard stop, a fault, a script error or its end)."""
        with self.lock:
            self.arm.stop()
            self.arm.runtime_state = RUNTIME_STOPPED
            self.sync_motion = False
            if self.async_running:
                self._async_finish()
            self.emulating = False
            self._runner = None
            self.watchdogs.clear()
            if reason:
                self.log.append(reason)

    def _watchdog_fired(self) -> bool:
        """Take a watchdog's action when its field was not updated at its minimum frequency (True if one fired).

        Not while an input package waits to be read or applied: after this process stalled, the kicks that
        came meanwhile are still queued (a real controller does not stall; its client is judged, not it).
        """
        for name, (hz, action, since) in self.watchdogs.items():
            last = self.input_ticks.get(name, -1)  # armed by the field's first update after it was set
            silent = (self.ticks - last) * telemetry.TICK_S
            if last >= since and silent > 1.0 / hz:
                if self.inputs_in_flight or self.inputs_pending():
                    return False
                text = f"RTDE watchdog: {name} not updated at {hz:g} Hz (silent {1000 * silent:.0f} ms)"
                if action == "stop":
                    self.stop_program(f"{text}: program stopped")
                    return True
                if action == "pause":
                    self.pause_program(f"{text}: program paused")
                    return True
        return False

    def _step_program(self) -> None:
        """One tick of the interpreted program, and its RTDE watchdogs."""
        if self._watchdog_fired():
            return
        try:
            next(self._runner)
        except StopIteration:
            self.stop_program(f"program {self.program_name} finished")
        except ScriptError as err:  # a real controller stops the program and shows the error in a popup
            self.stop_program(f"{self.program_name}: {err}")

    def _async_word(self) -> int:
        running = 0x8000 if self.async_running else 0
        return (self._async_op & 0x7F) << 24 | (self._async_writes & 0x7F) << 16 | running

    def _async_start(self) -> None:
        self._async_op += 1
        self._async_writes += 1
        self.async_running = True
        self.out_int[2 + self.offset] = self._async_word()

    def _async_finish(self) -> None:
        self._async_writes += 1
        self.async_running = False
        self.out_int[2 + self.offset] = self._async_word()

    def _execute(self, cmd: int) -> None:
        o = self.offset
        d = self.in_double[o:o + 8]
        if cmd in (CMD_MOVEJ, CMD_MOVEL):
            kind = "movej" if cmd == CMD_MOVEJ else "movel"
            reason = self.arm.command(kind, np.array(d[:6]), d[6], d[7])
            if reason:  # a real controller stops the program with a popup on an impossible move
                self.stop_program(f"{kind} refused: {reason}")
                return
            if self.in_int[1 + o]:
                self._async_start()
                self.out_int[o] = DONE
            else:
                self.sync_motion = True
        elif cmd in (CMD_STOPL, CMD_STOPJ):
            self.arm.stop()
            if self.async_running:
                self._async_finish()
            self.out_int[o] = DONE
        elif cmd == CMD_SET_WATCHDOG:  # rtde_set_watchdog on the command register, action "stop"
            field = f"input_int_register_{o}"
            if d[0] > 0:  # armed by this command's own update of the register
                self.watchdogs[field] = (float(d[0]), "stop", self.input_ticks.get(field, self.ticks))
            self.out_int[o] = DONE
        elif cmd == CMD_STOP_SCRIPT:
            self.stop_program()
        elif cmd == CMD_PROTECTIVE_STOP:
            self.protective_stop()
        elif cmd == CMD_SET_TCP:
            self.arm.set_tcp(from_pose_vector(d[:6]))
            self.out_int[o] = DONE
        else:
            self.out_int[o] = DONE  # accepted, not simulated

    def tick(self) -> None:
        """Advance the controller by one 2 ms tick: arm, program, the emulated script."""
        with self.lock:
            self.ticks += 1
            was_moving = self.arm.moving
            playing = self.runtime_state == RUNTIME_PLAYING
            self.arm.step(telemetry.TICK_S, self.speed_fraction if playing else 0.0)
            self.history.append((self.arm.q.copy(), self.arm.qd.copy()))
            if not self.arm.moving and not self._at_rest:  # came to rest (or was stopped): for the simulated camera
                self.write_world()
            self._at_rest = not self.arm.moving
            if was_moving and not self.arm.moving:
                if self.arm.last_error:
                    self.stop_program(self.arm.last_error)
                    self.arm.last_error = ""
                elif self.sync_motion:
                    self.sync_motion = False
                    self.out_int[self.offset] = DONE
                elif self.async_running:
                    self._async_finish()
            if self.gripper.holding:
                self.base_T_face = self.arm.true_tcp() @ self.gripper.tcp_T_face
                if self.faults["slip_on_lift"] and self.arm.true_tcp()[2, 3] > self.gripper.gripped_z + SLIP_RISE_M:
                    self.drop_part("slipped out during the lift (fault injection)")
            if self.runtime_state != RUNTIME_PLAYING:
                return
            if self._runner is not None:
                self._step_program()
                return
            if not self.emulating or self._watchdog_fired() or self.sync_motion:
                return
            cmd = self.in_int[self.offset]
            if cmd in REALTIME_COMMANDS:
                self.out_int[self.offset] = READY
            elif cmd == 0:
                self.executing = False
                self.out_int[self.offset] = READY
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
            self.faults.update(freeze_until=0.0, stall_until=0.0, refuse=False, slip_on_lift=False)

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

    def slip(self, on_lift: bool) -> None:
        """Fault: the held part drops out of the gripper now, or (``on_lift``) once the TCP next rises."""
        with self.lock:
            if on_lift:
                self.faults["slip_on_lift"] = True
                self.gripper.gripped_z = float(self.arm.true_tcp()[2, 3])
            elif self.gripper.holding:
                self.drop_part("slipped out (fault injection)")

    def drop_part(self, reason: str) -> None:
        """The held part falls straight down, standing as it stood where it was gripped; the jaws stay closed."""
        g = self.gripper
        fallen = g.base_T_gripped.copy()
        fallen[:2, 3] = self.base_T_face[:2, 3]
        g.holding, self.base_T_face = False, fallen
        g.last_grasp = {**g.last_grasp, "dropped": reason}
        self.faults["slip_on_lift"] = False
        self.log.append(f"part {reason}")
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
            g.holding, g.tcp_T_face, g.base_T_gripped = True, tcp_T_face, self.base_T_face.copy()
            g.gripped_z = float(self.arm.true_tcp()[2, 3])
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
                    "grip_sensor": None if self.gripper.sensor is None else ":".join(map(str, self.gripper.sensor)),
                    "last_grasp": self.gripper.last_grasp, "tcp_pose": self.arm.tcp_pose().tolist(),
                    "true_tcp_pose": to_pose_vector(self.arm.true_tcp()).tolist(),
                    "q": self.arm.q.tolist(), "robot_mode": self.arm.robot_mode, "safety_mode": self.arm.safety_mode,
                    "runtime_state": self.runtime_state, "program": self.program_name,
                    "speed_fraction": self.speed_fraction, "messages": list(self.log), "time": time.time()}

    def write_world(self) -> None:
        """Write the world state to the world file (atomically), if there is one."""
        if self.world_file:
            with self.lock:
                data = json.dumps(self.world())
                tmp = self.world_file.with_name(f"{self.world_file.name}.{threading.get_ident()}.tmp")
                tmp.write_text(data)
                tmp.replace(self.world_file)

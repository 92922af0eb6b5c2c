"""URScript programs on the simulated controller: the programs folder, and the interpreter's host.

A program is a URScript text file in the folder given by ``cyl-ursim --programs DIR`` (the controller's
``/programs``). Played programs and scripts sent to 30001-30003 run through :class:`ControllerHost`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cyl_locator.robot.grip_sensor import TOOL_DIGITAL_BIT
from cyl_locator.robot.poses import from_pose_vector, to_pose_vector
from cyl_locator.robot.ur_kinematics import UnreachableError
from cyl_locator.sim.ursim.rtde_types import BIT_REGISTERS, REGISTERS, set_bit
from cyl_locator.sim.ursim.urscript import MAX_SOURCE_BYTES, Program, ScriptError, compile_program

if TYPE_CHECKING:
    from cyl_locator.sim.ursim.controller import Controller

EXAMPLE_PROGRAMS = Path(__file__).parent / "example_programs"  # shipped with the package (package_data)
ROBOT_PROGRAMS = "/programs/"  # where a real e-Series keeps them; dashboard paths may start with it


class ProgramError(ValueError):
    """A program that cannot be loaded: the dashboard's answer says which and why."""


def load_program(folder: Path | None, request: str) -> tuple[str, Program]:
    """(path as the dashboard names it, compiled program) of ``load <request>``; ProgramError if it cannot."""
    name = request.removeprefix(ROBOT_PROGRAMS).lstrip("/")
    shown = ROBOT_PROGRAMS + name
    if folder is None or not name:
        raise ProgramError(f"File not found: {shown}")
    path = (folder / name).resolve()
    if not path.is_relative_to(folder.resolve()) or not path.is_file():
        raise ProgramError(f"File not found: {shown}")
    try:
        if path.stat().st_size > MAX_SOURCE_BYTES:
            raise ProgramError(f"Error while loading program: {shown} (larger than {MAX_SOURCE_BYTES} bytes)")
        program = compile_program(path.read_text(encoding="utf-8"), path.stem)
    except (OSError, UnicodeDecodeError, ScriptError) as err:
        raise ProgramError(f"Error while loading program: {shown} ({err})") from None
    return shown, program


class ControllerHost:
    """What a URScript program may do on the controller (the interpreter's host; the controller is locked)."""

    def __init__(self, controller: Controller) -> None:
        self.c = controller

    def move(self, kind: str, target: list[float], is_pose: bool, a: float, v: float, t: float, r: float) -> str:
        """Start movej/movel ('' when it started, else why not); ``t`` and ``r`` are not modelled."""
        arm = self.c.arm
        try:
            if kind == "movej" and is_pose:
                target = list(arm.arm.solve(from_pose_vector(target), arm.q))
            elif kind == "movel" and not is_pose:
                target = list(to_pose_vector(arm.arm.tcp(np.asarray(target, dtype=float))))
        except (UnreachableError, ValueError) as err:
            return str(err)
        return arm.command(kind, np.asarray(target, dtype=float), v, a)

    def moving(self) -> bool:
        """Whether the arm is moving."""
        return self.c.arm.moving

    def stop_motion(self) -> None:
        """Stopj / stopl."""
        self.c.arm.stop()

    def register(self, kind: str, direction: str, index: int) -> float | int | bool:
        """read_{input,output}_{integer,float,boolean}_register."""
        regs = self.c.registers
        if kind == "bool":
            _check(index, BIT_REGISTERS.stop)
            return bool(regs[f"{direction}_bits"] >> index & 1)
        _check(index, REGISTERS)
        return regs[f"{direction}_{'int' if kind == 'int' else 'double'}"][index]

    def write_register(self, kind: str, index: int, value: float | int | bool) -> None:
        """write_output_{integer,float,boolean}_register."""
        regs = self.c.registers
        if kind == "bool":
            _check(index, BIT_REGISTERS.stop)
            regs["output_bits"] = set_bit(regs["output_bits"], index, value)
        elif kind == "int":
            _check(index, REGISTERS)
            if not -(1 << 31) <= int(value) < 1 << 31:
                raise ValueError(f"integer register value {value} does not fit in 32 bits")
            regs["output_int"][index] = int(value)
        else:
            _check(index, REGISTERS)
            regs["output_double"][index] = float(value)

    def digital_out(self, n: int) -> bool:
        """get_standard_digital_out."""
        _check(n, 8, "standard digital output")
        return bool(self.c.digital_out >> n & 1)

    def set_digital_out(self, n: int, value: bool) -> None:
        """set_standard_digital_out."""
        _check(n, 8, "standard digital output")
        self.c.set_digital_out(n, bool(value))

    def digital_in(self, n: int) -> bool:
        """get_standard_digital_in (only a grip sensor is wired)."""
        _check(n, 8, "standard digital input")
        return bool(self.c.digital_input_bits() >> n & 1)

    def tool_digital_in(self, n: int) -> bool:
        """get_tool_digital_in."""
        _check(n, 2, "tool digital input")
        return bool(self.c.digital_input_bits() >> (TOOL_DIGITAL_BIT + n) & 1)

    def analog_in(self, where: str, n: int) -> float:
        """get_standard_analog_in (``where`` "standard") / get_tool_analog_in ("tool"), V."""
        _check(n, 2, f"{where} analog input")
        return self.c.analog_inputs(where)[n]

    def message(self, text: str, kind: str) -> None:
        """Textmsg and popup go to the controller's log."""
        self.c.log.append(f"{kind}: {text}")

    def pose(self, which: str) -> list[float]:
        """get_actual_tcp_pose / get_target_tcp_pose / get_actual_joint_positions / get_target_joint_positions."""
        out = self.c.outputs()
        return list({"actual_tcp": out["actual_TCP_pose"], "target_tcp": out["target_TCP_pose"],
                     "actual_q": out["actual_q"], "target_q": out["target_q"]}[which])

    def watchdog(self, variable: str, min_frequency: float, action: str) -> None:
        """rtde_set_watchdog: the field must be updated at min_frequency, else "pause" or "stop" (checked)."""
        if not min_frequency > 0:
            raise ValueError(f"rtde_set_watchdog frequency must be > 0, got {min_frequency}")
        if action != "ignore":
            self.c.watchdogs[variable] = (float(min_frequency), action, self.c.ticks)


def _check(index: int, size: int, what: str = "register") -> None:
    if not isinstance(index, int) or not 0 <= index < size:
        raise ValueError(f"{what} index {index} is out of range 0..{size - 1}")

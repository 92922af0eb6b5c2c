"""The dashboard server's commands (port 29999) with a real e-Series controller's replies."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from cyl_locator.sim.ursim.arm_motion import ROBOT_MODE, RUNTIME_PAUSED, RUNTIME_PLAYING, SAFETY_MODE
from cyl_locator.sim.ursim.programs import ProgramError, load_program

if TYPE_CHECKING:
    from cyl_locator.sim.ursim.controller import Controller
    from cyl_locator.sim.ursim.urscript import Program

MODE_NAMES = {v: k.upper() for k, v in ROBOT_MODE.items()}
SAFETY_NAMES = {v: k.upper() for k, v in SAFETY_MODE.items()}
STATE_NAMES = {RUNTIME_PLAYING: "PLAYING", RUNTIME_PAUSED: "PAUSED"}


class Dashboard:
    """Replies to dashboard command lines; holds the loaded program (shared by every dashboard connection)."""

    def __init__(self, controller: Controller, programs: Path | None = None) -> None:
        self.c = controller
        self.programs = programs
        self.loaded: tuple[str, Program] | None = None

    def reply(self, line: str) -> str | None:
        """The reply to one command line (None: close the connection)."""
        cmd = line.strip()
        with self.c.lock:
            if cmd in ("quit", "shutdown"):
                return None
            if cmd.startswith("load "):
                return self._load(cmd[5:].strip())
            handler = {"play": self._play, "pause": self._pause, "stop": self._stop, "power on": self._power_on,
                       "power off": self._power_off, "brake release": self._brake_release,
                       "unlock protective stop": self._unlock_protective_stop}.get(cmd)
            if handler is not None:
                return handler()
            return self._static().get(cmd, f"could not understand: '{cmd}'")

    def _static(self) -> dict[str, str]:
        c, arm = self.c, self.c.arm
        return {
            "close safety popup": "closing safety popup", "close popup": "closing popup",
            "robotmode": f"Robotmode: {MODE_NAMES[arm.robot_mode]}",
            "safetymode": f"Safetymode: {SAFETY_NAMES[arm.safety_mode]}",
            "safetystatus": f"Safetystatus: {SAFETY_NAMES[arm.safety_mode]}",
            "PolyscopeVersion": "URSoftware {}.{}.{}.{} (Feb 01 2024)".format(*c.version),
            "get serial number": "20185500001", "get robot model": "UR5",
            "is in remote control": "true" if c.remote_control else "false",
            "running": f"Program running: {str(c.runtime_state == RUNTIME_PLAYING).lower()}",
            "programState": f"{STATE_NAMES.get(c.runtime_state, 'STOPPED')} {self._name()}",
            "isProgramSaved": f"{'true' if self.loaded else 'false'} {self._name()}",
            "get loaded program": f"Loaded program: {self.loaded[0]}" if self.loaded else "No program loaded",
        }

    def _name(self) -> str:
        if self.c.emulating:
            return self.c.program_name
        return self.loaded[0].rsplit("/", 1)[-1] if self.loaded else "<unnamed>"

    def _load(self, request: str) -> str:
        if self.c.runtime_state in (RUNTIME_PLAYING, RUNTIME_PAUSED):
            return f"Error while loading program: {request} (a program is running)"
        try:
            self.loaded = load_program(self.programs, request)
        except ProgramError as err:
            return str(err)
        return f"Loading program: {self.loaded[0]}"

    def _play(self) -> str:
        c = self.c
        if c.runtime_state == RUNTIME_PAUSED:
            return "Starting program" if c.resume_program() else "Failed to execute: play"
        if self.loaded is None or c.runtime_state == RUNTIME_PLAYING:
            return "Failed to execute: play"
        reason = c.run_program(self.loaded[1])
        if reason:
            c.log.append(f"play refused: {reason}")
            return "Failed to execute: play"
        return "Starting program"

    def _pause(self) -> str:
        return "Pausing program" if self.c.pause_program() else "Failed to execute: pause"

    def _stop(self) -> str:
        self.c.stop_program()
        return "Stopped"

    def _power_on(self) -> str:
        arm = self.c.arm
        if arm.safety_mode == SAFETY_MODE["normal"] and arm.robot_mode == ROBOT_MODE["power_off"]:
            arm.robot_mode = ROBOT_MODE["idle"]
        return "Powering on"

    def _power_off(self) -> str:
        self.c.stop_program()
        self.c.arm.robot_mode = ROBOT_MODE["power_off"]
        return "Powering off"

    def _brake_release(self) -> str:
        arm = self.c.arm
        if arm.robot_mode in (ROBOT_MODE["idle"], ROBOT_MODE["power_on"]):
            arm.robot_mode = ROBOT_MODE["running"]
        return "Brake releasing"

    def _unlock_protective_stop(self) -> str:
        c, arm = self.c, self.c.arm
        if arm.safety_mode != SAFETY_MODE["protective_stop"]:
            return "Protective stop releasing"
        if time.monotonic() - c.protective_stop_time < c.unlock_delay_s:
            return ("Cannot unlock protective stop until 5s after occurrence. Always inspect cause of "
                    "protective stop before unlocking")
        arm.safety_mode = SAFETY_MODE["normal"]
        return "Protective stop releasing"

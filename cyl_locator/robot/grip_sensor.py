"""The grip sensor: which robot input tells that the gripper holds a part, and how to read it.

A digital input (standard 0-7, or the tool's 0-1: bits 16-17 of RTDE ``actual_digital_input_bits``) holds
a part at ``holding_level``; an analog input (standard or tool 0-1, in the input's unit: V or mA) holds
one on the ``holding_above`` side of ``threshold``. ``none``: no sensor, a grasp is never confirmed.
"""

from dataclasses import dataclass

from cyl_locator.robot.ur_client import RobotState

GRIP_SENSORS = ("none", "standard_digital_input", "tool_digital_input", "standard_analog_input",
                "tool_analog_input")
TOOL_DIGITAL_BIT = 16  # tool digital input 0 in actual_digital_input_bits
INPUTS = {"standard_digital_input": 8, "tool_digital_input": 2, "standard_analog_input": 2, "tool_analog_input": 2}


class GripSensorError(ValueError):
    """A grip sensor setting that names no input of the robot."""


@dataclass(frozen=True)
class GripSensor:
    """One input wired to the gripper's part sensor (``kind`` one of GRIP_SENSORS)."""

    kind: str
    input: int = 0
    holding_level: bool = True
    threshold: float = 4.0
    holding_above: bool = True

    def __post_init__(self) -> None:
        if self.kind not in GRIP_SENSORS:
            raise GripSensorError(f"grip_sensor must be one of {', '.join(GRIP_SENSORS)}, got {self.kind!r}")
        if self.kind != "none" and not 0 <= self.input < INPUTS[self.kind]:
            what = self.kind.replace("_", " ")
            raise GripSensorError(f"grip_sensor_input {self.input} is not a {what} (0-{INPUTS[self.kind] - 1})")

    @property
    def configured(self) -> bool:
        """Whether there is a sensor at all."""
        return self.kind != "none"

    @property
    def analog(self) -> bool:
        """Whether it is an analog input."""
        return self.kind.endswith("analog_input")

    def name(self) -> str:
        """The input as people name it, e.g. 'tool digital input 0' ('none' without a sensor)."""
        return "none" if not self.configured else f"{self.kind.replace('_', ' ')} {self.input}"

    def describe(self) -> str:
        """The input and what reads as holding, e.g. 'tool digital input 0, high when holding'."""
        if not self.configured:
            return "none"
        if self.analog:
            return f"{self.name()}, {'above' if self.holding_above else 'below'} {self.threshold:g} when holding"
        return f"{self.name()}, {'high' if self.holding_level else 'low'} when holding"

    def reading(self, state: RobotState, tool_analog: list[float] | None = None) -> float | bool:
        """The input's value in ``state`` (tool analog inputs from ``tool_analog``, V or mA)."""
        if self.kind == "standard_digital_input":
            return bool(state.digital_in_bits >> self.input & 1)
        if self.kind == "tool_digital_input":
            return bool(state.digital_in_bits >> (TOOL_DIGITAL_BIT + self.input) & 1)
        if self.kind == "standard_analog_input":
            return state.standard_analog_in[self.input]
        if self.kind == "tool_analog_input" and tool_analog is not None:
            return tool_analog[self.input]
        raise GripSensorError(f"no reading of {self.name()}")

    def holding(self, value: float | bool) -> bool:
        """Whether a reading says the gripper holds a part."""
        if self.analog:
            return value > self.threshold if self.holding_above else value < self.threshold
        return bool(value) == self.holding_level

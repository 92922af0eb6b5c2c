"""A node parameter described without ROS: name, default, description (with the unit), range, choices, check.

The nodes declare these as ROS parameters (``nodes/parameters.py``); the sources and the cores that define
parameters of their own describe them here, so they need no ROS import.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any


class Unset(Enum):
    """The default of a parameter declared with a type and no value."""

    DOUBLE_ARRAY = "double array"


@dataclass(frozen=True)
class Param:
    """One parameter: name, default, description (with the unit), optional range, choices and check."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] = ()
    check: Callable[[Any], str | None] | None = None  # returns the problem, or None when fine
    read_only: bool = False

    def text(self) -> str:
        """The description with the choices, as the ROS descriptor carries it."""
        return self.description + (f" (one of: {', '.join(self.choices)})" if self.choices else "")

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is refused, or None."""
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}"
        return self.check(value) if self.check else None


def value_text(value: Any) -> str:
    """A parameter value as ROS tools and YAML spell it: ``true``/``false``, quoted strings, ``[a, b]``."""
    if value is None or isinstance(value, Unset):
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, Sequence):  # lists, tuples, the array.array rclpy gives for a numeric array
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    return str(value)


def finite_vector(length: int) -> Callable[[object], str | None]:
    """A check: unset, or ``length`` finite numbers."""
    def check(value: object) -> str | None:
        if value is None:
            return None
        v = list(value)
        return None if len(v) == length and all(math.isfinite(x) for x in v) else \
            f"needs {length} finite numbers, got {v}"
    return check

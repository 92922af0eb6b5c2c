"""Declaring a node's parameters from one table: descriptors with description, unit, range and choices.

ROS enforces the type and numeric range; ``choices`` and a per-parameter ``check`` are enforced by the
set-parameters callback that :func:`declare` installs, both at start-up (overrides from YAML or the
command line) and on every change, so a bad value is refused with a clear reason.
"""

import difflib
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from cyl_locator.parameter_spec import Param, Unset, value_text

ROS_TYPES = {Unset.DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY}
ARRAYS = (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY,
          Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY)


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS descriptor of a parameter."""
    desc = ParameterDescriptor(description=p.text(), read_only=p.read_only)
    if p.low is not None and not isinstance(p.default, Unset):
        if isinstance(p.default, int) and not isinstance(p.default, bool):
            desc.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(p.high),
                                                            step=0.0)]
    return desc


class ParameterError(ValueError):
    """A parameter value refused at start-up."""


def _unset_as_none(p: Param, value: Any) -> Any:
    """An optional parameter's empty value (ROS: an empty array of its type) is None (unset) for the code."""
    return None if isinstance(p.default, Unset) and value is not None and len(value) == 0 else value


def declare(node: Node, table: Sequence[Param], on_change: Callable[[dict[str, Any]], str | None] | None = None
            ) -> dict[str, Any]:
    """Declare every parameter of ``table`` and return the effective values (ParameterError when refused).

    Values given for parameters the table does not have are warned about (:func:`warn_unknown_parameters`).

    Optional parameters (default :class:`Unset`) hold an empty array of their type in ROS while unset, so
    ``ros2 param get/dump`` answer; in the returned dict they are None.

    The dict follows every accepted change. ``on_change`` gets the changed values of a later
    set-parameters request after they passed their own checks, before they are applied; it may refuse
    them by returning a reason.
    """
    by_name = {p.name: p for p in table}
    values = {}
    for p in table:
        default = ROS_TYPES[p.default] if isinstance(p.default, Unset) else p.default
        try:
            values[p.name] = node.declare_parameter(p.name, default, descriptor(p)).value
        except InvalidParameterTypeException as err:  # e.g. rate_hz:=10 for a double
            text = str(err).removesuffix(f": {p.name}")
            hint = " (a double needs a decimal point: 10.0, not 10)" if "'INTEGER'" in text and "DOUBLE" in text else ""
            raise ParameterError(f"{p.name}: {text}{hint}") from None
        except InvalidParameterValueException as err:  # outside the descriptor's range
            raise ParameterError(f"{p.name}: {str(err).removesuffix(f': {p.name}')}") from None
        if isinstance(p.default, Unset):
            if values[p.name] is None:  # unset: an empty array of its type, so that get/dump answer
                node.set_parameters([Parameter(p.name, ROS_TYPES[p.default], [])])
            values[p.name] = _unset_as_none(p, values[p.name])
        problem = p.problem(values[p.name])
        if problem:
            raise ParameterError(problem)

    def callback(params: list[Parameter]) -> SetParametersResult:
        changed = {}
        for param in params:
            spec = by_name.get(param.name)
            if spec is None:
                continue
            value = _unset_as_none(spec, param.value)
            problem = spec.problem(value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
            changed[param.name] = value
        if changed and on_change is not None:
            reason = on_change(changed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        values.update(changed)
        return SetParametersResult(successful=True)

    def empty_means_unset(params: list[Parameter]) -> list[Parameter]:
        """An empty array of any type unsets an optional parameter.

        `ros2 param set N P "[]"` and `ros2 param load` of a dump send an empty bool array, which ROS would
        refuse as the wrong type.
        """
        return [Parameter(q.name, ROS_TYPES[by_name[q.name].default], [])
                if q.name in by_name and isinstance(by_name[q.name].default, Unset) and q.type_ in ARRAYS
                and len(q.value) == 0 else q for q in params]

    node.add_pre_set_parameters_callback(empty_means_unset)
    node.add_on_set_parameters_callback(callback)
    warn_unknown_parameters(node)
    return values


def log_parameters(node: Node, values: dict[str, Any]) -> None:
    """Print the effective parameters once at start-up."""
    node.get_logger().info("parameters: " + ", ".join(f"{k}={value_text(v)}" for k, v in sorted(values.items())))


def warn_unknown_parameters(node: Node) -> None:
    """Warn about every parameter given (parameter file or ``-p``) that the node did not declare.

    ROS ignores such a value silently, so a mistyped name would leave the default in force. The warning names
    the nearest declared parameter. QoS overrides (``qos_overrides.*``) belong to rclpy and are left alone.
    """
    given = getattr(node, "_parameter_overrides", {})  # rclpy keeps the overrides only privately
    declared = sorted(node.list_parameters([], 0).names)
    unknown = sorted(n for n in given if not node.has_parameter(n) and not n.startswith("qos_overrides."))
    for name in unknown:
        near = difflib.get_close_matches(name, declared, n=1, cutoff=0.6)
        node.get_logger().warning(f"unknown parameter {name!r} ignored (the node has no such parameter"
                                  + (f"; did you mean {near[0]!r}?)" if near else ")"))

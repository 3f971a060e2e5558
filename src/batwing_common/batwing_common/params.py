"""Typed, described, range-checked ROS parameters, turned into plain values once at start-up.

A node lists its parameters as :class:`ParamSpec` values; :func:`declare_parameters` declares
them with a ``ParameterDescriptor`` (type, description, range) and returns their values. A value
of the wrong type, out of range, not finite or not among the allowed choices raises
:class:`ParameterError`, whose message names the parameter, the value and what is allowed;
:func:`batwing_common.node_main.run_node` turns it into one log line and a non-zero exit.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

ParamValue = Any  # bool | int | float | str | list[float] | list[str] ...


class ParameterError(ValueError):
    """A parameter value that the node refuses."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")
        self.name = name
        self.value = value
        self.allowed = allowed


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, typed default, description and allowed values."""

    name: str
    default: ParamValue
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[Any, ...] | None = None
    read_only: bool = True

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        kind = _type_name(self.default)
        if self.choices is not None:
            return f"{kind}, one of {list(self.choices)}"
        if self.min is not None or self.max is not None:
            lo = '-inf' if self.min is None else repr(self.min)
            hi = 'inf' if self.max is None else repr(self.max)
            return f'{kind} in [{lo}, {hi}]'
        return kind

    def check(self, value: ParamValue) -> ParamValue:
        """Return ``value`` if allowed (ints accepted for floats), else raise ParameterError."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(self.default, (list, tuple)):
            if not isinstance(value, (list, tuple)):
                raise ParameterError(self.name, value, self.allowed())
            items = list(value)
            for item in items:
                self._check_scalar(item, value)
            return items
        if type(value) is not expected:
            raise ParameterError(self.name, value, self.allowed())
        self._check_scalar(value, value)
        return value

    def _check_scalar(self, item: Any, whole: Any) -> None:
        if isinstance(item, float) and not math.isfinite(item):
            raise ParameterError(self.name, whole, self.allowed() + ', finite')
        if self.choices is not None and item not in self.choices:
            raise ParameterError(self.name, whole, self.allowed())
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            if (self.min is not None and item < self.min) or (
                    self.max is not None and item > self.max):
                raise ParameterError(self.name, whole, self.allowed())


def _type_name(default: ParamValue) -> str:
    if isinstance(default, (list, tuple)):
        inner = type(default[0]).__name__ if default else 'value'
        return f'list of {inner}'
    return type(default).__name__


def declare_parameters(node: Any, specs: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """Declare every spec on ``node`` and return ``{name: checked value}``.

    Raises ParameterError for the first refused value (wrong type, out of range, ...).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import (InvalidParameterTypeException,
                                  InvalidParameterValueException)
    from rclpy.parameter import Parameter

    values: dict[str, ParamValue] = {}
    for spec in specs:
        descriptor = ParameterDescriptor(
            name=spec.name, description=spec.description,
            additional_constraints=f'allowed: {spec.allowed()}', read_only=spec.read_only)
        descriptor.type = Parameter.Type.from_parameter_value(spec.default).value
        if spec.choices is None and spec.min is not None and spec.max is not None:
            if isinstance(spec.default, float):
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(spec.min), to_value=float(spec.max), step=0.0)]
            elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
                descriptor.integer_range = [IntegerRange(
                    from_value=int(spec.min), to_value=int(spec.max), step=1)]
        try:
            param = node.declare_parameter(spec.name, spec.default, descriptor)
        except InvalidParameterTypeException as exc:
            raise ParameterError(spec.name, _override_value(node, spec.name, exc),
                                 spec.allowed()) from None
        except InvalidParameterValueException as exc:
            raise ParameterError(spec.name, _override_value(node, spec.name, exc),
                                 spec.allowed()) from None
        values[spec.name] = spec.check(param.value)
    return values


def _override_value(node: Any, name: str, exc: Exception) -> object:
    """The value the user passed for ``name`` (from the node's overrides), for the message."""
    override = getattr(node, '_parameter_overrides', {}).get(name)
    if override is not None:
        return override.value
    return getattr(exc, 'value', '?')

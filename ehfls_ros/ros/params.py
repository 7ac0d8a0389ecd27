"""Schema-driven ROS parameters: descriptors from a field's ParamSpec, a whole dataclass
declared with one call, and on-set validation with reasons."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.errors import ConfigError
from ..core.schema import ParamSpec, check_value

T = TypeVar("T")


def descriptor(spec: ParamSpec, name: str) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit else ""
    extra = f" (one of: {', '.join(spec.choices)})" if spec.choices else ""
    d = ParameterDescriptor(name=name, description=f"{spec.description}{unit}{extra}")
    if spec.low is not None and spec.high is not None:
        if isinstance(spec.low, int) and isinstance(spec.high, int):
            d.integer_range = [IntegerRange(from_value=spec.low, to_value=spec.high, step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    return d


def declare_params(node: Node, cls: type[T]) -> T:
    """Declare one parameter per field of the operating-parameters dataclass ``cls``
    (``parameters.py``; its defaults, descriptors, read-only unless the field is
    settable) and return the instance built from the values given. A value outside its
    choices or not finite is a ConfigError naming the parameter; ranges are enforced by
    rclpy from the descriptor."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        spec = f.metadata["spec"]
        d = descriptor(spec, f.name)
        d.read_only = not f.metadata.get("settable", False)
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        value = node.declare_parameter(f.name, default, d).value
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{node.get_name()}: parameter {f.name} must be finite")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(f"{node.get_name()}: parameter {f.name} must be one of "
                              f"{', '.join(spec.choices)}, got {value!r}")
        values[f.name] = tuple(value) if isinstance(f.default, tuple) else value
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{node.get_name()}: {exc}") from None


def updated(value: T, params: Sequence[Parameter]) -> T:
    """``value`` with the fields that ``params`` (accepted by the node) set."""
    names = {f.name for f in dataclasses.fields(value)}  # type: ignore[arg-type]
    changes = {p.name: p.value for p in params if p.name in names}
    return dataclasses.replace(value, **changes) if changes else value  # type: ignore[type-var]


def refuse_invalid(node: Node, current: Callable[[], Any]) -> None:
    """Refuse a set of parameters that the node's operating-parameters dataclass
    (``current()``) would refuse once updated (its checks: ranges, choices, and those of
    its __post_init__, such as the faults' JSON), with that reason; the node goes on."""
    def on_set(params: list[Parameter]) -> SetParametersResult:
        try:
            updated(current(), params)
        except ConfigError as exc:
            return result(str(exc))
        return result(None)

    node.add_on_set_parameters_callback(on_set)


def declare_dataclass(node: Node, prefix: str, value: T, read_only: bool = False,
                      skip: tuple[str, ...] = ()) -> T:
    """Declare one parameter per schema field of ``value`` (its values are the defaults) and
    return ``value`` rebuilt from them (the schema validates it). ``skip``: fields another
    parameter already sets."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(value):  # type: ignore[arg-type]
        if f.name in skip:
            continue
        name = f"{prefix}{f.name}"
        current = getattr(value, f.name)
        if dataclasses.is_dataclass(current):
            changes[f.name] = declare_dataclass(node, f"{name}.", current, read_only)
            continue
        spec = f.metadata.get("spec")
        d = descriptor(spec, name) if isinstance(spec, ParamSpec) else ParameterDescriptor(name=name)
        d.read_only = read_only
        got = node.declare_parameter(name, current, d).value
        # an array parameter comes back a list (from a params file) or as declared
        changes[f.name] = tuple(got) if isinstance(current, tuple) else got
    return dataclasses.replace(value, **changes)  # type: ignore[type-var]


def check_parameter(spec: ParamSpec | None, param: Parameter, expected: Any) -> str | None:
    """Why ``param`` is not an acceptable new value for a field like ``expected``, or None."""
    value = param.value
    if isinstance(expected, bool):
        ok = isinstance(value, bool)
    elif isinstance(expected, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif isinstance(expected, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(expected))
    if not ok:
        return f"{param.name}: expected {type(expected).__name__}, got {value!r}"
    if isinstance(value, float) and not math.isfinite(value):
        return f"{param.name}: must be finite, got {value!r}"
    if spec is not None:
        reason = check_value(spec, value)
        if reason is not None:
            return f"{param.name} {reason}"
    return None


def result(reason: str | None) -> SetParametersResult:
    return SetParametersResult(successful=reason is None, reason=reason or "")

"""Parameters as a schema: frozen dataclasses whose fields carry unit, description and range.

Every field is declared with :func:`param`, so one declaration gives the YAML loader its
validation, the ROS nodes their parameter descriptors, and the docs their table.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import ConfigError

T = TypeVar("T")


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1e9`` and ``1.0e-6`` as floats (YAML 1.1 wants a dot and a sign)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def load_yaml_text(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)


def yaml_error_line(exc: yaml.YAMLError) -> int | None:
    """The line (from 1) a YAML parser error points at, if it says one."""
    mark = getattr(exc, "problem_mark", None)
    return mark.line + 1 if mark is not None else None


def construct_yaml_node(node: Any) -> Any:
    """The value of one node of :func:`compose_yaml_text`'s tree, as load_yaml_text reads it."""
    loader = _Loader("")
    try:
        return loader.construct_document(node)
    finally:
        loader.dispose()


def compose_yaml_text(text: str) -> Any:
    """The node tree of ``load_yaml_text``'s document: keys with their lines (start_mark)."""
    return yaml.compose(text, Loader=_Loader)


@dataclass(frozen=True)
class ParamSpec:
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None


def param(
    default: Any,
    unit: str,
    description: str,
    low: float | None = None,
    high: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its schema (unit, description, inclusive range or choices)."""
    spec = ParamSpec(unit, description, low, high, choices)
    return field(default=default, metadata={"spec": spec})


def spec_of(cls: type, name: str) -> ParamSpec:
    for f in dataclasses.fields(cls):
        if f.name == name:
            spec = f.metadata.get("spec")
            if isinstance(spec, ParamSpec):
                return spec
    raise KeyError(name)


def check_value(spec: ParamSpec, value: Any) -> str | None:
    """Return why ``value`` violates ``spec``, or None when it is acceptable."""
    if spec.choices is not None:
        if value not in spec.choices:
            return f"must be one of {', '.join(spec.choices)}, got {value!r}"
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if not math.isfinite(float(value)):
        return f"must be finite, got {value!r}"
    if spec.low is not None and value < spec.low:
        return f"must be >= {spec.low:g} {spec.unit}, got {value!r}"
    if spec.high is not None and value > spec.high:
        return f"must be <= {spec.high:g} {spec.unit}, got {value!r}"
    return None


def validate_fields(obj: Any) -> None:
    """Check every field of a schema dataclass; raise ConfigError naming the first bad one."""
    for f in dataclasses.fields(obj):
        spec = f.metadata.get("spec")
        if isinstance(spec, ParamSpec):
            reason = check_value(spec, getattr(obj, f.name))
            if reason is not None:
                raise ConfigError(f"{type(obj).__name__}.{f.name} {reason}")


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return from_mapping(hint, value, where)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return tuple(_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    raise ConfigError(f"{where}: unsupported field type {hint!r}")


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build a schema dataclass from a mapping; every key must be known and every field given.

    Errors name the dotted key path (``where`` prefixes it, usually with the file name).
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    prefix = f"{where}." if where and not where.endswith(":") else where
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key (known: {', '.join(names)})")
    missing = [n for n in names if n not in data]
    if missing:
        raise ConfigError(f"{prefix}{missing[0]}: missing key")
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        # a class compiled by mypyc keeps the runtime class of a field's annotation only:
        # tuple[float, ...] is tuple; its items are of its default's items' type
        default = f.default
        if hints[f.name] is tuple and isinstance(default, tuple) and default:
            hints[f.name] = tuple[type(default[0]), ...]  # type: ignore[misc]
    values = {n: _coerce(data[n], hints[n], f"{prefix}{n}") for n in names}
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def to_mapping(obj: Any) -> dict[str, Any]:
    """Plain nested dict of a schema dataclass (tuples become lists), for YAML and JSON."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_mapping(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = load_yaml_text(text)
    except yaml.YAMLError as exc:
        n = yaml_error_line(exc)
        line = f" at line {n}" if n is not None else ""
        raise ConfigError(f"{path}: not valid YAML{line}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data

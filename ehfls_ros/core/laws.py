"""Force control laws as plugins: the interface a law implements, and the registry that finds
every installed law through the Python entry-point group ``ehfls_ros.controllers``.

A law is described by a :class:`LawSpec`, registered under its name in a package's entry
points (``[project.entry-points."ehfls_ros.controllers"] NAME = "module:SPEC"``). The four
laws of the paper register the same way (``setup.py``), so there is one path for all.

Its life cycle, the same offline, in lockstep and in realtime:

1. **configure**: ``spec.build(rig, gains)`` with the *nominal* rig model (the controller's
   model, never the plant's truth) and its gains, an instance of ``spec.gains``: a frozen
   schema dataclass (``core.schema.param`` fields: unit, description, range), so the gains
   become ROS parameters ``<name>.<gain>`` with descriptors and validation;
2. **activate**: ``law.activate(sample, previous_command)`` when the law takes over (at the
   start: ``sample`` None, ``previous_command`` 0 V), bumplessly from the command before;
3. **update**: ``law.update(sample) -> u`` once per sample: a :class:`ControlSample` in, the
   servo-valve command in V out. A non-finite result never reaches the valve (the node and
   the simulator send 0 V instead and say so).

A broken plugin (it does not import, it is not a LawSpec, its gains do not validate, its
build gives no ``activate``/``update``) is listed with its reason by ``ehfls controllers`` and
named in a one-line error when asked for; the other laws are not affected.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Protocol

from .controllers import ControlSample
from .errors import ControllerError
from .params import RigParams
from .schema import ParamSpec

ENTRY_POINT_GROUP = "ehfls_ros.controllers"
# the built-in laws (core/builtin_laws.py), the paper's four first: the order of every
# listing, and what `ehfls tune` and `ehfls robustness` run by default
BUILTIN = ("pid_vf", "backstepping", "abc", "nafbc", "abc_beta")
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")

__all__ = ["BUILTIN", "ENTRY_POINT_GROUP", "ControlSample", "InstalledLaw", "Law", "LawSpec", "build",
           "discover", "installed", "law", "names", "refresh"]


class Law(Protocol):
    """What a configured law is: its name, and the two calls of its life cycle."""

    algorithm: str

    def activate(self, sample: ControlSample | None, previous_command: float) -> None: ...

    def update(self, sample: ControlSample) -> float: ...


@dataclass(frozen=True)
class LawSpec:
    """A law as a plugin registers it.

    ``name``: lower-case identifier (the ``algorithm`` parameter's value, the bag's
    frame_id). ``gains``: its gains' schema dataclass (every field with a default).
    ``build``: ``(nominal rig, gains) -> Law``. ``tuning_space``: the gains ``ehfls tune``
    searches, each with its (low, high) box, searched in log10 (empty: not tunable).
    ``label``: its name in tables (default: ``name``)."""

    name: str
    gains: type
    build: Callable[[RigParams, Any], Law]
    description: str
    tuning_space: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    label: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ControllerError(f"law name {self.name!r} must be a lower-case identifier")
        if not (isinstance(self.gains, type) and dataclasses.is_dataclass(self.gains)):
            raise ControllerError(f"law {self.name}: gains must be a schema dataclass")
        if not callable(self.build):
            raise ControllerError(f"law {self.name}: build must be callable")
        fields = {f.name: f for f in dataclasses.fields(self.gains)}
        for gain, box in self.tuning_space.items():
            if gain not in fields:
                raise ControllerError(f"law {self.name}: tuning_space names no gain {gain!r}")
            if not (len(box) == 2 and 0 < box[0] < box[1]):
                raise ControllerError(f"law {self.name}: tuning box of {gain} must be "
                                      f"0 < low < high, got {box!r}")
        for f in fields.values():
            if not isinstance(f.metadata.get("spec"), ParamSpec):
                raise ControllerError(f"law {self.name}: gain {f.name} has no schema "
                                      "(declare it with core.schema.param)")

    def default_gains(self) -> Any:
        try:
            return self.gains()
        except Exception as exc:
            raise ControllerError(f"law {self.name}: its default gains do not validate "
                                  f"({exc})") from None

    @property
    def title(self) -> str:
        return self.label or self.name


@dataclass(frozen=True)
class InstalledLaw:
    """An entry point of the group: its law, or why it could not be loaded."""

    name: str
    package: str  # distribution and version
    spec: LawSpec | None
    error: str = ""


_CACHE: dict[str, InstalledLaw] | None = None


def _package(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else "?"


def _load(ep: metadata.EntryPoint) -> InstalledLaw:
    pkg = _package(ep)
    try:
        obj = ep.load()
    except Exception as exc:  # an import error of the plugin: it, not the registry, is broken
        return InstalledLaw(ep.name, pkg, None, f"does not import: {type(exc).__name__}: {exc}")
    if not isinstance(obj, LawSpec):
        return InstalledLaw(ep.name, pkg, None, f"{ep.value} is not a LawSpec "
                                                f"({type(obj).__name__})")
    if obj.name != ep.name:
        return InstalledLaw(ep.name, pkg, None, f"registered as {ep.name!r} but named "
                                                f"{obj.name!r}")
    try:
        obj.default_gains()
    except ControllerError as exc:
        return InstalledLaw(ep.name, pkg, None, str(exc))
    return InstalledLaw(ep.name, pkg, obj)


def discover() -> dict[str, InstalledLaw]:
    """Every entry point of the group, loaded once (sorted: the paper's laws first)."""
    global _CACHE
    if _CACHE is None:
        found: dict[str, InstalledLaw] = {}
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.name in found:  # the same name from two distributions: the first wins
                continue
            found[ep.name] = _load(ep)
        order = {n: i for i, n in enumerate(BUILTIN)}
        _CACHE = dict(sorted(found.items(), key=lambda kv: (order.get(kv[0], 99), kv[0])))
    return _CACHE


def refresh() -> None:
    """Forget what was discovered (a package installed since)."""
    global _CACHE
    _CACHE = None


def installed() -> dict[str, LawSpec]:
    """The laws that load, by name."""
    return {n: i.spec for n, i in discover().items() if i.spec is not None}


def names() -> tuple[str, ...]:
    return tuple(installed())


def law(name: str) -> LawSpec:
    """The law of that name, or a one-line ControllerError: unknown, or broken (why)."""
    found = discover().get(name)
    if found is None:
        known = ", ".join(installed()) or "none: is ehfls_ros installed (pip install -e .)?"
        raise ControllerError(f"unknown algorithm {name!r} (installed: {known})")
    if found.spec is None:
        raise ControllerError(f"algorithm {name!r} ({found.package}) is broken: {found.error}")
    return found.spec


def label(name: str) -> str:
    """A law's name in tables (its label, or its name; a name not installed as it is)."""
    found = discover().get(name)
    return found.spec.title if found is not None and found.spec is not None else name


def build(name: str, rig: RigParams, gains: Any) -> Law:
    """Configure law ``name`` with the nominal ``rig`` and ``gains``; a law whose build fails
    or gives no activate/update is a one-line ControllerError."""
    spec = law(name)
    if not isinstance(gains, spec.gains):
        raise ControllerError(f"algorithm {name!r}: gains must be {spec.gains.__name__}, got "
                              f"{type(gains).__name__}")
    try:
        made = spec.build(rig, gains)
    except ControllerError:
        raise
    except Exception as exc:
        raise ControllerError(f"algorithm {name!r}: build failed ({type(exc).__name__}: "
                              f"{exc})") from None
    for method in ("activate", "update"):
        if not callable(getattr(made, method, None)):
            raise ControllerError(f"algorithm {name!r}: its law has no {method}() method")
    return made

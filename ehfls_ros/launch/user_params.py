"""The user's parameters of a launch (``--params-file``, and options given per node), checked
against every node's schema before any process starts.

A node takes its own fields (``parameters.NODE_PARAMS``), the groups it declares under a
prefix (the controller's ``<law>.<gain>`` for every installed law, the reference generator's
``reference.*``, the disturbance actuator's ``profile.*``) and the parameters rclpy declares
itself. A name none of them has is refused with the file, its line and the nearest known
name; a value is checked where it lands, so that the error names the line that gave it.
Nested mappings under ``ros__parameters`` are dotted names, as rclpy reads them.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..core import laws
from ..core.config import load_controllers, load_experiment
from ..core.disturbance import DisturbanceProfileParams
from ..core.errors import EhflsError
from ..core.reference import ReferenceParams
from ..core.schema import (
    compose_yaml_text,
    construct_yaml_node,
    from_mapping,
    to_mapping,
    yaml_error_line,
)
from ..interface import CONTROLLER, DISTURBANCE, REFERENCE
from ..parameters import NODE_PARAMS, ros_values
from .options import LaunchError

# declared by rclpy in every node (rclpy.node.Node; Jazzy)
ROS_OWN = ("use_sim_time", "start_type_description_service")
EVERY_NODE = "**"  # a section that applies to every node (/** in a params file)


@dataclass(frozen=True)
class UserParam:
    """One parameter the user gave: the node it is for (``**``: every node that has it),
    its name and value, and where it was given (``file:line``, or ``options``) for errors."""

    node: str
    name: str
    value: Any
    where: str


def read_params_file(path: Path, namespace: str) -> list[UserParam]:
    """The parameters of a ROS 2 params file, in file order; a one-line LaunchError naming
    the file and line of what is not one (a section without ``ros__parameters``, a section
    of another namespace, a name given twice, YAML that does not parse). Section keys as
    rcl reads them: ``node``, ``/ns/node``, ``ns/node``, nested ``ns: {node: ...}``, with
    ``*`` (one token) and ``**`` (any) wildcards."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LaunchError(f"--params-file {path}: cannot be read ({exc.strerror})") from None
    try:
        root = compose_yaml_text(text)
    except yaml.YAMLError as exc:
        n = yaml_error_line(exc)
        at = f":{n}" if n is not None else ""
        problem = getattr(exc, "problem", None) or "not valid YAML"
        raise LaunchError(f"--params-file {path}{at}: {problem}") from None
    if root is None:
        return []
    if not isinstance(root, yaml.MappingNode):
        raise LaunchError(f"--params-file {path}: expected node sections with ros__parameters")
    out: list[UserParam] = []
    for key, line, params_node in _sections(root, "", path):
        where = f"{path}:{line}: {key}"
        node = _section_node(key, namespace, where)
        if node != EVERY_NODE and node not in NODE_PARAMS:
            raise LaunchError(f"{where}: no node {node!r} (the nodes: {', '.join(NODE_PARAMS)})")
        if params_node is None or (isinstance(params_node, yaml.ScalarNode)
                                   and params_node.tag.endswith(":null")):
            continue
        if not isinstance(params_node, yaml.MappingNode):
            raise LaunchError(f"{where}: ros__parameters must be a mapping of names to values")
        out += [UserParam(node, name, value, f"{path}:{n}")
                for name, value, n in _flattened(params_node, "", path)]
    return out


def _sections(mapping: yaml.MappingNode, prefix: str, path: Path
              ) -> list[tuple[str, int, Any]]:
    """(key, line, its ros__parameters node) of every section, nested keys joined by /."""
    out: list[tuple[str, int, Any]] = []
    for k, v in _unique(mapping, path, prefix):
        key, line = prefix + str(k.value), k.start_mark.line + 1
        params = _child(v, "ros__parameters")
        if params is not None:
            out.append((key, line, params))
        elif isinstance(v, yaml.MappingNode) and v.value and all(
                isinstance(c, yaml.MappingNode) for _, c in v.value):  # ns: {node: ...}
            out += _sections(v, key + "/", path)
        else:
            raise LaunchError(f"{path}:{line}: {key}: the section has no ros__parameters")
    return out


def _unique(mapping: yaml.MappingNode, path: Path, prefix: str) -> list[tuple[Any, Any]]:
    """A mapping's (key, value) nodes; a key given twice is refused at its second line."""
    seen: dict[str, int] = {}
    for k, _ in mapping.value:
        name, line = str(k.value), k.start_mark.line + 1
        if name in seen:
            raise LaunchError(f"{path}:{line}: {prefix}{name}: given twice (first at line "
                              f"{seen[name]})")
        seen[name] = line
    return list(mapping.value)


def options_params(extra: Mapping[str, Mapping[str, Any]]) -> list[UserParam]:
    """Parameters given per node by a launch's options (``LaunchOptions.extra``)."""
    return [UserParam(node, name, value, "options")
            for node, values in extra.items() for name, value in values.items()]


def known_names(node: str) -> tuple[str, ...]:
    """Every parameter name ``node`` declares: its fields, its prefixed groups, rclpy's."""
    names = [f.name for f in dataclasses.fields(NODE_PARAMS[node])]
    for prefix, cls, skip in _GROUPS.get(node, ()):
        names += [f"{prefix}{f.name}" for f in dataclasses.fields(cls) if f.name not in skip]
    if node == CONTROLLER:
        names += [f"{law}.{g.name}" for law, spec in laws.installed().items()
                  for g in dataclasses.fields(spec.gains)]
    return (*names, *ROS_OWN)


def apply(params: dict[str, dict[str, Any]], given: Iterable[UserParam]) -> None:
    """Merge ``given`` into the nodes' ``params`` (built by the launcher), each name checked
    against the schema of every node it lands on and each field or group it lands in checked
    once, with all of the user's values in it (a rule over two fields, as a stepped sine's
    frequencies and periods, sees both), typed as the node declares it; a one-line
    LaunchError naming where the first bad one was given (for a group, its last value)."""
    given = list(given)
    known = {node: set(known_names(node)) for node in params if node in NODE_PARAMS}
    for p in given:
        targets = list(known) if p.node == EVERY_NODE else [p.node]
        if p.node != EVERY_NODE and p.node not in params:
            raise LaunchError(f"{p.where}: no node {p.node!r} in this launch (its nodes: "
                              f"{', '.join(params)})")
        if not any(p.name in known.get(t, ()) for t in targets):
            pool = set().union(*(known.get(t, set()) for t in targets))
            raise LaunchError(f"{p.where}: {'/**' if p.node == EVERY_NODE else p.node}: "
                              f"unknown parameter {p.name!r}{_did_you_mean(p.name, pool, p.node)}")
    # (node, group: "" for its own fields, else the prefix) -> (a name in it, where its last
    # value was given)
    touched: dict[tuple[str, str], tuple[str, str]] = {}
    for p in given:
        for node in (list(known) if p.node == EVERY_NODE else [p.node]):
            if p.name in known.get(node, ()):
                params[node][p.name] = p.value
                touched[(node, _group_key(node, p.name))] = (p.name, p.where)
    # the nodes' own fields first: the groups' defaults depend on them (the gains file, the
    # experiment file, the disturbance scenario)
    for (node, _), (name, where) in sorted(touched.items(), key=lambda kv: kv[0][1] != ""):
        _check(node, params[node], name, where)
    for node, values in params.items():  # what the launcher built, typed the same way
        firsts = {_group_key(node, n): n for n in values
                  if n in known.get(node, ()) and n not in ROS_OWN}
        for (group, name) in firsts.items():
            if (node, group) not in touched:
                _check(node, values, name, "launch")


def _group_key(node: str, name: str) -> str:
    return "" if name in ROS_OWN or _is_field(node, name) else name.split(".", 1)[0]


# fields naming a file the node reads at start-up (empty: its default)
CONFIG_FIELDS = ("controllers_config", "rig_config", "design_config", "experiment_config",
                 "safety_config")


def _check(node: str, values: dict[str, Any], name: str, where: str) -> None:
    """Check the field or group ``name`` belongs to with ``values``; write it back typed."""
    if name in ROS_OWN:
        if not isinstance(values[name], bool):
            raise LaunchError(f"{where}: {name}: expected true/false, got {values[name]!r}")
        return
    try:
        if _is_field(node, name):
            cls = NODE_PARAMS[node]
            fields = [f.name for f in dataclasses.fields(cls)]
            given = {n: values[n] for n in fields if n in values}
            defaults = to_mapping(cls())
            built: Any = from_mapping(cls, {**defaults, **given}, f"{where}: {node}")
            values.update({n: v for n, v in ros_values(built).items() if n in given})
            for n in CONFIG_FIELDS:
                file = given.get(n)
                if isinstance(file, str) and file and not Path(file).is_file():
                    raise LaunchError(f"{where}: {node}.{n}: no such file {file}")
            if node == CONTROLLER and "algorithm" in given:
                laws.law(str(given["algorithm"]))
            return
        prefix, group = _group(node, name, values)
        names = [f.name for f in dataclasses.fields(group)]
        given = {n: values[prefix + n] for n in names if prefix + n in values}
        made = from_mapping(type(group), {**to_mapping(group), **given},
                            f"{where}: {node}.{prefix[:-1]}")
        values.update({prefix + n: v for n, v in ros_values(made).items() if n in given})
    except EhflsError as exc:
        raise LaunchError(f"{where}: {node}: {exc}" if not str(exc).startswith(where)
                          else str(exc)) from None


def _is_field(node: str, name: str) -> bool:
    return name in {f.name for f in dataclasses.fields(NODE_PARAMS[node])}


def _group(node: str, name: str, values: Mapping[str, Any]) -> tuple[str, Any]:
    """The prefix of ``name``'s group and the group's defaults as the node takes them."""
    prefix = name.split(".", 1)[0] + "."
    if node == CONTROLLER:
        path = values.get("controllers_config") or None
        return prefix, load_controllers(Path(path) if path else None).gains(prefix[:-1])
    path = values.get("experiment_config") or None
    experiment = load_experiment(Path(path) if path else None)
    if node == REFERENCE:
        return prefix, experiment.reference
    # the disturbance actuator: its scenario gives the kind (profile.scenario is no name)
    return prefix, experiment.disturbance(str(values.get("scenario", "random")))


_GROUPS: dict[str, tuple[tuple[str, type, tuple[str, ...]], ...]] = {
    REFERENCE: (("reference.", ReferenceParams, ()),),
    DISTURBANCE: (("profile.", DisturbanceProfileParams, ("scenario",)),),
}


def _did_you_mean(name: str, pool: Iterable[str], node: str) -> str:
    close = difflib.get_close_matches(name, sorted(pool), n=1, cutoff=0.6)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return (" (no node has it: `ehfls run NODE --help` lists a node's)" if node == EVERY_NODE
            else f" (`ehfls run {node} --help` lists them)")


def _section_node(key: str, namespace: str, where: str) -> str:
    """The node a section's key names (EVERY_NODE for a wildcard node), its namespace part
    matched against the launch's (a bare node name matches any, as in rcl)."""
    tokens = [t for t in key.split("/") if t]
    if not tokens:
        raise LaunchError(f"{where}: a section key names a node")
    *ns, node = tokens
    if ns and not _matches(ns, [t for t in namespace.split("/") if t]):
        raise LaunchError(f"{where}: the section is for namespace {'/' + '/'.join(ns)!r}, the "
                          f"launch's is {namespace!r} (--namespace)")
    return EVERY_NODE if node in ("*", "**") else node


def _matches(pattern: list[str], tokens: list[str]) -> bool:
    """rcl's namespace wildcards: ``*`` one token, ``**`` any number of them."""
    if not pattern:
        return not tokens
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_matches(rest, tokens[i:]) for i in range(len(tokens) + 1))
    return bool(tokens) and (head in ("*", tokens[0])) and _matches(rest, tokens[1:])


def _child(node: Any, key: str) -> Any:
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if k.value == key:
                return v
    return None


def _flattened(node: yaml.MappingNode, prefix: str, path: Path
               ) -> list[tuple[str, Any, int]]:
    """(dotted name, value, line) of every parameter, nested mappings as rclpy reads them."""
    out: list[tuple[str, Any, int]] = []
    for k, v in _unique(node, path, prefix):
        name = prefix + str(k.value)
        if isinstance(v, yaml.MappingNode):
            out += _flattened(v, name + ".", path)
        else:
            out.append((name, construct_yaml_node(v), k.start_mark.line + 1))
    return out

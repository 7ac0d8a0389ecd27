"""The node executables by name (``ros2 run ehfls_ros NAME`` / ``ehfls run NAME``): each of
the interface's nodes is the module ``ehfls_ros.nodes.NAME`` with its node class."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from .. import interface

_CLASSES = {interface.PLANT: "PlantSim", interface.DISTURBANCE: "DisturbanceNode",
            interface.REFERENCE: "ReferenceNode", interface.CONTROLLER: "ControllerNode",
            interface.MONITOR: "MetricsNode", interface.RECORDER: "BagRecorderNode",
            interface.VIEWER: "ViewNode"}
# name -> (module, class), in the order of interface.NODES
NODES: dict[str, tuple[str, str]] = {name: (f"ehfls_ros.nodes.{name}", _CLASSES[name])
                                     for name in interface.NODES}


def node_factory(name: str) -> Callable[[list[str] | None], Any]:
    module, cls = NODES[name]
    factory: Callable[[list[str] | None], Any] = getattr(importlib.import_module(module), cls)
    return factory

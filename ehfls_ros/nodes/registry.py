"""The node executables by name (``ros2 run ehfls_ros NAME`` / ``ehfls run NAME``)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from ..interface import HOST_NODES

__all__ = ["HOST_NODES", "NODES", "node_factory"]

NODES: dict[str, tuple[str, str]] = {
    "plant_sim": ("ehfls_ros.nodes.plant_sim", "PlantSim"),
    "disturbance_actuator": ("ehfls_ros.nodes.disturbance_actuator", "DisturbanceNode"),
    "reference_generator": ("ehfls_ros.nodes.reference_generator", "ReferenceNode"),
    "controller": ("ehfls_ros.nodes.controller", "ControllerNode"),
    "metrics": ("ehfls_ros.nodes.metrics", "MetricsNode"),
    "bag_recorder": ("ehfls_ros.nodes.bag_recorder", "BagRecorderNode"),
    "view": ("ehfls_ros.nodes.view", "ViewNode"),
}


def node_factory(name: str) -> Callable[[list[str] | None], Any]:
    module, cls = NODES[name]
    factory: Callable[[list[str] | None], Any] = getattr(importlib.import_module(module), cls)
    return factory

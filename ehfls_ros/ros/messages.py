"""Message classes by their type name (``pkg/msg/Type``)."""

from __future__ import annotations

import importlib
from typing import Any


def message_class(type_name: str) -> Any:
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)

"""The installable package: every subpackage is found, every node has an executable."""

from __future__ import annotations

import re
from pathlib import Path

from setuptools import find_packages

from ehfls_ros.nodes.registry import NODES

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_packaged():
    found = set(find_packages(str(ROOT), exclude=["test"]))
    dirs = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "ehfls_ros").rglob("*.py")}
    assert dirs <= found, f"missing __init__.py in {sorted(dirs - found)}"


def test_every_node_is_an_executable_for_ros2_run():
    setup = (ROOT / "setup.py").read_text()
    scripts = dict(re.findall(r'"(\w+) = (ehfls_ros[\w.]+:main)"', setup))
    for name, (module, _cls) in NODES.items():
        assert scripts.get(name) == f"{module}:main", name
    assert "install_scripts=$base/lib/ehfls_ros" in (ROOT / "setup.cfg").read_text()
    assert (ROOT / "resource" / "ehfls_ros").exists()

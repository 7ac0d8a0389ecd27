"""The example plugins in examples/ (ehfls_pi, the first one to copy, and ehfls_smc), as the
bootstrap installs them: each registers through the entry point its pyproject.toml declares,
runs stable offline on the rig preset, and its gains carry their units and reject a bad value
in one line. No DDS: test_plugins.py runs ehfls_smc through the graph and the tools."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.schema import spec_of
from ehfls_ros.core.simulator import simulate
from ehfls_ros.ros.params import check_parameter, descriptor

ROOT = Path(__file__).resolve().parents[1]
PROJECTS = sorted((ROOT / "examples").glob("*/pyproject.toml"))
# each example's law: its entry point's name
EXAMPLES = {"pi": "ehfls_pi", "sliding_mode": "ehfls_smc"}
FOLLOWED = 2000.0  # N RMSE: the loop follows the 5 kN, 15 Hz reference (its RMS is 3.5 kN)


def _declared(project: Path) -> dict[str, str]:
    meta = tomllib.loads(project.read_text())["project"]
    return dict(meta.get("entry-points", {}).get(laws.ENTRY_POINT_GROUP, {}))


def test_every_example_is_installed_with_the_entry_points_it_declares():
    """scripts/bootstrap.sh installs every examples/*/pyproject.toml (the test command and
    .ci/run call it first): each is a distribution here whose laws are the ones it declares."""
    assert {p.parent.name for p in PROJECTS} == set(EXAMPLES.values())
    for project in PROJECTS:
        name = tomllib.loads(project.read_text())["project"]["name"]
        dist = metadata.distribution(name)
        installed = {ep.name: ep.value for ep in dist.entry_points
                     if ep.group == laws.ENTRY_POINT_GROUP}
        assert installed == _declared(project), (name, installed)
    bootstrap = (ROOT / "scripts" / "bootstrap.sh").read_text()
    assert '"$ROOT"/examples/*/pyproject.toml' in bootstrap


@pytest.mark.parametrize("name", EXAMPLES)
def test_the_example_loads_through_its_entry_point(name):
    found = laws.discover()[name]
    assert found.spec is not None, found.error
    assert found.spec.name == name and found.package.startswith(
        EXAMPLES[name].replace("_", "-") + " "), found.package
    (ep,) = [ep for ep in metadata.entry_points(group=laws.ENTRY_POINT_GROUP) if ep.name == name]
    assert ep.load() is found.spec


@pytest.mark.parametrize("scenario", ["random", "step"])
@pytest.mark.parametrize("name", EXAMPLES)
def test_the_example_runs_stable_offline_on_the_rig_preset(real_rig, experiment, name, scenario):
    """Its default gains, 2 s: no interlock or detector trips, no saturation, no non-finite
    command, no growing oscillation (the error's sample-to-sample change, which an
    oscillating loop's dominates, no larger in the last 0.5 s than in 0.5-1 s), and the loop
    follows."""
    res = simulate(name, scenario, real_rig, load_controllers(), experiment.with_duration(2.0), 0)
    assert res.trips == () and res.nonfinite_commands == 0, res.trips
    assert res.metrics.saturation_fraction == 0.0
    d = np.diff(res.trace["reference"] - res.trace["force"])
    assert np.sqrt(np.mean(d[-500:] ** 2)) < 1.5 * np.sqrt(np.mean(d[500:1000] ** 2))
    assert res.metrics.rmse < FOLLOWED, res.metrics.rmse


@pytest.mark.parametrize("name", EXAMPLES)
def test_the_examples_gains_have_units_and_reject_bad_values_in_one_line(tmp_path, name):
    spec = laws.law(name)
    defaults = spec.default_gains()
    for f in dataclasses.fields(spec.gains):
        unit = spec_of(spec.gains, f.name)
        assert unit.unit and unit.low is not None and unit.high is not None, f.name
        # the ROS parameter's description says the unit and rclpy enforces the range
        d = descriptor(unit, f"{name}.{f.name}")
        assert d.description.endswith(f"[{unit.unit}]"), d.description
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (
            unit.low, unit.high)
        for bad in (unit.low - 1.0 if unit.low == 0 else -unit.low, unit.high * 10.0, math.nan):
            with pytest.raises(ConfigError) as exc:
                dataclasses.replace(defaults, **{f.name: bad})
            message = str(exc.value)
            assert "\n" not in message and f"{spec.gains.__name__}.{f.name}" in message, message
            reason = check_parameter(unit, Parameter(f"{name}.{f.name}", value=bad),
                                     getattr(defaults, f.name))
            assert reason is not None and "\n" not in reason and f"{name}.{f.name}" in reason
    # a gains file with a bad value: one line on the command line, naming file, law and gain
    first = dataclasses.fields(spec.gains)[0].name
    section = {f.name: getattr(defaults, f.name) for f in dataclasses.fields(spec.gains)}
    section[first] = -1.0
    path = tmp_path / "gains.yaml"
    path.write_text(f"{name}:\n" + "".join(f"  {k}: {float(v)!r}\n" for k, v in section.items()))
    with pytest.raises(ConfigError, match=rf"{name}: {spec.gains.__name__}\.{first} must be >="):
        load_controllers(path)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (
        str(ROOT), os.environ.get("PYTHONPATH"))))}
    out = subprocess.run([sys.executable, "-m", "ehfls_ros", "sim", "--algorithm", name,
                          "--controllers", str(path), "--duration", "0.1"],
                         capture_output=True, text=True, env=env, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert f"{path}:{name}: {spec.gains.__name__}.{first} must be >=" in lines[0], lines[0]

"""The per-sample core's small pieces that replaced Python objects (docs/performance.md):
the records' value semantics, the valve's finite(), the shared multisines, the safety
settings read once per version of their file. No DDS."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from ehfls_ros.core import signals
from ehfls_ros.core.controllers import ControlSample
from ehfls_ros.core.disturbance import DisturbanceSample
from ehfls_ros.core.params import config_dir
from ehfls_ros.core.rig import DisturbanceMotion, LoadMeasurement
from ehfls_ros.core.safety import load_safety
from ehfls_ros.core.valve import finite


def test_records_compare_by_value_with_nan_equal_to_nan():
    a = LoadMeasurement(1.0, 2e-3, 0.1, 3e5)  # chamber pressures default NaN
    assert a == LoadMeasurement(1.0, 2e-3, 0.1, 3e5)
    assert a != LoadMeasurement(1.0, 2e-3, 0.1, 3e5 + 1.0)
    assert a != DisturbanceMotion(1.0, 2e-3, 0.1)  # another record's class
    assert math.isnan(a.pressure_a) and a._fields[-2:] == ("pressure_a", "pressure_b")
    d = DisturbanceSample(DisturbanceMotion(1e-3, 0.1, 2.0), 1.1e-3, 0.11, 2.2)
    assert d == DisturbanceSample(DisturbanceMotion(1e-3, 0.1, 2.0), 1.1e-3, 0.11, 2.2)
    assert d != DisturbanceSample(DisturbanceMotion(1e-3, 0.2, 2.0), 1.1e-3, 0.11, 2.2)


def test_records_keep_the_namedtuple_api_they_replace():
    s = ControlSample(t=0.1, force=1.0, position=2.0, velocity=3.0, pressure=4.0,
                      dist_position=5.0, dist_velocity=6.0, dist_acceleration=7.0, ref=8.0,
                      ref_d1=9.0, ref_d2=10.0, ref_d3=11.0)
    moved = s._replace(force=-1.0, ref=0.5)
    assert (moved.force, moved.ref, moved.position) == (-1.0, 0.5, 2.0)
    assert s.force == 1.0  # the original unchanged
    assert list(s._asdict()) == list(s._fields) and s._asdict()["ref_d3"] == 11.0
    assert repr(s).startswith("ControlSample(t=0.1, force=1.0,")
    with pytest.raises(TypeError, match="no field 'forse'"):
        s._replace(forse=2.0)


@pytest.mark.parametrize("x", [0.0, -0.0, 1.0, -3e308, 1.7e308, 5e-324, math.inf, -math.inf,
                               math.nan])
def test_finite_is_math_isfinite(x):
    assert finite(x) == math.isfinite(x)


def test_a_multisine_is_shared_and_the_same_as_a_fresh_one():
    args = (1500.0, 10.0, 10.0, [7, 29])
    shared = signals.multisine(*args)
    assert signals.multisine(*args) is shared
    assert signals.multisine(1500.0, 10.0, 10.0, [8, 29]) is not shared
    fresh = signals.Multisine(*args)
    for a, b in zip(shared.evaluate_samples(0, 3000, 1e-3), fresh.evaluate_samples(0, 3000, 1e-3)):
        np.testing.assert_array_equal(a, b)


def test_the_safety_settings_are_read_again_when_their_file_changes(tmp_path):
    path = tmp_path / "safety.yaml"
    shutil.copy(config_dir() / "safety.yaml", path)
    first = load_safety(path)
    assert load_safety(path) is first  # read once
    text = path.read_text()
    assert "watchdog_samples:" in text
    lines = [("watchdog_samples: 7" if ln.startswith("watchdog_samples:") else ln)
             for ln in text.splitlines()]
    path.write_text("\n".join(lines) + "\n# edited\n")
    again = load_safety(path)
    assert again.watchdog_samples == 7 and first.watchdog_samples != 7

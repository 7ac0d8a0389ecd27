"""Regression bands: each tuned controller's RMSE per scenario (rig preset, 2 s, seed 0).

The figures were measured with the gains in config/controllers.yaml; a change that worsens a
controller by more than 10 % fails here (re-measure and update after a deliberate re-tune).
The runs are deterministic, so the bands only need to absorb deliberate model changes.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehfls_ros.core.simulator import simulate

MEASURED = {  # N: (random, step)
    "pid_vf": (965.5, 1524.0),
    "backstepping": (321.9, 699.2),
    "abc": (321.8, 704.3),
    "nafbc": (321.2, 703.7),
    "abc_beta": (321.3, 704.7),
}


@pytest.mark.parametrize("algorithm", list(MEASURED))
@pytest.mark.parametrize("scenario", ["random", "step"])
def test_rmse_stays_in_its_band(real_rig, experiment, gains, algorithm, scenario):
    rmse = simulate(algorithm, scenario, real_rig, gains, experiment.with_duration(2.0), 0).metrics.rmse
    expected = MEASURED[algorithm][0 if scenario == "random" else 1]
    assert rmse <= 1.10 * expected, f"{algorithm}/{scenario}: {rmse:.1f} N > {expected} N + 10 %"
    assert rmse >= 0.5 * expected, f"{algorithm}/{scenario}: {rmse:.1f} N suspiciously low"


def test_offline_runs_are_reproducible(real_rig, experiment, gains):
    a = simulate("nafbc", "random", real_rig, gains, experiment.with_duration(0.5), 7)
    b = simulate("nafbc", "random", real_rig, gains, experiment.with_duration(0.5), 7)
    for key in a.trace.arrays:  # (NaN where the paper's plant has no chamber transducers)
        np.testing.assert_array_equal(a.trace[key], b.trace[key], err_msg=key)
    c = simulate("nafbc", "random", real_rig, gains, experiment.with_duration(0.5), 8)
    assert (c.trace["force"] != a.trace["force"]).any()

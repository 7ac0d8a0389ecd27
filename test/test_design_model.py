"""One design model for every path (core/mismatch.design_model): every installed law through
the lockstep graph is bit-identical to the offline simulator with the same options (preset,
--mismatch, --model-config, gains file), and the node's model is the offline tools' model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment
from ehfls_ros.core.mismatch import design_model, load_rigs
from ehfls_ros.core.params import config_dir
from ehfls_ros.core.simulator import simulate
from ehfls_ros.launch import LaunchOptions
from ehfls_ros.launch.compose import node_params
from ehfls_ros.launch.topology import groups

from .rosutil import Background, opts, ros_domain

DURATION = 0.4  # s: a model difference shows in the first samples (abc_beta's spool path)
LAWS = ("pid_vf", "backstepping", "abc", "nafbc", "abc_beta", "sliding_mode", "pi")
# a covering design: each law under each preset, each scenario, with and without the
# mismatch and with and without a model config, in four runs (the full product is 24 runs a
# law; each factor reaches the model through its own option); late_command: the truth's
# command delay (core/hardware.py), which the lockstep plant takes as the offline loop does
CASES = (("step", "rig", "nominal", False), ("random", "ideal", "entrained_air", False),
         ("step", "ideal", "nominal", True), ("random", "rig", "late_command", True))


def _model_config(tmp: Path) -> str:
    """A rig YAML for the controller's model that is not the plant's: beta_e -20 %,
    the spool 10 % slower."""
    rig = yaml.safe_load((config_dir() / "rig.yaml").read_text())
    rig["load_cylinder"]["bulk_modulus"] = 0.8 * float(rig["load_cylinder"]["bulk_modulus"])
    rig["valve"]["spool_natural_frequency"] = 0.9 * float(rig["valve"]["spool_natural_frequency"])
    path = tmp / "model.yaml"
    path.write_text(yaml.safe_dump(rig))
    return str(path)


def _offline(o: LaunchOptions, controllers: str | None = None):
    """``ehfls sim`` with the launch's options: the same truth and design model."""
    rigs = load_rigs(o.preset, o.plant_config, o.model_config, o.mismatch)
    gains = load_controllers(Path(controllers) if controllers else None)
    exp = load_experiment().with_duration(o.duration)
    return simulate(o.algorithm, o.scenario, rigs.truth, gains, exp, o.seed, model=rigs.model)


def _identical(res, off) -> None:
    plant = res.stats["plant_sim"]
    assert plant["lockstep_timeouts"] == 0, f"lockstep timed out: see {res.out_dir}"
    rec = np.load(res.out_dir / "metrics.record.npz")
    for key in ("reference", "force", "command"):
        np.testing.assert_array_equal(rec[key], off.trace[key], err_msg=key)


def test_every_installed_law_is_covered():
    assert set(LAWS) == set(laws.names()), laws.names()


@pytest.mark.parametrize("scenario,preset,mismatch,with_model", CASES)
@pytest.mark.parametrize("algorithm", LAWS)
def test_the_node_builds_the_design_model_the_offline_tools_build(tmp_path, algorithm,
                                                                   scenario, preset, mismatch,
                                                                   with_model):
    model_config = _model_config(tmp_path) if with_model else None
    o = LaunchOptions(algorithm=algorithm, scenario=scenario, preset=preset,
                      mismatch=mismatch, model_config=model_config, duration=DURATION)
    params = node_params(o, tmp_path, 0.0, groups("composed", recorder=False))["controller"]
    node_model = design_model(params["preset"], params["rig_config"] or None)
    assert node_model == load_rigs(preset, None, model_config, mismatch).model


@pytest.mark.parametrize("case", range(len(CASES)))
def test_every_law_through_the_lockstep_graph_is_bit_identical_to_offline(tmp_path, case):
    scenario, preset, mismatch, with_model = CASES[case]
    model_config = _model_config(tmp_path) if with_model else None
    with ros_domain(151 + case):
        for i, algorithm in enumerate(LAWS):
            o = opts(tmp_path / algorithm, algorithm=algorithm, scenario=scenario,
                     preset=preset, mismatch=mismatch, model_config=model_config,
                     duration=DURATION, seed=case + i)
            _identical(Background(o).join(), _offline(o))


def test_abc_beta_with_the_robust_gains_is_the_same_law_through_the_graph(tmp_path):
    """The regression: the controller node built its model with the ideal preset and so
    without the spool path abc_beta's identification uses (1438 N through the graph
    against 811 N offline, step, seed 0, 5 s)."""
    robust = str(config_dir() / "controllers.robust.yaml")
    with ros_domain(159):
        o = opts(tmp_path, algorithm="abc_beta", scenario="step", seed=0, duration=1.0,
                 extra={"controller": {"controllers_config": robust}})
        res = Background(o).join()
    off = _offline(o, robust)
    _identical(res, off)
    assert res.summary["metrics"]["rmse"] == off.metrics.rmse

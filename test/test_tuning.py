"""The common tuning procedure (core/tuning.py): nested laws start at the optimum of the law
they contain, the robust objective over drawn plants, the order the searches run in."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.mismatch import scaled
from ehfls_ros.core.robustness import load_uncertainty
from ehfls_ros.core.simulator import simulate
from ehfls_ros.core.tuning import NESTED, Robust, objective_for, robust_plants, run_tuning, waves


def test_abc_without_adaptation_is_backstepping_to_the_bit():
    rig, gains, exp = load_rig("rig"), load_controllers(), load_experiment().with_duration(1.0)
    bs = gains.gains("backstepping")
    shared = {k: getattr(bs, k) for k in ("k1", "k2", "k3", "c2", "c3", "f1", "f2", "f3")}
    frozen = gains.with_gains("abc", **shared, **dict.fromkeys(NESTED["abc"][1], 0.0))
    for scenario in ("random", "step"):
        a = simulate("backstepping", scenario, rig, gains, exp, 2)
        b = simulate("abc", scenario, rig, frozen, exp, 2)
        np.testing.assert_array_equal(a.trace["command"], b.trace["command"])


def test_the_searches_run_contained_law_first():
    assert waves(["pid_vf", "backstepping", "abc", "nafbc"]) == [["backstepping", "pid_vf"],
                                                                ["abc"], ["nafbc"]]
    assert waves(["nafbc", "pid_vf"]) == [["nafbc", "pid_vf"]]  # nothing to start from


def test_a_nested_law_is_never_worse_than_the_law_it_contains_at_the_tuning_point(tmp_path):
    results = run_tuning(load_rig("rig"), load_controllers(), load_experiment(),
                         ["backstepping", "abc"], budget=140, duration=0.3,
                         out=tmp_path / "gains.yaml", report=tmp_path / "report.json", jobs=1)
    bs, abc = results
    assert abc.history[0] == bs.best_objective  # its first evaluation: backstepping's optimum
    assert abc.best_objective <= bs.best_objective
    assert abc.evaluations == bs.evaluations == 140  # the same budget, the nested start in it
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["procedure"]["nested"] == {"abc": "backstepping"}


def test_the_robust_objective_is_the_statistic_over_its_drawn_plants():
    rig, gains, exp = load_rig("rig"), load_controllers(), load_experiment().with_duration(0.3)
    robust = robust_plants(load_uncertainty(), 3, "mean")
    assert robust.plants == robust_plants(load_uncertainty(), 3, "p90").plants  # the tuning seed
    values = {"kp": 2e-5, "ki": 1e-4, "kd": 1e-8, "kvf": 10.0, "krf": 1e-6}
    f = objective_for("pid_vf", rig, gains, exp, model=rig, robust=robust)
    each = [objective_for("pid_vf", scaled(rig, p), gains, exp, model=rig)(values) for p in robust.plants]
    assert f(values) == pytest.approx(float(np.mean(each)), rel=1e-12)
    p90 = objective_for("pid_vf", rig, gains, exp, model=rig, robust=Robust(robust.plants, "p90"))
    assert p90(values) == pytest.approx(float(np.quantile(each, 0.9)), rel=1e-12)
    with pytest.raises(ConfigError, match="mean or p90"):
        Robust(robust.plants, "worst")


def test_searches_sharing_a_pool_find_what_they_find_one_after_the_other(tmp_path):
    # the same objective values, evaluation by evaluation, robust and nested (abc waits for
    # backstepping's optimum; pid_vf runs beside them), from threads on two worker processes
    args = (load_rig("rig"), load_controllers(), load_experiment(), ["pid_vf", "backstepping", "abc"])
    robust = robust_plants(load_uncertainty(), 2, "mean")
    runs = {jobs: run_tuning(*args, budget=130, duration=0.2, out=tmp_path / f"g{jobs}.yaml",
                             report=tmp_path / f"r{jobs}.json", jobs=jobs, robust=robust)
            for jobs in (1, 2)}
    for one, pooled in zip(runs[1], runs[2], strict=True):
        assert one.algorithm == pooled.algorithm
        assert one.history == pooled.history and len(one.history) == 130
        assert one.best_gains == pooled.best_gains
    assert runs[2][2].history[0] == runs[2][1].best_objective  # abc from backstepping's optimum


def test_a_failed_search_ends_the_others_and_is_what_the_tuning_raises(tmp_path, monkeypatch):
    import ehfls_ros.core.tuning as tuning

    real = tuning.tune

    def tune(algorithm, *args, **kw):
        if algorithm == "pid_vf":
            raise ValueError("pid_vf: a bad plant")
        return real(algorithm, *args, **kw)

    monkeypatch.setattr(tuning, "tune", tune)
    with pytest.raises(ValueError, match="pid_vf: a bad plant"):
        run_tuning(load_rig("rig"), load_controllers(), load_experiment(), ["pid_vf", "backstepping"],
                   budget=100_000, duration=0.2, out=tmp_path / "g.yaml", report=tmp_path / "r.json",
                   jobs=2)  # backstepping's 100000 evaluations would take an hour
    assert not (tmp_path / "r.json").exists()

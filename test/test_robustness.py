"""Monte-Carlo robustness studies (core/robustness.py) and the holdout scenarios
(core/scenarios.py): paired draws, the same numbers for any number of local jobs and on a
real Dask cluster, exact statistics, and scenarios the tuning never sees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.robustness import (
    Distribution,
    Uncertainty,
    bootstrap_ci,
    cases,
    load_uncertainty,
    run_study,
    spearman,
    summarize,
)
from ehfls_ros.core.scenarios import load_holdouts, resolve

SMALL = dict(algorithms=["pid_vf", "backstepping"], scenarios=["step", "sine_25hz"], draws=3)


def _study(**kw):
    args = {**SMALL, **kw}
    return run_study(args["algorithms"], args["scenarios"], args["draws"], load_uncertainty(),
                     load_rig("rig"), load_controllers(), load_experiment().with_duration(0.6),
                     seed=11, jobs=kw.get("jobs", 1), scheduler=kw.get("scheduler"))


def test_every_law_and_scenario_runs_on_the_same_drawn_plants():
    u = load_uncertainty()
    work = cases(["a", "b", "c"], ["random", "step"], u, 5, seed=7)
    assert len(work) == 3 * 2 * 5
    by_draw: dict[int, list] = {}
    for _algorithm, _scenario, draw, factors, seed in work:
        by_draw.setdefault(draw, []).append((factors, seed))
    for draw, seen in by_draw.items():
        assert all(s == seen[0] for s in seen), draw  # the same factors and plant seed
        assert seen[0][1] == 7 + draw
    # draw i depends on (seed, i) only: the same in a study of 5 draws and one of 50
    assert cases(["a"], ["step"], u, 50, seed=7)[3][3] == by_draw[3][0][0]
    assert u.draw(7, 3) != u.draw(8, 3)


def test_a_drawn_factor_stays_in_its_bounds_and_a_bad_distribution_is_named():
    rng = np.random.default_rng(0)
    d = Distribution("leakage", "lognormal", 1.0, 4.0, mean=1.5, std=0.5)
    xs = [d.draw(rng) for _ in range(2000)]
    assert min(xs) >= 1.0 and max(xs) <= 4.0
    assert 1.3 < float(np.median(xs)) < 1.7
    with pytest.raises(ConfigError, match="distribution must be one of uniform"):
        Distribution("mass", "beta", 0.9, 1.1)
    with pytest.raises(ConfigError, match=r"low .* must be below high"):
        Distribution("mass", "uniform", 1.1, 0.9)
    with pytest.raises(ConfigError, match="needs std > 0"):
        Distribution("mass", "normal", 0.9, 1.1)
    with pytest.raises(ConfigError, match="unknown parameter"):
        Distribution("beta", "uniform", 0.9, 1.1)
    with pytest.raises(ConfigError, match="each parameter once"):
        Uncertainty((Distribution("mass", "uniform", 0.9, 1.1),) * 2)


def test_a_delay_is_drawn_in_whole_samples_both_bounds_included():
    rng = np.random.default_rng(0)
    d = Distribution("command_delay", "uniform", 0, 2)
    xs = [d.draw(rng) for _ in range(600)]
    assert set(xs) == {0.0, 1.0, 2.0} and all(170 < xs.count(v) < 230 for v in (0.0, 1.0, 2.0))
    with pytest.raises(ConfigError, match="a number of samples is drawn uniform"):
        Distribution("command_delay", "normal", 0, 2, mean=1.0, std=0.5)
    with pytest.raises(ConfigError, match=r"command_delay 12(\.0)? outside 0-10"):
        Distribution("command_delay", "uniform", 0, 12)
    drift = Distribution("bulk_modulus_drift", "uniform", 0.0, 0.3)
    assert all(0.0 <= drift.draw(rng) <= 0.3 for _ in range(100))


def test_the_runs_are_grouped_by_a_whole_sample_setting_exactly():
    rows = [{"algorithm": "a", "scenario": "s", "draw": i, "rmse": rmse, "peak_error": 0.0,
             "factors": {"command_delay": float(n), "mass": 1.0}, "limit_hit": False,
             "diverged": div}
            for i, (n, rmse, div) in enumerate([(0, 100.0, False), (0, 300.0, False),
                                                (1, 500.0, True), (2, math.inf, True)])]
    by = summarize(rows, ["command_delay", "mass"], seed=0)["by_setting"]
    assert list(by) == ["command_delay"]  # a factor is not grouped
    assert by["command_delay"]["s"]["a"] == {
        "0": {"runs": 2, "rmse_median": 200.0, "diverged_fraction": 0.0},
        "1": {"runs": 1, "rmse_median": 500.0, "diverged_fraction": 1.0},
        "2": {"runs": 1, "rmse_median": pytest.approx(math.nan, nan_ok=True),
              "diverged_fraction": 1.0}}


def test_the_statistics_are_exact_on_known_outcomes():
    rows = []
    for draw, (a, b, factor) in enumerate([(100.0, 90.0, 0.5), (200.0, 150.0, 0.7),
                                           (300.0, 330.0, 0.9), (400.0, 380.0, 1.1)]):
        rows.append({"algorithm": "a", "scenario": "s", "draw": draw, "factors": {"mass": factor},
                     "rmse": a, "peak_error": 2 * a, "limit_hit": draw == 3, "diverged": False})
        rows.append({"algorithm": "b", "scenario": "s", "draw": draw, "factors": {"mass": factor},
                     "rmse": b, "peak_error": 2 * b, "limit_hit": False, "diverged": draw == 0})
    s = summarize(rows, ["mass"], seed=0)
    pa = s["per"]["s"]["a"]
    assert pa["rmse"] == {"median": 250.0, "p90": pytest.approx(370.0), "worst": 400.0}
    assert pa["peak_error"]["worst"] == 800.0
    assert pa["limit_fraction"] == 0.25 and s["per"]["s"]["b"]["diverged_fraction"] == 0.25
    assert pa["sensitivity"]["mass"] == pytest.approx(1.0)  # rmse rises with the factor
    (d,) = s["paired"]
    assert (d["a"], d["b"], d["draws"]) == ("a", "b", 4)
    assert d["mean_difference"] == pytest.approx((10 + 50 - 30 + 20) / 4)
    assert d["median_difference"] == pytest.approx(15.0)
    assert d["a_better_fraction"] == 0.25
    lo, hi = d["ci"]
    assert lo <= d["mean_difference"] <= hi
    # medians 250 and 240 (a: 100 200 300 400, b: 90 150 330 380): not the median difference
    assert d["difference_of_medians"] == pytest.approx(10.0) and d["non_finite_draws"] == 0
    mlo, mhi = d["difference_of_medians_ci"]
    assert mlo <= 10.0 <= mhi and mlo < mhi
    assert summarize(rows, ["mass"], seed=0) == s  # the bootstrap is seeded


def test_the_difference_of_medians_interval_is_paired_and_covers_a_known_shift():
    """b = a + 20 on every draw: every paired resample's medians differ by exactly 20; and
    for independent normal samples with medians 0 and 5 the 95 % interval covers 5 in about
    95 of 100 repetitions."""
    from ehfls_ros.core.robustness import bootstrap_median_difference_ci

    a = np.random.default_rng(1).normal(500.0, 50.0, 40)
    assert bootstrap_median_difference_ci(a + 20.0, a, 0) == pytest.approx((20.0, 20.0))
    rng = np.random.default_rng(4)
    covered = sum(lo <= 5.0 <= hi for lo, hi in (
        bootstrap_median_difference_ci(rng.normal(5.0, 2.0, 60), rng.normal(0.0, 2.0, 60), k)
        for k in range(100)))
    assert 88 <= covered <= 100, covered


def test_bootstrap_interval_covers_a_known_mean_and_spearman_ranks():
    rng = np.random.default_rng(3)
    covered = sum(lo <= 5.0 <= hi for lo, hi in
                  (bootstrap_ci(rng.normal(5.0, 2.0, 60), seed=i) for i in range(200)))
    assert 180 <= covered <= 200  # a 95 % interval: about 190 of 200
    x = np.arange(10.0)
    assert spearman(x, x**3) == pytest.approx(1.0)
    assert spearman(x, -x) == pytest.approx(-1.0)
    assert math.isnan(spearman(np.ones(5), x[:5]))


def test_a_study_gives_the_same_numbers_with_one_and_two_jobs():
    one, two = _study(jobs=1), _study(jobs=2)
    assert one.outcomes == two.outcomes
    assert one.summary == two.summary
    assert len(one.outcomes) == 2 * 2 * 3
    assert all(math.isfinite(o["rmse"]) for o in one.outcomes)


def test_a_study_on_a_dask_cluster_gives_the_local_numbers():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, scheduler_port=0) as cluster:
        remote = _study(scheduler=cluster.scheduler_address)
    local = _study(jobs=1)
    assert remote.outcomes == local.outcomes
    assert remote.summary == local.summary
    assert remote.executor.startswith("dask tcp://")


def test_holdout_scenarios_vary_the_paper_experiment_and_the_tuning_never_runs_them(monkeypatch):
    import ehfls_ros.core.tuning as tuning

    base = load_experiment()
    holdouts = load_holdouts()
    assert {"sine_8hz", "sine_25hz", "chirp", "step_1hz_1mm", "random_20hz"} <= set(holdouts)
    exp, kind = resolve("chirp", base)
    assert (kind, exp.reference.kind, exp.random) == ("random", "chirp", base.random)
    exp, kind = resolve("step_1hz_1mm", base)
    assert (kind, exp.step.step_frequency, exp.step.amplitude) == ("step", 1.0, 1e-3)
    assert exp.reference == base.reference
    seen = []

    def recording(algorithm, scenario, rig, gains, experiment, seed, model=None):
        seen.append((scenario, experiment.reference, experiment.random, experiment.step))
        raise ConfigError("stop")  # the objective's first evaluation is enough

    monkeypatch.setattr(tuning, "simulate", recording)
    f = tuning.objective_for("pid_vf", load_rig("rig"), load_controllers(), base)
    with pytest.raises(ConfigError):
        f({n: math.sqrt(lo * hi) for n, (lo, hi) in tuning.space_of("pid_vf").items()})
    assert seen == [("random", base.reference, base.random, base.step)]


@pytest.mark.parametrize("args, message", [
    (["--draws", "0"], "--draws must be at least 1, got 0"),
    (["--scenarios", "sine_9hz"], "scenario must be one of random, step, none, identify, sine_8hz"),
    (["--uncertainty", "/nonexistent.yaml"], "/nonexistent.yaml: cannot read"),
    (["--jobs", "0"], "--jobs must be at least 1"),
])
def test_a_bad_study_is_one_line_and_exit_2(tmp_path, args, message):
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "ehfls_ros", "robustness", "--draws", "2",
                        "--out", str(tmp_path), *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and message in p.stderr, p.stderr


def test_a_study_worker_runs_numpy_s_blas_on_one_thread():
    """The pools' initializer (one_blas_thread): in a fresh process, BLAS on one thread."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    code = ("import json, numpy, threadpoolctl\n"
            "from ehfls_ros.core.robustness import one_blas_thread\n"
            "def blas(): return [p['num_threads'] for p in threadpoolctl.threadpool_info()"
            " if p['user_api'] == 'blas']\n"
            "before = blas(); one_blas_thread(); print(json.dumps([before, blas()]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(root)}, timeout=60, check=True)
    before, after = json.loads(out.stdout)
    assert before and after == [1] * len(before), (before, after)
    if (os.cpu_count() or 1) > 1 and "OPENBLAS_NUM_THREADS" not in os.environ:
        assert max(before) > 1, before  # it changed something

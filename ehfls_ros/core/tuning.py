"""One tuning procedure and budget for every controller (docs/tuning.md).

Objective: the mean RMSE of the ``random`` and ``step`` scenarios on the ``rig`` preset, over
a short run with a seed reserved for tuning (never used for evaluation). Search, in log10 of
each tuned gain inside a box: ``sobol_points`` scrambled quasi-random points (the schema's
start point first), then Nelder-Mead from each of the three best, sharing the rest of the
budget equally.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from . import laws
from .config import ControllerConfig, ExperimentParams
from .errors import ConfigError
from .params import RigParams
from .schema import from_mapping, to_mapping
from .simulator import simulate

TUNING_SEED = 1000
PENALTY = 3e4  # N: any run worse than this (unstable, saturated) counts as this

def space_of(algorithm: str) -> dict[str, tuple[float, float]]:
    """The gains ``algorithm`` is tuned over and their boxes (its LawSpec's tuning_space)."""
    space = dict(laws.law(algorithm).tuning_space)
    if not space:
        raise ConfigError(f"algorithm {algorithm!r} declares no tuning_space: nothing to tune")
    return space


@dataclass
class TuningResult:
    algorithm: str
    best_gains: dict[str, float]
    best_objective: float
    start_objective: float
    evaluations: int
    seconds: float
    history: list[float]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def objective_for(algorithm: str, rig: RigParams, base: ControllerConfig,
                  experiment: ExperimentParams, seed: int = TUNING_SEED,
                  model: RigParams | None = None) -> Callable[[dict[str, float]], float]:
    """Mean RMSE over both scenarios on the plant ``rig`` (the controller built from
    ``model``, default the plant itself)."""
    def objective(values: dict[str, float]) -> float:
        try:
            cfg = base.with_gains(algorithm, **values)
        except ConfigError:  # a value outside the schema is simply infeasible
            return PENALTY
        total = 0.0
        for scenario in ("random", "step"):
            rmse = simulate(algorithm, scenario, rig, cfg, experiment, seed, model=model).metrics.rmse
            total += min(rmse, PENALTY) if math.isfinite(rmse) else PENALTY
        return total / 2.0

    return objective


def tune(algorithm: str, rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
         budget: int = 600, sobol_points: int = 128,
         progress: Callable[[str], None] | None = None,
         model: RigParams | None = None) -> TuningResult:
    space = space_of(algorithm)
    names = list(space)
    lo = np.log10([space[n][0] for n in names])
    hi = np.log10([space[n][1] for n in names])
    current = base.gains(algorithm)
    start = np.clip(np.log10([max(getattr(current, n), 1e-300) for n in names]), lo, hi)
    f = objective_for(algorithm, rig, base, experiment, model=model)
    history: list[float] = []
    t0 = time.perf_counter()

    def evaluate(logx: np.ndarray) -> float:
        logx = np.clip(logx, lo, hi)
        value = f({n: float(10.0**v) for n, v in zip(names, logx)})
        history.append(value)
        if progress and len(history) % 10 == 0:
            progress(f"{algorithm}: {len(history)}/{budget} evaluations, best {min(history):.1f} N")
        return value

    points = [start]
    # the first points of a 2^m Sobol' sequence (the start point takes the place of one)
    m = max(1, math.ceil(math.log2(sobol_points)))
    sobol = qmc.Sobol(d=len(names), scramble=True, seed=0).random_base2(m)[: sobol_points - 1]
    points += list(lo + sobol * (hi - lo))
    values = [evaluate(p) for p in points]
    order = np.argsort(values)
    best_value, best_x = float(values[order[0]]), points[int(order[0])]
    # Nelder-Mead from each of the best `starts` points in turn, restarting from the best
    # found when a search converges early, until the budget is spent: every controller
    # gets exactly the same number of objective evaluations
    starts = [points[int(i)] for i in order[:3]]
    for i, x0 in enumerate(starts):
        share = (budget - len(history)) // (len(starts) - i)
        stop_at = len(history) + share
        x = x0
        while len(history) < stop_at:
            simplex = [x] + [x + 0.3 * np.eye(len(names))[j] for j in range(len(names))]
            res = minimize(evaluate, x, method="Nelder-Mead",
                           options={"maxfev": stop_at - len(history),
                                    "initial_simplex": np.array(simplex),
                                    "xatol": 1e-3, "fatol": 0.1})
            x = np.clip(res.x, lo, hi)
            if float(res.fun) < best_value:
                best_value, best_x = float(res.fun), x
    return TuningResult(
        algorithm=algorithm,
        best_gains={n: float(10.0**v) for n, v in zip(names, best_x)},
        best_objective=float(best_value),
        start_objective=float(values[0]),
        evaluations=len(history),
        seconds=time.perf_counter() - t0,
        history=history,
    )


Job = tuple[str, dict[str, Any], dict[str, Any], dict[str, Any], int, dict[str, Any]]


def _job(algorithm: str, rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
         budget: int, model: RigParams) -> Job:
    """A tuning job as plain data: the compiled core's frozen dataclasses do not pickle."""
    return (algorithm, to_mapping(rig), base.to_mapping(), to_mapping(experiment), budget,
            to_mapping(model))


def _tune_one(job: Job) -> TuningResult:
    algorithm, rig_map, gains_map, exp_map, budget, model_map = job
    rig = from_mapping(RigParams, rig_map, "rig")
    model = from_mapping(RigParams, model_map, "model")
    base = ControllerConfig({name: from_mapping(laws.law(name).gains, section, name)
                             for name, section in gains_map.items()})
    experiment = from_mapping(ExperimentParams, exp_map, "experiment")
    return tune(algorithm, rig, base, experiment, budget,
                progress=lambda m: print(m, flush=True), model=model)


def run_tuning(rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
               algorithms: list[str], budget: int, duration: float, out: Any, report: Any,
               jobs: int = 2, model: RigParams | None = None) -> list[TuningResult]:
    """Tune ``algorithms`` (in parallel processes) on the plant ``rig`` with the controllers
    built from ``model`` (default: the plant), write the gains YAML and a JSON report."""
    import json
    from concurrent.futures import ProcessPoolExecutor

    import yaml

    exp = experiment.with_duration(duration)
    work = [_job(a, rig, base, exp, budget, model if model is not None else rig) for a in algorithms]
    # the largest search (most gains: the slowest laws here) first, so the workers finish
    # together
    work.sort(key=lambda w: -len(space_of(w[0])))
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        results = list(pool.map(_tune_one, work))
    cfg = base
    for r in results:
        cfg = cfg.with_gains(r.algorithm, **r.best_gains)
    header = (
        "# Controller gains, SI units (see the schema in ehfls_ros/core/controllers.py).\n"
        "# Written by `ehfls tune` (docs/tuning.md): every controller tuned by the same procedure\n"
        f"# and budget ({budget} evaluations of {duration:g} s random + step runs on the rig preset,\n"
        f"# tuning seed {TUNING_SEED}). Table 2 mapping: docs/controllers.md.\n"
    )
    out.write_text(header + yaml.safe_dump(cfg.to_mapping(), sort_keys=False))
    report.write_text(json.dumps({
        "procedure": {"budget": budget, "duration": duration, "seed": TUNING_SEED,
                      "objective": "mean RMSE (N) of random and step on the rig preset",
                      "search": ("128 scrambled Sobol points in a log10 box (start point first), then "
                   "Nelder-Mead from the best three, restarted until the budget is spent")},
        "results": [r.as_dict() for r in results],
    }, indent=1) + "\n")
    for r in results:
        print(f"{r.algorithm}: {r.start_objective:.1f} N -> {r.best_objective:.1f} N "
              f"in {r.evaluations} evaluations, {r.seconds:.0f} s")
    return results

"""One tuning procedure and budget for every controller (docs/tuning.md).

Objective: the mean RMSE of the ``random`` and ``step`` scenarios on the ``rig`` preset, over
a short run with a seed reserved for tuning (never used for evaluation). Search, in log10 of
each tuned gain inside a box: ``sobol_points`` scrambled quasi-random points (the schema's
start point first), then Nelder-Mead from each of the three best, sharing the rest of the
budget equally.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import pickle
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from . import laws
from .config import ControllerConfig, ExperimentParams
from .errors import ConfigError
from .mismatch import scaled
from .params import RigParams
from .robustness import Uncertainty, connect, one_blas_thread
from .scenarios import PAPER
from .schema import from_mapping, to_mapping
from .simulator import simulate

TUNING_SEED = 1000
PENALTY = 3e4  # N: any run worse than this (unstable, saturated) counts as this
ROBUST_STATISTICS = ("mean", "p90")
# the nested laws: a law and the law it contains with these gains at zero (ABC with no
# adaptation is backstepping, to the bit; NAFBC with no fuzzy adaptation is ABC with its
# fuzzy terms frozen at their start; abc_beta with theta_6 fixed is ABC with theta_4 fixed).
# Its search starts at the contained law's optimum.
NESTED = {"abc": ("backstepping", ("rate_theta2", "rate_theta4", "rate_theta5")),
          "nafbc": ("abc", ("rate_xi1", "rate_xi2", "rate_xi3")),
          "abc_beta": ("abc", ("rate_theta6", "identification_rate"))}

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


SCENARIOS = PAPER  # the objective's, in the order their RMSEs are summed


def objective_for(algorithm: str, rig: RigParams, base: ControllerConfig,
                  experiment: ExperimentParams, seed: int = TUNING_SEED,
                  model: RigParams | None = None, robust: Robust | None = None,
                  pool: Executor | None = None) -> Callable[[dict[str, float]], float]:
    """Mean RMSE over both scenarios on the plant ``rig`` (the controller built from
    ``model``, default the plant itself); with ``robust``, that figure's mean or p90 over
    its drawn plants around ``model`` instead (of the plant's load side, ``rig.plant_model``).
    ``pool``: an evaluation's runs (plants x scenarios) on its worker processes, shared by
    the searches that run at once; the same runs, summed in the same order: the same value
    to the bit."""
    plants = [rig] if robust is None else [
        scaled(model if model is not None else rig, f).with_plant_model(rig.plant_model)
        for f in robust.plants]
    context = None if pool is None else _Context.of(plants, model, experiment, base, seed)

    def objective(values: dict[str, float]) -> float:
        try:
            cfg = base.with_gains(algorithm, **values)
        except ConfigError:  # a value outside the schema is simply infeasible
            return PENALTY
        if pool is None or context is None:
            rmses = [simulate(algorithm, scenario, plant, cfg, experiment, seed,
                              model=model).metrics.rmse
                     for plant in plants for scenario in SCENARIOS]
        else:
            futures = [pool.submit(_run_one, context.key, context.blob, algorithm, values, i,
                                   scenario)
                       for i in range(len(plants)) for scenario in SCENARIOS]
            rmses = [f.result() for f in futures]
        per_plant = []
        for i in range(len(plants)):
            total = 0.0
            for rmse in rmses[i * len(SCENARIOS):(i + 1) * len(SCENARIOS)]:
                total += min(rmse, PENALTY) if math.isfinite(rmse) else PENALTY
            per_plant.append(total / 2.0)
        if robust is None:
            return per_plant[0]
        return robust.aggregate(per_plant)

    return objective


@dataclass(frozen=True)
class _Context:
    """What every run of one objective shares, as plain data for the pool's workers (the
    compiled core's dataclasses do not pickle): pickled once, sent with each run, rebuilt
    once per worker."""

    key: str
    blob: bytes

    _made = itertools.count()

    @classmethod
    def of(cls, plants: list[RigParams], model: RigParams | None,
           experiment: ExperimentParams, base: ControllerConfig, seed: int) -> _Context:
        payload = ([to_mapping(p) for p in plants],
                   None if model is None else to_mapping(model), to_mapping(experiment),
                   base.to_mapping(), seed)
        return cls(f"{os.getpid()}-{next(cls._made)}", pickle.dumps(payload))


# a worker's rebuilt contexts: plants, model, experiment, gains, seed (the newest few)
_BUILT: dict[str, tuple[list[RigParams], RigParams | None, ExperimentParams,
                        ControllerConfig, int]] = {}
_BUILT_KEPT = 16


def _run_one(key: str, blob: bytes, algorithm: str, values: dict[str, float], plant: int,
             scenario: str) -> float:
    """One run of an objective in a pool's worker: its RMSE (N)."""
    built = _BUILT.get(key)
    if built is None:
        plants, model, experiment, gains, seed = pickle.loads(blob)
        built = _BUILT[key] = (
            [from_mapping(RigParams, p, "plant") for p in plants],
            None if model is None else from_mapping(RigParams, model, "model"),
            from_mapping(ExperimentParams, experiment, "experiment"),
            ControllerConfig.from_mapping(gains),
            seed)
        while len(_BUILT) > _BUILT_KEPT:
            _BUILT.pop(next(iter(_BUILT)))
    rigs, model_rig, exp, base, run_seed = built
    cfg = base.with_gains(algorithm, **values)
    return float(simulate(algorithm, scenario, rigs[plant], cfg, exp, run_seed,
                          model=model_rig).metrics.rmse)


@dataclass(frozen=True)
class Robust:
    """A robust objective: the tuning figure over ``plants`` (factor sets drawn with the
    tuning seed, never those of an evaluation study), aggregated by ``statistic``."""

    plants: tuple[dict[str, float], ...]
    statistic: str = "mean"  # "mean" or "p90"

    def __post_init__(self) -> None:
        if self.statistic not in ROBUST_STATISTICS:
            raise ConfigError(f"--robust-statistic must be mean or p90, got {self.statistic!r}")
        if not self.plants:
            raise ConfigError("--robust needs at least one plant")

    def aggregate(self, values: list[float]) -> float:
        if self.statistic == "mean":
            return float(np.mean(values))
        return float(np.quantile(values, 0.9))


def objective_text(preset: str, plant_model: str, robust: Robust | None) -> str:
    """What a tuning minimised, as its report and gains file say it."""
    return (f"mean RMSE (N) of random and step on the {preset} preset, {plant_model} plant"
            + ("" if robust is None else
               f", {robust.statistic} over {len(robust.plants)} drawn plants"))


def gains_header(budget: int, duration: float, preset: str, plant_model: str,
                 robust: Robust | None) -> str:
    """The comment a tuned gains file starts with: how its gains were found."""
    return ("# Controller gains, SI units (see the schema in ehfls_ros/core/controllers.py).\n"
            "# Written by `ehfls tune` (docs/tuning.md): every controller tuned by the same "
            f"procedure\n# and budget ({budget} evaluations of {duration:g} s runs, tuning seed "
            f"{TUNING_SEED}); objective:\n# {objective_text(preset, plant_model, robust)}.\n"
            "# Table 2 mapping: docs/controllers.md.\n")


def robust_plants(uncertainty: Uncertainty, count: int, statistic: str = "mean") -> Robust:
    """``count`` plants of ``uncertainty`` drawn with the tuning seed."""
    return Robust(tuple(uncertainty.draw(TUNING_SEED, i) for i in range(count)), statistic)


def tune(algorithm: str, rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
         budget: int = 600, sobol_points: int = 128,
         progress: Callable[[str], None] | None = None,
         model: RigParams | None = None, robust: Robust | None = None,
         nested_start: dict[str, float] | None = None,
         pool: Executor | None = None) -> TuningResult:
    """Tune ``algorithm``'s gains: ``budget`` objective evaluations. ``nested_start``: the
    optimum of the law it contains, its extra gains at zero; evaluated first (counted in the
    budget), and a Nelder-Mead start, so the result is never worse than it. ``pool``: where
    the objective's runs go (objective_for)."""
    space = space_of(algorithm)
    names = list(space)
    lo = np.log10([space[n][0] for n in names])
    hi = np.log10([space[n][1] for n in names])
    current = base.gains(algorithm)
    start = np.clip(np.log10([max(getattr(current, n), 1e-300) for n in names]), lo, hi)
    f = objective_for(algorithm, rig, base, experiment, model=model, robust=robust, pool=pool)
    history: list[float] = []
    t0 = time.perf_counter()

    def record(value: float) -> float:
        history.append(value)
        if progress and len(history) % 10 == 0:
            progress(f"{algorithm}: {len(history)}/{budget} evaluations, best {min(history):.1f} N")
        return value

    nested_value = math.inf
    if nested_start is not None:  # exactly the contained law's optimum (zeros outside the box)
        nested_value = record(f({n: float(nested_start[n]) for n in names}))

    def evaluate(logx: np.ndarray) -> float:
        logx = np.clip(logx, lo, hi)
        return record(f({n: float(10.0**v) for n, v in zip(names, logx)}))

    points = [start]
    # the first points of a 2^m Sobol' sequence (the start point takes the place of one)
    m = max(1, math.ceil(math.log2(sobol_points)))
    sobol = qmc.Sobol(d=len(names), scramble=True, seed=0).random_base2(m)[: sobol_points - 1]
    points += list(lo + sobol * (hi - lo))
    if nested_start is not None:  # the nested optimum, its zeros at the box's floor
        points.insert(1, np.clip(np.log10([max(nested_start[n], 1e-300) for n in names]), lo, hi))
        points.pop()
    values = [evaluate(p) for p in points]
    order = np.argsort(values)
    best_value, best_x = float(values[order[0]]), points[int(order[0])]
    # Nelder-Mead from each of the best `starts` points in turn (the nested optimum first,
    # where there is one), restarting from the best found when a search converges early,
    # until the budget is spent: every controller gets exactly the same number of objective
    # evaluations
    starts = [points[int(i)] for i in order[:3]]
    if nested_start is not None:
        starts = [points[1], *[points[int(i)] for i in order if int(i) != 1][:2]]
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
    best_gains = {n: float(10.0**v) for n, v in zip(names, best_x)}
    if nested_start is not None and nested_value <= best_value:
        best_value, best_gains = nested_value, {n: float(nested_start[n]) for n in names}
    return TuningResult(
        algorithm=algorithm,
        best_gains=best_gains,
        best_objective=float(best_value),
        start_objective=float(values[0]),
        evaluations=len(history),
        seconds=time.perf_counter() - t0,
        history=history,
    )


Job = dict[str, Any]  # plain data: the compiled core's frozen dataclasses do not pickle


def _job(algorithm: str, rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
         budget: int, model: RigParams, robust: Robust | None,
         nested_start: dict[str, float] | None) -> Job:
    return {"algorithm": algorithm, "rig": to_mapping(rig), "gains": base.to_mapping(),
            "experiment": to_mapping(experiment), "budget": budget, "model": to_mapping(model),
            "robust": None if robust is None else [list(robust.plants), robust.statistic],
            "nested_start": nested_start}


def _tune_one(job: Job) -> TuningResult:
    base = ControllerConfig.from_mapping(job["gains"])
    robust = None if job["robust"] is None else Robust(tuple(job["robust"][0]), job["robust"][1])
    return tune(job["algorithm"], from_mapping(RigParams, job["rig"], "rig"), base,
                from_mapping(ExperimentParams, job["experiment"], "experiment"), job["budget"],
                progress=lambda m: print(m, flush=True),
                model=from_mapping(RigParams, job["model"], "model"), robust=robust,
                nested_start=job["nested_start"])


def waves(algorithms: list[str]) -> list[list[str]]:
    """The laws in the order their searches can run: a nested law after the law it contains
    (where both are tuned), the largest searches first within a wave."""
    left, out = list(algorithms), []
    while left:  # ready: the laws whose contained law is not waiting to be tuned
        ready = sorted((a for a in left if not (a in NESTED and NESTED[a][0] in left)),
                       key=lambda a: -len(space_of(a)))
        out.append(ready)
        left = [a for a in left if a not in ready]
    return out


def _nested(a: str, found: dict[str, TuningResult]) -> dict[str, float] | None:
    """The start of a nested law: the contained law's optimum, its extra gains at zero."""
    if a not in NESTED or NESTED[a][0] not in found:
        return None
    inner, extra = NESTED[a]
    return {**found[inner].best_gains, **dict.fromkeys(extra, 0.0)}


def _on_dask(scheduler: str, rig: RigParams, base: ControllerConfig, exp: ExperimentParams,
             algorithms: list[str], budget: int, model: RigParams, robust: Robust | None
             ) -> dict[str, TuningResult]:
    """The searches on the Dask cluster at ``scheduler`` (the executor of
    core/robustness.py), a wave at a time, each search on one worker."""
    found: dict[str, TuningResult] = {}
    with connect(scheduler) as client:
        for wave in waves(algorithms):
            work = [_job(a, rig, base, exp, budget, model, robust, _nested(a, found))
                    for a in wave]
            for r in client.gather(client.map(_tune_one, work, pure=False)):
                found[r.algorithm] = r
    return found


def _local(jobs: int, rig: RigParams, base: ControllerConfig, exp: ExperimentParams,
           algorithms: list[str], budget: int, model: RigParams, robust: Robust | None
           ) -> dict[str, TuningResult]:
    """Every search in a thread of this process, each starting when the law it contains is
    tuned; their runs on one pool of ``jobs`` worker processes, so that the cores stay busy
    while a nested law waits or runs alone (with a process a search, a nested law alone
    leaves a core idle: a third of ``--robust 8``). ``jobs`` 1: the searches one after the
    other, here."""
    def progress(m: str) -> None:
        print(m, flush=True)

    order = [a for wave in waves(algorithms) for a in wave]  # a contained law first
    if jobs <= 1:
        found: dict[str, TuningResult] = {}
        for a in order:
            found[a] = tune(a, rig, base, exp, budget, progress=progress, model=model,
                            robust=robust, nested_start=_nested(a, found))
        return found
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    searches: dict[str, Future[TuningResult]] = {}
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"),
                             initializer=one_blas_thread) as pool:
        # fork's workers all start at the first submission: here, before any search thread
        pool.submit(int).result()

        failed: list[BaseException] = []

        def search(a: str) -> TuningResult:
            try:
                done = {}
                if a in NESTED and NESTED[a][0] in searches:
                    done[NESTED[a][0]] = searches[NESTED[a][0]].result()
                return tune(a, rig, base, exp, budget, progress=progress, model=model,
                            robust=robust, nested_start=_nested(a, done), pool=pool)
            except BaseException as exc:
                # the other searches end at their next evaluation (the pool takes no more)
                failed.append(exc)
                pool.shutdown(wait=False, cancel_futures=True)
                raise

        with ThreadPoolExecutor(max_workers=len(order)) as threads:
            for a in order:
                searches[a] = threads.submit(search, a)
        if failed:
            raise failed[0]
        return {a: f.result() for a, f in searches.items()}


def run_tuning(rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
               algorithms: list[str], budget: int, duration: float, out: Any, report: Any,
               jobs: int = 2, model: RigParams | None = None, robust: Robust | None = None,
               scheduler: str | None = None) -> list[TuningResult]:
    """Tune ``algorithms`` on the plant ``rig`` with the controllers built from ``model``
    (default: the plant), nested laws starting at the optimum of the law they contain; write
    the gains YAML and a JSON report."""
    import json

    import yaml

    exp = experiment.with_duration(duration)
    design = model if model is not None else rig
    if scheduler:
        found = _on_dask(scheduler, rig, base, exp, list(algorithms), budget, design, robust)
    else:
        found = _local(jobs, rig, base, exp, list(algorithms), budget, design, robust)
    results = [found[a] for a in algorithms]
    cfg = base
    for r in results:
        cfg = cfg.with_gains(r.algorithm, **r.best_gains)
    out.write_text(gains_header(budget, duration, rig.preset, rig.plant_model, robust)
                   + yaml.safe_dump(cfg.to_mapping(), sort_keys=False))
    report.write_text(json.dumps({
        "procedure": {"budget": budget, "duration": duration, "seed": TUNING_SEED,
                      "objective": objective_text(rig.preset, rig.plant_model, robust),
                      "plant_model": rig.plant_model,
                      "robust_plants": [] if robust is None else [dict(p) for p in robust.plants],
                      "nested": {a: NESTED[a][0] for a in algorithms if a in NESTED
                                 and NESTED[a][0] in algorithms},
                      "search": ("128 scrambled Sobol points in a log10 box (start point first), then "
                   "Nelder-Mead from the best three, restarted until the budget is spent")},
        "results": [r.as_dict() for r in results],
    }, indent=1) + "\n")
    for r in results:
        print(f"{r.algorithm}: {r.start_objective:.1f} N -> {r.best_objective:.1f} N "
              f"in {r.evaluations} evaluations, {r.seconds:.0f} s")
    return results

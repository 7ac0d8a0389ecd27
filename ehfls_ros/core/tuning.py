"""One tuning procedure and budget for every controller (docs/tuning.md).

Objective: the mean RMSE of the ``random`` and ``step`` scenarios on the ``rig`` preset, over
a short run with a seed reserved for tuning (never used for evaluation). Search, in log10 of
each tuned gain inside a box: ``sobol`` scrambled quasi-random points (the config's current
gains first), then Nelder-Mead from the best point for the rest of the budget.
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

from .config import ControllerConfig, ExperimentParams
from .params import RigParams
from .simulator import simulate

TUNING_SEED = 1000
PENALTY = 3e4  # N: any run worse than this (unstable, saturated) counts as this

_STRUCTURE = {
    "k1": (10.0, 3000.0), "k2": (10.0, 3000.0), "k3": (10.0, 3000.0),
    "c2": (1e-1, 1e7), "c3": (1e-1, 1e7),
    "f1": (1.0, 1e6), "f2": (1e2, 1e9), "f3": (1e3, 1e12),
}
_ADAPTIVE = {"gamma2": (1e-14, 1e-6), "gamma4": (1e2, 1e10), "gamma5": (1e-15, 1e-7)}
_FUZZY = {"phi1": (1e-4, 1e2), "phi2": (1e-1, 1e5), "phi3": (1e1, 1e8)}

SPACES: dict[str, dict[str, tuple[float, float]]] = {
    "pid_vf": {"kp": (1e-7, 1e-3), "ki": (1e-7, 1e-1), "kd": (1e-11, 1e-5),
               "kvf": (0.1, 300.0), "krf": (1e-8, 1e-5)},
    "backstepping": dict(_STRUCTURE),
    "abc": {**_STRUCTURE, **_ADAPTIVE},
    "nafbc": {**_STRUCTURE, **_ADAPTIVE, **_FUZZY},
}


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
                  experiment: ExperimentParams, seed: int = TUNING_SEED
                  ) -> Callable[[dict[str, float]], float]:
    def objective(values: dict[str, float]) -> float:
        try:
            gains = dataclasses.replace(base.gains(algorithm), **values)  # type: ignore[type-var]
        except Exception:  # noqa: BLE001 - a value outside the schema is simply infeasible
            return PENALTY
        cfg = dataclasses.replace(base, **{algorithm: gains})
        total = 0.0
        for scenario in ("random", "step"):
            rmse = simulate(algorithm, scenario, rig, cfg, experiment, seed).metrics.rmse
            total += min(rmse, PENALTY) if math.isfinite(rmse) else PENALTY
        return total / 2.0

    return objective


def tune(algorithm: str, rig: RigParams, base: ControllerConfig, experiment: ExperimentParams,
         budget: int = 160, sobol_points: int = 64,
         progress: Callable[[str], None] | None = None) -> TuningResult:
    space = SPACES[algorithm]
    names = list(space)
    lo = np.log10([space[n][0] for n in names])
    hi = np.log10([space[n][1] for n in names])
    current = base.gains(algorithm)
    start = np.clip(np.log10([max(getattr(current, n), 1e-300) for n in names]), lo, hi)
    f = objective_for(algorithm, rig, base, experiment)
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
    sobol = qmc.Sobol(d=len(names), scramble=True, seed=0).random(sobol_points - 1)
    points += list(lo + sobol * (hi - lo))
    values = [evaluate(p) for p in points]
    best = points[int(np.argmin(values))]
    remaining = budget - len(points)
    simplex = [best] + [best + 0.3 * np.eye(len(names))[i] for i in range(len(names))]
    res = minimize(evaluate, best, method="Nelder-Mead",
                   options={"maxfev": remaining, "initial_simplex": np.array(simplex),
                            "xatol": 1e-3, "fatol": 0.1})
    candidates = [(values[int(np.argmin(values))], best), (float(res.fun), np.clip(res.x, lo, hi))]
    best_value, best_x = min(candidates, key=lambda c: c[0])
    return TuningResult(
        algorithm=algorithm,
        best_gains={n: float(10.0**v) for n, v in zip(names, best_x)},
        best_objective=float(best_value),
        start_objective=float(values[0]),
        evaluations=len(history),
        seconds=time.perf_counter() - t0,
        history=history,
    )

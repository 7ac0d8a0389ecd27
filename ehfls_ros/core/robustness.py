"""Monte-Carlo robustness studies: every law on the same drawn plants.

An uncertainty specification (``config/uncertainty.yaml``) gives each uncertain parameter of
the plant's truth (core/mismatch.PARAMETERS) a distribution of its factor, with bounds. Draw
``i`` of a study with seed ``S`` comes from a generator seeded by ``(S, i)`` alone, so the
draws are the same for every law (paired), every scenario and any number of workers; the
run of draw ``i`` uses the plant seed ``S + i`` for its sensor noise and random profiles.
The controller's model stays nominal. Each run is a pure function of plain data
(:func:`run_case`), so local processes and a Dask cluster compute the same numbers.

The statistics are data: per law and scenario the RMSE and peak-error distribution (median,
p90, worst), the fractions that hit a limit or diverged, the paired differences between laws
with percentile-bootstrap confidence intervals, and the Spearman rank correlation of the
RMSE with each parameter's factor.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import ControllerConfig, ExperimentParams
from .errors import ConfigError
from .mismatch import SETTINGS, UNCERTAIN, check_factors, scaled
from .params import RigParams, config_dir
from .safety import CHANNELS
from .scenarios import resolve
from .schema import from_mapping, read_yaml, to_mapping

DISTRIBUTIONS = ("uniform", "normal", "lognormal")
BOOTSTRAP_RESAMPLES = 4000
CONNECT_TIMEOUT = 10.0  # s to reach a Dask scheduler
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Distribution:
    """A factor's distribution: ``uniform`` on [low, high]; ``normal`` (mean, std) or
    ``lognormal`` (median, std of its log) truncated to [low, high] (redrawn until inside)."""

    parameter: str
    kind: str
    low: float
    high: float
    mean: float = 1.0
    std: float = 0.0

    def __post_init__(self) -> None:
        where = f"uncertainty: {self.parameter}"
        if self.kind not in DISTRIBUTIONS:
            raise ConfigError(f"{where}: distribution must be one of {', '.join(DISTRIBUTIONS)}, "
                              f"got {self.kind!r}")
        check_factors({self.parameter: self.low}, where)
        check_factors({self.parameter: self.high}, where)
        if not self.low < self.high:
            raise ConfigError(f"{where}: low ({self.low}) must be below high ({self.high})")
        if self.kind != "uniform" and not (math.isfinite(self.std) and self.std > 0.0):
            raise ConfigError(f"{where}: a {self.kind} distribution needs std > 0")
        if self.kind != "uniform" and not self.low <= self.mean <= self.high:
            raise ConfigError(f"{where}: mean {self.mean} outside [{self.low}, {self.high}]")
        if self.whole and self.kind != "uniform":
            raise ConfigError(f"{where}: a number of samples is drawn uniform, got {self.kind}")

    @property
    def whole(self) -> bool:
        """A whole number of samples (drawn uniformly from low to high, both included)."""
        setting = SETTINGS.get(self.parameter)
        return setting is not None and setting.integer

    def draw(self, rng: np.random.Generator) -> float:
        if self.whole:
            return float(rng.integers(int(self.low), int(self.high), endpoint=True))
        if self.kind == "uniform":
            return float(rng.uniform(self.low, self.high))
        for _ in range(10_000):
            x = (rng.normal(self.mean, self.std) if self.kind == "normal"
                 else self.mean * math.exp(rng.normal(0.0, self.std)))
            if self.low <= x <= self.high:
                return float(x)
        raise ConfigError(f"uncertainty: {self.parameter}: the bounds hold almost none of the "
                          "distribution")


@dataclass(frozen=True)
class Uncertainty:
    distributions: tuple[Distribution, ...]

    def __post_init__(self) -> None:
        names = [d.parameter for d in self.distributions]
        if len(set(names)) != len(names) or not names:
            raise ConfigError("uncertainty: give each parameter once, at least one")

    @property
    def parameters(self) -> tuple[str, ...]:
        return tuple(d.parameter for d in self.distributions)

    def draw(self, seed: int, index: int) -> dict[str, float]:
        """Draw ``index`` of a study seeded ``seed``: the same whoever asks, whenever."""
        rng = np.random.default_rng([seed, index])
        return {d.parameter: d.draw(rng) for d in self.distributions}


def load_uncertainty(path: Path | None = None) -> Uncertainty:
    path = path or config_dir() / "uncertainty.yaml"
    data = read_yaml(path)
    out = []
    for name, spec in data.items():
        if name not in UNCERTAIN:
            raise ConfigError(f"{path}: unknown parameter {name!r} (known: {', '.join(UNCERTAIN)})")
        if not isinstance(spec, dict):
            raise ConfigError(f"{path}: {name}: expected distribution, low, high")
        try:
            out.append(Distribution(str(name), str(spec.get("distribution", "")),
                                    float(spec["low"]), float(spec["high"]),
                                    float(spec.get("mean", 1.0)), float(spec.get("std", 0.0))))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: {name}: {type(exc).__name__} {exc}") from None
    return Uncertainty(tuple(out))


# -- one run -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome:
    algorithm: str
    scenario: str
    draw: int
    factors: tuple[tuple[str, float], ...]
    rmse: float  # N
    peak_error: float  # N
    limit_hit: bool  # an interlock's limit (force, stroke, pressure, disturbance stroke) tripped
    diverged: bool  # a non-finite command, or an RMSE above the reference's RMS

    def as_dict(self) -> dict[str, Any]:
        return {"algorithm": self.algorithm, "scenario": self.scenario, "draw": self.draw,
                "factors": dict(self.factors), "rmse": self.rmse, "peak_error": self.peak_error,
                "limit_hit": self.limit_hit, "diverged": self.diverged}


# a case as plain data (the compiled core's dataclasses do not pickle): algorithm, scenario,
# draw, factors, plant seed
Case = tuple[str, str, int, dict[str, float], int]
# the design model, gains, experiment, and the plant model of the drawn truths
Setup = tuple[dict[str, Any], dict[str, Any], dict[str, Any], str]


def setup_of(rig: RigParams, gains: ControllerConfig, experiment: ExperimentParams,
             plant_model: str = "paper") -> Setup:
    return to_mapping(rig), gains.to_mapping(), to_mapping(experiment), plant_model


_BUILT: dict[int, tuple[RigParams, ControllerConfig, ExperimentParams]] = {}


def _built(setup: Setup) -> tuple[RigParams, ControllerConfig, ExperimentParams]:
    key = hash(repr(setup))  # a worker builds the setup once per study
    if key not in _BUILT:
        rig_map, gains_map, exp_map, _ = setup
        _BUILT.clear()
        _BUILT[key] = (from_mapping(RigParams, rig_map, "rig"),
                       ControllerConfig.from_mapping(gains_map),
                       from_mapping(ExperimentParams, exp_map, "experiment"))
    return _BUILT[key]


def run_case(setup: Setup, case: Case) -> dict[str, Any]:
    """One drawn plant, one law, one scenario: the outcome as plain data."""
    from .simulator import simulate

    model, gains, base = _built(setup)
    algorithm, scenario, draw, factors, seed = case
    experiment, kind = resolve(scenario, base)
    truth = dataclasses.replace(scaled(model, factors), plant_model=setup[3])
    res = simulate(algorithm, kind, truth, gains, experiment, seed, model=model)
    t, r = res.trace["t"], res.trace["reference"]
    window = t >= experiment.settle_time
    ref_rms = float(np.sqrt(np.mean(r[window] ** 2))) if window.any() else math.inf
    rmse = res.metrics.rmse
    diverged = bool(res.nonfinite_commands) or not math.isfinite(rmse) or rmse > ref_rms
    return Outcome(algorithm, scenario, draw, tuple(factors.items()), float(rmse),
                   float(res.metrics.peak_error), any(s in CHANNELS for s in res.trips),
                   diverged).as_dict()


def cases(algorithms: Sequence[str], scenarios: Sequence[str], uncertainty: Uncertainty,
          draws: int, seed: int) -> list[Case]:
    """Every run of a study, in a fixed order; draw ``i`` the same for every law."""
    plants = [uncertainty.draw(seed, i) for i in range(draws)]
    return [(a, s, i, plants[i], seed + i) for s in scenarios for i in range(draws) for a in algorithms]


# -- executors -------------------------------------------------------------------------------
Progress = Callable[[int, int], None]


def one_blas_thread() -> None:
    """A study's worker process: its BLAS (numpy's OpenBLAS) on one thread. The parallelism
    is the pool's, one run a core; a multithreaded BLAS call (the multisine's matrix-vector
    products, signals.py) leaves threads spinning on the core of the other worker: 15-22 % of
    a study's CPU time (bench/robustness.py with and without, docs/performance.md)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def run_local(setup: Setup, work: list[Case], jobs: int, progress: Progress | None = None
              ) -> list[dict[str, Any]]:
    """The cases on ``jobs`` local processes (1: in this process), results in case order."""
    if jobs <= 1:
        out = []
        for i, c in enumerate(work):
            out.append(run_case(setup, c))
            if progress:
                progress(i + 1, len(work))
        return out
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[dict[str, Any] | None] = [None] * len(work)
    chunk = max(1, len(work) // (jobs * 8))
    batches = [list(range(i, min(i + chunk, len(work)))) for i in range(0, len(work), chunk)]
    with ProcessPoolExecutor(max_workers=jobs, initializer=one_blas_thread) as pool:
        futures = {pool.submit(_run_batch, setup, [work[i] for i in b]): b for b in batches}
        done = 0
        for f in as_completed(futures):
            for i, r in zip(futures[f], f.result()):
                results[i] = r
            done += len(futures[f])
            if progress:
                progress(done, len(work))
    return [r for r in results if r is not None]


def _run_batch(setup: Setup, batch: list[Case]) -> list[dict[str, Any]]:
    return [run_case(setup, c) for c in batch]


def connect(scheduler: str) -> Any:
    """A dask.distributed Client of the cluster at ``scheduler``, or a one-line ConfigError
    (dask.distributed not installed, or the scheduler not reached)."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed (pip install distributed)") from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: "
                          f"{' '.join(str(exc).split())[:200]})") from None


def run_dask(setup: Setup, work: list[Case], scheduler: str, progress: Progress | None = None
             ) -> list[dict[str, Any]]:
    """The cases on the Dask cluster at ``scheduler`` (dask.distributed), in case order."""
    client = connect(scheduler)
    from distributed import as_completed

    with client:
        shared = client.scatter(setup, broadcast=True)
        futures = client.map(run_case, [shared] * len(work), work, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[dict[str, Any] | None] = [None] * len(work)
        for done, f in enumerate(as_completed(futures), 1):
            results[index[f.key]] = f.result()
            if progress:
                progress(done, len(work))
    return [r for r in results if r is not None]


# -- statistics ------------------------------------------------------------------------------
def _q(x: np.ndarray, p: float) -> float:
    return float(np.quantile(x, p)) if x.size else math.nan


def bootstrap_ci(d: np.ndarray, seed: int, resamples: int = BOOTSTRAP_RESAMPLES,
                 confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the mean of ``d`` (seeded)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(resamples, d.size))
    means = d[idx].mean(axis=1)
    a = (1.0 - confidence) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def bootstrap_median_difference_ci(x: np.ndarray, y: np.ndarray, seed: int,
                                   resamples: int = BOOTSTRAP_RESAMPLES,
                                   confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of median(x) - median(y) for paired samples
    (the same draws resampled for both; seeded)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    diffs = np.median(x[idx], axis=1) - np.median(y[idx], axis=1)
    a = (1.0 - confidence) / 2.0
    return float(np.quantile(diffs, a)), float(np.quantile(diffs, 1.0 - a))


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (ties get their mean rank)."""
    from scipy.stats import spearmanr

    if x.size < 3 or np.all(x == x[0]) or np.all(y == y[0]):
        return math.nan
    return float(spearmanr(x, y).statistic)


def summarize(outcomes: Iterable[Mapping[str, Any]], parameters: Sequence[str], seed: int
              ) -> dict[str, Any]:
    """The study's statistics from its outcomes (plain data in, plain data out)."""
    rows = list(outcomes)
    algorithms = list(dict.fromkeys(r["algorithm"] for r in rows))
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    per: dict[str, dict[str, Any]] = {}
    by: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        by.setdefault((r["scenario"], r["algorithm"]), []).append(r)
    for s in scenarios:
        per[s] = {}
        for a in algorithms:
            sel = sorted(by.get((s, a), []), key=lambda r: int(r["draw"]))
            rmse = np.array([r["rmse"] for r in sel], float)
            peak = np.array([r["peak_error"] for r in sel], float)
            finite = _finite(sel, "rmse")
            per[s][a] = {
                "runs": len(sel),
                "rmse": {"median": _q(finite, 0.5), "p90": _q(finite, 0.9),
                         "worst": float(finite.max()) if finite.size else math.nan},
                "peak_error": {"median": _q(peak, 0.5), "p90": _q(peak, 0.9),
                               "worst": float(np.nanmax(peak)) if peak.size else math.nan},
                "limit_fraction": float(np.mean([r["limit_hit"] for r in sel])) if sel else math.nan,
                "diverged_fraction": float(np.mean([r["diverged"] for r in sel])) if sel else math.nan,
                "sensitivity": {p: spearman(np.array([r["factors"][p] for r in sel], float), rmse)
                                for p in parameters},
            }
    paired: list[dict[str, Any]] = []
    for s in scenarios:
        for i, a in enumerate(algorithms):
            for b in algorithms[i + 1:]:
                ra = {int(r["draw"]): r["rmse"] for r in by.get((s, a), [])}
                rb = {int(r["draw"]): r["rmse"] for r in by.get((s, b), [])}
                common = sorted(set(ra) & set(rb))
                xa = np.array([ra[k] for k in common], float)
                xb = np.array([rb[k] for k in common], float)
                both = np.isfinite(xa) & np.isfinite(xb)
                xa, xb = xa[both], xb[both]
                d = xa - xb
                if not d.size:
                    continue
                lo, hi = bootstrap_ci(d, seed + len(paired))
                mlo, mhi = bootstrap_median_difference_ci(xa, xb, seed + len(paired))
                paired.append({"scenario": s, "a": a, "b": b, "draws": int(d.size),
                               # the draws left out: a non-finite RMSE of either law
                               "non_finite_draws": len(common) - int(d.size),
                               "mean_difference": float(d.mean()), "ci": [lo, hi],
                               "median_difference": float(np.median(d)),
                               "difference_of_medians": float(np.median(xa) - np.median(xb)),
                               "difference_of_medians_ci": [mlo, mhi],
                               "a_better_fraction": float(np.mean(d < 0))})
    return {"algorithms": algorithms, "scenarios": scenarios, "parameters": list(parameters),
            "per": per, "paired": paired, "by_setting": _by_setting(by, parameters),
            "confidence": CONFIDENCE, "bootstrap_resamples": BOOTSTRAP_RESAMPLES}


def _finite(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    """The finite values of ``key`` over ``rows`` (a diverged run's RMSE may be inf or NaN;
    it is counted apart, never in a quantile)."""
    x = np.array([r[key] for r in rows], float)
    finite: np.ndarray = x[np.isfinite(x)]
    return finite


def _by_setting(by: Mapping[tuple[str, str], list[Mapping[str, Any]]], parameters: Sequence[str]
                ) -> dict[str, Any]:
    """For each whole-sample setting drawn (the command delay, a late start), each law's
    runs grouped by its value: their number, median RMSE and the fraction that diverged."""
    out: dict[str, Any] = {}
    for p in parameters:
        setting = SETTINGS.get(p)
        if setting is None or not setting.integer:
            continue
        table: dict[str, Any] = {}
        for (s, a), rows in by.items():
            groups: dict[int, list[Mapping[str, Any]]] = {}
            for r in rows:
                groups.setdefault(int(r["factors"][p]), []).append(r)
            table.setdefault(s, {})[a] = {
                str(v): {"runs": len(g),
                         "rmse_median": _q(_finite(g, "rmse"), 0.5),
                         "diverged_fraction": float(np.mean([r["diverged"] for r in g]))}
                for v, g in sorted(groups.items())}
        out[p] = table
    return out


@dataclass(frozen=True)
class Study:
    """A study's inputs and results, as data."""

    algorithms: tuple[str, ...]
    scenarios: tuple[str, ...]
    draws: int
    seed: int
    uncertainty: Uncertainty
    outcomes: tuple[dict[str, Any], ...]
    summary: dict[str, Any]
    wall_time_s: float
    executor: str

    def as_dict(self) -> dict[str, Any]:
        return {"algorithms": list(self.algorithms), "scenarios": list(self.scenarios),
                "draws": self.draws, "seed": self.seed, "executor": self.executor,
                "wall_time_s": self.wall_time_s,
                "uncertainty": {d.parameter: {"distribution": d.kind, "low": d.low, "high": d.high,
                                              "mean": d.mean, "std": d.std}
                                for d in self.uncertainty.distributions},
                "summary": self.summary, "outcomes": list(self.outcomes)}


def run_study(algorithms: Sequence[str], scenarios: Sequence[str], draws: int,
              uncertainty: Uncertainty, rig: RigParams, gains: ControllerConfig,
              experiment: ExperimentParams, seed: int = 0, jobs: int = 2,
              scheduler: str | None = None, progress: Progress | None = None,
              plant_model: str = "paper") -> Study:
    """Every law on the same ``draws`` plants of ``uncertainty`` around ``rig`` (the
    controllers' nominal model), on each scenario; the drawn plants are of ``plant_model``
    (core/hifi.py), the design model stays the paper's."""
    if draws < 1:
        raise ConfigError(f"--draws must be at least 1, got {draws}")
    for s in scenarios:
        resolve(s, experiment)
    work = cases(algorithms, scenarios, uncertainty, draws, seed)
    setup = setup_of(rig, gains, experiment, plant_model)
    t0 = time.perf_counter()
    if scheduler:
        outcomes = run_dask(setup, work, scheduler, progress)
        executor = f"dask {scheduler}"
    else:
        outcomes = run_local(setup, work, jobs, progress)
        executor = f"local, {jobs} job(s)"
    wall = time.perf_counter() - t0
    return Study(tuple(algorithms), tuple(scenarios), draws, seed, uncertainty, tuple(outcomes),
                 summarize(outcomes, uncertainty.parameters, seed), wall, executor)


def report_markdown(study: Study, labels: Callable[[str], str], figures: Sequence[str] = ()) -> str:
    """The study's report: tables per scenario, the paired differences, the sensitivities."""
    s = study.summary
    conf = round(100 * s["confidence"])
    lines = [f"# Robustness study: {len(study.algorithms)} laws x {len(study.scenarios)} scenarios "
             f"x {study.draws} drawn plants",
             "",
             f"Seed {study.seed}; every law on the same plants (paired); the controllers' model is "
             f"nominal. {study.executor}, {study.wall_time_s:.1f} s wall. Uncertain factors: "
             + ", ".join(f"{d.parameter} {d.kind} [{d.low:g}, {d.high:g}]"
                         for d in study.uncertainty.distributions) + ".",
             ""]
    for scen in study.scenarios:
        lines += [f"## {scen}", "",
                  "| law | RMSE median / p90 / worst (N) | peak error median / p90 / worst (N) "
                  "| hit a limit | diverged | most sensitive to (Spearman rho) |",
                  "|---|---|---|---|---|---|"]
        for a in study.algorithms:
            p = s["per"][scen][a]
            sens = {k: v for k, v in p["sensitivity"].items() if math.isfinite(v)}
            top = max(sens, key=lambda k: abs(sens[k])) if sens else ""
            r, e = p["rmse"], p["peak_error"]
            lines.append(f"| {labels(a)} | {r['median']:.0f} / {r['p90']:.0f} / {r['worst']:.0f} | "
                         f"{e['median']:.0f} / {e['p90']:.0f} / {e['worst']:.0f} | "
                         f"{100 * p['limit_fraction']:.0f} % | {100 * p['diverged_fraction']:.0f} % | "
                         + (f"{top} ({sens[top]:+.2f})" if top else "-") + " |")
        lines.append("")
    lines += ["## Paired differences (RMSE of the first minus the second, on the same plants)", "",
              f"| scenario | laws | mean difference (N) [{conf} % bootstrap CI] | difference "
              f"of medians (N) [{conf} % CI] | median difference (N) | first better on |",
              "|---|---|---|---|---|---|"]
    for d in s["paired"]:
        lo, hi = d["ci"]
        mlo, mhi = d["difference_of_medians_ci"]
        sure = " (CI excludes 0)" if lo > 0 or hi < 0 else ""
        msure = " (CI excludes 0)" if mlo > 0 or mhi < 0 else ""
        lines.append(f"| {d['scenario']} | {labels(d['a'])} - {labels(d['b'])} | "
                     f"{d['mean_difference']:+.0f} [{lo:+.0f}, {hi:+.0f}]{sure} | "
                     f"{d['difference_of_medians']:+.0f} [{mlo:+.0f}, {mhi:+.0f}]{msure} | "
                     f"{d['median_difference']:+.0f} | {100 * d['a_better_fraction']:.0f} % |")
    lines.append("")
    for param, table in s.get("by_setting", {}).items():
        if not SETTINGS[param].tabulated:  # tens of values: the sensitivity column says it
            continue
        values = sorted({int(v) for per_law in table.values() for cells in per_law.values()
                         for v in cells}, key=int)
        lines += [f"## By {param} (RMSE median, N; diverged; runs)", "",
                  "| scenario | law | " + " | ".join(f"{param} = {v}" for v in values) + " |",
                  "|---|---|" + "---|" * len(values)]
        for scen in study.scenarios:
            for a in study.algorithms:
                cells = table.get(scen, {}).get(a, {})
                lines.append(f"| {scen} | {labels(a)} | " + " | ".join(
                    (f"{c['rmse_median']:.0f}; {100 * c['diverged_fraction']:.0f} %; {c['runs']}"
                     if (c := cells.get(str(v))) else "-") for v in values) + " |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![]({f})" for f in figures] + [""]
    return "\n".join(lines)

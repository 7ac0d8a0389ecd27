"""Experiments on bags: evaluate from the bag alone, counterfactual re-simulation, and the
paper reproduction (four controllers x two disturbance scenarios through the ROS graph)."""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bag import BagError, BagSignals, aligned, read_signals
from .core import frequency as fr
from .core import laws, scenarios
from .core.config import load_controllers, load_experiment, load_rig
from .core.identify import Record
from .core.metrics import Metrics, compute_metrics
from .core.mismatch import Rigs, check_factors, design_model, factor_text, load_rigs, scaled
from .core.mismatch import mismatch as load_mismatch
from .core.paper import PAPER_ALGORITHMS, PAPER_TABLES
from .core.params import RigParams
from .core.simulator import SimResult, simulate_replay
from .interface import DEFAULT_LAYOUT, EXPERIMENT_FINISHED_KEY


@dataclass
class BagEvaluation:
    path: Path
    config: dict[str, Any]
    metrics: Metrics
    t: np.ndarray
    reference: np.ndarray
    force: np.ndarray
    command: np.ndarray
    controllers: dict[str, int]  # valve_command's frame_ids: who answered, how often
    overload: dict[str, Any] | None = None  # realtime: the plant's overload flag (bag.signals)
    nonfinite: int = 0  # paired samples left out for a NaN or infinite value

    @property
    def overloaded(self) -> bool:
        return bool(self.overload and self.overload.get("overloaded"))


def _settle_time(config: dict[str, Any]) -> float:
    settle = config.get("settle_time")
    return float(settle) if settle is not None else load_experiment().settle_time


def evaluate_bag(path: Path) -> BagEvaluation:
    """The metrics from the bag alone: reference, force and command paired by sample stamp."""
    sig = read_signals(Path(path))
    for need in ("reference", "force", "valve_command"):
        if sig.counts.get(need, 0) == 0:
            raise BagError(f"{path}: no {need} messages, cannot evaluate")
    stamps, idx = aligned(sig, "reference", "force", "valve_command")
    r = sig.values["reference"]["value"][idx["reference"]]
    f = sig.values["force"]["value"][idx["force"]]
    u = sig.values["valve_command"]["value"][idx["valve_command"]]
    # a non-finite sample is no measurement (the rig never publishes one; a second writer's
    # can reach a bag when it arrives first): left out, and counted
    finite = np.isfinite(r) & np.isfinite(f) & np.isfinite(u)
    nonfinite = int((~finite).sum())
    stamps, r, f, u = stamps[finite], r[finite], f[finite], u[finite]
    if stamps.size < 3:
        raise BagError(f"{path}: fewer than 3 samples with reference, force and command")
    ideal = load_rig("ideal")
    dt = ideal.integration.sample_time
    period_ns = round(dt * 1e9)
    offsets = stamps - stamps[0]
    # on the sample grid: k * dt, as the offline simulator and the monitor have it
    t = (offsets // period_ns) * dt if np.all(offsets % period_ns == 0) else offsets / 1e9
    umax = ideal.valve.max_voltage
    settle = _settle_time(sig.config)
    if t[-1] < settle:
        raise BagError(f"{path}: the recording ({t[-1]:.3f} s) ends before the settle time "
                       f"{settle:g} s")
    m = compute_metrics(t, r, f, u, umax, settle)
    return BagEvaluation(Path(path), sig.config, m, t, r, f, u, dict(sig.controllers),
                         sig.overload, nonfinite)


def resim_bag(path: Path, algorithm: str, preset: str | None = None,
              mismatch: str | None = None) -> tuple[SimResult, BagSignals]:
    """Counterfactual: the bag's reference and disturbance motion, another controller, the rig
    model seeded as the recording was. The plant's truth is the recorded one (its mismatch
    factors), or the named ``mismatch``; the controller's model is the nominal rig."""
    sig = read_signals(Path(path))
    for need in ("reference", "disturbance/displacement"):
        if sig.counts.get(need, 0) == 0:
            raise BagError(f"{path}: no {need} messages, cannot re-simulate")
    stamps, idx = aligned(sig, "reference", "disturbance/displacement")
    rv, dv = sig.values["reference"], sig.values["disturbance/displacement"]
    ir, idd = idx["reference"], idx["disturbance/displacement"]
    if "force" in sig.stamps and sig.stamps["force"].size:
        stamps = stamps[stamps <= sig.stamps["force"][-1]]  # the samples the run actually had
    n = stamps.size
    ref = tuple(rv[k][ir][:n] for k in ("value", "d1", "d2", "d3"))
    true = tuple(dv[k][idd][:n] for k in ("true_position", "true_velocity", "true_acceleration"))
    sensed = tuple(dv[k][idd][:n] for k in ("position", "velocity", "acceleration"))
    # the design model as the recording's controller had it (its preset, its model config),
    # and the plant's truth as recorded (its config and mismatch factors) or the named one
    preset = preset or str(sig.config.get("preset", "rig"))
    model = design_model(preset, str(sig.config.get("model_config") or "") or None)
    plant_config = str(sig.config.get("plant_config") or "")
    plant = load_rig(preset, Path(plant_config) if plant_config else None)
    if mismatch is not None:
        truth = load_mismatch(mismatch).apply(plant)
    else:
        recorded = sig.config.get("mismatch_factors") or {}
        truth = scaled(plant, check_factors(recorded, f"{path}: mismatch_factors")
                       if isinstance(recorded, dict) else {})
    seed = int(sig.config.get("seed", 0))
    res = simulate_replay(algorithm, truth, load_controllers(), _settle_time(sig.config), seed,
                          ref, true, sensed, model=model)
    return res, sig


# the topics `ehfls identify` regresses on (the chamber pressures are read where recorded)
IDENTIFY_TOPICS = ("force", "displacement", "pressure", "disturbance/displacement",
                   "valve_command")


@dataclass
class IdentifyBag:
    record: Record
    signals: BagSignals
    preset: str
    left_out: int  # paired samples outside the longest run of consecutive ones


def identify_record(path: Path, sample_time: float) -> IdentifyBag:
    """What ``ehfls identify`` takes from a bag: the sensed signals and the commands of the
    longest run of consecutive samples every needed topic has (the disturbance cylinder's
    LVDT, never its true motion); a BagError in one line saying why the bag cannot be
    identified from."""
    path = Path(path)
    sig = read_signals(path)
    missing = [t for t in IDENTIFY_TOPICS if sig.counts.get(t, 0) == 0]
    if missing:
        raise BagError(f"{path}: no {', '.join(missing)} messages; identifying needs "
                       f"{', '.join(IDENTIFY_TOPICS)} (a bag of `ehfls launch --bag`)")
    for _topic, values, _message in sig.status:
        if values.get("latched"):
            raise BagError(f"{path}: the {values['latched']} interlock latched during the run: "
                           "the valve did not follow the commands after it; record again")
        if values.get("faults_active"):
            raise BagError(f"{path}: faults were injected ({values['faults_active']}): the "
                           "signals are not the rig's own")
        if int(values.get("missed_commands") or 0):
            raise BagError(f"{path}: the plant held its last command at "
                           f"{values['missed_commands']} samples (commands late): the valve's "
                           "commands are not the recorded ones; record in lockstep")
    chambers = all(sig.counts.get(t, 0) for t in ("pressure_a", "pressure_b"))
    topics = IDENTIFY_TOPICS + (("pressure_a", "pressure_b") if chambers else ())
    stamps, idx = aligned(sig, *topics)
    v = sig.values

    def col(topic: str, key: str) -> np.ndarray:
        return np.asarray(v[topic][key][idx[topic]], dtype=float)

    cols = {"force": col("force", "value"), "position": col("displacement", "position"),
            "pressure": col("pressure", "value"),
            "dist_position": col("disturbance/displacement", "position"),
            "command": col("valve_command", "value")}
    if chambers:
        cols["pressure_a"] = col("pressure_a", "value")
        cols["pressure_b"] = col("pressure_b", "value")
    finite = np.logical_and.reduce([np.isfinite(a) for a in cols.values()]) if stamps.size \
        else np.zeros(0, dtype=bool)
    # runs of consecutive samples (a missing or non-finite sample ends one)
    period = sample_time * 1e9
    good = np.flatnonzero(finite)
    if good.size < 2:
        raise BagError(f"{path}: fewer than 2 samples with every needed topic")
    breaks = np.flatnonzero(np.abs(np.diff(stamps[good]) - period) > 0.5 * period) + 1
    runs = np.split(good, breaks)
    run = max(runs, key=len)
    record = Record(sample_time, name=str(path), **{k: a[run] for k, a in cols.items()})
    return IdentifyBag(record, sig, str(sig.config.get("preset", "rig")), stamps.size - run.size)


def bag_info(path: Path) -> dict[str, Any]:
    sig = read_signals(Path(path))
    return {"path": str(sig.path), "config": sig.config, "result": sig.result,
            "duration_s": sig.duration_ns / 1e9,
            "topics": {t: {"type": sig.types.get(t, ""), "count": sig.counts.get(t, 0)}
                       for t in sig.counts}}


# -- the frequency response through the graph ----------------------------------------------
def _latched(sig: BagSignals) -> tuple[str, int]:
    """The interlock the plant latched during a recorded run and the sample of its trip, by
    the plant's status in the bag ('' and -1: none)."""
    for _topic, values, _message in sig.status:
        if EXPERIMENT_FINISHED_KEY not in values or not values.get("latched"):
            continue
        source = values["latched"]
        sample = values.get("event_sample") if values.get("event") == source else None
        return source, int(sample if sample is not None else values.get("sample", "0"))
    return "", -1


def bag_response(bag: Path, algorithm: str, plan: fr.SteppedPlan, mode: str,
                 rig: RigParams) -> fr.DwellResponse:
    """A stepped run's dwell points from its bag alone (core/frequency.fit_stepped): the
    recorded reference, the load cell's force (the bag has no true force), the law's
    command and, for the surplus force, the disturbance cylinder's true position as the
    disturbance actuator published it; ``rig``: the plant's (its sample time and u_max)."""
    sig = read_signals(Path(bag))
    topics = ["reference", "force", "valve_command"]
    if mode == "disturbance":
        topics.append("disturbance/displacement")
    for need in topics:
        if sig.counts.get(need, 0) == 0:
            raise BagError(f"{bag}: no {need} messages, cannot fit a frequency response")
    stamps, idx = aligned(sig, *topics)
    dt = rig.integration.sample_time
    k = (stamps - stamps[0]) // round(dt * 1e9)
    if stamps.size == 0 or not np.array_equal(k, np.arange(k.size)) or stamps[0] != 0:
        raise BagError(f"{bag}: the samples are not every one from sample 0 (a lockstep "
                       f"run's bag has them all), cannot fit the dwells")
    t = k * dt
    if mode == "tracking":
        x = sig.values["reference"]["value"][idx["reference"]]
    else:
        d = "disturbance/displacement"
        x = sig.values[d]["true_position"][idx[d]]
    latched, sample = _latched(sig)
    return fr.fit_stepped(algorithm, mode, plan, dt, t, x,
                          sig.values["force"]["value"][idx["force"]],
                          sig.values["valve_command"]["value"][idx["valve_command"]],
                          rig.valve.max_voltage, latched, sample, output="load cell")


def graph_response(algorithm: str, settings: fr.ResponseSettings, mode: str, out: Path,
                   preset: str = "rig", controllers: str | None = None,
                   mismatch: str = "nominal", plant_config: str | None = None,
                   model_config: str | None = None, plant_model: str | None = None,
                   processes: str = DEFAULT_LAYOUT) -> tuple[fr.DwellResponse, Path]:
    """The sine-dwell response of ``algorithm`` through the ROS graph in lockstep: one
    launch that runs the stepped plan (core/frequency.stepped_plan) and records it to
    ``out/bags/<algorithm>_<mode>``, the dwells fitted from the bag (bag_response). In
    lockstep the graph is the offline loop to the bit, so this is
    ``frequency.stepped_dwell(..., output="load cell")``."""
    import shutil

    from .launch import LaunchError, LaunchOptions, launch

    rigs = load_rigs(preset, plant_config, model_config, mismatch, plant_model)
    settings.check(rigs.truth)
    plan = fr.stepped_plan(settings, rigs.truth.integration.sample_time)
    reference, profile = fr.stepped_excitation(settings, plan, mode)
    bag = out / "bags" / f"{algorithm}_{mode}"
    if bag.exists():
        shutil.rmtree(bag)
    extra = ({"controller": {"controllers_config": str(Path(controllers).resolve())}}
             if controllers else {})
    res = launch(LaunchOptions(
        scenario="none", algorithm=algorithm, duration=plan.duration, clock="lockstep",
        preset=preset, seed=settings.seed, bag=str(bag), processes=processes,
        out_dir=str(out / "logs" / f"{algorithm}_{mode}"), extra=extra, mismatch=mismatch,
        plant_config=plant_config, model_config=model_config, plant_model=plant_model,
        reference=reference, profile=profile))
    if res.failed:
        raise LaunchError(f"frequency response of {algorithm} ({mode}): {res.failure_log}")
    if res.recording_error:
        raise LaunchError(f"frequency response of {algorithm} ({mode}): the recording "
                          f"stopped: {res.recording_error}")
    return bag_response(bag, algorithm, plan, mode, rigs.truth), bag


# -- the paper reproduction ---------------------------------------------------------------
@dataclass(frozen=True)
class FrequencyPlan:
    """The offline frequency responses ``ehfls reproduce`` adds to its report: the tracking
    response and the surplus force at one or more disturbance amplitudes, with
    docs/results.md's settings (its table at 1000 N and its surplus-force table)."""

    tracking: fr.ResponseSettings = fr.ResponseSettings(points=40)
    surplus: tuple[fr.ResponseSettings, ...] = (
        fr.ResponseSettings(frequencies=(1.0, 5.0, 10.0, 20.0, 30.0, 40.0)),
        fr.ResponseSettings(frequencies=(50.0, 100.0), disturbance_amplitude=1e-4))


def frequency_section(out: Path, algorithms: list[str], rigs: Rigs, seed: int,
                      plan: FrequencyPlan, progress: Any = print) -> dict[str, Any]:
    """The plan's responses of ``algorithms`` offline (core/frequency.sine_dwell, the true
    force) on the reproduction's plant and model, the Bode and surplus-force figures in
    ``out/figures``; JSON data for results.json and the report."""
    from .plots import bode_figure, surplus_figure

    t0 = time.monotonic()
    gains = load_controllers()
    tracking_settings = dataclasses.replace(plan.tracking, seed=seed)
    surplus_settings = [dataclasses.replace(s, seed=seed) for s in plan.surplus]
    tracking, surplus = [], []
    for a in algorithms:
        tracking.append(fr.sine_dwell(a, rigs.truth, gains, rigs.model, tracking_settings))
        for s in surplus_settings:
            surplus.append((fr.sine_dwell(a, rigs.truth, gains, rigs.model, s, "disturbance"),
                            s.disturbance_amplitude))
    plant = f"preset {rigs.truth.preset}, {rigs.truth.plant_model} plant"
    figures = {
        "bode": bode_figure(tracking, [], out / "figures" / "bode.png", laws.label,
                            f"tracking, {plant}, {tracking_settings.amplitude:g} N reference "
                            f"sine, true force"),
        "surplus": surplus_figure(surplus, out / "figures" / "surplus.png", laws.label,
                                  f"surplus force, {plant}, reference 0 N, true force")}
    wall = time.monotonic() - t0
    progress(f"      {len(algorithms)} laws in {wall:.0f} s")
    return {"wall_time_s": wall, "algorithms": algorithms,
            "tracking_settings": dataclasses.asdict(tracking_settings),
            "surplus_settings": [dataclasses.asdict(s) for s in surplus_settings],
            "tracking": [fr.as_dict(r) for r in tracking],
            "surplus": [{"amplitude_m": a, **fr.as_dict(r)} for r, a in surplus],
            "figures": {k: str(v.relative_to(out)) for k, v in figures.items()}}


def reproduce(out: Path, clock: str = "lockstep", duration: float = 5.0, seed: int = 0,
              processes: str = DEFAULT_LAYOUT, progress: Any = print,
              algorithms: tuple[str, ...] | list[str] = PAPER_ALGORITHMS, mismatch: str = "nominal",
              plant_config: str | None = None, model_config: str | None = None,
              robustness_draws: int = 20, plant_model: str | None = None,
              frequency: FrequencyPlan | None = FrequencyPlan()) -> dict[str, Any]:
    from .launch import LaunchOptions, launch
    from .plots import tracking_figure

    out.mkdir(parents=True, exist_ok=True)
    (out / "bags").mkdir(exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    runs = []
    t0 = time.monotonic()
    total = len(algorithms) * len(scenarios.PAPER)
    for i, (scenario, algorithm) in enumerate(
            (s, a) for s in scenarios.PAPER for a in algorithms):
        bag = out / "bags" / f"{algorithm}_{scenario}"
        if bag.exists():
            import shutil

            shutil.rmtree(bag)
        progress(f"[{i + 1}/{total}] {laws.label(algorithm)}, {scenario} disturbance: running "
                 f"{duration:g} s ({clock}) ... ({time.monotonic() - t0:.0f} s so far)")
        res = launch(LaunchOptions(scenario=scenario, algorithm=algorithm, duration=duration,
                                   clock=clock, seed=seed, bag=str(bag), processes=processes,
                                   out_dir=str(out / "logs" / f"{algorithm}_{scenario}"),
                                   mismatch=mismatch, plant_config=plant_config,
                                   model_config=model_config, plant_model=plant_model))
        if res.failed:
            from .launch import LaunchError

            raise LaunchError(f"run {algorithm}/{scenario}: {res.failure_log}")
        ev = evaluate_bag(bag)
        fig = out / "figures" / f"{algorithm}_{scenario}.png"
        tracking_figure(ev.t, ev.reference, ev.force,
                        f"{laws.label(algorithm)}, {scenario} position disturbance", fig)
        online = res.summary.get("metrics", {})
        runs.append({"algorithm": algorithm, "scenario": scenario, "rmse": ev.metrics.rmse,
                     "peak_error": ev.metrics.peak_error, "units": "N",
                     "bag": str(bag.relative_to(out)), "figure": str(fig.relative_to(out)),
                     "online_rmse": online.get("rmse"), "lost_samples": res.summary.get("lost_samples"),
                     "wall_time_s": res.wall_time, **{k: v for k, v in ev.metrics.as_dict().items()
                                                      if k not in ("rmse", "peak_error")}})
        progress(f"      RMSE {ev.metrics.rmse:.1f} N, peak error {ev.metrics.peak_error:.1f} N")
    rigs = load_rigs("rig", plant_config, model_config, mismatch, plant_model)
    robustness = None
    if robustness_draws:  # a small Monte-Carlo study beside the paper's runs (offline)
        from .core.robustness import load_uncertainty, run_study
        from .core.robustness import report_markdown as study_markdown

        progress(f"robustness: {len(algorithms)} laws x {len(scenarios.PAPER)} scenarios x "
                 f"{robustness_draws} drawn plants, offline ...")
        study = run_study(list(algorithms), list(scenarios.PAPER), robustness_draws, load_uncertainty(),
                          rigs.model, load_controllers(),
                          load_experiment().with_duration(duration), seed,
                          plant_model=rigs.truth.plant_model)
        robustness = {"report": study_markdown(study, laws.label),
                      "summary": study.summary, "wall_time_s": study.wall_time_s}
        progress(f"      {len(study.outcomes)} runs in {study.wall_time_s:.0f} s")
    response = None
    if frequency is not None:  # the frequency responses beside them (offline)
        with_builtin = list(laws.BUILTIN) + [a for a in algorithms if a not in laws.BUILTIN]
        progress(f"frequency response: {len(with_builtin)} laws, tracking at "
                 f"{len(frequency.tracking.dwell_frequencies())} frequencies and the surplus "
                 f"force at {sum(len(s.dwell_frequencies()) for s in frequency.surplus)}, "
                 f"offline ...")
        response = frequency_section(out, with_builtin, rigs, seed, frequency, progress)
    result = {"clock": clock, "duration": duration, "seed": seed, "preset": "rig",
              "robustness": robustness, "frequency_response": response,
              "settle_time": load_experiment().settle_time,
              "rigs": rigs.describe(), "runs": runs,
              "total_time_s": time.monotonic() - t0}
    (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "report.md").write_text(report_markdown(result))
    progress(f"done in {result['total_time_s']:.0f} s: {out / 'report.md'}")
    return result


def report_tables(runs: list[dict[str, Any]]) -> str:
    lines = []
    for scenario, table in (("random", "Table 3"), ("step", "Table 4")):
        sel = {r["algorithm"]: r for r in runs if r["scenario"] == scenario}
        if not sel:
            continue
        base = sel.get("pid_vf")
        lines += [f"**{table}: {scenario} position disturbance** (errors in N)", "",
                  "| controller | peak error | RMSE | paper peak | paper RMSE "
                  "| RMSE reduction vs PID+VF | paper's reduction |", "|---|---|---|---|---|---|---|"]
        order = [a for a in PAPER_ALGORITHMS if a in sel] + [a for a in sel if a not in PAPER_ALGORITHMS]
        for a in order:
            r = sel[a]
            ppk, prm = PAPER_TABLES[scenario].get(a, (float("nan"), float("nan")))
            ours = f"{100 * (1 - r['rmse'] / base['rmse']):+.1f} %" if base and a != "pid_vf" else "-"
            theirs = (f"{100 * (1 - prm / PAPER_TABLES[scenario]['pid_vf'][1]):+.1f} %"
                      if a in PAPER_TABLES[scenario] and a != "pid_vf" else "-")
            lines.append(f"| {laws.label(a)} | {r['peak_error']:.1f} | {r['rmse']:.1f} | {ppk:.1f} | "
                         f"{prm:.1f} | {ours} | {theirs} |")
        lines.append("")
    return "\n".join(lines)


def _truth_line(rigs: dict[str, Any]) -> str:
    """The plant's truth against the controllers' model, in one sentence."""
    name = rigs.get("mismatch", "nominal")
    if name == "nominal" and rigs.get("plant_config") == rigs.get("model_config"):
        return "The plant's true parameters are the controllers' model (no mismatch)."
    factors = ", ".join(factor_text(k, v) for k, v in (rigs.get("mismatch_factors") or {}).items())
    return (f"The plant's truth differs from the controllers' model: mismatch `{name}` "
            f"({factors or 'no factors'}; {rigs.get('mismatch_reason', '')}), plant config "
            f"`{rigs.get('plant_config') or 'config/rig.yaml'}`, model config "
            f"`{rigs.get('model_config') or 'config/rig.yaml'}`.")


def _robustness_section(robustness: dict[str, Any] | None) -> str:
    if not robustness:
        return ""
    body = str(robustness["report"]).split("\n", 1)[1]  # under this report's own heading
    return ("\n## Robustness: the same laws on drawn plants (offline, `ehfls robustness`)\n"
            + body.replace("\n## ", "\n### ") + "\n")


def _figure_cell(figure: dict[str, Any]) -> str:
    return f"{figure['value']:.1f}" if figure.get("value") is not None else str(figure["note"])


def frequency_report(response: dict[str, Any] | None) -> str:
    """The report's frequency-response section from frequency_section's data."""
    if not response:
        return ""
    t = response["tracking_settings"]
    lines = ["", "## Frequency response (offline, `ehfls frequency-response`)", "",
             f"Sine dwell of the closed loop on the plant above (docs/frequency.md), a run per "
             f"frequency, fitted on the true force; computed in {response['wall_time_s']:.0f} s. "
             f"Tracking: a {t['amplitude']:g} N reference sine at {t['points']} frequencies "
             f"log-spaced over {t['f_min']:g}-{t['f_max']:g} Hz, each run settling "
             f"{t['settle']:g} s and fitted over {t['measure']:g} s (whole periods). The "
             f"figures in Hz:", "",
             "| law | −3 dB bandwidth | −90° | double ten (10 %, 10°) |", "|---|---|---|---|"]
    for r in response["tracking"]:
        f = r["figures"]
        lines.append(f"| {laws.label(r['algorithm'])} | {_figure_cell(f['bandwidth_hz'])} | "
                     f"{_figure_cell(f['phase_90_hz'])} | {_figure_cell(f['double_ten_hz'])} |")
    amplitudes = [s["disturbance_amplitude"] for s in response["surplus_settings"]]
    columns = [(a, p["frequency"]) for a, s in zip(amplitudes, response["surplus_settings"])
               for p in next(r for r in response["surplus"]
                             if r["amplitude_m"] == a)["dwell"]]
    head = " | ".join(f"{f:g} Hz" + (f" ({1e3 * a:g} mm)" if a != amplitudes[0] else "")
                      for a, f in columns)
    lines += ["", f"Surplus force, N/mm of the disturbance cylinder's true position, force "
              f"reference 0 N, the cylinder commanded to {1e3 * amplitudes[0]:g} mm"
              + "".join(f" ({1e3 * a:g} mm where marked)" for a in amplitudes[1:])
              + "; stopped: an interlock (config/safety.yaml) stopped the run:", "",
              f"| law | {head} |", "|---|" + "---|" * len(columns)]
    for algorithm in response["algorithms"]:
        cells = []
        for a, f in columns:
            r = next(x for x in response["surplus"]
                     if x["algorithm"] == algorithm and x["amplitude_m"] == a)
            p = next(q for q in r["dwell"] if q["frequency"] == f)
            cells.append("stopped" if p["interlock"] else f"{p['gain'] / 1e3:.0f}")
        lines.append(f"| {laws.label(algorithm)} | {' | '.join(cells)} |")
    figs = response["figures"]
    lines += ["", f"- Bode plot: ![]({figs['bode']})", f"- surplus force: ![]({figs['surplus']})",
              ""]
    return "\n".join(lines)


def report_markdown(result: dict[str, Any]) -> str:
    runs = result["runs"]
    figs = "\n".join(f"- {laws.label(r['algorithm'])}, {r['scenario']}: ![]({r['figure']})"
                     for r in runs)
    return f"""# Paper reproduction: force loading tracking, four controllers, two disturbances

Run through the ROS 2 graph ({result['clock']} clock), {result['duration']:g} s per run, seed
{result['seed']}, preset `{result['preset']}`; metrics computed from the recorded bags only,
over t >= {result['settle_time']:g} s. "Reduction vs PID+VF": 1 - RMSE / RMSE of PID+VF.
Total time {result['total_time_s']:.0f} s. {_truth_line(result.get('rigs') or {})}

{report_tables(runs)}
Chattering (total variation of the command, V/s): {', '.join(
        f"{laws.label(r['algorithm'])}/{r['scenario']} {r['chattering']:.0f}" for r in runs)}.

What this does and does not show: `docs/results.md` in the ehfls_ros repository.

## Figures (like the paper's Figs. 6-13)

{figs}
{frequency_report(result.get("frequency_response"))}{_robustness_section(result.get("robustness"))}"""

"""The error detectors' healthy spreads: how close each comes to its band, and how often it
trips, over the robustness study's drawn plants, laws and scenarios with no fault injected.

A trip on a run whose loop followed (the robustness study's ``diverged`` is false: the
law's RMSE below the reference's RMS and every command finite) is a false trip. A diverged
run (a law unstable on that plant, the valve banging between its limits) is counted apart:
there a following-error trip is the detector doing its job, and a transducer or valve
detector's trip a misdiagnosis of a rig out of control.

    python bench/detectors.py [--draws 100] [--plant-model paper|hifi|both] [--jobs 2]

Writes bench/results/detectors_<plant>.json and .md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment
from ehfls_ros.core.detectors import DETECTORS
from ehfls_ros.core.faults import FAULT_TABLE, Fault
from ehfls_ros.core.mismatch import design_model, scaled
from ehfls_ros.core.params import config_dir
from ehfls_ros.core.robustness import cases, load_uncertainty
from ehfls_ros.core.safety import load_safety
from ehfls_ros.core.scenarios import resolve
from ehfls_ros.core.simulator import simulate

OUT = Path(__file__).parent / "results"
SCENARIOS = ("random", "step")
UNCERTAINTY = {"paper": "uncertainty.yaml", "hifi": "uncertainty.hifi.yaml"}


def run_one(args: tuple[str, tuple[Any, ...]]) -> dict[str, Any]:
    plant_model, (algorithm, scenario, draw, factors, seed) = args
    model = design_model("rig")
    experiment, kind = resolve(scenario, load_experiment())
    truth = dataclasses.replace(scaled(model, factors), plant_model=plant_model)
    res = simulate(algorithm, kind, truth, load_controllers(), experiment, seed, model=model)
    t, r = res.trace["t"], res.trace["reference"]
    window = t >= experiment.settle_time
    ref_rms = float(np.sqrt(np.mean(r[window] ** 2)))
    rmse = res.metrics.rmse
    diverged = bool(res.nonfinite_commands) or not math.isfinite(rmse) or rmse > ref_rms
    peaks = dict(res.detector_peaks)
    return {"algorithm": algorithm, "scenario": scenario, "draw": draw, "rmse": float(rmse),
            "diverged": diverged, "trips": [s for s in res.trips if s in DETECTORS],
            "peaks": peaks}


BANDS = {"following_error": "following_band", "force_consistency": "consistency_band",
         "force_noise": "noise_band", "pressure_flow": "flow_band",
         "disturbance_consistency": "accel_band"}


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    det = load_safety().detectors
    out: dict[str, Any] = {}
    for name in DETECTORS:
        healthy = [r for r in rows if not r["diverged"]]
        peaks = np.array([r["peaks"].get(name, 0.0) for r in healthy])
        false = sum(1 for r in healthy if name in r["trips"])
        out[name] = {
            "band": getattr(det, BANDS[name]),
            "healthy_peak_max": float(peaks.max()) if peaks.size else None,
            "healthy_peak_p99": float(np.quantile(peaks, 0.99)) if peaks.size else None,
            "false_trips": false,
            "trips_on_diverged_runs": sum(1 for r in rows if r["diverged"] and name in r["trips"]),
        }
    out["runs"] = len(rows)
    out["diverged_runs"] = sum(1 for r in rows if r["diverged"])
    out["false_trips"] = sum(v["false_trips"] for k, v in out.items() if k in DETECTORS)
    return out


def markdown(plant: str, draws: int, s: dict[str, Any], wall: float) -> str:
    lines = [f"Error detectors on healthy rigs: {draws} drawn {plant} plants "
             f"(config/{UNCERTAINTY[plant]}) x {len(laws.names())} laws x {len(SCENARIOS)} "
             f"scenarios = {s['runs']} runs, {s['diverged_runs']} of them diverged; "
             f"{wall:.0f} s (`python bench/detectors.py --plant-model {plant}`). A peak: the "
             "largest value of the statistic on a run whose loop followed (of a band-for-time "
             "check, the largest value it kept for its time).", "",
             "| detector | band | healthy peak, max | p99 | false trips | trips on diverged runs |",
             "|---|---|---|---|---|---|"]
    for name in DETECTORS:
        v = s[name]
        lines.append(f"| {name} | {v['band']:.4g} | {v['healthy_peak_max']:.4g} | "
                     f"{v['healthy_peak_p99']:.4g} | {v['false_trips']} | "
                     f"{v['trips_on_diverged_runs']} |")
    return "\n".join(lines) + "\n"


FAULT_LAWS = ("pid_vf", "nafbc")


def detection(target: str, kind: str, value: float, algorithm: str, plant_model: str = "paper",
              start: float = 1.0) -> dict[str, Any]:
    """One fault through the offline closed loop (core/simulator.py applies it where the
    graph's nodes do): which interlock or detector saw it first and after how long."""
    model = design_model("rig")
    truth = model.with_plant_model(plant_model)
    experiment = dataclasses.replace(load_experiment(), duration=start + 2.0)
    fault = Fault(target, kind, value, start, 1.0)
    res = simulate(algorithm, "random", truth, load_controllers(), experiment, 0, model=model,
                   faults=(fault,))
    k0 = round(start / truth.integration.sample_time)
    after = sorted((k - k0, src) for src, k in res.first_trips if k >= k0)
    return {"fault": fault.describe(), "law": algorithm, "plant_model": plant_model,
            "detected": bool(after), "first": after[0][1] if after else None,
            "after_ms": after[0][0] * truth.integration.sample_time * 1e3 if after else None,
            "by": [src for _, src in after]}


def fault_table(plant_model: str) -> list[dict[str, Any]]:
    return [detection(t, k, v, a, plant_model) for t, k, v in FAULT_TABLE for a in FAULT_LAWS]


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{x:.0f}"


def fault_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| fault | law | detected by (first) | after (ms) | every detector that tripped |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['fault']} | {r['law']} | {r['first'] or '**not detected**'} | "
                     f"{_ms(r['after_ms'])} | "
                     f"{', '.join(r['by']) or '-'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--plant-model", choices=("paper", "hifi", "both"), default="both")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--faults", action="store_true", help="the offline fault table instead")
    a = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    if a.faults:
        for plant in (("paper", "hifi") if a.plant_model == "both" else (a.plant_model,)):
            rows = fault_table(plant)
            (OUT / f"detectors_faults_{plant}.json").write_text(json.dumps(rows, indent=1))
            text = fault_markdown(rows)
            (OUT / f"detectors_faults_{plant}.md").write_text(text)
            print(text)
        return
    for plant in (("paper", "hifi") if a.plant_model == "both" else (a.plant_model,)):
        unc = load_uncertainty(config_dir() / UNCERTAINTY[plant])
        work = cases(laws.names(), SCENARIOS, unc, a.draws, 0)
        t0 = time.perf_counter()
        with multiprocessing.Pool(a.jobs) as pool:
            rows = pool.map(run_one, [(plant, c) for c in work], chunksize=4)
        wall = time.perf_counter() - t0
        s = summarize(rows)
        (OUT / f"detectors_{plant}.json").write_text(json.dumps(
            {"plant_model": plant, "draws": a.draws, "summary": s, "runs": rows}, indent=1))
        text = markdown(plant, a.draws, s, wall)
        (OUT / f"detectors_{plant}.md").write_text(text)
        print(text)


if __name__ == "__main__":
    main()

"""What the command's delay and a late start do to each built-in law on the nominal plant:
RMSE, the share of the command's power above 30 Hz and the frequency of its largest peak
there, for a delay of 0, 1 and 2 samples and for a late start of 15 samples (core/mismatch
SETTINGS), both scenarios, seed 0, 5 s, config/controllers.yaml's gains. Writes
bench/results/delay_margin.json.

    python bench/delay_margin.py [--plant-model paper|hifi] [--controllers FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment
from ehfls_ros.core.mismatch import design_model, scaled
from ehfls_ros.core.params import PLANT_MODELS
from ehfls_ros.core.scenarios import PAPER
from ehfls_ros.core.simulator import simulate

OUT = Path(__file__).parent / "results" / "delay_margin.json"
CASES = ({}, {"command_delay": 1.0}, {"command_delay": 2.0}, {"late_start": 15.0})
HIGH = 30.0  # Hz: above the references' and the disturbances' band


def spectrum(command: np.ndarray, dt: float) -> tuple[float, float]:
    """The share of the (mean-removed) command's power above HIGH and its peak there (Hz)."""
    u = command - command.mean()
    f = np.fft.rfftfreq(u.size, dt)
    p = np.abs(np.fft.rfft(u)) ** 2
    high = f > HIGH
    return float(p[high].sum() / p.sum()), float(f[high][p[high].argmax()])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plant-model", choices=PLANT_MODELS, default="paper")
    ap.add_argument("--controllers", type=Path)
    args = ap.parse_args()
    model = design_model("rig")
    gains, exp = load_controllers(args.controllers), load_experiment()
    rows = []
    for case in CASES:
        truth = scaled(model.with_plant_model(args.plant_model), case)
        for algorithm in laws.BUILTIN:
            for scenario in PAPER:
                r = simulate(algorithm, scenario, truth, gains, exp, 0, model=model)
                t = r.trace["t"]
                share, peak = spectrum(r.trace["command"][t >= exp.settle_time],
                                       model.integration.sample_time)
                rows.append({"case": case, "algorithm": algorithm, "scenario": scenario,
                             "rmse": r.metrics.rmse, "high_power_share": share,
                             "high_peak_hz": peak, "latched": r.latched})
                print(f"{json.dumps(case):24s} {algorithm:12s} {scenario:6s} RMSE "
                      f"{r.metrics.rmse:7.1f} N, {100 * share:3.0f} % of the command's power "
                      f"above {HIGH:g} Hz, peak {peak:5.1f} Hz", flush=True)
    OUT.write_text(json.dumps({"plant_model": args.plant_model, "seed": 0, "duration_s": 5.0,
                               "controllers": str(args.controllers or "config/controllers.yaml"),
                               "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()

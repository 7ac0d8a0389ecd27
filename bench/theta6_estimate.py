"""How abc_beta's estimate of theta_6 = 4 beta_e / V_t ends, by which of its two update terms
run: the Lyapunov term alone (identification_rate 0), the identification from the sampled
pressure equation alone (rate_theta6 1e-4 1/s), or both. Writes
bench/results/theta6_estimate.json and prints the table of docs/decisions/012.

Plant: the preset with entrained air (bulk modulus x0.5; the controller's model nominal, so
the estimate starts at twice the truth). Structural gains: abc_beta's in
config/controllers.yaml. Figure: estimate / truth after 2 s and 4 s, seed 0.

    python bench/theta6_estimate.py
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.mismatch import mismatch
from ehfls_ros.core.simulator import ClosedLoop

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "theta6_estimate.json"
VARIANTS = {
    "Lyapunov term alone, rate 0.1 1/s": dict(rate_theta6=0.1, identification_rate=0.0),
    "Lyapunov term alone, rate 10 1/s": dict(rate_theta6=10.0, identification_rate=0.0),
    "identification alone, 10 1/s": dict(rate_theta6=1e-4, identification_rate=10.0),
    "both, rate 1e-3 and identification 10 1/s": dict(rate_theta6=1e-3, identification_rate=10.0),
    "both, rate 0.1 and identification 10 1/s": dict(rate_theta6=0.1, identification_rate=10.0),
}


def run(preset: str, scenario: str, rates: dict[str, float]) -> list[float]:
    model = load_rig(preset)
    truth = mismatch("entrained_air").apply(model)
    gains = dataclasses.replace(load_controllers().gains("abc_beta"), **rates)
    law = laws.build("abc_beta", model, gains)
    law.activate(None, 0.0)
    loop = ClosedLoop(truth, load_experiment(), scenario, 0, law)
    c = truth.load_cylinder
    true = 4.0 * c.bulk_modulus / c.total_volume
    ends = []
    for k in range(4000):
        s, d = loop.sense()
        loop.actuate(law.update(s), d)
        if k + 1 in (2000, 4000):
            ends.append(law.theta[3] / true)  # type: ignore[attr-defined]
    return ends


def main() -> None:
    rows = []
    for name, rates in VARIANTS.items():
        for preset in ("ideal", "rig"):
            for scenario in ("random", "step"):
                at2, at4 = run(preset, scenario, rates)
                rows.append({"variant": name, "preset": preset, "scenario": scenario,
                             "estimate_over_truth_2s": at2, "estimate_over_truth_4s": at4})
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"case": "entrained_air", "seed": 0, "rows": rows}, indent=1) + "\n")
    print("| update | ideal random | ideal step | rig random | rig step |")
    print("|---|---|---|---|---|")
    for name in VARIANTS:
        cells = [f"{r['estimate_over_truth_2s']:.2f} / {r['estimate_over_truth_4s']:.2f}"
                 for r in rows if r["variant"] == name]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

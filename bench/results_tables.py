"""The offline figures docs/results.md quotes, with the gains of config/controllers.yaml
(or --controllers FILE), for the five built-in laws: the paper-style table (seed 0), the mean
over seeds 0-2 with the command's chattering, the ablations (adaptation, fuzzy terms and
abc_beta's theta_6 terms off; backstepping with the larger laws' structural gains), the
ideal preset and the holdout scenarios. Deterministic. Writes
bench/results/results_tables.json.

``python bench/results_tables.py [--controllers FILE] [--out FILE]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.laws import BUILTIN
from ehfls_ros.core.scenarios import load_holdouts, resolve
from ehfls_ros.core.simulator import simulate
from ehfls_ros.core.tuning import NESTED

OUT = Path(__file__).parent / "results" / "results_tables.json"
# the structural gains: everything backstepping is tuned over (the larger laws add rates)
STRUCTURE = tuple(laws.law("backstepping").tuning_space)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--controllers", metavar="FILE")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    gains = load_controllers(Path(a.controllers) if a.controllers else None)
    rig, ideal, exp = load_rig("rig"), load_rig("ideal"), load_experiment()

    def run(algorithm, scenario, g=gains, seed=0, plant=rig):  # type: ignore[no-untyped-def]
        e, kind = resolve(scenario, exp)
        m = simulate(algorithm, kind, plant, g, e, seed).metrics
        return {"rmse": m.rmse, "peak_error": m.peak_error, "chattering": m.chattering}

    out: dict[str, dict[str, object]] = {"seed0": {}, "seeds012": {}, "ideal": {}, "holdout": {},
                                         "ablations": {}}
    for alg in BUILTIN:
        out["seed0"][alg] = {s: run(alg, s) for s in ("random", "step")}
        out["ideal"][alg] = {s: run(alg, s, plant=ideal)["rmse"] for s in ("random", "step")}
        out["seeds012"][alg] = {s: {k: sum(run(alg, s, seed=i)[k] for i in range(3)) / 3
                                    for k in ("rmse", "chattering")} for s in ("random", "step")}
        out["holdout"][alg] = {h: run(alg, h) for h in load_holdouts()}
    off = {}
    abc_off = gains.with_gains("abc", **dict.fromkeys(NESTED["abc"][1], 0.0))
    off["abc, adaptation off"] = {s: run("abc", s, abc_off)["rmse"] for s in ("random", "step")}
    nafbc_fuzzy_off = gains.with_gains("nafbc", **dict.fromkeys(NESTED["nafbc"][1], 0.0))
    off["nafbc, fuzzy adaptation off"] = {s: run("nafbc", s, nafbc_fuzzy_off)["rmse"]
                                          for s in ("random", "step")}
    all_off = nafbc_fuzzy_off.with_gains("nafbc", **dict.fromkeys(NESTED["abc"][1], 0.0))
    off["nafbc, all adaptation off"] = {s: run("nafbc", s, all_off)["rmse"] for s in ("random", "step")}
    beta = {"abc_beta, identification off": gains.with_gains("abc_beta", identification_rate=0.0),
            "abc_beta, theta_6 fixed": gains.with_gains(
                "abc_beta", **dict.fromkeys(NESTED["abc_beta"][1], 0.0))}
    for name, g in beta.items():
        off[name] = {s: run("abc_beta", s, g)["rmse"] for s in ("random", "step")}
    for larger in ("abc", "nafbc", "abc_beta"):
        structural = {k: getattr(gains.gains(larger), k) for k in STRUCTURE}
        bs = gains.with_gains("backstepping", **structural)
        off[f"backstepping with {larger}'s structural gains"] = {
            s: run("backstepping", s, bs)["rmse"] for s in ("random", "step")}
    out["ablations"] = off
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    for alg in BUILTIN:
        r, st = out["seed0"][alg]["random"], out["seed0"][alg]["step"]  # type: ignore[index]
        print(f"{alg:<13} random {r['rmse']:.1f} / {r['peak_error']:.1f}  step {st['rmse']:.1f} / "
              f"{st['peak_error']:.1f}")
    for name, v in off.items():
        print(f"{name:<45} {v['random']:.1f} / {v['step']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The identification loop closed (docs/identify.md, the study): for each truth, an
identification bag of the ``identify`` scenario through the lockstep graph (the tuned pid_vf),
a held-out bag of another seed, ``ehfls identify`` on them, then the model-based laws offline
(``ehfls sim``, bit-identical to lockstep) with three models: the nominal design file, the
identified one, and the truth's parameters (core/mismatch.scaled: for the comparison only).
Deterministic. Writes bench/results/identify_study.json and prints the tables.

``python bench/identify_study.py [--duration 90] [--held-out 10] [--work DIR] [--out FILE]``
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from ehfls_ros.cli import main as ehfls
from ehfls_ros.core.identify import FIELDS, IDENTIFIED
from ehfls_ros.core.mismatch import load_rigs, values
from ehfls_ros.core.rig import LoadRig
from ehfls_ros.core.schema import read_yaml

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "identify_study.json"
CASES = (("paper", "worn_rig"), ("hifi", "worn_rig"), ("hifi", "nominal"))
LAWS = ("backstepping", "abc", "nafbc", "abc_beta")
SCENARIOS = ("random", "step")


def launch(bag: Path, plant: str, mismatch: str, seed: int, duration: float) -> None:
    cmd = [sys.executable, "-m", "ehfls_ros", "launch", "--clock", "lockstep", "--scenario",
           "identify", "--algorithm", "pid_vf", "--mismatch", mismatch, "--plant-model", plant,
           "--seed", str(seed), "--duration", str(duration), "--bag", str(bag), "--out",
           str(bag.parent / f"{bag.name}.logs")]
    print("$ ehfls " + " ".join(cmd[3:]), flush=True)
    subprocess.run(cmd, check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})


def quiet(*args: str) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = ehfls(list(args))
    if rc != 0:
        raise SystemExit(f"ehfls {' '.join(args)} -> {rc}")
    return buf.getvalue()


def true_model(path: Path, truth: dict[str, float]) -> None:
    """config/rig.yaml with the truth's six values (the comparison's model, not a result)."""
    data = read_yaml(ROOT / "config" / "rig.yaml")
    for name in IDENTIFIED:
        *parents, leaf = FIELDS[name].split(".")
        node = data
        for part in parents:
            node = node[part]
        node[leaf] = float(truth[name])
    path.write_text("# the truth's parameters: the comparison's model (bench/identify_study.py)\n"
                    + yaml.safe_dump(data, sort_keys=False))


def rmse(d: Path, plant: str, mismatch: str, law: str, scenario: str, model: Path | None
         ) -> float:
    out = d / "sim.json"
    quiet("sim", "--algorithm", law, "--scenario", scenario, "--mismatch", mismatch,
          "--plant-model", plant, "--json", str(out), *(["--model-config", str(model)]
                                                        if model else []))
    return float(json.loads(out.read_text())["runs"][0]["rmse"])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=90.0,
                    help="the identification bag (90 s: whole periods of the B and C_t drifts)")
    ap.add_argument("--held-out", type=float, default=10.0, help="the held-out bag (seed 1)")
    ap.add_argument("--work", default="out/identify_study")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    work = Path(a.work)
    study: dict[str, object] = {"duration": a.duration, "held_out": a.held_out, "cases": {}}
    for plant, mismatch in CASES:
        d = work / f"{plant}_{mismatch}"
        d.mkdir(parents=True, exist_ok=True)
        for bag, seed, duration in (("id", 0, a.duration), ("held_out", 1, a.held_out)):
            if not (d / bag).exists():
                launch(d / bag, plant, mismatch, seed, duration)
        print(f"$ ehfls identify {d / 'id'} --out {d / 'model.yaml'} --validate "
              f"{d / 'held_out'}", flush=True)
        print(quiet("identify", str(d / "id"), "--out", str(d / "model.yaml"), "--validate",
                    str(d / "held_out")))
        side = json.loads((d / "model.identify.json").read_text())
        rigs = load_rigs("rig", mismatch_name=mismatch, plant_model=plant)
        truth = values(rigs.truth)
        # the truth's B and C_t drift: their means over the samples regressed on
        lr = LoadRig(rigs.truth, 0)
        t = np.arange(100, round(a.duration * 1000) - 100) * 1e-3
        means = {"damping": float(np.mean([lr.true_damping(x) for x in t])),
                 "leakage": float(np.mean([lr.true_leakage(x) for x in t]))}
        hf, cyl = rigs.truth.hifi, rigs.truth.load_cylinder
        effective = (cyl.bulk_modulus * cyl.total_volume / (cyl.total_volume + 2 * hf.line_volume)
                     if plant == "hifi" else cyl.bulk_modulus)
        true_model(d / "true.yaml", truth)
        rows = {}
        for law in LAWS:
            for scenario in SCENARIOS:
                runs = {"nominal": rmse(d, plant, mismatch, law, scenario, None),
                        "identified": rmse(d, plant, mismatch, law, scenario, d / "model.yaml"),
                        "true": rmse(d, plant, mismatch, law, scenario, d / "true.yaml")}
                rows[f"{law}/{scenario}"] = runs
                print(f"  {law:<13}{scenario:<7} RMSE nominal {runs['nominal']:8.1f} N, "
                      f"identified {runs['identified']:8.1f} N, true {runs['true']:8.1f} N "
                      f"({100 * (runs['identified'] / runs['true'] - 1):+.1f} %)", flush=True)
        study["cases"][f"{plant}/{mismatch}"] = {  # type: ignore[index]
            "estimates": side["estimates"], "nuisance": side["nuisance"], "fit": side["fit"],
            "validation": side["validation"], "truth": {k: truth[k] for k in IDENTIFIED},
            "truth_record_mean": means, "effective_bulk_modulus": effective, "rmse": rows}
    Path(a.out).write_text(json.dumps(study, indent=1) + "\n")
    print(f"identify_study: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The stability margins of the PI example's law (examples/ehfls_pi), the law of
docs/interface.md's controller node (the same with ki = 0) and test/conformance_controller.py's
defaults: the P gain (ki 0) and the integral gain (kp at its default) at which the force loop
goes unstable, by bisection over offline runs (lockstep is bit-identical to them).

    python bench/gain_margin.py [--out bench/results/gain_margin.json]

A run is unstable when a limit detector (force, stroke, pressure) trips, or when the force
error's sample-to-sample change, which the loop's oscillation dominates, is in the run's
last second more than 1.5x what it is in its second second. Each plant (the rig preset, the
ideal preset, the rig preset with the hifi plant), each scenario, 6 s, seed 0; then the
RMSE at the default gains and the oscillation's frequency just past the P limit.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate

LAW = "pi"
SCENARIOS = ("none", "random", "step")
LIMITS = ("force", "stroke", "pressure")
DURATION = 6.0
STEPS = 12  # bisection steps in log10: the limit to within 0.1 %


def _run(rig, kp: float, ki: float, scenario: str):
    gains = load_controllers().with_gains(LAW, kp=kp, ki=ki)
    return simulate(LAW, scenario, rig, gains, load_experiment().with_duration(DURATION), 0)


def unstable(rig, kp: float, ki: float, scenario: str) -> bool:
    res = _run(rig, kp, ki, scenario)
    if any(source in LIMITS for source in res.trips):
        return True
    d = np.diff(res.trace["reference"] - res.trace["force"])
    second, last = (float(np.sqrt(np.mean(d[i * 1000:(i + 1) * 1000] ** 2)))
                    for i in (1, int(DURATION) - 1))
    return last > 1.5 * second


def limit(stable_at: float, unstable_at: float, is_unstable) -> float:
    """The gain between a stable and an unstable one where the loop turns unstable."""
    lo, hi = stable_at, unstable_at
    for _ in range(STEPS):
        mid = (lo * hi) ** 0.5
        lo, hi = (lo, mid) if is_unstable(mid) else (mid, hi)
    return (lo * hi) ** 0.5


def oscillation_hz(rig, kp: float) -> float:
    res = _run(rig, kp, 0.0, "none")
    e = res.trace["reference"] - res.trace["force"]
    e = e[1000:] - e[1000:].mean()
    f = np.fft.rfftfreq(e.size, res.trace["t"][1] - res.trace["t"][0])
    a = np.abs(np.fft.rfft(e))
    a[f < 20.0] = 0.0  # the reference's 15 Hz and below
    return float(f[int(a.argmax())])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "gain_margin.json"))
    a = ap.parse_args()
    defaults = load_controllers().gains(LAW)
    plants = {"rig": load_rig("rig"), "ideal": load_rig("ideal"),
              "rig, hifi plant": load_rig("rig").with_plant_model("hifi")}
    out: dict[str, object] = {"law": LAW, "kp": defaults.kp, "ki": defaults.ki,
                              "duration_s": DURATION, "seed": 0, "plants": {}}
    t0 = time.perf_counter()
    for name, rig in plants.items():
        rows = {}
        for sc in SCENARIOS:
            kp_limit = limit(1e-6, 1e-3, lambda kp, sc=sc, rig=rig: unstable(rig, kp, 0.0, sc))
            ki_limit = limit(1e-6, 10.0,
                             lambda ki, sc=sc, rig=rig: unstable(rig, defaults.kp, ki, sc))
            rmse_p = _run(rig, defaults.kp, 0.0, sc).metrics.rmse
            rmse_pi = _run(rig, defaults.kp, defaults.ki, sc).metrics.rmse
            rows[sc] = {"kp_limit": kp_limit, "kp_margin": kp_limit / defaults.kp,
                        "ki_limit": ki_limit, "ki_margin": ki_limit / defaults.ki,
                        "rmse_ki0_N": rmse_p, "rmse_N": rmse_pi}
            print(f"{name:16s} {sc:6s}: unstable from kp {kp_limit:.4g} V/N "
                  f"({kp_limit / defaults.kp:.2f}x the default {defaults.kp:g}), ki "
                  f"{ki_limit:.4g} V/(N s) ({ki_limit / defaults.ki:.0f}x {defaults.ki:g}); "
                  f"RMSE {rmse_p:.0f} N (ki 0), {rmse_pi:.0f} N", flush=True)
        hz = oscillation_hz(rig, 1.1 * min(r["kp_limit"] for r in rows.values()))
        print(f"{name:16s} at 1.1x the P limit it oscillates at {hz:.1f} Hz", flush=True)
        out["plants"][name] = {"scenarios": rows, "oscillation_hz": hz}  # type: ignore[index]
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"-> {a.out} ({out['wall_s']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

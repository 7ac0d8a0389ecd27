"""A long run: the memory of each process over time, the bag complete, the recorder's flush.

    python bench/soak.py [--minutes 30] [--clock lockstep realtime] [--period 10]

One NAFBC run of ``--minutes`` of experiment per clock mode, composed layout, recorded
(MCAP): the resident memory (VmRSS) of every node process every ``--period`` s, its growth
per hour fitted after the warm-up (with its 95 % interval; target: below 5 MB/h), the bag
read back (one message per sample on every signal topic, nothing lost), the recorder's flush times
(p99), the monitor's lost samples. Writes bench/results/soak_<clock>.json and soak.md.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ehfls_ros.bag import read_signals
from ehfls_ros.interface import SIGNAL_TOPICS
from ehfls_ros.launch import STARTUP_MARGIN, LaunchOptions
from test.rosutil import Background, MemorySampler

OUT = Path(__file__).parent / "results"
TARGET_MB_PER_HOUR = 5.0


def soak(clock: str, minutes: float, period: float, tmp: Path) -> dict[str, Any]:
    duration = 60.0 * minutes
    bag = tmp / f"bag_{clock}"
    out = tmp / f"run_{clock}"
    t0 = time.monotonic()
    run = Background(LaunchOptions(clock=clock, duration=duration, algorithm="nafbc",
                                   bag=str(bag), out_dir=str(out), quiet=True))
    mem = MemorySampler(out, period)
    res = run.join(timeout=STARTUP_MARGIN + 20.0 * duration + 120.0)
    samples = mem.stop()
    wall = time.monotonic() - t0
    n = round(duration * 1000)
    sig = read_signals(bag)
    counts = {t: int(sig.counts.get(t, 0)) for t in SIGNAL_TOPICS if t in sig.counts}
    lost = {t: int(np.sum(np.diff(sig.stamps[t]) // 1_000_000 - 1)) for t in counts}
    memory = memory_stats(samples, wall, duration)
    rec = res.stats.get("bag_recorder", {})
    return {"clock": clock, "minutes": minutes, "wall_s": wall, "samples": n,
            "plant_samples": res.stats["plant_sim"]["samples"],
            "bag_counts": counts, "bag_lost": lost,
            # every sample's message (the sources publish a few beyond the last), no gap
            "bag_complete": all(c >= n for c in counts.values()) and not any(lost.values()),
            "monitor_lost": res.summary.get("lost_samples"),
            "flush_s": rec.get("flush_s"), "bag_bytes": sum(
                f.stat().st_size for f in bag.rglob("*") if f.is_file()),
            "memory": memory, "overloaded": res.overloaded,
            "rmse": res.summary["metrics"]["rmse"]}


def memory_stats(samples: dict[str, list[tuple[float, float]]], wall: float,
                 duration: float) -> dict[str, dict[str, Any]]:
    """Each process's RSS during the run: its growth fitted after the warm-up and up to the
    run's end (the rig's process's last sample), and its peak after it (the monitor's
    evaluation of the whole run, which reads its log back: a transient, not growth)."""
    # warm-up: the first 20 % of the wall time, and at least until the timing rings are full
    # (protocol/timing.Stats, 2**17 values each: their pages become resident as they fill,
    # the first 131 s of experiment, a few MB of each process)
    warmup = max(0.2 * wall, STARTUP_MARGIN + 140.0 * wall / duration)
    rig = [v for k, v in samples.items() if k.startswith("plant_sim")]
    end = rig[0][-1][0] if rig and rig[0] else wall
    memory = {}
    for name, series in samples.items():
        during = [(t, m) for t, m in series if t <= end]
        slope, ci, grown = MemorySampler.growth(during, warmup)
        memory[name] = {"first_mb": series[0][1], "last_mb": during[-1][1],
                        "max_mb": max(m for _, m in during), "mb_per_hour": slope,
                        "mb_per_hour_ci95": ci,
                        # per hour of experiment: a lockstep run does an hour's samples in less
                        "mb_per_experiment_hour": slope * wall / duration,
                        "grown_after_warmup_mb": grown, "samples": len(series),
                        "after_run_peak_mb": max((m for t, m in series if t > end), default=None),
                        "series": [[round(t, 1), round(m, 3)] for t, m in series]}
    return memory


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = []
    for r in rows:
        f = r["flush_s"] or {}
        lines += [f"**{r['clock']}, {r['minutes']:g} min of experiment** ({r['wall_s']:.0f} s "
                  f"wall; `python bench/soak.py --minutes {r['minutes']:g} --clock "
                  f"{r['clock']}`): bag {'complete' if r['bag_complete'] else 'INCOMPLETE'} "
                  f"({r['samples']} samples a topic, lost {sum(r['bag_lost'].values())}; "
                  f"{r['bag_bytes'] / 1e6:.0f} MB), monitor lost {r['monitor_lost']}, recorder "
                  f"flush p99 {1e3 * f.get('p99', float('nan')):.1f} ms (max "
                  f"{1e3 * f.get('max', float('nan')):.1f} ms, {f.get('count', 0)} flushes), "
                  f"RMSE {r['rmse']:.1f} N{', OVERLOADED' if r['overloaded'] else ''}.", "",
                  "| process | RSS first (MB) | last | max | growth after warm-up (MB/h of "
                  "wall, 95 % interval) | per hour of experiment | target | after the run |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, m in sorted(r["memory"].items()):
            slope, ci = m["mb_per_hour"], m.get("mb_per_hour_ci95")
            band = 0.0 if ci is None else ci  # a file of a run that kept no series: none
            ok = ("met" if slope + band < TARGET_MB_PER_HOUR else "**not met**"
                  if slope - band > TARGET_MB_PER_HOUR else "not shown: run longer")
            lines.append(f"| {name} | {m['first_mb']:.1f} | {m['last_mb']:.1f} | "
                         f"{m['max_mb']:.1f} | {slope:.2f}{'' if ci is None else f' +- {ci:.2f}'} | "
                         f"{m.get('mb_per_experiment_hour', slope):.2f} | {ok} | "
                         f"{_mb(m.get('after_run_peak_mb'))} |")
        lines.append("")
    return "\n".join(lines)


def _mb(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--clock", nargs="+", choices=("lockstep", "realtime"),
                    default=["lockstep", "realtime"])
    ap.add_argument("--period", type=float, default=10.0)
    a = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "91")
    OUT.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ehfls-soak-") as d:
        for clock in a.clock:
            r = soak(clock, a.minutes, a.period, Path(d))
            (OUT / f"soak_{clock}.json").write_text(json.dumps(r, indent=1) + "\n")
            print(markdown([r]), flush=True)
    # soak.md: each clock mode's last run (the one run now, the other's from its file)
    rows = [json.loads(p.read_text()) for c in ("lockstep", "realtime")
            if (p := OUT / f"soak_{c}.json").exists()]
    (OUT / "soak.md").write_text(markdown(rows))


if __name__ == "__main__":
    main()

"""The rig on one host and the host PC on another, in realtime: sensor-to-command latency and
the recorder's losses across the pair, against the same run on one host.

Two network namespaces joined by a veth pair, each process with a /dev/shm of its own
(test/netns.py; needs root), discovery by static peers. Each configuration runs ``--runs``
times, alternating. Writes bench/results/two_hosts.json.

``python bench/two_hosts.py [--duration 10] [--runs 2] [--algorithm nafbc]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from ehfls_ros.bag import open_reader
from ehfls_ros.interface import SIGNAL_TOPICS
from test.netns import two_hosts, unavailable

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "two_hosts.json"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "96"),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _counts(bag: Path) -> dict[str, int]:
    reader = open_reader(bag)
    try:
        return {c.topic.rsplit("/ehfls/", 1)[-1]: c.msgcount for c in reader.connections}
    finally:
        reader.close()


def _figures(out: Path, bag: Path, duration: float) -> dict[str, Any]:
    stats = {p.name.split(".")[0]: json.loads(p.read_text()) for p in out.rglob("*.stats.json")}
    summary = json.loads(next(out.rglob("metrics.summary.json")).read_text())
    plant = stats["plant_sim"]
    samples = round(duration * 1000)
    counts = _counts(bag)
    return {
        "plant_command_latency_ms": {k: plant["command_latency_s"][k] * 1e3 for k in ("p50", "p99", "max")},
        "monitor_latency_ms": {k: summary["latency_s"][k] * 1e3 for k in ("p50", "p99", "max")},
        "monitor_lost": summary["lost_samples"],
        "bag_missing": {t: samples - counts.get(t, 0) for t in SIGNAL_TOPICS
                        if t not in ("reference", "disturbance/displacement")},
        "overload": plant.get("overload"),
        "rmse_N": summary["metrics"]["rmse"],
    }


def one_host(work: Path, run: list[str], duration: float) -> dict[str, Any]:
    out, bag = work / "one", work / "one_bag"
    subprocess.run([sys.executable, "-m", "ehfls_ros", "launch", *run, "--bag", str(bag),
                    "--out", str(out)], env=_env(), check=True, capture_output=True, timeout=600)
    return _figures(out, bag, duration)


def across(work: Path, run: list[str], duration: float, index: int) -> dict[str, Any]:
    out, bag = work / "two", work / "two_bag"
    launch = [sys.executable, "-m", "ehfls_ros", "launch", *run, "--bag", str(bag)]
    with two_hosts("ehflsb", 90 + index % 5) as (rig, host):
        h = subprocess.Popen(host.command([*launch, "--part", "host", "--out", str(out / "host")]),
                             env=host.env(_env()), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            subprocess.run(rig.command([*launch, "--part", "rig", "--out", str(out / "rig")]),
                           env=rig.env(_env()), check=True, capture_output=True, timeout=600)
            h.wait(timeout=120)
        finally:
            h.kill()
    return _figures(out, bag, duration)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--algorithm", default="nafbc")
    a = ap.parse_args()
    if why := unavailable():
        print(f"two_hosts: {why}", file=sys.stderr)
        return 2
    run = ["--clock", "realtime", "--algorithm", a.algorithm, "--duration", str(a.duration)]
    rows: dict[str, list[dict[str, Any]]] = {"one host": [], "two hosts": []}
    for i in range(a.runs):
        for name in rows:
            with tempfile.TemporaryDirectory(prefix="ehfls-2h-") as tmp:
                f = (one_host(Path(tmp), run, a.duration) if name == "one host"
                     else across(Path(tmp), run, a.duration, i))
            rows[name].append(f)
            print(f"{name:<10} run {i}: monitor latency p50/p99 {f['monitor_latency_ms']['p50']:.2f}/"
                  f"{f['monitor_latency_ms']['p99']:.2f} ms, plant's command latency p99 "
                  f"{f['plant_command_latency_ms']['p99']:.2f} ms, bag missing {f['bag_missing']}, "
                  f"monitor lost {f['monitor_lost']}, overloaded "
                  f"{bool(f['overload'] and f['overload'].get('overloaded'))}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"duration_s": a.duration, "algorithm": a.algorithm,
                               "runs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

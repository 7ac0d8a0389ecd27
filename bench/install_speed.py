"""The offline real-time factor of a plain pip install: the package installed with only its
runtime requirements into a fresh venv, once with the per-sample core left as plain Python
(EHFLS_PURE_PYTHON=1 at install time, what every pip install gave before setup.py compiled
it) and once as pip builds it now (compiled by mypyc). Writes bench/results/install_speed.json.

The figure: NAFBC, random scenario, rig preset, simulated seconds per wall second from the
difference of a 20 s and a 2 s run in one process (start-up and imports cancel), best of
three, run by the installed venv's interpreter outside the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "install_speed.json"
SKIP = (".git", ".venv", "out", "build", "install", "log", "__pycache__", ".mypy_cache",
        ".ruff_cache", ".pytest_cache", "*.egg-info")

MEASURE = """
import json, time
from ehfls_ros.core import native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate
rig, gains = load_rig("rig"), load_controllers()
def run(d):
    exp = load_experiment().with_duration(d)
    t0 = time.perf_counter()
    simulate("nafbc", "random", rig, gains, exp, seed=0)
    return time.perf_counter() - t0
best = min(run(20.0) - run(2.0) for _ in range(3))
print(json.dumps({"compiled_core": native_active(), "real_time_factor": 18.0 / best}))
"""


def install(work: Path, pure: bool) -> Path:
    venv = work / ("plain" if pure else "compiled")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    src = work / f"src-{venv.name}"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*SKIP))
    env = {**os.environ, "EHFLS_PURE_PYTHON": "1" if pure else "0"}
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
           "-q", "--no-compile", "--disable-pip-version-check"]
    for args in (["-r", str(ROOT / "requirements.txt")], [str(src)]):
        done = subprocess.run([*pip, *args], env=env, capture_output=True, text=True)
        if done.returncode:  # this machine's pip config warns once per package: not those
            raise SystemExit("\n".join(ln for ln in done.stderr.splitlines() if "is ignored" not in ln))
    return venv


def measure(venv: Path, work: Path) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "EHFLS_PURE_PYTHON")}
    out = subprocess.run([str(venv / "bin" / "python"), "-c", MEASURE], cwd=work, env=env,
                         check=True, capture_output=True, text=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    rows = {}
    with tempfile.TemporaryDirectory(prefix="ehfls-install-") as tmp:
        work = Path(tmp)
        for name, pure in (("before: plain Python", True), ("now: compiled at install", False)):
            venv = install(work, pure)
            rows[name] = measure(venv, work)
            print(f"{name:<28} NAFBC {rows[name]['real_time_factor']:.1f}x real time "
                  f"(core compiled: {rows[name]['compiled_core']})")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"measure": "NAFBC, random, rig preset, (20 s - 2 s) / wall, "
                               "best of 3", "installs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

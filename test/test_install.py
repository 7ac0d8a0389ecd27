"""The package as others install it: built and tested in a colcon workspace with
pip-installed colcon, and pip-installed with only its runtime requirements into a fresh venv.

Both builds compile the per-sample core (setup.py, scripts/build_native.py) as the bootstrap
does for the checkout; the commands a user runs first then work and say what is wrong in
one line. The pip install builds it profile-guided in pip's isolated build environment (its
training needs the build requirements alone); the colcon build, in the development
environment the bootstrap's profile-guided build already ran in, builds it in one pass
(EHFLS_NATIVE_PGO=0: 80 s of the suite less).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ehfls_ros.interface import NODES, SIGNAL_TOPICS

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
# what `colcon test` runs here: the tests of the model, the protocols and the interface
# contract, which need no ROS graph (a plain `colcon test` runs the whole suite)
COLCON_SUBSET = ("test/test_protocol.py", "test/test_reference_metrics.py", "test/test_valve_sensors.py")
SKIP = (".git", ".venv", "out", "build", "install", "log", "__pycache__", ".mypy_cache",
        ".ruff_cache", ".pytest_cache", "*.egg-info")


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    return {**env, "PATH": f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}", "ROS_DOMAIN_ID": "162",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra}


def _run(cmd: list[str], cwd: Path, timeout: float = 300, **extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=_env(**extra), capture_output=True, text=True,
                          timeout=timeout)


def _source(to: Path) -> Path:
    """A copy of the package's sources (what a clone has), so no build output is shared."""
    shutil.copytree(ROOT, to, ignore=shutil.ignore_patterns(*SKIP))
    return to


def _test_result(ws: Path) -> str:
    return _run([str(VENV_BIN / "colcon"), "test-result", "--all"], ws).stdout


@pytest.mark.skipif(shutil.which("colcon", path=str(VENV_BIN)) is None,
                    reason="colcon is not installed (requirements-dev.txt)")
def test_colcon_builds_the_package_and_its_tests_run_and_fail(tmp_path):
    ws = tmp_path / "ws"
    _source(ws / "src" / "ehfls_ros")
    colcon = str(VENV_BIN / "colcon")
    build = _run([colcon, "build", "--event-handlers", "console_direct+"], ws, EHFLS_NATIVE_PGO="0")
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "ehfls_ros: compiled the per-sample core with mypyc" in build.stdout + build.stderr
    # sourced as a ROS user does: `ehfls` on the PATH, the nodes in lib/, the config found
    # through the ament index; every node answers --help with its parameters and exits
    script = ("source install/setup.bash && cd / && command -v ehfls && ehfls --version && "
              "python -c 'from ament_index_python.packages import get_package_share_directory "
              "as d; print(d(\"ehfls_ros\"))' && ehfls sim --algorithm pid_vf --duration 1 && "
              + " && ".join(f"{ws}/install/ehfls_ros/lib/ehfls_ros/{n} --help | head -1" for n in NODES))
    used = _run(["bash", "-c", script], ws, timeout=120)
    assert used.returncode == 0, used.stdout[-2000:] + used.stderr[-2000:]
    lines = used.stdout.splitlines()
    assert lines[0] == str(ws / "install" / "ehfls_ros" / "bin" / "ehfls")
    assert lines[1].endswith("per-sample core: compiled (mypyc)"), lines[1]
    assert lines[2] == str(ws / "install" / "ehfls_ros" / "share" / "ehfls_ros")
    assert any(line.startswith("pid_vf / random") and "RMSE" in line for line in lines), lines
    assert [line for line in lines if line.endswith(": an ehfls_ros node. Parameters "
            "(--ros-args -p NAME:=VALUE, or --params-file FILE):")] == [
        f"{n}: an ehfls_ros node. Parameters (--ros-args -p NAME:=VALUE, or --params-file FILE):"
        for n in NODES]
    test = _run([colcon, "test", "--return-code-on-test-failure", "--pytest-args", *COLCON_SUBSET], ws)
    assert test.returncode == 0, test.stdout[-3000:]
    summary = _test_result(ws)
    collected = _run([sys.executable, "-m", "pytest", "-q", "--collect-only", *COLCON_SUBSET], ROOT)
    n = int(collected.stdout.strip().splitlines()[-1].split()[0])
    assert n > 50 and f"Summary: {n} tests, 0 errors, 0 failures, 0 skipped" in summary, summary
    # a failing test fails `colcon test`
    (ws / "src" / "ehfls_ros" / "test" / "test_zz_fails.py").write_text(
        "def test_fails():\n    assert 1 + 1 == 3\n")
    failing = _run([colcon, "test", "--return-code-on-test-failure", "--pytest-args",
                    COLCON_SUBSET[0], "test/test_zz_fails.py"], ws)
    assert failing.returncode != 0
    assert "1 failure" in _test_result(ws)


def test_a_runtime_only_install_runs_the_first_commands(tmp_path):
    venv = tmp_path / "venv"
    # a venv of the runtime requirements alone (not even pip: this venv's pip installs into it)
    assert _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path).returncode == 0
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
           "--no-compile", "--disable-pip-version-check"]
    deps = _run([*pip, "-q", "-r", str(ROOT / "requirements.txt")], tmp_path, timeout=600)
    assert deps.returncode == 0, deps.stderr[-2000:]
    # pip's build isolation installs the build requirements (mypy); -v shows the build's output
    own = _run([*pip, "-v", str(_source(tmp_path / "src"))], tmp_path, timeout=600)
    assert own.returncode == 0, own.stderr[-2000:]
    assert "ehfls_ros: compiled the per-sample core with mypyc" in own.stdout + own.stderr
    assert ", profile-guided (" in own.stdout + own.stderr, own.stderr[-2000:]
    ehfls = str(venv / "bin" / "ehfls")
    # on the PATH: `ehfls` alone; the nodes (`ehfls run NODE`) shadow no command (vim's view)
    assert not [n for n in NODES if (venv / "bin" / n).exists()], sorted(
        p.name for p in (venv / "bin").iterdir())
    work = tmp_path / "work"
    work.mkdir()
    version = _run([ehfls, "--version"], work)
    assert version.stdout.strip() == "ehfls_ros 0.2.0, per-sample core: compiled (mypyc)", version
    sim = _run([ehfls, "sim", "--algorithm", "abc", "--scenario", "step", "--duration", "1"], work)
    assert sim.returncode == 0 and "RMSE" in sim.stdout, sim.stderr
    bag = work / "bag"
    params = work / "params.yaml"  # made durable every 0.1 s, as a killed recording would be
    params.write_text("/ehfls/bag_recorder:\n  ros__parameters:\n    flush_period: 0.1\n")
    launched = _run([ehfls, "launch", "--algorithm", "pid_vf", "--duration", "1", "--bag", str(bag),
                     "--params-file", str(params)], work)
    assert launched.returncode == 0, launched.stderr[-2000:]
    for cmd in (["evaluate", str(bag)], ["bag", "info", str(bag)]):
        done = _run([ehfls, *cmd], work)
        assert done.returncode == 0 and done.stdout, (cmd, done.stderr)
    # a recording killed mid-run: the MCAP file cut in the middle of a chunk, no metadata
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    (bag / "metadata.yaml").unlink()
    unrecovered = _run([ehfls, "evaluate", str(bag)], work)
    assert unrecovered.returncode != 0 and len(unrecovered.stderr.strip().splitlines()) == 1, unrecovered
    assert "ehfls bag recover" in unrecovered.stderr, unrecovered.stderr
    recovered = _run([ehfls, "bag", "recover", str(bag)], work)
    assert recovered.returncode == 0, recovered.stderr
    info = _run([ehfls, "bag", "info", str(bag)], work)
    assert info.returncode == 0 and all(t in info.stdout for t in SIGNAL_TOPICS), info.stdout
    # a bag that is no bag: one line, exit 1, no traceback
    nothing = _run([ehfls, "bag", "recover", str(work / "missing")], work)
    assert nothing.returncode != 0 and len(nothing.stderr.strip().splitlines()) == 1, nothing.stderr

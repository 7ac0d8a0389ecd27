"""An overloaded realtime run is a result, not a secret: the plant's process is stopped for
0.2 s (SIGSTOP, as when the machine stands still); the run is marked overloaded in its result,
its bag's metadata and `ehfls evaluate`, or, with overload_action halt, it ends there with the
valve at null and the launch command exits non-zero."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ehfls_ros.bag import custom_data, read_signals

from .rosutil import Background, opts, pid_of, ros_domain, wait_for_sample

ROOT = Path(__file__).resolve().parents[1]
STOP_S = 0.2


def _stall(pattern: str) -> None:
    """The plant's process stopped STOP_S, a second or so into its experiment (at the
    plant's sample 1000, as its status says it)."""
    pid = pid_of(pattern, 40.0)
    wait_for_sample(1000, within=60.0)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(STOP_S)
    os.kill(pid, signal.SIGCONT)


def test_a_stalled_run_is_marked_overloaded_in_its_result_bag_and_evaluation(tmp_path):
    bag = tmp_path / "bag"
    with ros_domain(141):
        run = Background(opts(tmp_path, clock="realtime", duration=4.0, algorithm="pid_vf",
                              bag=str(bag), processes="per-node"))
        _stall(f"run plant_sim --ros-args --params-file {tmp_path}")
        res = run.join()
    assert not res.failed, res.failure_log
    over = res.overload
    assert over is not None and over["overloaded"] and not over["halted"], over
    assert over["longest_stall_s"] >= 0.9 * STOP_S, over
    assert over["threshold_s"] == 0.010 and over["first_sample"] > 0
    assert res.stats["plant_sim"]["samples"] == 4000  # continue: the run went on to its end
    # the bag says so in its metadata (standard readers show custom_data) and its status
    meta = custom_data(bag)
    assert '"overloaded": true' in meta["ehfls_result.overload"], meta
    sig = read_signals(bag)
    assert sig.overload is not None and sig.overload["overloaded"], sig.overload
    assert sig.result["overload"]["longest_stall_s"] >= 0.9 * STOP_S
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "ehfls_ros", "evaluate", str(bag)],
                         capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "OVERLOADED (longest stall" in out.stdout, out.stdout


def test_overload_action_halt_ends_the_run_with_the_valve_at_null(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("/ehfls/plant_sim:\n  ros__parameters:\n    overload_action: halt\n")
    bag = tmp_path / "bag"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with ros_domain(142):
        env.update({k: os.environ[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        proc = subprocess.Popen(
            [sys.executable, "-m", "ehfls_ros", "launch", "--clock", "realtime", "--duration",
             "6", "--algorithm", "pid_vf", "--params-file", str(params), "--bag", str(bag),
             "--processes", "per-node", "--out", str(tmp_path / "run")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            _stall(f"run plant_sim --ros-args --params-file {tmp_path}")
            stdout, stderr = proc.communicate(timeout=120)
        finally:
            proc.kill()
    assert proc.returncode == 1, (stdout, stderr)
    assert "HALTED by overload" in stdout, stdout
    sig = read_signals(bag)
    last = sig.stamps["force"]
    assert 0 < last.size < 6000  # it ended at the stall, not at its duration
    # said on status (its message, unless a latched interlock's takes precedence)
    assert any(v.get("overload_halted") == "true" for _t, v, _m in sig.status), sig.status[-3:]
    assert sig.overload is not None and sig.overload["overloaded"]
    plant = json.loads((tmp_path / "run" / "plant_sim.stats.json").read_text())
    assert plant["overload"]["halted"] and plant["valve_voltage_at_end"] == 0.0, plant["overload"]

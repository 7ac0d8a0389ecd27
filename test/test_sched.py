"""Real-time priority of the rig's processes (SCHED_FIFO): through the launcher, and by hand
(only when asked)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ehfls_ros.launch import LaunchError, LaunchOptions, launch, priority
from ehfls_ros.launch.topology import GROUPED, PER_NODE

PROBE = ("from ehfls_ros.ros.sched import apply_realtime_priority, realtime_priority; "
         "print(apply_realtime_priority(), realtime_priority())")


def _probe(value: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          env={**os.environ, "EHFLS_RT_PRIORITY": value}, timeout=60)


def fifo_permitted() -> bool:
    try:
        return _probe("1").stdout.split() == ["1", "1"]
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")
def test_a_node_process_runs_at_the_priority_it_is_given():
    done = _probe("37")
    assert done.stdout.split() == ["37", "37"], done.stderr
    assert _probe("0").stdout.split() == ["0", "0"]


def test_a_node_process_takes_sched_fifo_only_when_asked():
    """What run_nodes calls before rclpy.init: unasked, a process keeps normal scheduling (it
    took SCHED_FIFO 50); run_nodes asks for nothing of its own."""
    import inspect

    from ehfls_ros.ros import runner

    env = {k: v for k, v in os.environ.items() if k != "EHFLS_RT_PRIORITY"}
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          env=env, timeout=60)
    assert done.stdout.split() == ["0", "0"], done.stderr
    assert "apply_realtime_priority()" in inspect.getsource(runner.run_nodes)


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")
def test_asked_by_the_environment_a_node_process_takes_the_priority():
    """EHFLS_RT_PRIORITY, which ``ehfls run --rt-priority`` and the launcher set."""
    env = {k: v for k, v in os.environ.items() if k != "EHFLS_RT_PRIORITY"}
    for extra, expected in (({"EHFLS_RT_PRIORITY": "0"}, ["0", "0"]),
                            ({"EHFLS_RT_PRIORITY": "12"}, ["12", "12"])):
        done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                              env={**env, **extra}, timeout=60)
        assert done.stdout.split() == expected, (extra, done.stderr)


@pytest.mark.parametrize("own, given, expected", [
    ([], None, None), (["--rt-priority", "50"], None, 50), (["--rt-priority=7"], None, 7),
    ([], 0, 0), (["--rt-priority", "3"], 9, 3), (["--rt-priority", "5", "--rt-priority=6"], None, 6)])
def test_ehfls_run_takes_the_priority_before_or_after_the_node(own, given, expected):
    from ehfls_ros.cli.graph import _run_priority

    assert _run_priority(given, own) == expected


@pytest.mark.parametrize("args, match", [
    (["plant_sim", "--rt-priority", "120"], "--rt-priority must be 0 (off) to 99, got 120"),
    (["--rt-priority", "-1", "plant_sim"], "--rt-priority must be 0 (off) to 99, got -1"),
    (["plant_sim", "--rt-priority"], "--rt-priority must be an integer, got ''"),
    (["plant_sim", "--bogus"], "unknown argument '--bogus' (the nodes' parameters go after "
                               "--ros-args"),
])
def test_ehfls_run_refuses_a_bad_option_in_one_line_before_the_node_starts(args, match):
    done = subprocess.run([sys.executable, "-m", "ehfls_ros", "run", *args], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ehfls run: {match}"), done.stderr


@pytest.mark.parametrize("value", ["high", "120", "-3"])
def test_a_bad_priority_is_one_line_and_normal_scheduling(value):
    done = _probe(value)
    assert done.returncode == 0
    assert done.stdout.split() == ["0", "0"]
    assert done.stderr.count("\n") == 1 and "EHFLS_RT_PRIORITY" in done.stderr


def test_the_rig_processes_get_the_priority_and_the_host_does_not():
    for groups in (GROUPED, PER_NODE):
        for g in groups:
            host = "metrics" in g
            assert priority("realtime", list(g), None) == (0 if host else 50)
            assert priority("lockstep", list(g), None) == (0 if host else 50)
            assert priority("lockstep", list(g), 0) == 0
            assert priority("lockstep", list(g), 20) == (0 if host else 20)
    assert priority("realtime", ["metrics", "bag_recorder"], None) == 0


def test_launch_rejects_a_priority_out_of_range(tmp_path):
    with pytest.raises(LaunchError, match="rt-priority"):
        launch(LaunchOptions(rt_priority=100, out_dir=str(tmp_path)))

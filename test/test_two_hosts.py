"""The rig on one host, the host PC (monitor, recorder) on another: two network namespaces
joined by a veth pair (test/netns.py), discovery by static peers, nothing shared but the
network (each host has a /dev/shm of its own, so every message crosses the pair over UDP).

A lockstep experiment run so records a bag whose signal topics are bit-identical, message
for message and log time for log time, to the one-host run's.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ehfls_ros.bag import open_reader
from ehfls_ros.interface import SIGNAL_TOPICS

from .netns import two_hosts, unavailable

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = "161"
RUN = ["--algorithm", "pid_vf", "--scenario", "step", "--duration", "1.5", "--seed", "2"]

pytestmark = pytest.mark.skipif(bool(unavailable()), reason=unavailable() or "available")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": DOMAIN,
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _launch(extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "ehfls_ros", "launch", *RUN, *extra]


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    reader = open_reader(bag)
    try:
        out: dict[str, list[tuple[int, bytes]]] = {}
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
        return out
    finally:
        reader.close()


def test_rig_and_host_on_two_hosts_record_the_one_host_bag(tmp_path):
    one = subprocess.run(_launch(["--bag", str(tmp_path / "one"), "--out", str(tmp_path / "o1")]),
                         env=_env(), capture_output=True, text=True, timeout=120)
    assert one.returncode == 0, one.stderr[-2000:]
    with two_hosts("ehfls2h", 61) as (rig, host):
        bag = tmp_path / "two"
        host_run = subprocess.Popen(
            host.command(_launch(["--part", "host", "--bag", str(bag), "--out", str(tmp_path / "h")])),
            env=host.env(_env()), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            rig_run = subprocess.run(
                rig.command(_launch(["--part", "rig", "--bag", str(bag), "--out", str(tmp_path / "r")])),
                env=rig.env(_env()), capture_output=True, text=True, timeout=180)
            out, err = host_run.communicate(timeout=60)
        finally:
            host_run.kill()
    assert rig_run.returncode == 0, rig_run.stderr[-2000:]
    assert "the rig's part: the plant ran 1500 samples" in rig_run.stdout, rig_run.stdout
    assert host_run.returncode == 0, err[-2000:]
    # the host's part evaluated the run as the one-host launch did, to the digit
    assert out.splitlines()[-1].split(", wall")[0] == one.stdout.splitlines()[-1].split(", wall")[0]
    # the rig's part has no recorder of its own: the bag is the host's
    assert not (tmp_path / "r" / "bag_recorder.stats.json").exists()
    a, b = _messages(tmp_path / "one"), _messages(bag)
    signals = [f"/ehfls/{t}" for t in SIGNAL_TOPICS]
    for topic in signals:
        assert len(a[topic]) >= 1500, topic
        assert len(b[topic]) == len(a[topic]), (topic, len(b[topic]), len(a[topic]))
        assert b[topic] == a[topic], f"{topic}: the two-host bag differs from the one-host bag"
    assert set(a) == set(b)  # status and metrics too (their contents carry wall-clock figures)

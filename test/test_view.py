"""ehfls view: the rig's topics over the Foxglove WebSocket protocol, checked with a plain
`websockets` client that subscribes and decodes force messages (CDR, as passed through)."""

from __future__ import annotations

import asyncio
import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ehfls_ros.bag import read_signals
from ehfls_ros.bag.base import typestore

from .rosutil import Background, opts, ros_domain

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 serves (the Foxglove WebSocket protocol)
MESSAGE_DATA = 0x01


def _collect(port: int, topic: str, count: int, within: float) -> tuple[dict, list[tuple[int, bytes]]]:
    """Connect (retrying until the server is up), subscribe to ``topic`` and return its
    channel advertisement and up to ``count`` (log time, payload) messages."""
    import websockets

    async def run() -> tuple[dict, list[tuple[int, bytes]]]:
        deadline = time.monotonic() + within
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                              max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)
        channel: dict = {}
        got: list[tuple[int, bytes]] = []
        async with ws:
            while time.monotonic() < deadline and len(got) < count:
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
                except (TimeoutError, websockets.exceptions.ConnectionClosed):
                    break  # the run (and its view) ended
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise" and not channel:
                        for c in msg["channels"]:
                            if c["topic"] == topic:
                                channel = c
                                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                    {"id": 7, "channelId": c["id"]}]}))
                    continue
                if frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    assert sub == 7
                    got.append((log_time, bytes(frame[13:])))
        return channel, got

    return asyncio.run(run())


def _check_force(channel: dict, got: list[tuple[int, bytes]]) -> np.ndarray:
    assert channel["encoding"] == "cdr" and channel["schemaName"] == "geometry_msgs/msg/WrenchStamped"
    assert channel["schemaEncoding"] == "ros2msg" and "MSG: std_msgs/Header" in channel["schema"]
    ts = typestore()
    stamps = []
    for log_time, payload in got:
        msg = ts.deserialize_cdr(payload, "geometry_msgs/msg/WrenchStamped")
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert msg.header.frame_id == "load_cell" and np.isfinite(msg.wrench.force.x)
        assert log_time == stamp  # per-sample topics: logged at the sample's stamp
        stamps.append(stamp)
    return np.asarray(stamps)


def test_launch_view_serves_the_live_force_to_a_foxglove_client(tmp_path):
    port = 18765
    with ros_domain(146):
        run = Background(opts(tmp_path, clock="lockstep", duration=30.0, algorithm="pid_vf",
                              view=True, view_port=port))
        channel, got = _collect(port, "/ehfls/force", 2000, 120.0)
        res = run.join()
    logs = {p.name: p.read_text()[-600:] for p in res.out_dir.glob("*.log")}
    assert len(got) >= 200, (len(got), channel, logs)
    stamps = _check_force(channel, got)
    # in order, on the sample grid (the server drops what a slow client cannot take, so a
    # loaded machine may leave gaps; bench/view_cost.py measures the rates)
    assert np.all(np.diff(stamps) > 0) and np.all(np.diff(stamps) % 1_000_000 == 0)
    assert res.returncodes.get("view") in (0, -2, 130), res.returncodes  # stopped with the run
    assert "view: serving" in (res.out_dir / "view.log").read_text()


def test_view_serves_a_bag_decimated(tmp_path):
    bag = tmp_path / "bag"
    with ros_domain(147):
        Background(opts(tmp_path, clock="lockstep", duration=2.0, algorithm="pid_vf",
                        bag=str(bag))).join()
    port = 18766
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "view", str(bag), "--port",
                             str(port), "--decimation", "10", "--wait", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        channel, got = _collect(port, "/ehfls/force", 200, 60.0)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    stamps = _check_force(channel, got)
    recorded = read_signals(bag).stamps["force"]
    np.testing.assert_array_equal(stamps, recorded[::10][:stamps.size])  # every 10th sample
    assert stamps.size == 200
    assert "view: served" in out


def test_view_refuses_a_bad_port_in_one_line():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "ehfls_ros", "view", "--port", "70000"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and r.stderr.strip() == (
        "ehfls view: --port must be 1 to 65535, got 70000"), r.stderr

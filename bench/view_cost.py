"""What `ehfls view` costs: the view process's CPU at the graph's rate, and at 1 kHz.

A lockstep run of the graph with ``--view`` (the view node at normal priority beside it), a
Foxglove WebSocket client (``websockets``) subscribed to every channel; the view's CPU time
(/proc/PID/stat) over a window of the run. Lockstep runs the graph as fast as it can (its
speed in x real time from the plant's statistics), so the view takes in 6000 x speed
messages a second (six per-sample topics); its cost at 1 kHz is its cores divided by the
speed. The client's received rate is said too (a slow client is dropped messages by the
server's backlog, not the graph). Written to bench/results/view_cost.json.

    python bench/view_cost.py
"""

from __future__ import annotations

import asyncio
import json
import os
import struct
import threading
import time
from pathlib import Path
from typing import Any

from ehfls_ros.launch import LaunchOptions
from ehfls_ros.launch.supervise import cpu_seconds
from test.rosutil import Background, pid_of

OUT = Path(__file__).parent / "results"
PER_SAMPLE_TOPICS = 6  # force, displacement, pressure, disturbance, reference, valve command


def _client(port: int, stop: threading.Event, counts: list[int]) -> None:
    import websockets

    async def run() -> None:
        while not stop.is_set():
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                              subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                await asyncio.sleep(0.2)
        else:
            return
        async with ws:
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":  # the server advertises channels as they come
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif frame[0] == 0x01:
                    struct.unpack_from("<IQ", frame, 1)
                    counts[0] += 1

    asyncio.run(run())


def measure(tmp: Path, decimation: int, port: int) -> dict[str, Any]:
    out = tmp / f"d{decimation}"
    extra = {"view": {"decimation": decimation}}
    run = Background(LaunchOptions(clock="lockstep", duration=30.0, algorithm="pid_vf",
                                   view=True, view_port=port, out_dir=str(out), quiet=True,
                                   extra=extra))
    pid = pid_of(f"ehfls_ros run view --ros-args --params-file {out}", 60.0)
    counts, stop = [0], threading.Event()
    client = threading.Thread(target=_client, args=(port, stop, counts), daemon=True)
    client.start()
    while counts[0] < 1000:  # subscribed and streaming
        time.sleep(0.1)
    c0, n0, t0 = cpu_seconds(pid), counts[0], time.monotonic()
    time.sleep(8.0)
    c1, n1, t1 = cpu_seconds(pid), counts[0], time.monotonic()
    stop.set()
    res = run.join()
    speed = res.stats["plant_sim"]["samples"] / 1000 / max(
        res.stats["plant_sim"]["lockstep_wall_s"], 1e-9)  # x real time
    cores = (c1 - c0) / (t1 - t0)
    taken = PER_SAMPLE_TOPICS * 1000 * speed  # messages per s the view takes in
    return {"decimation": decimation, "lockstep_speed": speed, "wall_s": t1 - t0,
            "view_cpu_s": c1 - c0, "view_cores": cores,
            "cpu_per_message_taken_us": cores / taken * 1e6,
            # the graph at 1 kHz: the same work per message at 6000 messages a second
            "cores_at_1khz": cores / speed,
            "client_messages_per_s": (n1 - n0) / (t1 - t0)}


def main() -> None:
    import tempfile

    os.environ.setdefault("ROS_DOMAIN_ID", "97")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rows = []
    with tempfile.TemporaryDirectory(prefix="ehfls-view-") as d:
        for i, decimation in enumerate((1, 10)):
            row = measure(Path(d), decimation, 18900 + i)
            rows.append(row)
            print(f"decimation {decimation}: the view {row['view_cores']:.3f} cores with the "
                  f"graph at {row['lockstep_speed']:.2f}x real time, "
                  f"{row['cpu_per_message_taken_us']:.1f} us a message taken in: "
                  f"{row['cores_at_1khz']:.3f} cores at 1 kHz; the client received "
                  f"{row['client_messages_per_s']:.0f} messages/s", flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "view_cost.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

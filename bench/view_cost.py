"""What `ehfls view` costs: the view process's CPU per message it passes on, and at 1 kHz.

A lockstep run of the graph with ``--view`` (the view node at normal priority beside it), a
Foxglove WebSocket client (``websockets``) subscribed to every channel; the view's CPU time
(/proc/PID/stat) over a window of the run against the messages the client received in it.
Lockstep runs the graph as fast as it can, so the window holds more samples than wall
seconds; the cost at 1 kHz is the per-message cost times the messages a realtime second has
(the six per-sample topics at 1 kHz divided by the decimation). Written to
bench/results/view_cost.json.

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
            subscribed = False
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise" and not subscribed:
                        subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(msg["channels"])]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        subscribed = True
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
    per_message = (c1 - c0) / max(n1 - n0, 1)
    realtime_rate = PER_SAMPLE_TOPICS * 1000 / decimation
    return {"decimation": decimation, "messages": n1 - n0, "wall_s": t1 - t0,
            "view_cpu_s": c1 - c0, "messages_per_s": (n1 - n0) / (t1 - t0),
            "cpu_per_message_us": per_message * 1e6,
            "cores_at_1khz": per_message * realtime_rate,
            "lockstep_speed": res.stats["plant_sim"]["samples"] / 1000 / max(
                res.stats["plant_sim"]["lockstep_wall_s"], 1e-9)}


def main() -> None:
    import tempfile

    os.environ.setdefault("ROS_DOMAIN_ID", "97")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rows = []
    with tempfile.TemporaryDirectory(prefix="ehfls-view-") as d:
        for i, decimation in enumerate((1, 10)):
            row = measure(Path(d), decimation, 18900 + i)
            rows.append(row)
            print(f"decimation {decimation}: {row['messages']} messages in {row['wall_s']:.1f} s, "
                  f"{row['cpu_per_message_us']:.1f} us of CPU each: "
                  f"{row['cores_at_1khz']:.3f} cores at 1 kHz", flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "view_cost.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""Helpers for the tests that run real nodes over DDS on loopback."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ehfls_ros.launch import LaunchOptions, LaunchResult, launch


@contextmanager
def ros_domain(domain: int) -> Iterator[None]:
    """Every ROS test gets its own domain; traffic stays on this machine."""
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Background:
    """``launch(options)`` in a thread; ``join()`` returns its result or raises its error."""

    def __init__(self, options: LaunchOptions):
        self.options = options
        self.result: LaunchResult | None = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.result = launch(self.options)
        except BaseException as exc:
            self.error = exc

    def join(self, timeout: float = 180.0) -> LaunchResult:
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError("launch did not finish")
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def opts(tmp_path: Any, **kw: Any) -> LaunchOptions:
    kw.setdefault("out_dir", str(tmp_path / "run"))
    return LaunchOptions(**kw)


def pid_of(pattern: str, within: float) -> int:
    """The first process whose command line matches ``pattern`` (pgrep -f), waiting up to
    ``within`` seconds for it to appear; the test fails if none does."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
        if out:
            return int(out[0])
        time.sleep(0.02)
    raise AssertionError(f"no process matches {pattern!r} after {within} s")


# a lockstep run that outlasts what a test does in it on a loaded machine (each command's or
# each DDS participant's start-up is seconds, the lockstep's 1000 samples a fraction of one),
# ended by the test with stop_rig()
LONG_LOCKSTEP_S = 400.0


def stop_rig(tmp_path: Any) -> None:
    """End the run started under ``tmp_path`` (its params file is there): SIGINT to the
    process of its plant, the launcher's clean stop; nothing if it has already ended."""
    with contextlib.suppress(AssertionError, ProcessLookupError):  # (gone, or going)
        os.kill(pid_of(f"run plant_sim.*--params-file {tmp_path}/", 5.0), signal.SIGINT)


def wait_for_recording(bag: Any, within: float, at_least: int = 100_000) -> None:
    """Wait until the bag's first flush is on disk: the experiment is under way (start-up can
    take longer than the launcher's margin on a loaded machine); fail after ``within`` s."""
    deadline = time.monotonic() + within
    while bytes_in(bag) < at_least:
        if time.monotonic() > deadline:
            raise AssertionError(f"{bag}: fewer than {at_least} bytes recorded after {within} s")
        time.sleep(0.1)


def bytes_in(directory: Any) -> int:
    total = 0
    for f in directory.glob("*") if directory.is_dir() else ():
        with contextlib.suppress(FileNotFoundError):  # sqlite3's journal comes and goes
            total += f.stat().st_size
    return total


HOST_DRAIN_LIMIT = 0.5  # s: hosts this far behind at the end were starved
HOST_LAG_LIMIT = 0.2  # s: the per-sample writers' history (interface.SIGNAL_QOS, 200 samples)


def machine_overloaded(res: LaunchResult, induced: int = 0, joins_late: bool = False) -> str:
    """Why a realtime run says nothing about realtime performance, or '': the plant's own
    overload report (protocol/overload.py) shows more stalls of its ticks than the
    ``induced`` ones, or the plant joined the experiment late (``joins_late``: the test
    makes it), so the machine, not the rig, decided the losses. The tests assert the
    protocol on every run and the performance only on runs this returns '' for."""
    over = res.overload
    plant = res.stats.get("plant_sim") or {}
    first = int(plant.get("first_sample") or 0)
    if first > 0 and not joins_late:
        return (f"the machine overloaded this realtime run: its start-up took longer than the "
                f"launcher's margin, and the plant joined the experiment at sample {first}")
    lag = float(plant.get("hosts_max_lag_s") or 0.0)
    if lag > HOST_LAG_LIMIT:
        return (f"the machine overloaded this realtime run: the host's readers (monitor, "
                f"recorder, at normal priority beside the rig's real-time processes) fell "
                f"{lag:.2f} s behind the plant, beyond the writers' {HOST_LAG_LIMIT} s history")
    drain = plant.get("hosts_drain_s")
    if drain is not None and drain > HOST_DRAIN_LIMIT:
        return (f"the machine overloaded this realtime run: the host's readers (monitor, "
                f"recorder, at normal priority beside the rig's real-time processes) took "
                f"{drain:.2f} s after the last sample to have it (a few hundredths where "
                "they get the CPU)")
    if over is None or over["stalls_over"] <= induced:
        return ""
    return (f"the machine overloaded this realtime run: {over['stalls_over']} stalls of the "
            f"plant's ticks over {over['threshold_s'] * 1e3:.0f} ms ({induced} induced), the "
            f"longest {over['longest_stall_s'] * 1e3:.0f} ms; its performance assertions "
            "say nothing here (bench/graph.py measures it)")


def wait_for_sample_0(log: Any, within: float) -> None:
    """Wait until the plant has logged when its sample 0 is due (realtime), then until that
    instant: the experiment is under way whatever the recorder's pace."""
    from pathlib import Path

    log = Path(log)
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace") if log.exists() else ""
        if "realtime: sample 0 in " in text:
            time.sleep(float(text.split("realtime: sample 0 in ")[1].split()[0]))
            return
        if "realtime: starting " in text:  # sample 0 was due already
            return
        time.sleep(0.1)
    raise AssertionError(f"the plant did not start within {within} s ({log})")


def wait_for_sample(k: int, within: float, namespace: str = "/ehfls",
                    after_now: bool = False) -> int:
    """Wait until the plant says on its ``status`` (twice a second, key ``sample``) that it
    has reached sample ``k`` (``after_now``: ``k`` samples past the one it says now): a graph
    test acts at a point of the experiment, not at a wall-clock instant a loaded machine can
    move. Returns the sample it said; fails after ``within`` seconds (the domain is the
    test's, ros_domain)."""
    return wait_for_status("status", "/interlocks", "sample", k, within, namespace, after_now)


def wait_for_status(topic: str, name_suffix: str, key: str, k: int, within: float,
                    namespace: str = "/ehfls", after_now: bool = False) -> int:
    """Wait until a DiagnosticArray ``topic`` (the plant's ``status``, the monitor's
    ``metrics``) says ``key`` >= ``k`` in its status named ``...name_suffix``; the value it
    said. ``after_now``: ``k`` past the value said first (its transient history drained)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from ehfls_ros.ros.qos import STATUS_QOS

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["--ros-args", "--log-level", "warn"])
    seen = [-1]

    def on_status(msg: DiagnosticArray) -> None:
        for st in msg.status:
            for kv in st.values:
                if kv.key == key and st.name.endswith(name_suffix):
                    seen[0] = max(seen[0], int(kv.value))

    try:
        node = rclpy.create_node("test_wait_for_status", context=ctx)
        node.create_subscription(DiagnosticArray, f"{namespace}/{topic}", on_status, STATUS_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        deadline = time.monotonic() + within
        target = None if after_now else k
        while target is None or seen[0] < target:
            if time.monotonic() > deadline:
                raise AssertionError(f"{topic} did not say {key} {target if target is not None else k} "
                                     f"within {within} s (last said: {seen[0]})")
            executor.spin_once(timeout_sec=0.1)
            if target is None and seen[0] >= 0:
                end = time.monotonic() + 0.3  # the rest of the transient history
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                target = seen[0] + k
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return seen[0]


def plant_log(out_dir: Any, text: str, within: float) -> str:
    """The log of the plant's process (``plant_sim*.log`` in the run's directory, whatever the
    layout) once it contains ``text``; fails after ``within`` seconds."""
    from pathlib import Path

    deadline = time.monotonic() + within
    while True:
        logs = sorted(Path(out_dir).glob("plant_sim*.log"))
        log = logs[0].read_text(errors="replace") if logs else ""
        if text in log:
            return log
        if time.monotonic() > deadline:
            raise AssertionError(f"{text!r} not in the plant's log after {within} s: {log[-2000:]}")
        time.sleep(0.1)


class MemorySampler:
    """The resident memory (VmRSS) of a run's node processes, sampled every ``period`` s in
    a thread: the processes whose command line names the run's params file (``out_dir``).
    ``samples[name]`` is a list of (seconds since start, MB)."""

    def __init__(self, out_dir: Any, period: float = 10.0):
        self.params = str(Path(out_dir) / "params.yaml")
        self.period = period
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _processes(self) -> dict[str, int]:
        out = {}
        for pid in subprocess.run(["pgrep", "-f", self.params], capture_output=True,
                                  text=True).stdout.split():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            words = [w.decode(errors="replace") for w in cmd]
            if "run" in words:  # python -m ehfls_ros run NODE+NODE --ros-args ...
                out[words[words.index("run") + 1]] = int(pid)
        return out

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            now = time.monotonic() - self._t0
            for name, pid in self._processes().items():
                try:
                    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                        if line.startswith("VmRSS:"):
                            mb = int(line.split()[1]) / 1024.0
                            self.samples.setdefault(name, []).append((now, mb))
                except OSError:
                    pass

    def stop(self) -> dict[str, list[tuple[float, float]]]:
        self._stop.set()
        self._thread.join(self.period + 5.0)
        return self.samples

    @staticmethod
    def growth(series: list[tuple[float, float]], warmup: float) -> tuple[float, float, float]:
        """After ``warmup`` s: the MB per hour fitted, the half-width of its 95 % interval
        (the RSS saws by a megabyte or so as buffers fill and flush, so a short series says
        little), and the MB grown from the first sample to the largest; zeros with fewer
        than three samples."""
        import numpy as np

        pts = [(t, m) for t, m in series if t >= warmup]
        if len(pts) < 3:
            return 0.0, 0.0, 0.0
        t, m = np.array(pts).T
        (slope, _), cov = np.polyfit(t, m, 1, cov="unscaled")
        resid = m - np.polyval((slope, _), t)
        se = float(np.sqrt(cov[0, 0] * resid @ resid / (len(t) - 2)))
        return float(slope) * 3600.0, 1.96 * se * 3600.0, float(m.max() - m[0])

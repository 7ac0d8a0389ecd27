"""Process supervision: start each group as ``python -m ehfls_ros run NODE[+NODE...]``,
wait for the plant to finish, stop everything cleanly, measure each process's CPU."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .options import LaunchError, LaunchOptions


def command(nodes: list[str], params_path: Path, namespace: str, clock_remap: bool) -> list[str]:
    cmd = [sys.executable, "-m", "ehfls_ros", "run", "+".join(nodes), "--ros-args",
           "--params-file", str(params_path), "-r", f"__ns:={namespace}"]
    if clock_remap:
        cmd += ["-r", f"/clock:={namespace.rstrip('/')}/clock"]
    return cmd


def wait_for(procs: dict[str, subprocess.Popen[bytes]], ends: set[str], limit: float,
             o: LaunchOptions, steady: tuple[float, float] | None = None
             ) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Wait for the processes ``ends`` to finish (the plant's; on the host's part, the host
    nodes'); return each process's CPU use (cores) while it ran, in the steady state:
    between the monotonic instants ``steady`` (realtime: after the start-up, its imports and
    discovery, and before the run's end), from the first to the last look within them
    while every process is alive (empty if there were not two), and its peak resident
    memory (MB, the kernel's high-water mark at the last look)."""
    end = time.monotonic() + limit
    t0 = time.monotonic()
    dead: set[str] = set()
    start = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    last = dict(start)
    t_last = t0
    window: list[tuple[float, dict[str, float]]] = []  # the steady state's first and last look
    peak = dict.fromkeys(procs, 0.0)
    while time.monotonic() < end:
        if all(procs[n].poll() is not None for n in ends):
            span = max(t_last - t0, 1e-9)
            cores = {n: (last[n] - start[n]) / span for n in procs}
            if len(window) < 2 or window[-1][0] <= window[0][0]:
                return cores, {}, peak
            (ta, a), (tb, b) = window[0], window[-1]
            return cores, {n: (b[n] - a[n]) / (tb - ta) for n in procs}, peak
        now = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        for n, v in now.items():
            if v > 0:
                last[n] = v
        for n, p in procs.items():
            peak[n] = max(peak[n], peak_resident_mb(p.pid))
        t_last = time.monotonic()
        if steady is not None and steady[0] <= t_last <= steady[1]:
            if all(v > 0 for v in now.values()):
                window[1:] = [(t_last, now)]  # the first look stays, the last moves on
            else:  # one ended: so did the steady state
                steady = None
        for name, p in procs.items():
            # a process that dies (a killed controller) is reported at the end; the rig goes
            # on, as a real one does (its watchdog takes care of the valve)
            if p.poll() is not None and p.returncode != 0 and name not in ends and name not in dead:
                dead.add(name)
                if not o.quiet:
                    print(f"ehfls launch: process {name} exited with {p.returncode}; the rig goes on",
                          file=sys.stderr)
        time.sleep(0.05)
    raise LaunchError(f"the experiment did not finish within {limit:.0f} s")


def stop_all(procs: dict[str, subprocess.Popen[bytes]]) -> tuple[dict[str, int], list[str]]:
    """SIGINT, then SIGTERM after 10 s, then SIGKILL after 5 more; the exit codes, and the
    processes that had to be forced (after a peer was SIGKILLed, a writer's teardown can
    wait on the dead reader)."""
    running = {n: p for n, p in procs.items() if p.poll() is None}
    for p in running.values():
        p.send_signal(signal.SIGINT)
    codes = {n: p.returncode for n, p in procs.items() if n not in running}
    forced = []
    for name, p in running.items():
        try:
            codes[name] = p.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            forced.append(name)
            p.terminate()
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            codes[name] = 0
    return codes, forced


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def peak_resident_mb(pid: int) -> float:
    """The process's peak resident set so far (VmHWM, MB; 0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def tail(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    return lines[-1][-300:] if lines else "empty log"

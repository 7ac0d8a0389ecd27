"""metrics: the host-PC monitor.

Subscribes ``reference``, ``force`` and ``valve_command``; pairs them by sample stamp and
publishes ``metrics`` (diagnostic_msgs/DiagnosticArray, a few Hz): running RMSE and peak error
over the evaluation window (t >= settle_time after the first sample), sample count, the active
algorithm and every swap, and timing health (force message rate, lost samples = the stamps
missing between received force and reference samples and, in lockstep, before the first of
each, sensor-to-command latency in realtime). On shutdown it writes the full end-of-run metrics,
computed by the same function as the offline simulator, to ``summary_file``.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node

from ..core.config import load_experiment, load_rig
from ..core.metrics import RunningMetrics, compute_metrics
from ..interface import sample_index
from ..parameters import MetricsParams
from ..protocol.monitor import LawSwitches, SignalLog, StampGaps
from ..protocol.timing import Stats
from ..protocol.writers import SampleGuard
from ..ros.bus import subscribe_raw
from ..ros.diagnostics import DiagnosticsOut
from ..ros.handshake import EndWithPlant, HostProgress
from ..ros.log import logger
from ..ros.params import declare_params
from ..ros.qos import RECORDER_QOS
from ..ros.runner import node_help, run_nodes, write_json
from ..ros.wire import Vector3, Wrench, decode_vector3, decode_wrench
from ..ros.writers import WriterWatch


class MetricsNode(Node):
    LIVE_LATENCY_SAMPLES = 4096  # the status's latency percentiles: the newest 4.1 s at 1 kHz

    def __init__(self, args: list[str] | None = None):
        super().__init__("metrics")
        self.p = declare_params(self, MetricsParams)
        self.lockstep = self.p.clock_mode == "lockstep"
        path = self.p.experiment_config
        settle = self.p.settle_time
        if settle < 0:
            settle = load_experiment(Path(path) if path else None).settle_time
        self.settle_time = settle
        rig = load_rig("ideal")
        self.umax = rig.valve.max_voltage
        self.dt = rig.integration.sample_time
        self.running = RunningMetrics(settle)
        self.pub = DiagnosticsOut(self, "metrics")
        self.progress = HostProgress(self, True)  # both modes: the plant ends when the hosts have all
        # a monitor needs no wake-up per message: batches (ProcessBus), latency from the
        # middleware's receive times
        subscribe_raw(self, WrenchStamped, "reference", decode_wrench, self._on_ref, RECORDER_QOS,
                      batch=True)
        subscribe_raw(self, WrenchStamped, "force", decode_wrench, self._on_force, RECORDER_QOS,
                      batch=True)
        subscribe_raw(self, Vector3Stamped, "valve_command", decode_vector3, self._on_command,
                      RECORDER_QOS, batch=True)
        # one writer per topic: a second writer's samples are rejected (protocol/writers.py)
        self.guard = SampleGuard()
        self.writers = WriterWatch(self, ["reference", "force", "valve_command"], self.guard)
        self.refs: dict[int, float] = {}
        self.forces: dict[int, float] = {}
        self.cmds: dict[int, float] = {}
        self.origin_ns: int | None = None
        # t, r, F, u of every paired sample, on disk a chunk at a time (protocol/monitor.py)
        if self.p.record_file:
            log_path = self.p.record_file + ".log"
        else:
            fd, log_path = tempfile.mkstemp(prefix="ehfls-metrics-", suffix=".log")
            os.close(fd)
        self.log = SignalLog(log_path, 4)
        self.laws = LawSwitches()
        period_ns = round(self.dt * 1e9)
        first = 0 if self.lockstep else None
        self.force_gaps, self.reference_gaps = StampGaps(period_ns, first), StampGaps(period_ns, first)
        self.force_count = 0
        self.latency = Stats()
        self._rate_mark = (time.monotonic(), 0)
        self.rate = 0.0
        self.finished = False
        if self.p.end_with_plant:
            EndWithPlant(self, self.progress)
        rate = self.p.publish_rate
        self.create_timer(1.0 / max(rate, 0.1), self._publish)

    def _on_ref(self, msg: Wrench, _received_ns: int) -> None:
        ns = msg.stamp_ns
        if not self.guard.accept("reference", ns, math.isfinite(msg.force_x)):
            return
        self.reference_gaps.seen(ns)
        self.refs[ns] = msg.force_x
        self._pair(ns)

    def _on_force(self, msg: Wrench, _received_ns: int) -> None:
        ns = msg.stamp_ns
        if not self.guard.accept("force", ns, math.isfinite(msg.force_x)):
            return
        self.force_count += 1
        self.force_gaps.seen(ns)
        self.progress.taken(ns)
        self.forces[ns] = msg.force_x
        self._pair(ns)

    def _on_command(self, msg: Vector3, received_ns: int) -> None:
        ns = msg.stamp_ns
        if not self.guard.accept("valve_command", ns, math.isfinite(msg.x)):
            return
        self.progress.answered(ns)
        if not self.lockstep:
            self.latency.add((received_ns - ns) / 1e9)
        previous = self.laws.current
        t = (ns - (ns if self.origin_ns is None else self.origin_ns)) / 1e9
        swap = self.laws.command(msg.frame_id, t)
        if swap is not None and previous:
            logger(self).info(f"metrics: algorithm {previous} -> {swap[1]} at {swap[0]:.3f} s")
        self.cmds[ns] = msg.x
        self._pair(ns)

    def _pair(self, ns: int) -> None:
        if ns in self.refs and ns in self.forces and ns in self.cmds:
            if self.origin_ns is None:
                self.origin_ns = ns
            t = sample_index(ns, self.dt, self.origin_ns) * self.dt
            r, f, u = self.refs.pop(ns), self.forces.pop(ns), self.cmds.pop(ns)
            self.running.add(t, r, f)
            self.log.append(t, r, f, u)
        for buf in (self.refs, self.forces, self.cmds):
            while len(buf) > 2000:
                buf.pop(next(iter(buf)))

    @property
    def lost(self) -> int:
        return self.force_gaps.missing + self.reference_gaps.missing

    def _publish(self) -> None:
        now = time.monotonic()
        t0, c0 = self._rate_mark
        if now - t0 >= 1.0:
            self.rate = (self.force_count - c0) / (now - t0)
            self._rate_mark = (now, self.force_count)
        # of the newest commands only (the summary has the whole run's)
        p50, p99 = self.latency.recent_percentiles((50.0, 99.0), self.LIVE_LATENCY_SAMPLES)
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f"{self.get_namespace().rstrip('/')}/metrics")
        st.level = DiagnosticStatus.OK if self.lost == 0 else DiagnosticStatus.WARN
        st.message = f"{self.laws.current or 'waiting'}: RMSE {self.running.rmse:.1f} N"
        values: dict[str, Any] = {
            "rmse_N": f"{self.running.rmse:.6f}", "peak_error_N": f"{self.running.peak:.6f}",
            "samples": self.running.count, "paired_samples": len(self.log),
            "algorithm": self.laws.current,
            "switches": ";".join(f"{t:.3f}:{a}" for t, a in self.laws.switches[-20:]),
            "law_flips": self.laws.flips,
            "force_rate_hz": f"{self.rate:.1f}", "lost_samples": self.lost,
            "latency_p50_s": f"{p50:.6f}", "latency_p99_s": f"{p99:.6f}",
        }
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub.publish(arr)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"samples": len(self.log), "lost_samples": self.lost,
                               "lost_force_samples": self.force_gaps.missing,
                               "lost_reference_samples": self.reference_gaps.missing,
                               "switches": self.laws.switches, "algorithm": self.laws.current,
                               "law_flips": self.laws.flips,
                               "latency_s": self.latency.summary(), "settle_time": self.settle_time,
                               "running_rmse": self.running.rmse, "running_peak": self.running.peak,
                               "writers": self.guard.report()}
        if len(self.log) > 2 and self.log.last[0] >= self.settle_time:
            t, r, f, u = self.log.arrays()
            m = compute_metrics(np.asarray(t), np.asarray(r), np.asarray(f), np.asarray(u),
                                self.umax, self.settle_time)
            out["metrics"] = m.as_dict()
        return out

    def close(self) -> None:
        write_json(self.p.summary_file, self.summary())
        record = self.p.record_file
        if record:
            import numpy as np

            t, r, f, u = self.log.arrays()
            np.savez(record, t=np.asarray(t), reference=np.asarray(r), force=np.asarray(f),
                     command=np.asarray(u))
        self.log.remove()


def main(args: list[str] | None = None) -> int:
    if node_help("metrics", args):
        return 0
    return run_nodes([MetricsNode], args)

"""A force controller written only against docs/interface.md: plain rclpy, standard
messages, nothing imported from ehfls_ros. A PI law with disturbance-velocity and
reference-rate feedforward: u = kp e + ki int(e) - kvf v_ex + krf r_dot, e = r - F.

    python conformance_controller.py [--namespace /ehfls] [--name NAME] [--fault KIND]
        [--kp V/N] [--ki V/(N s)] [--kvf V s/m] [--krf V s/N] [--samples N]

``--fault`` makes it break the contract on purpose, for ehfls check-controller's tests:
``wrong_stamp`` (stamps half a period off), ``skip`` (leaves samples 200-204 unanswered),
``late`` (answers 3 ms after the sensors), ``nan``, ``out_of_range`` (15 V), ``duplicate``
(answers every sample twice). It ends after ``--samples`` answered samples or on SIGINT.
"""

from __future__ import annotations

import argparse
import math
import signal
import time

import rclpy
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import FluidPressure, JointState

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                 history=HistoryPolicy.KEEP_LAST, depth=200)
DT = 1e-3
UMAX = 10.0


def key(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Conformance(Node):
    def __init__(self, a: argparse.Namespace):
        super().__init__("conformance_controller", namespace=a.namespace)
        self.a = a
        self.inputs: dict[int, dict[str, object]] = {}
        self.integral = 0.0
        self.answered = 0
        self.pub = self.create_publisher(Vector3Stamped, "valve_command", QOS)
        self.create_subscription(WrenchStamped, "force", lambda m: self._in(m, "force"), QOS)
        self.create_subscription(JointState, "displacement", lambda m: self._in(m, "disp"), QOS)
        self.create_subscription(FluidPressure, "pressure", lambda m: self._in(m, "pres"), QOS)
        self.create_subscription(JointState, "disturbance/displacement",
                                 lambda m: self._in(m, "dist"), QOS)
        self.create_subscription(WrenchStamped, "reference", lambda m: self._in(m, "ref"), QOS)

    def _in(self, msg, what: str) -> None:
        k = key(msg.header.stamp)
        got = self.inputs.setdefault(k, {})
        got[what] = msg
        if len(got) == 5:  # the three plant messages, the disturbance and the reference
            del self.inputs[k]
            self._answer(k, got)
        if len(self.inputs) > 500:  # inputs of samples that never completed
            for old in sorted(self.inputs)[:100]:
                del self.inputs[old]

    def _answer(self, k: int, got: dict[str, object]) -> None:
        a = self.a
        force = got["force"].wrench.force.x
        ref = got["ref"].wrench.force.x
        ref_rate = got["ref"].wrench.torque.x
        dist = got["dist"]
        i = list(dist.name).index("disturbance_cylinder")
        ve = dist.velocity[i]
        e = ref - force
        u = a.kp * e + a.ki * (self.integral + e * DT) - a.kvf * ve + a.krf * ref_rate
        if abs(u) < UMAX:  # anti-windup: integrate only while not saturated
            self.integral += e * DT
        u = max(-UMAX, min(UMAX, u))
        sample = k // 1_000_000
        fault = a.fault
        if fault == "skip" and 200 <= self.answered < 205:
            self.answered += 1
            return
        if fault == "late":
            time.sleep(0.003)
        if fault == "nan":
            u = math.nan
        if fault == "out_of_range":
            u = 15.0
        msg = Vector3Stamped()
        stamp = k + (500_000 if fault == "wrong_stamp" else 0)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.header.frame_id = a.name
        msg.vector.x = u
        self.pub.publish(msg)
        if fault == "duplicate":
            self.pub.publish(msg)
        del sample
        self.answered += 1


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", default="/ehfls")
    ap.add_argument("--name", default="conformance_pi")
    ap.add_argument("--fault", default="")
    ap.add_argument("--kp", type=float, default=7e-4)
    ap.add_argument("--ki", type=float, default=2e-3)
    ap.add_argument("--kvf", type=float, default=26.0)
    ap.add_argument("--krf", type=float, default=1.4e-6)
    ap.add_argument("--samples", type=int, default=10**9)
    a = ap.parse_args()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    node = Conformance(a)
    try:
        from rclpy.experimental.events_executor import EventsExecutor

        executor = EventsExecutor()
    except Exception:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop["now"] and node.answered < a.samples:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    waiting = sorted(node.inputs)
    missing = ""
    if waiting:
        first = node.inputs[waiting[0]]
        missing = (f"; {len(waiting)} samples incomplete, the first (t = {waiting[0] / 1e9:.3f} s) "
                   f"without {sorted({'force', 'disp', 'pres', 'dist', 'ref'} - set(first))}")
    print(f"answered {node.answered} samples{missing}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

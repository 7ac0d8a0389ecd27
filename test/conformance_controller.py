"""A force controller written only against docs/interface.md: plain rclpy, standard
messages, nothing imported from ehfls_ros. A PI law with disturbance-velocity and
reference-rate feedforward: u = kp e + ki int(e) - kvf v_ex + krf r_dot, e = r - F.

    python conformance_controller.py [--namespace /ehfls] [--name NAME] [--fault KIND]
        [--kp V/N] [--ki V/(N s)] [--kvf V s/m] [--krf V s/N] [--samples N]

Its default gains (DEFAULTS) are stable with margin on the rig preset; the tests give it
config/controllers.yaml's pid_vf gains.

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
# The default gains, stable with margin on the rig preset (docs/interface.md, "Gains";
# measured by bench/gain_margin.py):
# kp a quarter of the P gain at which the force loop oscillates (about 1.15e-4 V/N, at
# 48 Hz); ki 50x below the integral gain that destabilises it with that kp (about 0.015
# V/(N s)); kvf and krf the valve's volts per load flow at null (u_max / (Q_r sqrt(P_s /
# dP_r)), 13925 V s/m^3) times the flow that cancels the disturbance velocity (A_p) and the
# flow that gives the reference rate (A_p / k_f + V_t / (4 beta_e A_p)), from Table 1.
DEFAULTS = {"kp": 3e-5, "ki": 3e-4, "kvf": 26.2, "krf": 2.08e-6}


class PiLaw:
    """The law alone (no ROS): u = kp e + ki int(e) - kvf v_ex + krf r_dot, e = r - F, the
    integral held while the output is saturated (anti-windup), the output within +-UMAX."""

    def __init__(self, kp: float, ki: float, kvf: float, krf: float):
        self.kp, self.ki, self.kvf, self.krf = kp, ki, kvf, krf
        self.integral = 0.0

    def command(self, force: float, ref: float, ref_rate: float, ve: float) -> float:
        e = ref - force
        u = self.kp * e + self.ki * (self.integral + e * DT) - self.kvf * ve + self.krf * ref_rate
        if abs(u) < UMAX:  # anti-windup: integrate only while not saturated
            self.integral += e * DT
        return max(-UMAX, min(UMAX, u))


def key(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Conformance(Node):
    def __init__(self, a: argparse.Namespace):
        super().__init__("conformance_controller", namespace=a.namespace)
        self.a = a
        self.law = PiLaw(a.kp, a.ki, a.kvf, a.krf)
        self.inputs: dict[int, dict[str, object]] = {}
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
        dist = got["dist"]
        i = list(dist.name).index("disturbance_cylinder")
        u = self.law.command(got["force"].wrench.force.x, got["ref"].wrench.force.x,
                             got["ref"].wrench.torque.x, dist.velocity[i])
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
    for gain, value in DEFAULTS.items():
        ap.add_argument(f"--{gain}", type=float, default=value)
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

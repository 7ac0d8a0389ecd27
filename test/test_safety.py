"""Interlocks (exact, in the core) and faults on a live graph."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.params import config_dir
from ehfls_ros.core.safety import (
    ARM_AFTER,
    LimitParams,
    PlausibilityParams,
    Readings,
    SafetyParams,
    SafetySupervisor,
    load_safety,
)
from ehfls_ros.ros.sched import RIG_PRIORITY

ROOT = Path(__file__).resolve().parents[1]
OK = Readings(0.0, 0.0, 0.0, 0.0)
# these tests hold the readings constant: the stuck-transducer check (test_faults.py) is off
QUIET = PlausibilityParams(stuck_samples=0, sign_samples=0)


def test_watchdog_trips_after_exactly_n_missed_commands_and_latches():
    sup = SafetySupervisor(SafetyParams(plausibility=QUIET, watchdog_samples=5))
    for k in range(20):  # not armed before the controller is online
        assert sup.step(k, None, 0.0, OK) == (0.0, ())
    for k in range(ARM_AFTER):
        assert sup.step(k, 2.0, 0.0, OK)[0] == 2.0
    for k in range(1, 5):  # four missed: the valve keeps the last command
        u, events = sup.step(k, None, 2.0, OK)
        assert u == 2.0 and not events
    u, events = sup.step(5, None, 2.0, OK)  # the fifth: null and latched
    assert u == 0.0 and events[0].source == "watchdog" and events[0].sample == 5
    assert sup.step(6, 3.0, 0.0, OK)[0] == 0.0  # a command comes back: still safe
    ok, msg = sup.reset()
    assert ok and "watchdog" in msg
    assert sup.step(7, 3.0, 0.0, OK)[0] == 3.0
    for k in range(8, 30):  # re-armed only when the controller is online again
        assert sup.step(k, None, 3.0, OK) == (3.0, ())


def test_a_controller_answering_a_backlog_does_not_arm_the_watchdog_until_it_keeps_up():
    sup = SafetySupervisor(SafetyParams(plausibility=QUIET, watchdog_samples=20))
    k = 0
    for lag in range(189, 19, -1):  # a restarted controller catching up from 189 samples behind
        u, events = sup.step(k, 1.0, 0.0, OK, silent=0.3, lag=float(lag))
        assert u == 1.0 and not events and not sup.armed
        k += 1
    for _ in range(ARM_AFTER - 1):  # now on time
        sup.step(k, 1.0, 1.0, OK, silent=0.5, lag=0.5)
        k += 1
    assert not sup.armed
    sup.step(k, 1.0, 1.0, OK, silent=0.5, lag=30.0)  # one late answer: the count starts again
    for _ in range(ARM_AFTER):
        assert not sup.armed
        sup.step(k, 1.0, 1.0, OK, silent=0.5, lag=0.5)
    assert sup.armed
    u, events = sup.step(k, None, 1.0, OK, silent=19.9, lag=19.9)
    assert u == 1.0 and not events  # 19.9 periods without a new command: within the window
    u, events = sup.step(k, None, 1.0, OK, silent=20.0, lag=20.0)  # 20: trips
    assert u == 0.0 and events[0].source == "watchdog"


def test_an_armed_watchdog_is_not_tripped_by_a_backlog_that_keeps_answering():
    """After a stall the controller answers the samples it missed, late but one after the
    other: it is alive. Silence, not the age of the oldest unanswered sample, trips."""
    sup = SafetySupervisor(SafetyParams(plausibility=QUIET, watchdog_samples=20))
    for k in range(ARM_AFTER):
        sup.step(k, 1.0, 1.0, OK, silent=0.5, lag=0.5)
    assert sup.armed
    for k in range(ARM_AFTER, ARM_AFTER + 80):  # 80 samples behind, a new command every sample
        u, events = sup.step(k, 2.0, 1.0, OK, silent=0.3, lag=80.0)
        assert u == 2.0 and not events
    assert sup.latched is None


@pytest.mark.parametrize("action,expected", [("indicate", 1.5), ("hold", 0.7), ("stop", 0.0)])
def test_each_limit_action(action, expected):
    params = SafetyParams(plausibility=QUIET, force=LimitParams(-1000.0, 1000.0, action))
    sup = SafetySupervisor(params)
    sup.step(0, 0.7, 0.0, OK)
    u, events = sup.step(1, 1.5, 0.7, OK._replace(force=1200.0))
    assert u == expected
    assert events and events[0].source == "force" and events[0].value == 1200.0
    assert events[0].limit == 1000.0 and events[0].action == action
    u, events = sup.step(2, 1.6, u, OK._replace(force=1300.0))  # still out: no second event
    assert not events
    assert u == (1.6 if action == "indicate" else expected)
    if action != "indicate":
        ok, reason = sup.reset()
        assert not ok and "force still outside" in reason
        sup.step(3, 1.6, u, OK)
        assert sup.reset()[0]


def test_limits_cover_stroke_pressure_and_disturbance_stroke():
    sup = SafetySupervisor(load_safety())
    for name, value in (("stroke", 0.046), ("pressure", -9e6), ("disturbance_stroke", -0.05)):
        _, events = sup.step(0, 0.0, 0.0, OK._replace(**{name: value}))
        assert [e.source for e in events] == [name]


def test_nan_reading_trips_its_limit():
    sup = SafetySupervisor(load_safety())
    u, events = sup.step(0, 1.0, 0.0, OK._replace(force=math.nan))
    assert u == 0.0 and events[0].source == "force"


def test_bad_safety_config(tmp_path):
    data = yaml.safe_load((config_dir() / "safety.yaml").read_text())
    data["force"]["action"] = "explode"
    path = tmp_path / "safety.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="must be one of indicate, hold, stop"):
        load_safety(path)
    data["force"] = {"lower": 5.0, "upper": 1.0, "action": "stop"}
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="lower"):
        load_safety(path)


def _run(*args, env=None, timeout=60):
    e = dict(os.environ if env is None else env)
    e["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", "ehfls_ros", *args], capture_output=True,
                          text=True, env=e, timeout=timeout)


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d["valve"].pop("rated_flow"), "valve.rated_flow: missing key"),
    (lambda d: d.__setitem__("sensor_stifness", d.pop("sensor_stiffness")), "sensor_stifness: unknown key"),
    (lambda d: d["load_cylinder"].__setitem__("moving_mass", "heavy"), "moving_mass: expected a number"),
])
def test_a_bad_config_file_stops_a_node_with_one_line(tmp_path, mutate, needle):
    data = yaml.safe_load((config_dir() / "rig.yaml").read_text())
    mutate(data)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    env = dict(os.environ, ROS_DOMAIN_ID="131", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = _run("run", "plant_sim", "--ros-args", "-p", f"rig_config:={path}", env=env)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(path) in lines[0], p.stderr
    assert "Traceback" not in p.stderr


class _ControllerFeeder:
    """A controller process started by hand, fed sensor samples by a test node (no plant):
    ``sample()`` sends one sample of every input, ``spin()`` collects the commands."""

    def __init__(self, *ros_args: str):
        import rclpy
        from geometry_msgs.msg import Vector3Stamped, WrenchStamped
        from rclpy.node import Node
        from sensor_msgs.msg import FluidPressure, JointState

        from ehfls_ros.ros.qos import SIGNAL_QOS, STATUS_QOS

        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "controller",
                                      "--ros-args", *ros_args], env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        rclpy.init()
        self.node = Node("fault_feeder")
        self.types = {"force": WrenchStamped, "displacement": JointState,
                      "pressure": FluidPressure, "disturbance/displacement": JointState,
                      "reference": WrenchStamped}
        self.pubs = {n: self.node.create_publisher(t, f"/ehfls/{n}", SIGNAL_QOS)
                     for n, t in self.types.items()}
        from diagnostic_msgs.msg import DiagnosticArray

        self.status_pub = self.node.create_publisher(DiagnosticArray, "/ehfls/status", STATUS_QOS)
        self.got: list[Vector3Stamped] = []
        self.node.create_subscription(Vector3Stamped, "/ehfls/valve_command", self.got.append,
                                      SIGNAL_QOS)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in self.pubs.values()):
            rclpy.spin_once(self.node, timeout_sec=0.05)
        self.spin(0.5)

    def sample(self, force: float, ns: int) -> None:
        from sensor_msgs.msg import JointState

        msgs = {name: t() for name, t in self.types.items()}
        msgs["displacement"] = JointState(name=["load_cylinder"], position=[0.0], velocity=[0.0])
        msgs["disturbance/displacement"] = JointState(
            name=["disturbance_cylinder", "disturbance_cylinder_true"], position=[0.0, 0.0],
            velocity=[0.0, 0.0], effort=[0.0, 0.0])
        msgs["force"].wrench.force.x = force
        msgs["reference"].wrench.force.x = 1000.0
        for name in ("disturbance/displacement", "reference", "force", "displacement", "pressure"):
            m = msgs[name]
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            self.pubs[name].publish(m)

    def plant_finished(self, end_ns: int, samples: int) -> None:
        """What the plant says with its last sample (its interlocks status)."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        from ehfls_ros.interface import EXPERIMENT_FINISHED_KEY

        arr = DiagnosticArray()
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(end_ns, 1_000_000_000)
        arr.status = [DiagnosticStatus(name="/ehfls/plant_sim/interlocks", message="experiment finished",
                                       values=[KeyValue(key="sample", value=str(samples)),
                                               KeyValue(key=EXPERIMENT_FINISHED_KEY, value="true")])]
        self.status_pub.publish(arr)

    def spin(self, seconds: float, until: Any = None) -> None:
        import rclpy

        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until is not None and until()):
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def close(self) -> str:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=10)
        return out


def test_bad_sensor_samples_and_stale_inputs_give_a_safe_command():
    """A controller fed NaN, inf, out-of-range and then no samples at all (plant killed)."""
    from .rosutil import ros_domain

    with ros_domain(132):
        feeder = _ControllerFeeder("-p", "stale_timeout:=1.0")
        try:
            for f in [100.0, math.nan, math.inf, 1e9, 200.0]:
                feeder.sample(f, time.time_ns())
                feeder.spin(0.05)
            feeder.spin(0.3, until=lambda: len(feeder.got) >= 5)
            n_before_stale = len(feeder.got)
            feeder.spin(1.6)  # no samples for 1 s: the controller must go safe
        finally:
            out = feeder.close()
    got = feeder.got
    values = [m.vector.x for m in got]
    assert all(math.isfinite(v) for v in values)
    flags = [m.vector.y for m in got[:n_before_stale]]
    assert flags == [0.0, 1.0, 1.0, 1.0, 0.0], (flags, out)
    assert values[1:4] == [0.0, 0.0, 0.0]
    stale = got[n_before_stale:]
    assert len(stale) >= 10 and all(m.vector.x == 0.0 and m.vector.y == 1.0 for m in stale)
    assert "bad sample" in out and "no sensor sample" in out


def test_the_silence_after_the_plants_last_sample_is_no_fault_but_a_new_experiments_is():
    """The plant says its experiment is over with its last sample: the controller stays
    quiet after it (it used to log an error and send ~100 safe commands stamped after the
    experiment at the end of every realtime run); a later experiment's silence is a fault
    again."""
    from .rosutil import ros_domain

    def answered_all(n):
        return lambda: len(feeder.got) >= n

    with ros_domain(136):
        feeder = _ControllerFeeder("-p", "stale_timeout:=0.1")
        try:
            t0 = time.time_ns()
            for k in range(3):
                feeder.sample(100.0, t0 + k * 1_000_000)
            feeder.spin(2.0, until=answered_all(3))
            feeder.plant_finished(t0 + 3 * 1_000_000, 3)
            feeder.spin(0.6)  # six stale timeouts of silence
            after_first = len(feeder.got)
            t1 = time.time_ns()  # a new experiment, later stamps
            for k in range(3):
                feeder.sample(100.0, t1 + k * 1_000_000)
            feeder.spin(2.0, until=answered_all(after_first + 3))
            answered_second = len(feeder.got)
            feeder.spin(0.6)  # and then silence without the plant's word
        finally:
            out = feeder.close()
    flags = [m.vector.y for m in feeder.got]
    assert after_first == 3 and flags[:3] == [0.0] * 3, (flags, out)
    assert answered_second == 6 and flags[3:6] == [0.0] * 3, (flags, out)
    stale = feeder.got[6:]
    assert len(stale) >= 10 and all(m.vector.y == 1.0 for m in stale), (len(stale), out)
    assert all(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec > t1 for m in stale)
    assert "the plant finished its experiment after 3 samples" in out
    assert out.count("no sensor sample") == 1, out


def test_killed_controller_trips_the_watchdog_and_a_restarted_one_resumes_after_reset(tmp_path):
    """kill -9 of the target's process (controller and reference) during a realtime run."""
    from ehfls_ros.bag import read_signals
    from ehfls_ros.tools import GraphClient

    from .rosutil import (
        Background,
        machine_overloaded,
        opts,
        pid_of,
        ros_domain,
        wait_for_recording,
        wait_for_sample,
    )

    bag = tmp_path / "bag"
    # only the watchdog may latch here: realtime start-up transients on this machine can
    # cross the force limit (docs/architecture.md), which would mask what this test is about
    lenient = yaml.safe_load((config_dir() / "safety.yaml").read_text())
    for channel in ("force", "stroke", "pressure", "disturbance_stroke"):
        lenient[channel]["action"] = "indicate"
    (tmp_path / "safety.yaml").write_text(yaml.safe_dump(lenient))
    with ros_domain(133):
        # the grouped layout: the controller in a process of its own, as a target apart
        # from the rig's I/O (composed, the controller's death is the plant's)
        run = Background(opts(tmp_path, clock="realtime", duration=14.0, algorithm="pid_vf",
                              processes="grouped",
                              bag=str(bag),
                              extra={"plant_sim": {"safety_config": str(tmp_path / "safety.yaml")}}))
        pid = pid_of(f"run controller.reference_generator --ros-args --params-file {tmp_path}", 30.0)
        # during control: once the recording is under way (a controller killed before the
        # plant starts never armed the watchdog), 1 s later
        wait_for_recording(bag, 40.0)
        killed_at = wait_for_sample(2000, within=60.0)
        os.kill(pid, signal.SIGKILL)
        wait_for_sample(killed_at + 2000, within=60.0)  # two seconds of the rig without it
        restarted, env = _restart_target(tmp_path / "run" / "params.yaml")
        try:
            # the restarted controller answers (its commands are ignored while the fault
            # is latched); the reset a second of the experiment later
            with GraphClient() as g:
                assert g.echo("/ehfls/valve_command", 1, timeout=60.0)
            wait_for_sample(1000, within=60.0, after_now=True)
            reset = _run("rig", "reset", env=env)
            reset_mono_ns = time.monotonic_ns()
            res = run.join()
        finally:
            restarted.send_signal(signal.SIGINT)
            restarted.wait(timeout=10)
    assert reset.returncode == 0 and "reset watchdog fault" in reset.stdout, reset.stdout + reset.stderr
    assert res.failed == {"controller+reference_generator": -9}
    plant = res.stats["plant_sim"]
    assert plant["samples"] == 14000  # the plant kept publishing throughout ...
    # ... and never froze (with Fast DDS's 20 s lease the dead process's full shared-memory
    # port blocked its writers for up to 28 s; config/fastdds.xml)
    assert plant["timer"]["period_deviation_s"]["max"] < 1.0, plant["timer"]
    sig = read_signals(bag)
    assert any(v.get("event") == "watchdog" or v.get("latched") == "watchdog"
               for _, v, _ in sig.status), "the bag records the fault"
    if why := machine_overloaded(res):
        pytest.skip(why)
    steps = np.diff(sig.stamps["force"]) // 1_000_000
    lost = [(int(i), int(steps[i]) - 1) for i in np.flatnonzero(steps != 1)]
    assert not lost, f"force samples lost in the bag, (index, count): {lost[:10]}"
    cmd_stamps = sig.stamps["valve_command"]
    origin = sig.stamps["force"][0]
    reset_ns = res.on_graph_clock(reset_mono_ns)  # the stamps' clock
    # the kill: the longest silence of the command stream before the restart
    gaps = np.diff(cmd_stamps)
    i = int(np.argmax(gaps))
    last_before = cmd_stamps[i]
    assert gaps[i] > 1e9  # about 2 s without a controller
    trips = [e for e in plant["safety_events"] if e["source"] == "watchdog"]
    after_kill = [e for e in trips if origin + e["sample"] * 1_000_000 > last_before]
    assert after_kill, trips
    detected_ms = (origin + after_kill[0]["sample"] * 1_000_000 - last_before) / 1e6
    window = load_safety().watchdog_samples
    assert detected_ms <= window + 5, f"watchdog tripped {detected_ms:.1f} ms after the last command"
    # false trips (the 5 ms window missed while the controller was alive) are measured in
    # bench/faults.py; here they are only reported
    print(f"watchdog trips: {len(trips)}, detection after the kill: {detected_ms:.1f} ms")
    after = cmd_stamps[cmd_stamps > reset_ns]
    assert after.size > 1000  # the restarted controller drives the rig after the reset ...
    # ... without the watchdog re-tripping on its slow first answers (it re-arms once the
    # controller is online again); later false trips are measured in bench/faults.py
    reset_sample = (reset_ns - origin) / 1e6
    assert not [e for e in trips if reset_sample < e["sample"] < reset_sample + 500], trips


def _restart_target(params: Path) -> tuple[subprocess.Popen[bytes], dict[str, str]]:
    """Start the target's process (controller and reference) again with the run's parameters;
    it is this test's child and must not outlive it."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), EHFLS_PARENT_PID=str(os.getpid()))
    # at the priority the launcher gave it
    return subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "controller+reference_generator",
                             "--rt-priority", str(RIG_PRIORITY), "--ros-args", "--params-file", str(params), "-r", "__ns:=/ehfls"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), env


def test_a_plant_whose_peers_come_up_after_sample_0_joins_the_running_experiment(tmp_path):
    """The target's process dies at launch and is started again after sample 0 was due: the
    disturbance actuator has run on, and the plant, waiting for the controller, starts late.
    It used to wait for disturbance sample 0, long dropped, for ever."""
    from .rosutil import Background, machine_overloaded, opts, pid_of, plant_log, ros_domain

    with ros_domain(135):
        run = Background(opts(tmp_path, clock="realtime", duration=6.0, algorithm="pid_vf",
                              processes="grouped"))
        os.kill(pid_of(f"run controller.reference_generator --ros-args --params-file {tmp_path}", 30.0),
                signal.SIGKILL)
        params = tmp_path / "run" / "params.yaml"
        start = yaml.safe_load(params.read_text())["/ehfls/plant_sim"]["ros__parameters"]["start_time"]
        time.sleep(max(0.0, start + 1.5 - time.time()))
        restarted, _ = _restart_target(params)
        try:
            res = run.join()
        finally:
            restarted.send_signal(signal.SIGINT)
            restarted.wait(timeout=10)
    assert res.failed == {"controller+reference_generator": -9}
    plant = res.stats["plant_sim"]
    assert plant["samples"] == 6000
    assert 1450 <= plant["first_sample"] < 6000
    log = plant_log(res.out_dir, "joining the running experiment", within=0.0)
    assert f"joining the running experiment at sample {plant['first_sample']}" in log
    if why := machine_overloaded(res, joins_late=True):
        pytest.skip(why)
    # from there on every sample measured, and closed-loop samples once the restarted
    # reference generator's first sample (its own first tick: 0.1 s later here, more on a
    # loaded machine) is in
    assert res.summary["lost_samples"] == 0
    closed = 6000 - plant["first_sample"]
    assert closed // 2 < res.summary["samples"] <= closed


@pytest.mark.parametrize("node,arg,needle", [
    ("reference_generator", "reference.amplitude:=-5.0", "reference.amplitude out of range"),
    ("plant_sim", "seed:=1.5", "expecting type 'INTEGER'"),
    ("controller", "nafbc.k1:=-1.0", "nafbc.k1 out of range"),
    ("plant_sim", "clock_mode:=sometimes", "clock_mode must be one of"),
])
def test_a_bad_start_up_parameter_stops_a_node_with_one_line(node, arg, needle):
    env = dict(os.environ, ROS_DOMAIN_ID="134", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = _run("run", node, "--ros-args", "-p", arg, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr



def test_a_command_source_conflict_holds_the_last_command_then_stops_and_blocks_reset():
    params = SafetyParams(plausibility=QUIET, command_conflict="hold", command_conflict_stop_after=0.5)
    sup = SafetySupervisor(params)
    u, _ = sup.step(0, 1.5, 0.0, None)
    assert u == 1.5
    (ev,) = sup.conflict(1, writers=2, lasted=0.0, applied_before=u)
    assert ev.source == "command_conflict" and ev.action == "hold"
    assert sup.step(1, 3.0, u, None)[0] == 1.5  # held: the controller with control's last
    assert sup.conflict(2, 2, 0.2, 1.5) == ()
    (stop,) = sup.conflict(600, 2, 0.5, 1.5)
    assert stop.action == "stop" and sup.latched == stop
    assert sup.step(601, 3.0, 1.5, None)[0] == 0.0
    ok, why = sup.reset()
    assert not ok and "second writer" in why
    sup.conflict_over()
    ok, why = sup.reset()
    assert ok and "command_conflict" in why
    assert sup.step(602, 2.0, 0.0, None)[0] == 2.0


def test_a_conflict_that_only_indicates_lets_the_valve_follow_the_controller():
    sup = SafetySupervisor(SafetyParams(plausibility=QUIET, command_conflict="indicate"))
    (ev,) = sup.conflict(5, 2, 0.0, 0.0)
    assert ev.action == "indicate" and sup.latched is None
    assert sup.conflict(6, 2, 10.0, 0.0) == ()  # reported once per conflict
    assert sup.step(6, 0.7, 0.0, None)[0] == 0.7

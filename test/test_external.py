"""Your own controller node by contract (docs/interface.md), ehfls check-controller, and the
plant's exclusive control of the valve; real processes over DDS, each test in its own domain."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehfls_ros.bag import read_signals
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.params import config_dir
from ehfls_ros.core.simulator import simulate
from ehfls_ros.launch import STARTUP_MARGIN, LaunchOptions
from ehfls_ros.ros.sched import RIG_PRIORITY

from .conformance_controller import DEFAULTS, PiLaw
from .rosutil import Background, machine_overloaded, plant_log, ros_domain, wait_for_sample
from .test_sched import fifo_permitted

ROOT = Path(__file__).resolve().parents[1]
CONFORMANCE = ROOT / "test" / "conformance_controller.py"
INTERFACE = ROOT / "docs" / "interface.md"
# N RMSE: a loop that follows the 5 kN, 15 Hz reference (its RMS 3.5 kN), as test_detectors
FOLLOWED = 2000.0


def _gains() -> list[str]:
    """The PID+VF gains of config/controllers.yaml, for the conformance controller's PI."""
    g = yaml.safe_load((config_dir() / "controllers.yaml").read_text())["pid_vf"]
    return [f"--{k}={g[k]!r}" for k in ("kp", "ki", "kvf", "krf")]


def _external(*args: str, realtime: bool = False) -> subprocess.Popen[str]:
    """The conformance controller: a separate process that imports nothing of ehfls_ros
    (its output to a file: a pipe nobody reads would block it once full). ``realtime``: at
    SCHED_FIFO 50 as a controller on a real-time target runs (and the built-in one here),
    where that is permitted."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    prefix = ["chrt", "-f", "50"] if realtime and fifo_permitted() else []
    log = open(Path(os.environ.get("TMPDIR", "/tmp")) / f"conformance-{os.getpid()}-{time.monotonic_ns()}.log", "w")  # noqa: SIM115
    p = subprocess.Popen([*prefix, sys.executable, str(CONFORMANCE), *_gains(), *args], env=env,
                         text=True,
                         stdout=log, stderr=subprocess.STDOUT)
    p.log = log  # type: ignore[attr-defined]
    return p


def _stop(p: subprocess.Popen[str]) -> str:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    p.log.close()  # type: ignore[attr-defined]
    return Path(p.log.name).read_text()  # type: ignore[attr-defined]


def test_the_conformance_controller_imports_nothing_of_ehfls_ros():
    source = CONFORMANCE.read_text()
    assert "ehfls_ros" not in source.split('"""', 2)[2]


class _Offline:
    """A law of (force, ref, ref_rate, v_ex) -> volts as the offline simulator runs one."""

    def __init__(self, algorithm: str, command):
        self.algorithm, self.command = algorithm, command

    def activate(self, sample, previous_command) -> None:
        pass

    def update(self, s) -> float:
        return self.command(s.force, s.ref, s.ref_d1, s.dist_velocity)


def _doc_node() -> str:
    """The controller node of docs/interface.md as a reader copies it: its python block."""
    section = INTERFACE.read_text().split("## Your own controller node", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def _doc_law(kp_scale: float = 1.0):
    """The node's law, from the page's own code (its main block does not run)."""
    names: dict[str, object] = {"__name__": "docs_interface"}
    exec(compile(_doc_node(), str(INTERFACE), "exec"), names)
    names["KP"] = kp_scale * names["KP"]
    return names["law"]


@pytest.mark.parametrize("scale", [1.0, 2.0])
@pytest.mark.parametrize("law", ["conformance", "docs_node"])
def test_the_default_gains_are_stable_with_margin_on_the_rig(law, scale):
    """The conformance controller's law (PiLaw, the arithmetic its node runs) with its
    DEFAULTS, and the law of docs/interface.md's node with its gains, each also with its P
    and I gains doubled (bench/gain_margin.py: the P limit is 3.8x, the I limit 50x): 5 s of
    each scenario on the rig preset trip no interlock or detector and follow the reference."""
    for scenario in ("random", "step"):
        if law == "conformance":
            gains = {**DEFAULTS, "kp": scale * DEFAULTS["kp"], "ki": scale * DEFAULTS["ki"]}
            command = PiLaw(**gains).command
        else:
            command = _doc_law(scale)
        res = simulate(law, scenario, load_rig("rig"), load_controllers(), load_experiment(), 0,
                       controller=_Offline(law, command))
        assert res.trips == () and res.nonfinite_commands == 0, (scenario, res.trips)
        assert res.metrics.rmse < FOLLOWED, (scenario, res.metrics.rmse)


def test_the_conformance_controllers_former_defaults_tripped_the_force_limit_at_once():
    """Its defaults until they were measured: kp 6x the P limit (23x the present default);
    the force limit stops the valve within 0.1 s."""
    old = {"kp": 7e-4, "ki": 2e-3, "kvf": 26.0, "krf": 1.4e-6}
    res = simulate("conformance", "step", load_rig("rig"), load_controllers(),
                   load_experiment().with_duration(0.5), 0,
                   controller=_Offline("conformance", PiLaw(**old).command))
    assert dict(res.first_trips).get("force", 10**9) < 100, res.first_trips


def test_the_node_of_docs_interface_md_closes_the_loop_as_its_law_does_offline(tmp_path):
    """The page's node, copied from it, as the external controller of a 2 s lockstep run: it
    answers every sample, trips nothing, ends by itself when the plant says the experiment
    is over, and its commands are its law's offline, bit for bit, so its RMSE is the offline
    run's, and the loop follows."""
    node = tmp_path / "my_controller.py"
    node.write_text(_doc_node())
    assert "ehfls_ros" not in node.read_text()
    o = LaunchOptions(controller="external", clock="lockstep", duration=2.0, scenario="random",
                      seed=0, out_dir=str(tmp_path / "run"))
    with ros_domain(198):
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        log = open(tmp_path / "node.log", "w")  # noqa: SIM115 - closed below
        p = subprocess.Popen([sys.executable, str(node)], env=env, text=True, stdout=log,
                             stderr=subprocess.STDOUT)
        try:
            res = Background(o).join()
            code = p.wait(timeout=30)  # the launcher does not stop it: experiment_finished does
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
            log.close()
    assert code == 0, (tmp_path / "node.log").read_text()
    plant = res.stats["plant_sim"]
    assert plant["samples"] == 2000 and plant["lockstep_timeouts"] == 0, plant
    assert plant["safety_events"] == [], plant["safety_events"]
    assert res.summary["algorithm"] == "my_controller"
    rec = np.load(res.out_dir / "metrics.record.npz")
    off = simulate("my_controller", "random", load_rig("rig"), load_controllers(),
                   load_experiment().with_duration(2.0), 0,
                   controller=_Offline("my_controller", _doc_law()))
    np.testing.assert_array_equal(rec["command"], off.trace["command"])
    np.testing.assert_array_equal(rec["force"], off.trace["force"])
    assert res.summary["metrics"]["rmse"] == off.metrics.rmse < FOLLOWED


def _lockstep_run(tmp: Path, domain: int) -> tuple[object, object]:
    with ros_domain(domain):
        ctrl = _external()
        try:
            res = Background(LaunchOptions(controller="external", clock="lockstep",
                                           duration=1.5, scenario="step", seed=2,
                                           bag=str(tmp / "bag"), out_dir=str(tmp / "run"))).join()
        finally:
            _stop(ctrl)
    return res, read_signals(tmp / "bag")


def test_an_external_controller_by_contract_closes_the_loop_in_lockstep_deterministically(tmp_path):
    a, sig_a = _lockstep_run(tmp_path / "a", 181)
    b, sig_b = _lockstep_run(tmp_path / "b", 182)
    for res, sig in ((a, sig_a), (b, sig_b)):
        plant = res.stats["plant_sim"]
        assert plant["lockstep_timeouts"] == 0 and plant["samples"] == 1500
        np.testing.assert_array_equal(sig.stamps["valve_command"], sig.stamps["force"])  # all answered
        assert sig.config["controller"] == "external" and sig.controllers == {"conformance_pi": 1500}
        assert "controller" not in res.stats  # no built-in controller ran
        assert res.summary["algorithm"] == "conformance_pi"
    np.testing.assert_array_equal(sig_a.values["force"]["value"], sig_b.values["force"]["value"])
    np.testing.assert_array_equal(sig_a.values["valve_command"]["value"],
                                  sig_b.values["valve_command"]["value"])
    assert a.summary["metrics"]["rmse"] < 5000.0  # closed: a PI on a 5 kN reference


def test_an_external_controller_closes_the_loop_in_realtime(tmp_path):
    with ros_domain(183):
        ctrl = _external(realtime=True)
        try:
            res = Background(LaunchOptions(controller="external", clock="realtime",
                                           duration=3.0, scenario="step",
                                           bag=str(tmp_path / "bag"),
                                           out_dir=str(tmp_path / "run"))).join()
        finally:
            _stop(ctrl)
    sig = read_signals(tmp_path / "bag")
    answered = np.isin(sig.stamps["force"], sig.stamps["valve_command"]).mean()
    assert answered > 0.2, answered  # the loop closed
    if why := machine_overloaded(res):
        pytest.skip(why)
    assert answered > 0.95, answered
    # plain rclpy message objects at normal priority answer later than the built-in nodes
    # (about 0.35 ms of conversion a sample): looser tracking than in lockstep, but closed
    m = res.summary["metrics"]
    assert np.isfinite(m["rmse"]) and m["rmse"] < 15000.0, m
    assert not [e for e in res.stats["plant_sim"]["safety_events"] if e["source"] == "watchdog"]


def test_the_launcher_waits_for_an_external_controller_and_says_so(tmp_path):
    with ros_domain(184):
        run = Background(LaunchOptions(controller="external", clock="lockstep", duration=0.5,
                                       out_dir=str(tmp_path / "run")))
        log = plant_log(tmp_path / "run", "a controller publishing valve_command", within=120.0)
        assert "waiting for " in log, log[-2000:]
        ctrl = _external()
        try:
            res = run.join()
        finally:
            _stop(ctrl)
    assert res.stats["plant_sim"]["samples"] == 500


def _check(tmp: Path, domain: int, fault: str, clock: str = "lockstep") -> tuple[int, str]:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONPATH": str(ROOT)}
    with ros_domain(domain):
        ctrl = _external(*(["--fault", fault] if fault else []))
        try:
            p = subprocess.run([sys.executable, "-m", "ehfls_ros", "check-controller",
                                "--duration", "1.0", "--clock", clock, "--out", str(tmp)],
                               capture_output=True, text=True, env=env, timeout=240)
        finally:
            _stop(ctrl)
    return p.returncode, p.stdout + p.stderr


def test_check_controller_passes_a_conforming_controller(tmp_path):
    code, out = _check(tmp_path, 185, "")
    assert code == 0 and "conforms to docs/interface.md" in out, out


@pytest.mark.parametrize("fault,kind,clock,domain", [
    ("wrong_stamp", "wrong_stamp", "lockstep", 186),
    ("skip", "unanswered", "lockstep", 187),
    ("duplicate", "duplicate", "lockstep", 188),
    ("nan", "nonfinite", "lockstep", 189),
    ("out_of_range", "out_of_range", "lockstep", 190),
    ("late", "late", "realtime", 191),
])
def test_check_controller_reports_each_kind_of_violation(tmp_path, fault, kind, clock, domain):
    code, out = _check(tmp_path, domain, fault, clock)
    assert code == 1, out
    assert f"VIOLATION {kind}:" in out, out


def _lenient_safety(tmp_path: Path) -> None:
    """tmp_path/safety.yaml: the limits only indicate, since a realtime start-up transient on
    this machine can cross the force limit in the first 0.1 s (docs/architecture.md) and a
    stop then would leave no controller to be in conflict with; nor may a false watchdog
    trip of this noisy machine (bench/faults.py measures those) latch the valve first."""
    lenient = yaml.safe_load((config_dir() / "safety.yaml").read_text())
    for channel in ("force", "stroke", "pressure", "disturbance_stroke"):
        lenient[channel]["action"] = "indicate"
    lenient["watchdog_samples"] = 1000
    (tmp_path / "safety.yaml").write_text(yaml.safe_dump(lenient))


def _second_controller_run(tmp_path: Path, domain: int, *second_args: str,
                           rt_priority: str = "") -> tuple[object, subprocess.CompletedProcess[str]]:
    """A 20 s realtime NAFBC run; 9 s into it a second controller (pid_vf) is started by hand
    in its namespace, and ended 8 s later (or when it ends by itself)."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONPATH": str(ROOT)}
    if rt_priority:
        env["EHFLS_RT_PRIORITY"] = rt_priority
    _lenient_safety(tmp_path)
    with ros_domain(domain):
        run = Background(LaunchOptions(clock="realtime", duration=20.0, algorithm="nafbc",
                                       bag=str(tmp_path / "bag"), out_dir=str(tmp_path / "run"),
                                       extra={"plant_sim": {"safety_config":
                                                            str(tmp_path / "safety.yaml")}}))
        wait_for_sample(9000, within=STARTUP_MARGIN + 120.0)  # 9 s into the run
        second = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "controller",
                                   "--ros-args", "-r", "__ns:=/ehfls", "-p", "algorithm:=pid_vf",
                                   *second_args], env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            second.wait(timeout=8.0)
        except subprocess.TimeoutExpired:
            second.send_signal(signal.SIGINT)
        out, err = second.communicate(timeout=20)
        res = run.join()
    return res, subprocess.CompletedProcess(second.args, second.returncode, out, err)


def _whole(tmp_path: Path, res: object) -> object:
    """Every force sample from the recorder's first to the run's last is in the bag, once
    (a realtime recorder can match the plant's writer a few samples after sample 0 on this
    machine: up to 10 are allowed to be missing at the start), and the monitor lost none."""
    if why := machine_overloaded(res):  # type: ignore[arg-type]
        pytest.skip(why)
    sig = read_signals(tmp_path / "bag")
    force = sig.stamps["force"]
    assert np.all(np.diff(force) == 1_000_000), "a gap in the bag's force samples"
    assert 19990 <= force.size <= 20000, force.size
    assert res.summary["lost_samples"] == 0, res.summary["lost_samples"]
    return sig


def test_a_second_controller_started_by_hand_does_not_start(tmp_path):
    """Started at the rig's real-time priority, as one that would contend with the rig's, it
    looks before it writes, says why in one line, and never writes on the valve; the run
    loses nothing."""
    res, second = _second_controller_run(tmp_path, 192, rt_priority=str(RIG_PRIORITY))
    if second.returncode in (130, -2) and (why := machine_overloaded(res)):
        # still starting when it was stopped: the check it is about never ran
        pytest.skip(f"the second controller did not get through its start-up ({why})")
    lines = second.stderr.strip().splitlines()
    assert second.returncode == 2 and len(lines) == 1, second.stderr
    assert "already has a writer" in lines[0] and "does not start" in lines[0], lines[0]
    assert res.stats["plant_sim"]["command_conflicts"] == 0
    assert [a for _, a in res.summary["switches"]] == ["nafbc"]
    _whole(tmp_path, res)


STRAY = """
import sys, time, rclpy
from geometry_msgs.msg import Vector3Stamped
rclpy.init()
node = rclpy.create_node("stray", namespace="/ehfls")
pub = node.create_publisher(Vector3Stamped, "valve_command", 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    msg = Vector3Stamped()
    msg.header.frame_id, msg.vector.x = "stray", 3.0
    pub.publish(msg)
    time.sleep(0.01)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_second_writer_on_the_valve_is_a_command_source_conflict_and_loses_nothing(tmp_path):
    """A stray writer on valve_command for 8 s of a 20 s realtime run (a node started by
    mistake, 100 commands/s): the plant stops the valve, says so on status and in the bag.
    (Backstepping: realtime NAFBC on this machine can be thrown into the force limit by the
    CPU a process starting beside it takes. That start-up at normal priority also competes
    with the host's recorder and monitor on two cores and can cost them samples: what is
    lost is measured by bench/faults.py, not asserted here.) Composed: the host's recorder
    reads the valve's topic through the middleware, so it takes, counts and rejects the
    stray's commands; in single no reader in the rig's process gets another process's."""
    env = {**os.environ, "ROS_DOMAIN_ID": "193", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.pop("PYTHONPATH", None)
    _lenient_safety(tmp_path)
    with ros_domain(193):
        run = Background(LaunchOptions(clock="realtime", duration=20.0, algorithm="backstepping",
                                       processes="composed",
                                       bag=str(tmp_path / "bag"), out_dir=str(tmp_path / "run"),
                                       extra={"plant_sim": {"safety_config":
                                                            str(tmp_path / "safety.yaml")}}))
        wait_for_sample(9000, within=STARTUP_MARGIN + 120.0)  # 9 s into the run
        stray = subprocess.run([sys.executable, "-c", STRAY, "8.0"], env=env, timeout=60,
                               capture_output=True, text=True)
        res = run.join()
    assert stray.returncode == 0, stray.stderr
    plant = res.stats["plant_sim"]
    assert plant["command_conflicts"] >= 1 and plant["command_source"] == "/ehfls/controller"
    assert "/ehfls/stray" in plant["other_command_writers"], plant["other_command_writers"]
    events = [e for e in plant["safety_events"] if e["source"] == "command_conflict"]
    assert [e["action"] for e in events] == ["stop"], plant["safety_events"]
    conflict_at = events[0]["sample"]
    assert 8500 < conflict_at < 14000, conflict_at  # it came 9 s in
    assert plant["samples"] == 20000  # the rig ran on
    sig = read_signals(tmp_path / "bag")
    force = sig.values["force"]["value"][sig.stamps["force"] >= sig.stamps["force"][0]
                                         + conflict_at * 1_000_000]
    assert force.size and np.all(np.abs(force) < 18000.0)
    assert any(values.get("event") == "command_conflict" for _, values, _ in sig.status)
    # the bag's command stream is the controller's alone; the stray's commands are counted
    # and its name said on status by the recorder (protocol/writers.py)
    assert "stray" not in sig.controllers, sig.controllers
    assert any(int(v.get("valve_command.rejected", "0")) > 0 and
               "/ehfls/stray" in v.get("valve_command.writers", "") for _, v, _ in sig.status)


HOG = "while True:\n    pass\n"


def test_the_rigs_sample_is_what_a_test_waits_for_under_a_cpu_hog(tmp_path):
    """wait_for_sample (test/rosutil.py) under a busy loop on each core at normal priority,
    as a loaded machine: it returns once the plant has said sample k, not before, and while
    the run is still on (a test acting then acts mid-run), whatever the start-up took."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    try:
        with ros_domain(196):
            run = Background(LaunchOptions(clock="realtime", duration=8.0, algorithm="pid_vf",
                                           out_dir=str(tmp_path / "run")))
            said = wait_for_sample(3000, within=STARTUP_MARGIN + 120.0)
            res = run.join()
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    plant = res.stats["plant_sim"]
    assert 3000 <= said < plant["samples"] == 8000, (said, plant["samples"])

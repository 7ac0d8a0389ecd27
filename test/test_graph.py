"""The ROS 2 graph over real DDS on loopback (issue: 1 kHz node graph).

Each test has its own ROS_DOMAIN_ID and waits for discovery through the launcher (the
nodes wait for matched peers before sample 0). Realtime assertions are deliberately loose
(the machine is shared); the strict timing figures are in bench/.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from ehfls_ros.bag.signals import read_signals
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate

from .rosutil import (
    LONG_LOCKSTEP_S,
    Background,
    machine_overloaded,
    opts,
    plant_log,
    ros_domain,
    stop_rig,
    wait_for_sample,
)
from .test_sched import fifo_permitted

ROOT = Path(__file__).resolve().parents[1]

TYPES = {
    "/ehfls/force": "geometry_msgs/msg/WrenchStamped",
    "/ehfls/displacement": "sensor_msgs/msg/JointState",
    "/ehfls/pressure": "sensor_msgs/msg/FluidPressure",
    "/ehfls/disturbance/displacement": "sensor_msgs/msg/JointState",
    "/ehfls/reference": "geometry_msgs/msg/WrenchStamped",
    "/ehfls/valve_command": "geometry_msgs/msg/Vector3Stamped",
    "/ehfls/metrics": "diagnostic_msgs/msg/DiagnosticArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",  # beside status and metrics
}


def _offline(algorithm, scenario, seed, duration, preset="rig"):
    exp = load_experiment().with_duration(duration)
    return simulate(algorithm, scenario, load_rig(preset), load_controllers(), exp, seed)


def _record(result):
    """The monitor's record of a lockstep run, after checking that the run waited for every
    command (a lockstep timeout lets the plant go on without one: no longer deterministic)."""
    plant = result.stats["plant_sim"]
    assert plant["lockstep_timeouts"] == 0, (
        f"lockstep timed out {plant['lockstep_timeouts']} times "
        f"(clock resent {plant['lockstep_clock_resends']} times): see {result.out_dir}")
    return np.load(result.out_dir / "metrics.record.npz")


def test_lockstep_is_bit_identical_to_offline_and_to_itself(tmp_path):
    # the second run with every node in one process (single), its bag of every sample
    with ros_domain(111):
        a = Background(opts(tmp_path / "a", algorithm="abc", scenario="step", seed=4,
                            duration=1.5)).join()
        b = Background(opts(tmp_path / "b", algorithm="abc", scenario="step", seed=4,
                            duration=1.5, processes="single",
                            bag=str(tmp_path / "bag"))).join()
    off = _offline("abc", "step", 4, 1.5)
    ra, rb = _record(a), _record(b)
    assert ra["t"].size == 1500
    assert [p.name for p in b.out_dir.glob("*.log")] == [
        "plant_sim+disturbance_actuator+controller+reference_generator+metrics+bag_recorder.log"]
    bag = read_signals(tmp_path / "bag")
    np.testing.assert_array_equal(bag.values["force"]["value"], off.trace["force"])
    np.testing.assert_array_equal(bag.values["valve_command"]["value"], off.trace["command"])
    for key, trace_key in (("reference", "reference"), ("force", "force"), ("command", "command")):
        np.testing.assert_array_equal(ra[key], rb[key])  # lockstep == lockstep
        np.testing.assert_array_equal(ra[key], off.trace[trace_key])  # lockstep == offline
    assert a.summary["metrics"] == off.metrics.as_dict()
    assert a.summary["lost_samples"] == 0


def test_realtime_graph_comes_up_with_the_interface_types_and_rates(tmp_path):
    from ehfls_ros.tools import GraphClient

    with ros_domain(112):
        run = Background(opts(tmp_path, clock="realtime", duration=9.0, algorithm="pid_vf"))
        wait_for_sample(1000, within=120.0)  # the experiment under way
        with GraphClient() as g:
            types = dict(g.topics())
            rates = g.hz_many([t for t in TYPES if t not in ("/ehfls/metrics", "/diagnostics")],
                              2.0)
            # ROS's diagnostics: each node's status under its own name as the hardware id
            hardware = {st.hardware_id for m in g.echo("/diagnostics", 6, timeout=10.0)
                        for st in m.status}
        res = run.join()
    for topic, type_name in TYPES.items():
        assert types.get(topic) == [type_name], topic
    assert all(rate > 0 for rate in rates.values()), rates
    assert {"/ehfls/plant_sim", "/ehfls/metrics"} <= hardware, hardware
    assert res.summary["metrics"]["samples"] > 0
    assert res.stats["plant_sim"]["samples"] == 9000
    assert res.stats["controller"]["plant_finished"]  # told, so quiet after the last sample
    # the plant's process (its writers) outlived the hosts' taking its last sample
    plant_log(res.out_dir, "realtime: the hosts had taken the last sample", within=0.0)
    for log in res.out_dir.glob("*.log"):  # stopped cleanly: no callback failing at SIGINT
        text = log.read_text(errors="replace")
        assert "FATAL" not in text and "Traceback" not in text, (log.name, text[-2000:])
    # one clock for the rig's processes, whenever each started (timing.grid_now_ns)
    offsets = {res.stats[n]["timer"]["grid_clock_offset_ns"]
               for n in ("plant_sim", "disturbance_actuator", "reference_generator")}
    assert offsets == {res.clock_offset_ns}, (offsets, res.clock_offset_ns)
    if fifo_permitted():  # the rig's processes at real-time priority, as launched by default
        assert [res.stats[n]["rt_priority"] for n in ("plant_sim", "disturbance_actuator",
                                                      "controller", "reference_generator")] == [50] * 4
    if why := machine_overloaded(res):
        pytest.skip(why)
    # what a Python subscriber in this test's process takes in, at normal priority beside the
    # rig's real-time processes on two cores: the per-sample topics, told apart from the
    # fastest of the others (host_progress, 50 per s); the plant's own rate, 1000 +- 0.5 per
    # s, is bench/graph.py's, and every sample is counted in the assertions below
    for topic, rate in rates.items():
        assert rate >= 200.0, f"{topic}: {rate:.0f} msg/s"
    for name in ("plant_sim", "disturbance_actuator", "reference_generator"):
        # ticks on the sample instants (0.01-0.2 ms after them here, median); ticks at a
        # phase left to chance would be 0.5 ms late on average
        lateness = res.stats[name]["timer"]["lateness_s"]
        assert lateness["p50"] < 0.4e-3, f"{name}: ticks {lateness['p50'] * 1e3:.2f} ms late"


def test_controller_swaps_between_all_four_without_a_bump_and_rejects_bad_values(tmp_path):
    from ehfls_ros.tools import GraphClient

    order = ["pid_vf", "backstepping", "abc", "nafbc"]
    with ros_domain(113):
        run = Background(opts(tmp_path, algorithm="nafbc", duration=LONG_LOCKSTEP_S,
                              scenario="random"))
        try:  # ended by the test a second after the last swap
            with GraphClient() as g:
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:
                    try:
                        assert g.param_get("/ehfls/controller", "algorithm") == "nafbc"
                        break
                    except Exception:
                        time.sleep(0.3)
                # the experiment is running (commands flow) before anything is swapped: the
                # node answers parameters before the plant's first sample on a slow start
                first = g.echo("/ehfls/valve_command", 1, timeout=30.0)
                assert first and first[0].header.frame_id == "nafbc", first
                ok, reason = g.param_set("/ehfls/controller", "algorithm", "fuzzy_pid")
                assert not ok and "must be one of" in reason and "nafbc goes on" in reason
                ok, reason = g.param_set("/ehfls/controller", "abc.k1", -3.0)
                assert not ok and "abc.k1" in reason and ("range" in reason or ">=" in reason), \
                    reason
                ok, reason = g.param_set("/ehfls/controller", "abc.k1", "fast")
                assert not ok
                assert g.param_get("/ehfls/controller", "algorithm") == "nafbc"
                # each swap at a sample of the experiment (the plant's status): 3, 6, 9, 12 s
                for k, algo in zip((3000, 6000, 9000, 12000), order):
                    wait_for_sample(k, within=120.0)
                    ok, reason = g.param_set("/ehfls/controller", "algorithm", algo)
                    assert ok, reason
            wait_for_sample(1000, within=60.0, after_now=True)  # a second under the last law
        finally:
            stop_rig(tmp_path)
        res = run.join()
    switches = [a for _, a in res.summary["switches"]]
    assert switches == ["nafbc", *order], switches
    rec = _record(res)
    t, u = rec["t"], rec["command"]
    assert np.all(np.isfinite(u))
    du = np.abs(np.diff(u))
    for when, algo in res.summary["switches"][1:]:
        i = int(np.searchsorted(t, when))
        assert 100 < i < t.size - 5, (algo, when)
        # no bump: the step at the switch is no larger than the command's usual variation
        # under either law (100 samples before and after, the switch itself left out)
        around = np.concatenate([du[i - 100:i - 1], du[i + 1:i + 100]])
        typical = np.percentile(around, 95)
        jump = du[i - 1:i + 1].max()
        assert jump <= 2 * typical + 0.02, f"{algo}: jump {jump:.3f} V vs typical {typical:.3f} V"


def test_two_namespaced_rigs_run_side_by_side_without_crosstalk(tmp_path):
    with ros_domain(114):
        one = Background(opts(tmp_path / "one", namespace="/rig1", algorithm="backstepping",
                              scenario="random", seed=1, duration=1.0))
        two = Background(opts(tmp_path / "two", namespace="/rig2", algorithm="pid_vf",
                              scenario="step", seed=2, duration=1.0))
        r1, r2 = one.join(), two.join()
    for res, (algo, scen, seed) in ((r1, ("backstepping", "random", 1)), (r2, ("pid_vf", "step", 2))):
        off = _offline(algo, scen, seed, 1.0)
        np.testing.assert_array_equal(_record(res)["force"], off.trace["force"])
        assert res.summary["algorithm"] == algo


def test_lockstep_is_paced_by_the_host_and_goes_on_without_a_silent_one(tmp_path):
    with ros_domain(116):
        # a 30 ms window: the plant has to wait for the monitor's progress again and again
        tight = Background(opts(tmp_path / "tight", algorithm="pid_vf", scenario="step", seed=2,
                                duration=1.0, extra={"plant_sim": {"host_window": 0.03}})).join()
        # a host that never reports: the plant waits command_timeout, says so, goes on
        # (an int duration from a Python caller is accepted as the nodes' double)
        ghost = Background(opts(tmp_path / "ghost", algorithm="pid_vf", scenario="step", seed=2,
                                duration=1, extra={"plant_sim": {"expected_hosts": 2,
                                                                "peer_timeout": 3.0}})).join()
    assert tight.stats["plant_sim"]["lockstep_host_waits"] > 0
    off = _offline("pid_vf", "step", 2, 1.0)
    np.testing.assert_array_equal(_record(tight)["force"], off.trace["force"])
    assert tight.summary["lost_samples"] == 0
    # a host gone is no lockstep timeout: the plant still had every command
    assert ghost.stats["plant_sim"]["hosts_given_up"] == 1
    assert ghost.stats["plant_sim"]["lockstep_timeouts"] == 0
    assert ghost.stats["plant_sim"]["samples"] == 1000
    plant_log(ghost.out_dir, "no progress from the host's readers", within=0.0)


def test_nodes_started_by_hand_stamp_on_one_grid(tmp_path):
    """Started one by one as a user would, without the launcher (no common start time, no
    common clock offset, no priority asked for, no count of the hosts): the sources' samples
    carry the sensors' stamps, so the controller
    answers with same-stamp inputs and the monitor pairs the samples. Each node used to
    start its grid half a second after itself: no stamp in common, the monitor paired none.
    The plant, given a duration, ends only when the hosts it has heard from (a recorder and a
    monitor started by hand) have its last sample; it used to end at once, and a last
    sample could miss the bag. The sources start again from their sample 0 at the plant's,
    which it says on its status, so the experiment is the offline one: each used to start
    its signal half a second after itself (here the disturbance 1.5 s before the plant, the
    reference 21 ms after it, and the controller left the first samples unanswered)."""
    import json
    import os
    import signal
    import subprocess
    import sys

    import yaml

    from ehfls_ros.bag import read_signals
    from ehfls_ros.interface import CLOCK_OFFSET_ENV

    files = {n: tmp_path / f"{n}.json" for n in ("plant_sim", "controller", "metrics")}
    bag = tmp_path / "bag"
    params = {"/ehfls/plant_sim": {"stats_file": str(files["plant_sim"]), "duration": 4.0},
              "/ehfls/bag_recorder": {"output": str(bag)},
              "/ehfls/controller": {"stats_file": str(files["controller"]),
                                    "algorithm": "pid_vf"},
              "/ehfls/metrics": {"summary_file": str(files["metrics"]), "settle_time": 0.5}}
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(
        {k: {"ros__parameters": {"clock_mode": "realtime", **v}} for k, v in params.items()}))
    env = {k: v for k, v in os.environ.items() if k not in (CLOCK_OFFSET_ENV, "EHFLS_RT_PRIORITY")}
    env["PYTHONPATH"] = str(ROOT)
    procs = []
    with ros_domain(117):
        env.update({k: os.environ[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        try:
            # the monitor and the recorder first, so that they see the run from sample 0
            # (the plant waits for the controller and the disturbance actuator, not for
            # them); the plant alone, as `ros2 run` starts it: its process ends with its
            # duration
            for group in ("metrics+bag_recorder", "disturbance_actuator", "plant_sim",
                          "controller+reference_generator"):
                with open(tmp_path / f"{group}.log", "wb") as log:
                    # the rig's processes ask for the launcher's priority, the host's do not
                    asked = [] if group.startswith("metrics") else ["--rt-priority", "50"]
                    procs.append(subprocess.Popen(
                        [sys.executable, "-m", "ehfls_ros", "run", group, *asked, "--ros-args",
                         "--params-file", str(params_file)], env=env,
                        stdout=log, stderr=subprocess.STDOUT))
                time.sleep(1.5)  # one after the other, each with its own start-up
            procs[2].wait(timeout=60)  # the plant ends by itself after its duration
            assert procs[2].returncode == 0
        finally:
            for p in procs:
                p.send_signal(signal.SIGINT)
            for p in procs:
                p.wait(timeout=30)
    plant, controller, monitor = (json.loads(files[n].read_text()) for n in
                                  ("plant_sim", "controller", "metrics"))
    assert plant["samples"] == 4000, plant["samples"]
    assert controller["samples"] > 2000
    log = (tmp_path / "plant_sim.log").read_text()
    assert "realtime: the hosts had taken the last sample" in log, log
    assert plant["hosts_given_up"] == 0
    sig = read_signals(bag)
    # what the recorder knows of the run (by hand there is no run configuration)
    assert sig.config == {"namespace": "/ehfls", "clock": "realtime"}, sig.config
    # every sample in the bag is on the plant's grid, sample 0 to its last (the plant ended
    # only when the recorder had that); the hosts run at normal priority here and on an
    # overloaded machine lose samples (counted below), the samples they do have are exact
    s0 = plant["sample_0_stamp_ns"]
    stamps = sig.stamps["force"]
    k = (stamps - s0) // 1_000_000
    assert np.all((stamps - s0) % 1_000_000 == 0) and np.all(np.diff(k) > 0), stamps[:5]
    assert k[-1] == 3999, f"the bag's last force sample is sample {k[-1]}"
    assert stamps.size > 0.5 * 4000, f"{stamps.size} of 4000 force samples in the bag"
    # the open-loop signals of the experiment are the offline run's, sample for sample (each
    # used to start its signal on its own grid, up to 1.5 s off)
    off = _offline("pid_vf", "random", 0, 4.0)
    for topic, field, trace in (("reference", "value", "reference"),
                                ("disturbance/displacement", "position", "dist_position")):
        st = sig.stamps[topic]
        ks = (st - s0) // 1_000_000
        during = (ks >= 0) & (ks < 4000)
        assert np.all((st - s0) % 1_000_000 == 0), topic
        assert during.sum() > 0.5 * 4000, f"{topic}: {during.sum()} of 4000 samples"
        np.testing.assert_array_equal(sig.values[topic][field][during], off.trace[trace][ks[during]],
                                      err_msg=topic)
    # the controller answered from sample 0 (it used to leave the first samples unanswered)
    answered = (sig.stamps["valve_command"] - s0) // 1_000_000
    assert answered.size > 0.5 * 4000 and answered[0] <= 5, answered[:5]
    # the sources run two samples ahead: only a late one (a stall) is answered inexactly
    assert controller["inexact_inputs"] < 0.05 * controller["samples"], controller
    assert monitor["samples"] > 0.5 * controller["samples"], (monitor["samples"], controller)
    if fifo_permitted():  # the rig's side at the priority it asked for
        assert plant["rt_priority"] == controller["rt_priority"] == 50



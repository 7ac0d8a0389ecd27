"""Fault injection, the model (core/faults.py): exact values sample by sample, and the specs
refused with a reason."""

from __future__ import annotations

import math

import pytest

from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.faults import KINDS, Fault, FaultSet, faults_from, value_meaning
from ehfls_ros.parameters import PlantParams, parse_faults


def _set(*faults: Fault) -> FaultSet:
    return FaultSet(tuple(faults), seed=3)


def test_sensor_faults_act_on_the_reading_in_their_window_only():
    fs = _set(Fault("force", "offset", 500.0, 1.0, 0.5), Fault("pressure", "gain", 0.5, 0.0),
              Fault("displacement", "drift", 1e-3, 2.0, 1.0))
    assert fs.sensor("force", 0.999, 100.0) == 100.0
    assert fs.sensor("force", 1.0, 100.0) == 600.0
    assert fs.sensor("force", 1.499, 100.0) == 600.0
    assert fs.sensor("force", 1.5, 100.0) == 100.0  # [start, start + duration)
    assert fs.sensor("pressure", 7.0, 2e6) == 1e6  # until cleared
    assert fs.sensor("displacement", 2.5, 0.01) == pytest.approx(0.0105, abs=1e-15)
    assert fs.sensor("displacement", 3.0, 0.01) == 0.01


def test_a_stuck_sensor_holds_its_reading_at_the_start_and_lets_go_after():
    fs = _set(Fault("force", "stuck", 0.0, 1.0, 0.002))
    assert fs.sensor("force", 1.0, 42.0) == 42.0
    assert fs.sensor("force", 1.001, 50.0) == 42.0
    assert fs.sensor("force", 1.002, 60.0) == 60.0
    assert fs.sensor("force", 1.003, 70.0) == 70.0


def test_dropout_saturation_and_noise():
    fs = _set(Fault("force", "dropout", 0.0, 1.0, 1.0), Fault("pressure", "saturation", 5e6),
              Fault("displacement", "noise", 1e-4))
    assert fs.sensor("force", 1.5, 1.0) is None and fs.sensor("force", 2.0, 1.0) == 1.0
    assert fs.sensor("pressure", 0.0, 9e6) == 5e6 and fs.sensor("pressure", 0.0, -9e6) == -5e6
    a = [fs.sensor("displacement", 0.0, 0.0) for _ in range(3)]
    b = [_set(*fs.faults).sensor("displacement", 0.0, 0.0) for _ in range(1)]
    assert a[0] == b[0] and len(set(a)) == 3  # seeded: the same draws run after run
    assert all(abs(x) < 1e-3 for x in a)


def test_valve_faults_act_on_the_held_voltage():
    assert _set(Fault("valve", "dead_band", 0.5)).valve(0.0, 0.4) == 0.0
    assert _set(Fault("valve", "dead_band", 0.5)).valve(0.0, -2.0) == -1.5
    assert _set(Fault("valve", "flow_loss", 0.25)).valve(0.0, 4.0) == 3.0
    assert _set(Fault("valve", "command_ignored")).valve(0.0, 4.0) == 0.0
    fs = _set(Fault("valve", "stuck_spool", 0.0, 1.0, 1.0))
    assert [fs.valve(t, u) for t, u in ((0.5, 1.0), (1.0, 2.0), (1.5, -3.0), (2.0, -4.0))] == [
        1.0, 2.0, 2.0, -4.0]
    leak = _set(Fault("cylinder", "leak", 3.0, 1.0))
    assert leak.leak_factor(0.9) == 1.0 and leak.leak_factor(1.0) == 3.0
    # velocity channel of the displacement sensor: gain and stuck act on it
    assert _set(Fault("displacement", "gain", 2.0)).velocity(0.0, 0.1) == 0.2
    assert _set(Fault("displacement", "stuck")).velocity(0.0, 0.1) == 0.0
    assert _set(Fault("displacement", "offset", 1.0)).velocity(0.0, 0.1) == 0.1


def test_a_faults_value_says_its_unit_on_its_target():
    """`ehfls fault kinds` and a fault's description give the target's own SI unit (it said
    "[sensor unit]")."""
    assert value_meaning("force", "offset") == "added to the reading [N]"
    assert value_meaning("pressure", "drift") == "added per second since the start [Pa/s]"
    assert value_meaning("displacement", "saturation") == "the reading clipped to +-value [m]"
    assert value_meaning("valve", "dead_band") == "half-width [V]"
    assert value_meaning("force", "gain") == "factor on the reading [1]"
    assert value_meaning("force", "stuck") == "unused"
    assert not [(t, k) for t, ks in KINDS.items() for k in ks if "unit" in value_meaning(t, k)]
    assert Fault("pressure", "drift", 2e5).describe() == "pressure drift 200000 Pa/s from 0 s"
    assert Fault("cylinder", "leak", 3.0).describe() == "cylinder leak 3 from 0 s"


def test_replacing_the_list_keeps_a_stuck_faults_held_reading():
    stuck = Fault("force", "stuck")
    fs = _set(stuck)
    assert fs.sensor("force", 0.0, 5.0) == 5.0
    fs.replace((Fault("valve", "flow_loss", 0.5), stuck))
    assert fs.sensor("force", 0.1, 9.0) == 5.0


@pytest.mark.parametrize("spec, match", [
    ({"target": "lvdt", "kind": "offset"}, "target must be one of force, displacement"),
    ({"target": "valve", "kind": "offset"}, "kind for valve must be one of stuck_spool"),
    ({"target": "valve", "kind": "flow_loss", "value": 1.5}, "fraction lost, 0 to 1"),
    ({"target": "force", "kind": "noise", "value": -1}, "value must be >= 0"),
    ({"target": "force", "kind": "offset", "value": "big"}, r"faults\[0\].value: expected a number"),
    ({"target": "force", "kind": "offset", "duration": 0}, "duration > 0"),
    ({"target": "force", "kind": "offset", "when": 1}, r"faults\[0\].when: unknown key"),
])
def test_a_bad_fault_is_refused_with_a_reason(spec, match):
    with pytest.raises(ConfigError, match=match):
        faults_from([spec])


def test_the_plants_faults_parameter_is_checked_as_json():
    assert parse_faults('[{"target": "cylinder", "kind": "leak", "value": 3}]') == (
        Fault("cylinder", "leak", 3.0),)
    with pytest.raises(ConfigError, match="faults: not JSON"):
        PlantParams(faults="[{")
    with pytest.raises(ConfigError, match="expected a list of faults"):
        PlantParams(faults='{"target": "force"}')
    f = Fault("force", "offset", 100.0, 2.0, 0.5)
    assert faults_from([f.as_dict()]) == (f,) and math.isinf(Fault("force", "stuck").duration)
    assert f.describe() == "force offset 100 N from 2 s for 0.5 s"


# -- plausibility checks (core/safety.py) ------------------------------------------------------
def _supervisor(**plaus):
    import dataclasses

    from ehfls_ros.core.safety import PlausibilityParams, SafetyParams, SafetySupervisor

    params = dataclasses.replace(SafetyParams(watchdog_samples=1000),
                                 plausibility=PlausibilityParams(**plaus))
    return SafetySupervisor(params, piston_area=2e-3)


def test_a_reading_identical_for_stuck_samples_is_reported_once_per_episode():
    from ehfls_ros.core.safety import Readings

    sup = _supervisor(stuck_samples=4, stuck_action="indicate")
    events = []
    for k, force in enumerate([1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0]):
        _u, ev = sup.step(k, 0.0, 0.0, Readings(force, 1e-3 * k, 1e5 * k, 0.0))
        events += [(e.sample, e.source, e.action) for e in ev]
    # four identical readings (samples 1-4), then again 6-9
    assert events == [(4, "force_stuck", "indicate"), (9, "force_stuck", "indicate")]


def test_a_load_cell_force_against_the_cylinders_is_reported_after_sign_samples():
    from ehfls_ros.core.safety import Readings

    sup = _supervisor(stuck_samples=0, sign_min_force=1000.0, sign_samples=3,
                      sign_action="stop")
    out = []
    # A P_L = 2e-3 m^2 x 1e6 Pa = 2 kN; the load cell says -1.5 kN from sample 2 on
    for k, force in enumerate([1500.0, 1500.0, -1500.0, -1500.0, -1500.0, -1500.0]):
        u, ev = sup.step(k, 1.0, 1.0, Readings(force, 0.0, 1e6 + k, 0.0))
        out.append((u, [(e.sample, e.source, e.value, e.limit) for e in ev]))
    assert [u for u, _ in out] == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0]  # stop: valve to null, latched
    assert out[4][1] == [(4, "force_pressure_sign", -1500.0, 2e-3 * (1e6 + 4))]
    small = _supervisor(stuck_samples=0, sign_min_force=1000.0, sign_samples=1)
    assert small.step(0, 1.0, 1.0, Readings(-900.0, 0.0, 1e6, 0.0))[1] == ()  # below the floor


def test_healthy_offline_runs_raise_no_plausibility_event():
    from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
    from ehfls_ros.core.simulator import ClosedLoop, make_from_config, run_loop

    exp, gains = load_experiment().with_duration(3.0), load_controllers()
    for preset in ("rig", "ideal"):
        rig = load_rig(preset)
        for algorithm in ("pid_vf", "nafbc"):
            for scenario in ("random", "step", "none"):
                loop = ClosedLoop(rig, exp, scenario, 0, make_from_config(algorithm, rig, gains))
                run_loop(loop, 3000)
                found = [e for e in loop.safety.events
                         if e.source.endswith("_stuck") or e.source == "force_pressure_sign"]
                assert not found, (preset, algorithm, scenario, found[:3])


# -- through the graph: real processes over DDS, each test in its own domain ----------------
def test_faults_from_a_file_act_in_their_windows_of_a_lockstep_run_and_are_in_the_bag(tmp_path):
    import numpy as np
    import yaml

    from ehfls_ros.bag import read_signals
    from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
    from ehfls_ros.core.simulator import simulate

    from .rosutil import Background, opts, ros_domain

    faults = tmp_path / "faults.yaml"
    faults.write_text(yaml.safe_dump([
        {"target": "force", "kind": "stuck", "start": 1.0, "duration": 0.5},
        {"target": "valve", "kind": "flow_loss", "value": 0.5, "start": 2.0},
        {"target": "disturbance", "kind": "offset", "value": 0.002, "start": 2.5,
         "duration": 0.2}]))
    bag = tmp_path / "bag"
    with ros_domain(144):
        res = Background(opts(tmp_path, clock="lockstep", duration=3.0, algorithm="pid_vf",
                              bag=str(bag), faults_file=str(faults))).join()
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    off = simulate("pid_vf", "random", load_rig("rig"), load_controllers(),
                   load_experiment().with_duration(3.0), 0)
    sig = read_signals(bag)
    force = sig.values["force"]["value"]
    assert force.size == 3000
    np.testing.assert_array_equal(force[:1000], off.trace["force"][:1000])  # before: exact
    assert np.all(force[1000:1500] == force[1000]) and force[1000] == off.trace["force"][1000]
    assert not np.array_equal(force[1500:], off.trace["force"][1500:])  # the loop answered
    # the offline closed loop with the same faults is the same run, sample for sample, and
    # its interlocks and error detectors trip at the same samples as the plant's
    from ehfls_ros.launch.options import read_faults

    faulty = simulate("pid_vf", "random", load_rig("rig"), load_controllers(),
                      load_experiment().with_duration(3.0), 0, faults=read_faults(str(faults)))
    np.testing.assert_array_equal(force, faulty.trace["force"])
    first: dict[str, int] = {}
    for e in res.stats["plant_sim"]["safety_events"]:
        first.setdefault(e["source"], e["sample"])
    assert tuple(first.items()) == faulty.first_trips, (first, faulty.first_trips)
    assert "force_consistency" in first  # the stuck load cell, seen by the error detectors
    # the disturbance cylinder's LVDT, open loop: the offline reading plus the offset in
    # [2.5, 2.7) s, the offline reading elsewhere; its true motion untouched
    sensed = sig.values["disturbance/displacement"]["position"][:3000]
    window = np.zeros(3000, dtype=bool)
    window[2500:2700] = True
    np.testing.assert_array_equal(sensed[window], off.trace["dist_position"][window] + 0.002)
    np.testing.assert_array_equal(sensed[~window], off.trace["dist_position"][~window])
    changes = [v["fault_change"] for _t, v, _m in sig.status if v.get("fault_change")]
    assert changes == ["started: force stuck from 1 s for 0.5 s",
                       "ended: force stuck from 1 s for 0.5 s",
                       "started: valve flow_loss 0.5 from 2 s",
                       "started: disturbance offset 0.002 m from 2.5 s for 0.2 s",
                       "ended: disturbance offset 0.002 m from 2.5 s for 0.2 s"], changes


def test_faults_injected_and_cleared_at_run_time_and_bad_ones_refused(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from .rosutil import (
        LONG_LOCKSTEP_S,
        Background,
        opts,
        ros_domain,
        stop_rig,
        wait_for_recording,
        wait_for_sample,
    )

    root = Path(__file__).resolve().parents[1]
    bag = tmp_path / "bag"

    def start(*args):
        env = {**os.environ, "PYTHONPATH": str(root)}
        return subprocess.Popen([sys.executable, "-m", "ehfls_ros", *args], env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def done(p):
        out, err = p.communicate(timeout=120)
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)

    with ros_domain(145):
        # ended by the test 1000 samples after the clear: what the commands see is the
        # run's, not its end's
        run = Background(opts(tmp_path, clock="lockstep", duration=LONG_LOCKSTEP_S,
                              algorithm="pid_vf", bag=str(bag)))
        try:
            wait_for_recording(bag, 60.0)
            injected = done(start("fault", "inject", "force", "offset", "--value", "2000"))
            # the rest side by side
            listed, bad, bad_json = (done(p) for p in [
                start("fault", "list"), start("fault", "inject", "valve", "offset"),
                start("param", "set", "plant_sim", "faults", "[{")])
            # cleared 1000 samples after the plant is seen with the fault listed, whatever
            # the lockstep's speed
            at = wait_for_sample(0, within=60.0)
            wait_for_sample(at + 1000, within=60.0)
            cleared = done(start("fault", "clear"))
            last = wait_for_sample(1000, within=60.0, after_now=True)
        finally:
            stop_rig(tmp_path)
        res = run.join()
    assert injected.returncode == 0 and "force offset 2000 N from when it was injected" in \
        injected.stdout, (injected.stdout, injected.stderr)
    assert "force offset 2000 N" in listed.stdout, listed.stdout
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "kind for valve must be one of stuck_spool" in bad.stderr
    assert bad_json.returncode == 1 and "faults: not JSON" in bad_json.stderr, bad_json.stderr
    assert cleared.returncode == 0 and "no faults" in cleared.stdout
    plant = json.loads((res.out_dir / "plant_sim.stats.json").read_text())
    assert plant["samples"] >= last  # the rig ran on through all of it, to its stop
    from ehfls_ros.bag import read_signals

    changes = [v["fault_change"] for _t, v, _m in read_signals(bag).status
               if v.get("fault_change")]
    assert len(changes) == 2 and changes[0].startswith("started: force offset 2000 N from "), changes
    assert changes[1].startswith("ended: force offset 2000 N"), changes


def test_each_node_takes_only_the_faults_of_its_own_hardware():
    from ehfls_ros.core.faults import DISTURBANCE_TARGETS, PLANT_TARGETS
    from ehfls_ros.parameters import DisturbanceParams

    with pytest.raises(ConfigError, match="target disturbance is not this node's"):
        faults_from([{"target": "disturbance", "kind": "stuck"}], targets=PLANT_TARGETS)
    with pytest.raises(ConfigError, match="target valve is not this node's"):
        DisturbanceParams(faults='[{"target": "valve", "kind": "command_ignored"}]')
    assert faults_from([{"target": "disturbance", "kind": "dropout"}],
                       targets=DISTURBANCE_TARGETS)[0].kind == "dropout"


def test_a_cleared_leak_leaves_the_cylinder(real_rig):
    """Clearing the faults (ehfls fault clear) takes an injected leak with them."""
    from ehfls_ros.core.disturbance import DisturbanceSample
    from ehfls_ros.core.hardware import LoadHardware
    from ehfls_ros.core.rig import DisturbanceMotion
    from ehfls_ros.core.safety import SafetySupervisor, load_safety

    hw = LoadHardware(real_rig, 0, SafetySupervisor(load_safety()))
    still = DisturbanceSample(DisturbanceMotion(0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    hw.faults.replace([Fault("cylinder", "leak", 3.0, 0.0)])
    hw.sample(0, still.true)
    hw.actuate(0, 0.0, still, 0.0)
    assert hw.plant.leak_factor == 3.0
    hw.faults.replace([])
    hw.sample(1, still.true)
    hw.actuate(1, 0.0, still, 0.0)
    assert hw.plant.leak_factor == 1.0


def test_the_offline_loops_reading_is_the_plant_nodes_sample_under_faults(real_rig):
    """LoadHardware.read (the offline loop's) gives what sample() gives the plant node as
    its readings, a dropped transducer's held value included; sample() adds what each
    transducer published (None: dropped)."""
    from ehfls_ros.core.disturbance import DisturbanceSample
    from ehfls_ros.core.hardware import LoadHardware
    from ehfls_ros.core.rig import DisturbanceMotion
    from ehfls_ros.core.safety import SafetySupervisor, load_safety

    faults = [Fault("force", "dropout", 0.0, 0.01, 0.01), Fault("pressure", "offset", 1e5, 0.0)]
    a, b = (LoadHardware(real_rig, 4, SafetySupervisor(load_safety())) for _ in range(2))
    for hw in (a, b):
        hw.faults.replace(faults)
    dropped = 0
    last = None
    for k in range(40):
        moving = DisturbanceSample(DisturbanceMotion(1e-4 * k, 0.1, 0.0), 1e-4 * k, 0.1, 0.0)
        reading, force, position, pressure = a.sample(k, moving.true)
        assert b.read(k, moving.true) == reading and b.true_force == a.true_force
        assert (position, pressure) == (reading.position, reading.pressure)
        if force is None:  # dropped: no message, the reading held
            dropped += 1
            assert last is not None and reading.force == last.force
        else:
            assert force == reading.force
        last = reading
        for hw in (a, b):
            hw.actuate(k, 0.5, moving, 0.0)
    assert dropped == 10

"""What the plant node decides, without DDS: its start-up, its status, its waits, exclusive
control of the valve, its inputs, and the load side's hardware at one sample (the class the
offline loop runs too). Exact decisions from given counts, times and messages."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ehfls_ros import interface
from ehfls_ros.core.config import load_rig
from ehfls_ros.core.disturbance import DisturbanceSample
from ehfls_ros.core.faults import Fault
from ehfls_ros.core.hardware import LoadHardware
from ehfls_ros.core.rig import DisturbanceMotion
from ehfls_ros.core.safety import Event, SafetySupervisor, load_safety
from ehfls_ros.protocol.arbiter import CommandArbiter, ValveControl
from ehfls_ros.protocol.hosts import HostTable
from ehfls_ros.protocol.overload import OverloadWatch
from ehfls_ros.protocol.plant import RunEnd, TimeoutWatch
from ehfls_ros.protocol.plant_inputs import ReferenceBuffer, disturbance_sample
from ehfls_ros.protocol.startup import Need, StartGate, missing_peers, realtime_start, start_wait
from ehfls_ros.protocol.status import (
    ERROR,
    OK,
    WARN,
    PlantState,
    RealtimeState,
    event_text,
    interlocks_status,
)
from ehfls_ros.protocol.timing import LockstepTiming

MS = 1_000_000


# -- start-up -------------------------------------------------------------------------------
def test_sample_0_waits_for_what_is_short_and_says_it_every_two_seconds():
    needs = [Need("force", 2, 3), Need("displacement", 3, 3),
             Need("a controller publishing valve_command", 0, 1, readers=False)]
    missing = missing_peers(needs, hosts_expected=2, hosts_heard=1)
    assert missing == ["force: 2 of 3 readers", "a controller publishing valve_command",
                       "host_progress from 2 hosts (1 heard)"]
    assert missing_peers(needs[1:2]) == []
    assert missing_peers([], hosts_expected=2, hosts_heard=None) == []  # realtime: not asked
    gate = StartGate(now=100.0, timeout=10.0)
    assert gate.check(100.5, missing) == (False, "", False)
    step = gate.check(102.0, missing)
    assert not step.start and step.say.startswith("waiting for force: 2 of 3 readers; ")
    assert step.say.endswith("(sample 0 in at most 8 s)") and not step.error
    assert gate.check(103.0, missing).say == ""  # said two seconds ago
    assert gate.check(103.5, []) == (True, "", False)
    assert gate.check(104.0, []).start is False  # once


def test_past_the_peer_timeout_sample_0_goes_anyway_as_an_error():
    gate = StartGate(now=0.0, timeout=5.0)
    step = gate.check(5.01, ["the disturbance actuator"])
    assert step.start and step.error
    assert step.say == "peers did not appear in time (the disturbance actuator); starting anyway"
    with pytest.raises(ValueError, match="peer timeout must be > 0 s"):
        StartGate(0.0, 0.0)


def test_a_realtime_start_waits_until_just_before_sample_0_or_says_it_is_late():
    text, late = realtime_start(origin_ns=2_000 * MS, now_ns=1_000 * MS)
    delay = start_wait(origin_ns=2_000 * MS, now_ns=1_000 * MS, dt=1e-3)
    assert delay == pytest.approx(1.0 - 0.9e-3) and text == "realtime: sample 0 in 1.000 s"
    assert not late
    text, late = realtime_start(origin_ns=1_000 * MS, now_ns=1_250 * MS)
    delay = start_wait(origin_ns=1_000 * MS, now_ns=1_250 * MS, dt=1e-3)
    assert (delay, late) == (0.0, True)
    assert text == "realtime: starting 0.250 s after sample 0 was due (peers late)"


# -- status ---------------------------------------------------------------------------------
def _state(**kw):
    base = dict(sample=1234, latched=None, trips=0, missed_commands=0, command_source="/ehfls/c",
                conflicting=False, writers=("/ehfls/c",), over=False, faults_active=())
    base.update(kw)
    return PlantState(**base)


def test_the_status_says_ok_then_finished_with_the_contracts_keys():
    s = interlocks_status(_state())
    assert (s.level, s.message) == (OK, "ok")
    assert s.values == {"latched": "", "trips": "0", "missed_commands": "0", "sample": "1234",
                        "command_source": "/ehfls/c", "command_conflict": "false",
                        "command_writers": "/ehfls/c",
                        interface.EXPERIMENT_FINISHED_KEY: "false", "faults_active": ""}
    s = interlocks_status(_state(over=True, realtime=RealtimeState(5 * MS, True, 0.0156, False)))
    assert (s.level, s.message) == (OK, "experiment finished")
    assert s.values[interface.EXPERIMENT_FINISHED_KEY] == "true"
    assert s.values[interface.SAMPLE_0_KEY] == "5000000"
    assert s.values[interface.OVERLOADED_KEY] == "true"
    assert s.values[interface.LONGEST_STALL_KEY] == "0.015600"
    assert s.values["overload_halted"] == "false"
    # what the launcher and the tests read back from it
    assert interface.plant_overload(s.values) == {"overloaded": True, "longest_stall_s": 0.0156}
    assert interface.plant_sample_0_ns([{}, s.values]) == 5 * MS


def test_a_latched_fault_outranks_an_event_which_outranks_a_halt():
    stop = Event(39, "force", 18_500.0, 18_000.0, "stop")
    ind = Event(40, "following_error", 2500.0, 2000.0, "indicate")
    halted = RealtimeState(0, True, 0.2, True)
    s = interlocks_status(_state(latched=stop, trips=2, event=ind, realtime=halted))
    assert (s.level, s.message) == (ERROR, "force fault latched: valve stop")
    assert s.values["latched"] == "force" and s.values["trips"] == "2"
    assert s.values["event"] == "following_error" and s.values["event_sample"] == "40"
    assert s.values["event_value"] == "2500" and s.values["event_action"] == "indicate"
    s = interlocks_status(_state(event=ind, realtime=halted))
    assert (s.level, s.message) == (WARN, "following_error limit indicated")
    s = interlocks_status(_state(realtime=halted, fault_change="started: force offset 500 N",
                            faults_active=("force offset 500 N", "valve flow_loss 0.5")))
    assert (s.level, s.message) == (ERROR, "halted: overload")
    assert s.values["fault_change"] == "started: force offset 500 N"
    assert s.values["faults_active"] == "force offset 500 N; valve flow_loss 0.5"
    assert event_text(stop, 0.039) == ("force trip at sample 39 (t = 0.039 s): value 18500, "
                                       "limit 18000, action stop")


# -- waits and the end of a run ------------------------------------------------------------
def test_the_timeout_watch_keeps_the_books_of_each_wait():
    hosts = HostTable(expected=1)
    hosts.heard("monitor", 0, 0)
    w = TimeoutWatch(now=0.0, resend_period=0.1)
    asked = []

    def alive():
        asked.append(1)
        return 1

    d = w.check(0.05, 2.0, waiting_hosts=False, hosts=hosts, hosts_alive=alive, lockstep=True)
    assert not d.resend_clock and w.clock_resends == 0
    d = w.check(0.2, 2.0, False, hosts, alive, True)
    assert d.resend_clock and w.clock_resends == 1 and not asked  # not asked: not needed
    d = w.check(2.5, 2.0, False, hosts, alive, True)
    assert d.input_timeout and w.timeouts == 1 and w.since == 2.5  # the wait starts again
    d = w.check(5.0, 2.0, True, hosts, alive, True)
    assert d.hosts == "slow" and w.host_stalls == 1 and asked and w.alive == 1
    # still there but not moving for more than five limits: given up
    d = w.check(16.0, 2.0, True, hosts, alive, True)
    assert d.hosts == "gone" and w.hosts_given_up == 1
    w.waiting(16.0)
    hosts.heard("monitor", MS, MS)  # it moved: slow again, not gone
    assert w.check(18.5, 2.0, True, hosts, alive, True).hosts == "slow"


def test_the_run_end_keeps_the_hosts_drain_time_and_their_largest_lag():
    hosts = HostTable(expected=1)
    end = RunEnd()
    hosts.heard("monitor", 90 * MS, 90 * MS)
    end.progress(hosts, 100 * MS)
    assert end.max_lag_s == pytest.approx(0.010)
    assert not end.last_sample_out(hosts, 100 * MS, 100 * MS, now=50.0)
    end.progress(hosts, 100 * MS)  # after the last sample: no lag counted
    hosts.heard("monitor", 100 * MS, 100 * MS)
    assert end.host_progress(hosts, 100 * MS, 100 * MS, now=50.25)
    assert end.finished and end.drain_s == pytest.approx(0.25)
    alone = RunEnd()
    assert alone.last_sample_out(HostTable(expected=0), 0, 0) and alone.drain_s == 0.0


def test_the_lockstep_timing_says_the_runs_speed():
    t = LockstepTiming()
    t.start(10.0)
    t.command_in(10.0)  # applied before any sample went out: no wait (not 10 s from 0)
    t.sample_sent(10.0)  # before any /clock: no wait for the disturbance
    assert t.wait_command.total == 0 and t.wait_disturbance.total == 0
    t.clock_sent(10.0)
    t.sample_sent(10.001)
    t.command_in(10.003)
    assert t.wait_disturbance.maximum == pytest.approx(0.001)
    assert t.wait_command.maximum == pytest.approx(0.002)
    assert t.done(12.5, 10_000, 1e-3) == "lockstep: 10000 samples done in 2.50 s (4.00x real time)"


def test_the_first_overload_stall_is_said_once_with_what_follows():
    w = OverloadWatch(0.010, "continue")
    halt = w.period(92, 0.0156)
    assert w.stall_text(92, 0.0156, halt) == (
        "realtime: overload, a stall of 15.6 ms (limit 10.0 ms) at sample 92; the run goes "
        f"on, marked overloaded ({w.report().describe()})")
    h = OverloadWatch(0.010, "halt")
    assert h.stall_text(5, 0.02, h.period(5, 0.02)).endswith(
        "halting: valve to null, the run ends")


# -- exclusive control ----------------------------------------------------------------------
def test_a_second_writer_trips_the_conflict_which_escalates_and_ends():
    params = dataclasses.replace(load_safety(), command_conflict="hold",
                                 command_conflict_stop_after=0.05)
    sup = SafetySupervisor(params)
    vc = ValveControl(CommandArbiter(), sup)
    assert vc.watch(["/ehfls/controller"], 0.0, 10, 1.5) is None
    assert vc.command(5 * MS, "pid_vf", 0.001, 10, 1.5) is None
    news = vc.command(5 * MS, "pid_vf", 0.002, 10, 1.5)  # a second answer to sample 5
    assert news.error and news.say.startswith(
        "command source conflict: a second writer on valve_command (a second command for "
        "sample 5000000 ('pid_vf'); writers /ehfls/controller); /ehfls/controller has control")
    assert [e.source for e in news.events] == ["command_conflict"]
    assert sup.latched.action == "hold" and sup.hold_value == 1.5
    two = ["/ehfls/controller", "/ehfls/stray"]
    assert vc.watch(two, 0.02, 30, 1.5) is None  # held, not yet for 50 ms
    news = vc.watch(two, 0.06, 70, 1.5)
    assert [e.action for e in news.events] == ["stop"] and not news.error
    assert vc.watch(["/ehfls/controller"], 0.07, 80, 0.0) is None  # one left, not yet quiet
    news = vc.watch(["/ehfls/controller"], 0.3, 300, 0.0)
    assert news.over and news.say == ("command source conflict over: one writer left "
                                      "(/ehfls/controller); `ehfls rig reset` clears the fault")
    assert not sup.conflicting and sup.reset()[0]


# -- inputs ---------------------------------------------------------------------------------
def test_the_disturbance_message_gives_the_true_and_the_sensed_motion_or_why_not():
    names = (interface.DISTURBANCE_TRUE_JOINT, interface.DISTURBANCE_JOINT)
    s = disturbance_sample(names, (1e-3, 1.1e-3), (0.1, 0.11), (2.0, 2.2))
    assert s == DisturbanceSample(DisturbanceMotion(1e-3, 0.1, 2.0), 1.1e-3, 0.11, 2.2)
    s = disturbance_sample(names[:1], (1e-3,), (0.1,), (2.0,))  # no sensed entry: the truth
    assert s == DisturbanceSample(DisturbanceMotion(1e-3, 0.1, 2.0), 1e-3, 0.1, 2.0)
    assert disturbance_sample(names[1:], (1e-3,), (0.1,), (2.0,)) == (
        "disturbance/displacement without a true-motion entry; ignored")
    assert disturbance_sample(names[:1], (1e-3,), (0.1,), ()) == (
        "disturbance/displacement without a true-motion entry; ignored")
    assert disturbance_sample(names, (math.nan, 0.0), (0.0, 0.0), (0.0, 0.0)) == (
        "non-finite disturbance motion ignored")


def test_the_reference_of_a_sample_is_its_stamps_else_the_last_one_had():
    refs = ReferenceBuffer(kept=3)
    assert refs.at(0) == 0.0
    for k, f in enumerate((10.0, 20.0, 30.0, 40.0)):
        refs.add(k * MS, f)
    refs.add(9 * MS, math.inf)  # not finite: not kept
    assert len(refs) == 3  # the oldest gone
    assert refs.at(2 * MS) == 30.0
    assert refs.at(2 * MS + 1) == 30.0  # none with this stamp: the last one had
    assert refs.at(5 * MS) == 40.0 and len(refs) == 0


# -- the load side's hardware ---------------------------------------------------------------
def _hardware(faults=(), **effects):
    rig = load_rig("rig")
    rig = dataclasses.replace(rig, effects=dataclasses.replace(rig.effects, **effects))
    hw = LoadHardware(rig, 0, SafetySupervisor(load_safety(),
                                               piston_area=rig.load_cylinder.piston_area))
    hw.faults.replace(faults)
    return hw


def _dist(x=0.0):
    return DisturbanceSample(DisturbanceMotion(x, 0.0, 0.0), x, 0.0, 0.0)


def test_the_hardware_starts_at_rest_and_integrates_the_held_command():
    hw = _hardware()
    assert not hw.started
    m, force, pos, pres = hw.sample(0, _dist(2e-3).true)
    assert hw.started and (force, pos, pres) == (m.force, m.position, m.pressure)
    assert abs(hw.true_force) < 1e-9  # at rest, the sensor unloaded where x_ex starts
    for k in range(20):
        assert hw.actuate(k, 1.0, _dist(2e-3), 0.0) == ()
        hw.sample(k + 1, _dist(2e-3).true)
    assert hw.held == pytest.approx(1.0, abs=0.01)  # the D/A's quantisation
    assert hw.true_force > 100.0  # +V drives the force up
    assert hw.peak_true_force == 0.0  # kept only while faults are injected


@pytest.mark.parametrize("delay", [1, 2])
def test_a_command_delay_of_n_samples_puts_sample_ks_answer_on_the_valve_at_k_plus_n(delay):
    """effects.command_delay: the D/A takes the answer to sample k - n at sample k, nothing
    before sample n (the valve stays at null): the valve sees the undelayed valve's commands
    n samples late."""
    late, now = _hardware(command_delay=delay), _hardware()
    commands = [0.1 * (k + 1) for k in range(12)]
    held_late, held_now = [], []
    for k, u in enumerate(commands):
        for hw, out in ((late, held_late), (now, held_now)):
            hw.sample(k, _dist().true)
            hw.actuate(k, u, _dist(), 0.0)
            out.append(hw.held)
    assert held_late[:delay] == [0.0] * delay
    assert held_late[delay:] == held_now[:-delay]


def test_the_late_start_counts_the_answered_sample_and_the_delay_follows_it():
    hw = _hardware(command_start=3, command_delay=2)
    held = []
    for k in range(8):
        hw.sample(k, _dist().true)
        hw.actuate(k, 1.0, _dist(), 0.0)
        held.append(hw.held)
    assert held[:5] == [0.0] * 5 and held[5] == pytest.approx(1.0, abs=0.01)  # 3 + 2


def test_before_the_command_start_no_command_reaches_the_valve():
    """effects.command_start: a realtime run's late start, the first answers not in time (no
    command: the D/A holds null; the watchdog, not yet armed, does not count them)."""
    hw = _hardware(command_start=5)
    held = []
    for k in range(8):
        hw.sample(k, _dist().true)
        assert hw.actuate(k, 1.0, _dist(), 0.0) == ()
        held.append(hw.held)
    assert held[:5] == [0.0] * 5 and held[5] == held[7] == pytest.approx(1.0, abs=0.01)


def test_a_dropped_reading_is_no_message_and_the_interlocks_keep_the_last():
    hw = _hardware([Fault("force", "dropout", start=0.005, duration=0.003)])
    readings = []
    for k in range(12):
        m, force, _, _ = hw.sample(k, _dist().true)
        readings.append((force, m.force))
        hw.actuate(k, 0.5, _dist(), 0.0)
    dropped = [k for k, (f, _) in enumerate(readings) if f is None]
    assert dropped == [5, 6, 7]
    assert all(readings[k][1] == readings[4][1] for k in dropped)  # held
    assert readings[8][0] is not None and readings[8][1] != readings[4][1]
    assert hw.peak_true_force > 0.0


def test_an_ignored_command_reaches_no_valve_but_the_interlocks_see_it():
    hw, ok = _hardware([Fault("valve", "command_ignored")]), _hardware()
    for k in range(50):
        for h in (hw, ok):
            h.sample(k, _dist().true)
            h.actuate(k, 2.0, _dist(), 0.0)
    assert hw.held == ok.held  # the D/A holds the command
    assert abs(hw.true_force) < 0.01 * abs(ok.true_force)  # the spool did not follow


def test_a_runs_events_say_what_latched_and_what_else_tripped_first():
    from ehfls_ros.protocol.status import run_events_text

    assert run_events_text([]) == ""
    events = [Event(28, "pressure", 8.1e6, 8e6, "indicate"), Event(40, "force", 18.3e3, 18e3, "stop"),
              Event(41, "force", 18.6e3, 18e3, "stop"), Event(361, "following_error", 2.1e3, 2e3,
                                                               "indicate")]
    assert run_events_text(events) == (
        "STOPPED: the force interlock latched at sample 40 (the metrics are the stopped rig's); "
        "events: pressure at sample 28, following_error at sample 361")
    assert run_events_text([Event(5, "watchdog", 5.0, 5.0, "hold")]).startswith(
        "HELD: the watchdog interlock latched at sample 5")

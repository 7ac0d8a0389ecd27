"""The rig's protocols without DDS (protocol/): exact decisions from given times and messages.

Each fault that was first seen only in whole-graph runs has its test here: the host_progress
history overwrite, the message delivered after stop_reading, the source that finished while
holding samples, the future-stamped safe command, the plant that starts late and joins.
"""

from __future__ import annotations

import math
from collections import deque

import pytest

from ehfls_ros import interface
from ehfls_ros.protocol.hosts import HostTable, PlantEnd, ProgressReport
from ehfls_ros.protocol.monitor import StampGaps
from ehfls_ros.protocol.pairing import InputWatch, SamplePairing
from ehfls_ros.protocol.plant import (
    PENDING_DISTURBANCE,
    Apply,
    Clock,
    Done,
    LockstepStepper,
    RealtimeStepper,
    RunEnd,
    Sample,
    WaitHost,
    timeout_decision,
)
from ehfls_ros.protocol.source import LOOKAHEAD, RESTARTED_AFTER, SourceSchedule

DT = 1e-3
MS = 1_000_000


def drain(stepper):
    out = []
    while (a := stepper.next_action()) is not None:
        out.append(a)
    return out


# -- hosts ---------------------------------------------------------------------------------
def test_hosts_are_heard_waited_for_and_given_up():
    t = HostTable(expected=2)
    assert not t.all_heard and t.required == 2
    assert t.heard("metrics", 5 * MS, 4 * MS)
    assert not t.all_heard
    assert t.heard("bag_recorder", 3 * MS, 3 * MS)
    assert t.all_heard
    assert t.have_all(3 * MS, 3 * MS) and not t.have_all(4 * MS, 3 * MS)
    assert not t.have_all(3 * MS, 4 * MS)  # the last command not yet taken by one
    t.give_up()
    assert t.expected == 0 and t.required == 0 and not t.samples


def test_a_message_delivered_after_stop_reading_counts_no_host_again():
    """An executor can deliver a message it queued before the subscription went away; after
    give_up it used to count a gone host again, and the plant waited at its end for ever."""
    t = HostTable(expected=2)
    t.heard("metrics", 149 * MS, 149 * MS)
    t.give_up()
    assert not t.heard("metrics", 150 * MS, 150 * MS)
    assert t.samples == {} and t.required == 0


def test_hosts_heard_but_not_expected_are_waited_for_at_the_end():
    t = HostTable(expected=0)  # started by hand: nobody said how many
    assert t.required == 0 and t.all_heard
    t.heard("metrics", 10 * MS, 9 * MS)
    assert t.required == 1
    assert not t.have_all(10 * MS, 10 * MS) and t.have_all(10 * MS, 9 * MS)


def test_pacing_keeps_the_plant_within_the_window_of_the_slowest_host():
    t = HostTable(expected=2)
    window = 150 * MS
    assert not t.behind(0, window) and t.behind(window, window)  # the slowest is at -1
    t.heard("metrics", 100 * MS, 100 * MS)
    assert t.behind(window, window)  # one of two heard: still at -1
    t.heard("bag_recorder", 50 * MS, 50 * MS)
    assert not t.behind(200 * MS, window)
    assert t.behind(200 * MS + 1, window)
    assert not HostTable(expected=0).behind(10**12, window)  # no host: never paced


def test_the_progress_history_holds_every_hosts_message():
    """host_progress has no key: a reader keeps every host's messages in one KEEP_LAST
    history. Two hosts sending at once into a history of the contract's depth, the plant
    taking after both: it hears both. With depth 1 (the contract before) it heard one, and
    waited for the other for ever."""
    def plant_hears(depth):
        history = deque(maxlen=depth)
        for host, stamp in (("metrics", 7 * MS), ("bag_recorder", 7 * MS)):
            history.append((host, stamp))
        t = HostTable(expected=2)
        for host, stamp in history:
            t.heard(host, stamp, stamp)
        return t.all_heard

    assert plant_hears(interface.PROGRESS_QOS.depth)
    assert not plant_hears(1)
    assert interface.PROGRESS_QOS.depth > len(interface.HOST_NODES)


def test_a_host_reports_its_newest_stamps_and_never_goes_back():
    r = ProgressReport()
    assert (r.newest_ns, r.newest_command_ns) == (-1, -1)
    r.taken(5)
    r.taken(3)
    r.answered(4)
    r.answered(2)
    assert (r.newest_ns, r.newest_command_ns) == (5, 4)
    r.unbounded()
    assert r.newest_ns == r.newest_command_ns == ProgressReport.UNBOUNDED_NS


# -- lockstep ------------------------------------------------------------------------------
def test_a_host_part_ends_after_the_plants_word_once_it_has_taken_a_sample():
    e = PlantEnd(grace_s=0.5)
    e.plant_said(True, -1, 10.0)  # an earlier experiment's word, before any sample here
    assert not e.over(100.0)
    e.plant_said(False, 5_000_000, 11.0)
    assert not e.over(100.0)
    e.plant_said(True, 5_000_000, 12.0)
    e.plant_said(True, 6_000_000, 12.4)  # said again: the first word counts
    assert not e.over(12.49)
    assert e.over(12.5)


def test_the_parts_of_a_layout_are_the_rigs_and_the_hosts_processes():
    from ehfls_ros.launch.topology import groups, started

    layout = groups("grouped", recorder=True)
    assert started(layout, False, "rig") == [["plant_sim", "disturbance_actuator"],
                                             ["controller", "reference_generator"]]
    assert started(layout, False, "host") == [["metrics", "bag_recorder"]]
    assert started(layout, False, "all") == layout
    per_node = groups("per-node", recorder=True, external_controller=True)
    assert started(per_node, True, "host") == [["metrics"], ["bag_recorder"]]
    assert ["controller"] not in started(per_node, True, "rig")


def test_lockstep_takes_a_sample_when_its_disturbance_is_in_and_steps_on_its_command():
    s = LockstepStepper(DT, 3, HostTable(0), 150 * MS)
    assert s.start() == Clock(0, 0, True)
    assert drain(s) == []  # no disturbance yet
    s.disturbance(0, "d0")
    s.disturbance(MS, "d1")
    assert drain(s) == [Sample(0, 0, "d0")]
    s.command(MS, 0.5)  # the answer to sample 1 before that to sample 0: kept
    assert drain(s) == []
    s.command(0, 0.25)
    assert drain(s) == [Apply(0, 0, 0.25), Clock(1, MS, False), Sample(1, MS, "d1"),
                        Apply(1, MS, 0.5), Clock(2, 2 * MS, False)]
    s.disturbance(2 * MS, "d2")
    s.command(2 * MS, -1.0)
    assert drain(s) == [Sample(2, 2 * MS, "d2"), Apply(2, 2 * MS, -1.0), Done(3)]
    assert s.last_answered_ns == 2 * MS and s.done
    s.disturbance(3 * MS, "d3")
    assert drain(s) == []  # done: nothing more


def test_lockstep_sends_the_clock_every_clock_every_samples():
    s = LockstepStepper(DT, -1, HostTable(0), 150 * MS)
    s.start()
    sent = []
    for k in range(25):
        s.disturbance(k * MS, k)
        s.command(k * MS, 0.0)
        sent += [a.k for a in drain(s) if isinstance(a, Clock) and a.send]
    assert sent == [10, 20]
    assert interface.CLOCK_EVERY == 10


def test_lockstep_goes_on_without_a_lost_controller_and_takes_it_back():
    s = LockstepStepper(DT, -1, HostTable(0), 150 * MS)
    s.start()
    s.disturbance(0, "d0")
    s.disturbance(MS, "d1")
    assert drain(s) == [Sample(0, 0, "d0")]
    s.lose_controller()
    assert drain(s) == [Apply(0, 0, None), Clock(1, MS, False), Sample(1, MS, "d1"),
                        Apply(1, MS, None), Clock(2, 2 * MS, False)]
    s.disturbance(2 * MS, "d2")
    s.command(2 * MS, 0.1)  # a command for the current sample brings it back
    assert drain(s)[:2] == [Sample(2, 2 * MS, "d2"), Apply(2, 2 * MS, 0.1)]
    assert not s.controller_lost and s.last_answered_ns == 2 * MS


def test_lockstep_waits_for_a_slow_host_and_resumes_when_it_catches_up():
    hosts = HostTable(expected=1)
    hosts.heard("metrics", 0, 0)
    s = LockstepStepper(DT, -1, hosts, 2 * MS)
    s.start()
    for k in range(5):
        s.disturbance(k * MS, k)
        s.command(k * MS, 0.0)
    actions = []
    while not isinstance(a := s.next_action(), WaitHost):  # the node stops at a WaitHost
        actions.append(a)
    assert a == WaitHost(3) and s.waiting_host and s.host_waits == 1
    assert actions[-1] == Apply(2, 2 * MS, 0.0)
    assert s.host_progress() is None  # nothing new from the host
    # an input that comes while it waits is taken (the sources are at most their lookahead
    # past the last /clock, so this stays bounded)
    assert s.next_action() == Sample(3, 3 * MS, 3)
    hosts.heard("metrics", 2 * MS, 2 * MS)
    assert s.host_progress() == Clock(3, 3 * MS, False)
    assert not s.waiting_host


# -- realtime ------------------------------------------------------------------------------
def test_realtime_integrates_each_sample_with_the_newest_command_and_catches_up():
    r = RealtimeStepper(DT, 1000 * MS, -1)
    r.start(now=0.0)
    for k in range(4):
        r.disturbance(1000 * MS + k * MS, k)
    assert r.first_sample() == 0
    assert r.due(1000 * MS) == 0
    assert r.take_sample() == (1000 * MS, 0)
    assert not r.published(1000 * MS, 0.0)
    assert r.command(1000 * MS, 0.5, now=0.0005).accepted
    # a tick 2 ms late: samples 1 and 2 in a burst
    r.tick(blind=0.002)
    assert r.due(1002 * MS + 100) == 2 and r.catch_up == 1
    a = r.answer(now=0.003)
    assert a.command == 0.5 and a.lag == 0.0
    assert a.silent == pytest.approx(0.5)  # 2.5 ms since the command, 2 ms of it the plant's
    r.take_sample()
    r.published(1001 * MS, 0.003)
    a = r.answer(now=0.003)
    assert a.command is None  # no new command since the last sample
    assert r.late_commands == 1  # the answer to sample 1 had not come


def test_a_future_stamped_command_answers_no_sample_and_is_ignored():
    """A controller whose inputs went stale sends its safe command stamped at the wall
    clock, past the newest sample; taken as the newest it made the answers to the samples
    before it look old, and the watchdog tripped on a live controller."""
    r = RealtimeStepper(DT, 0, -1)
    r.disturbance(0, 0)
    r.take_sample()
    r.published(0, 0.0)
    assert r.command(5 * MS, 0.0, now=0.0) == (False, "future")
    assert r.future_commands == 1 and r.latest_command_ns == -1
    assert r.command(0, 0.2, now=0.0).accepted
    assert r.command(0, 0.3, now=0.0) == (False, "older")


def test_a_plant_that_starts_late_joins_the_running_experiment():
    r = RealtimeStepper(DT, 0, -1, pending=50)
    for k in range(300):  # a plant late by 300 samples has only the last 50
        r.disturbance(k * MS, k)
    assert len(r.dist) == 50
    assert r.first_sample() == 250 and r.first_k == 250
    assert r.take_sample() == (250 * MS, 250)
    assert RealtimeStepper(DT, 0, -1).first_sample() is None  # nothing in yet


def test_the_watchdog_does_not_count_the_plants_own_stall_against_the_controller():
    r = RealtimeStepper(DT, 0, -1)
    r.start(now=10.0)
    r.disturbance(0, 0)
    r.take_sample()
    r.published(0, 10.0)
    r.command(0, 0.1, now=10.0)
    r.tick(blind=0.050)  # the plant stood still 50 ms
    a = r.answer(now=10.052)
    assert a.silent == pytest.approx(2.0)  # 52 ms - 50 ms, in periods
    r.take_sample()
    r.published(MS, 10.052)
    r.tick(blind=0.0)
    a = r.answer(now=10.060)
    assert a.command is None
    assert a.lag == pytest.approx(8.0)  # sample 1, published at 10.052, unanswered
    assert a.silent == pytest.approx(10.0)


def test_the_run_ends_after_its_last_sample():
    r = RealtimeStepper(DT, 0, 2)
    r.take_sample()
    assert not r.published(0, 0.0)
    r.take_sample()
    assert r.published(MS, 0.0)


# -- the end of a run and timeouts -----------------------------------------------------------
def test_a_run_ends_at_once_without_hosts_and_drains_with_them():
    end = RunEnd()
    assert end.last_sample_out(HostTable(0), 9 * MS, 9 * MS) and end.finished
    hosts = HostTable(expected=1)
    end = RunEnd()
    assert not end.last_sample_out(hosts, 9 * MS, 9 * MS)
    assert end.over and end.draining and not end.finished
    hosts.heard("metrics", 9 * MS, 8 * MS)
    assert not end.host_progress(hosts, 9 * MS, 9 * MS)
    hosts.heard("metrics", 9 * MS, 9 * MS)
    assert end.host_progress(hosts, 9 * MS, 9 * MS) and end.finished and not end.draining


def test_the_host_table_counts_only_progress_that_moves():
    hosts = HostTable(1)
    assert hosts.heard("rec", -1, -1) and hosts.moves == 1
    assert hosts.heard("rec", -1, -1) and hosts.moves == 1  # repeated every 20 ms: no move
    hosts.heard("rec", 5 * MS, -1)
    hosts.heard("rec", 5 * MS, 4 * MS)
    assert hosts.moves == 3
    hosts.give_up()  # waits for no one; what each said last stays known (the plant's stats)
    assert hosts.samples == {} and hosts.last_taken == {"rec": 5 * MS}


def test_timeouts_keep_waiting_for_a_slow_host_and_give_up_a_gone_one():
    kw = dict(limit=2.0, resend_period=0.1, lockstep=True)
    assert timeout_decision(1.9, waiting_hosts=True, hosts_alive=0, hosts_required=2, **kw).hosts == ""
    assert timeout_decision(2.1, waiting_hosts=True, hosts_alive=2, hosts_required=2, **kw).hosts == "slow"
    assert timeout_decision(2.1, waiting_hosts=True, hosts_alive=1, hosts_required=2, **kw).hosts == "gone"
    # there, but its progress has not moved for more than five limits: hung, given up
    assert timeout_decision(2.1, waiting_hosts=True, hosts_alive=2, hosts_required=2,
                            hosts_still=10.0, **kw).hosts == "slow"
    assert timeout_decision(2.1, waiting_hosts=True, hosts_alive=2, hosts_required=2,
                            hosts_still=10.1, **kw).hosts == "gone"
    d = timeout_decision(0.05, waiting_hosts=False, hosts_alive=0, hosts_required=0, **kw)
    assert not d.resend_clock and not d.input_timeout
    d = timeout_decision(0.2, waiting_hosts=False, hosts_alive=0, hosts_required=0, **kw)
    assert d.resend_clock and not d.input_timeout
    d = timeout_decision(2.5, waiting_hosts=False, hosts_alive=0, hosts_required=0, **kw)
    assert d.resend_clock and d.input_timeout
    d = timeout_decision(2.5, 2.0, 0.1, False, 0, 0, lockstep=False)
    assert not d.resend_clock and d.input_timeout


# -- the controller ---------------------------------------------------------------------------
def test_lockstep_pairs_all_five_inputs_of_one_stamp():
    p = SamplePairing(lockstep=True)
    assert p.force(0, 100.0) is None
    assert p.displacement(0, 0.001, 0.0) is None
    assert p.pressure(0, 1e6) is None
    assert p.disturbance(0, (0.0, 0.0, 0.0)) is None
    got = p.reference(0, (5.0, 1.0, 2.0, 3.0))
    assert got is not None and got.stamp_ns == 0 and got.force == 100.0
    assert got.reference == (5.0, 1.0, 2.0, 3.0) and p.inexact == 0
    assert not p.force_ and not p.dist and not p.ref


def test_with_chamber_transducers_the_pairing_waits_for_both_chamber_pressures():
    p = SamplePairing(lockstep=True, chambers=True)
    p.disturbance(0, (0.0, 0.0, 0.0))
    p.reference(0, (5.0, 0.0, 0.0, 0.0))
    p.force(0, 100.0)
    p.displacement(0, 0.001, 0.0)
    assert p.pressure(0, 1e6) is None  # P_A and P_B of this stamp are not in yet
    assert p.pressure_b(0, 4.0e6) is None
    got = p.pressure_a(0, 5.0e6)
    assert got is not None and (got.pressure_a, got.pressure_b) == (5.0e6, 4.0e6)
    assert not p.pa and not p.pb
    plain = SamplePairing(lockstep=True)  # a plant without them: NaN, not waited for
    plain.disturbance(0, (0.0, 0.0, 0.0))
    plain.reference(0, (5.0, 0.0, 0.0, 0.0))
    plain.force(0, 100.0)
    plain.displacement(0, 0.001, 0.0)
    got = plain.pressure(0, 1e6)
    assert got is not None and math.isnan(got.pressure_a) and math.isnan(got.pressure_b)


def test_realtime_answers_with_the_newest_source_samples_when_its_own_are_late():
    p = SamplePairing(lockstep=False)
    p.disturbance(0, (1.0, 0.0, 0.0))
    p.reference(0, (1.0, 0.0, 0.0, 0.0))
    p.force(MS, 1.0)
    p.displacement(MS, 0.0, 0.0)
    got = p.pressure(MS, 0.0)
    assert got is not None and got.disturbance == (1.0, 0.0, 0.0) and p.inexact == 1
    assert p.disturbance(2 * MS, (2.0, 0.0, 0.0)) is None  # realtime: sources never complete


def test_unmatched_inputs_stay_bounded():
    p = SamplePairing(lockstep=True, max_pending=5)
    for k in range(20):
        p.force(k, 0.0)
    assert len(p.force_) <= 5 + 1
    p.trim()
    assert list(p.force_) == [15, 16, 17, 18, 19]


def test_stale_inputs_are_reported_once_and_the_process_own_stall_excused():
    w = InputWatch(check_period=0.005, now=0.0)
    assert w.check(0.010, limit=0.02, samples=0) == ""  # no run under way yet
    w.sample(0, 0.010)
    verdicts = [w.check(0.010 + 0.005 * i, 0.02, samples=1) for i in range(1, 7)]
    assert verdicts == ["", "", "", "", "stale", "still stale"] and w.stale_count == 1
    assert w.sample(MS, 0.041)  # fresh again
    # a check 100 ms late: this process stood still, not the plant
    assert w.check(0.046, 0.02, samples=2) == ""
    assert w.check(0.150, 0.02, samples=2) == ""


def test_silence_after_the_plant_finished_is_no_fault_until_the_next_experiment():
    w = InputWatch(check_period=0.005, now=0.0)
    w.sample(5 * MS, 0.0)
    assert w.plant_finished(6 * MS)
    assert not w.plant_finished(6 * MS)  # said already
    assert w.check(10.0, 0.02, samples=5) == ""
    w.sample(6 * MS, 10.0)  # a new experiment
    assert w.plant_finished_ns is None
    assert not InputWatch(0.005, 0.0).plant_finished(-1)  # an earlier experiment's


# -- the sources and the monitor --------------------------------------------------------------
def test_a_source_runs_its_lookahead_ahead_of_the_clock_and_stops_after_its_last():
    s = SourceSchedule(DT, LOOKAHEAD + interface.CLOCK_EVERY)
    s.n_samples = 20
    assert [k for k, _ in s.ahead_of_clock(0)] == list(range(13))
    assert s.ahead_of_clock(0) == []  # a repeated clock
    assert [k for k, _ in s.ahead_of_clock(10 * MS)] == list(range(13, 22))
    assert s.emitted_all and s.ahead_of_clock(20 * MS) == []


def test_a_realtime_source_starts_two_ahead_and_a_restarted_one_joins_the_present():
    s = SourceSchedule(DT)
    s.restart(1000 * MS)
    assert s.at_tick(1000 * MS - 3 * MS, first_tick=True) is None
    joined, out = s.at_tick(1000 * MS - 2 * MS, first_tick=True)
    assert joined is None and out == [(0, 1000 * MS)]
    r = SourceSchedule(DT)
    r.restart(0)
    joined, out = r.at_tick(500 * MS, first_tick=True)
    assert joined == 500 and [k for k, _ in out] == [500, 501, 502]
    # a first tick a few samples late (the first samples' work of the nodes sharing its
    # process) is no restart: it catches up from sample 0, in a burst the waiting plant
    # keeps whole (it would join the run itself otherwise)
    late = SourceSchedule(DT)
    late.restart(1000 * MS)
    joined, out = late.at_tick(1000 * MS + 4 * MS, first_tick=True)
    assert joined is None and [k for k, _ in out] == list(range(7))
    edge = SourceSchedule(DT)
    edge.restart(0)
    joined, out = edge.at_tick(RESTARTED_AFTER * MS, first_tick=True)
    assert joined is None and len(out) == RESTARTED_AFTER + LOOKAHEAD + 1 <= PENDING_DISTURBANCE
    again = SourceSchedule(DT)
    again.restart(0)
    assert again.at_tick((RESTARTED_AFTER + 1) * MS, first_tick=True)[0] == RESTARTED_AFTER + 1
    later = SourceSchedule(DT)  # only a first tick joins
    later.restart(0)
    joined, out = later.at_tick(500 * MS, first_tick=False)
    assert joined is None and [k for k, _ in out] == list(range(503))


def test_a_source_that_holds_unsent_samples_has_not_finished():
    s = SourceSchedule(DT)
    s.n_samples = 1
    s.ahead_of_clock(0)
    assert s.emitted_all
    assert not s.finished(holding=True)
    assert s.finished(holding=False)


def test_the_monitor_counts_the_gaps_and_the_samples_before_the_first():
    g = StampGaps(MS, 0)
    for ns in (2 * MS, 3 * MS, 6 * MS, 5 * MS):
        g.seen(ns)
    assert g.missing == 2 + 2


# -- exclusive control of the valve ---------------------------------------------------------
def test_the_first_writer_has_control_and_a_second_one_in_the_graph_is_a_conflict():
    from ehfls_ros.protocol.arbiter import CommandArbiter

    a = CommandArbiter(quiet_after=0.2)
    assert not a.graph(["/ehfls/controller"], 0.0)
    assert a.owner == "/ehfls/controller"
    assert not a.command(0, 0.001) and not a.command(MS, 0.002)
    # the same node name twice: a second controller started by hand in the namespace
    assert a.graph(["/ehfls/controller", "/ehfls/controller"], 1.0)
    assert a.conflict_since == 1.0 and a.conflicts == 1
    assert not a.graph(["/ehfls/controller", "/ehfls/controller"], 1.01)  # goes on
    assert not a.one_writer_left(1.5)
    a.graph(["/ehfls/controller"], 2.0)
    assert not a.one_writer_left(2.1)  # one writer, but not for quiet_after yet
    assert a.one_writer_left(2.2) and a.conflict_since is None
    assert a.owner == "/ehfls/controller"


def test_a_second_answer_to_a_sample_is_a_conflict_before_the_graph_shows_it():
    from ehfls_ros.protocol.arbiter import RECENT, CommandArbiter

    a = CommandArbiter()
    a.graph(["/ehfls/controller"], 0.0)
    assert not a.command(5 * MS, 0.0)
    assert a.command(5 * MS, 0.001) and a.duplicates == 1  # a second writer answers it too
    assert not a.command(5 * MS, 0.002)  # the same conflict
    b = CommandArbiter()
    for k in range(RECENT + 1):
        assert not b.command(k * MS, 0.0)
    assert not b.command(0, 0.0)  # older than what it remembers: not seen as a second answer


def test_a_named_controller_and_a_restarted_one():
    from ehfls_ros.protocol.arbiter import CommandArbiter

    a = CommandArbiter(named="/ehfls/mine")
    assert a.graph(["/ehfls/theirs"], 0.0)  # a writer that is not the named one
    b = CommandArbiter()
    b.graph(["/ehfls/controller"], 0.0)
    b.graph([], 1.0)  # killed: gone from the graph after its lease
    assert not b.graph(["/ehfls/controller"], 3.0)  # started again: the same writer
    c = CommandArbiter()
    c.graph(["/a/one"], 0.0)
    c.graph([], 1.0)
    assert not c.graph(["/b/two"], 2.0) and c.owner == "/b/two"  # the one writer left


def test_the_monitor_reports_a_swap_once_it_holds_and_counts_interleaving_writers():
    from ehfls_ros.protocol.monitor import LawSwitches

    s = LawSwitches(confirm=3)
    assert s.command("nafbc", 0.0) == (0.0, "nafbc")
    assert s.command("nafbc", 0.001) is None
    assert [s.command("pid_vf", t) for t in (0.002, 0.003)] == [None, None]
    assert s.command("pid_vf", 0.004) == (0.002, "pid_vf")  # dated at its first command
    for k in range(100):  # two writers interleaving: no swap, every change counted
        s.command("nafbc" if k % 2 else "abc", 0.01 + k * 1e-3)
    assert s.switches == [(0.0, "nafbc"), (0.002, "pid_vf")] and s.flips >= 98


def test_a_writer_not_yet_named_gets_control_only_provisionally():
    from ehfls_ros.protocol.arbiter import UNKNOWN, CommandArbiter

    a = CommandArbiter()
    a.graph([UNKNOWN], 0.0)
    assert a.graph(["/ehfls/controller"], 0.01) is False and a.owner == "/ehfls/controller"
    assert a.others == {}


def test_a_clock_passed_while_waiting_for_a_host_goes_out_when_the_plant_resumes():
    """The plant takes the inputs that come while it waits for a host; when that carried it
    past a multiple of CLOCK_EVERY, the /clock of that stretch was never sent, the sources
    (ahead of the last /clock only) stopped, and the run waited at sample 163 for ever."""
    hosts = HostTable(expected=1)
    hosts.heard("metrics", 0, 0)
    s = LockstepStepper(DT, -1, hosts, 8 * MS)
    sent = [c.k for c in [s.start()] if c.send]
    for k in range(13):  # what the sources sent ahead of /clock 0
        s.disturbance(k * MS, k)
        s.command(k * MS, 0.0)
    while (a := s.next_action()) is not None:
        if isinstance(a, Clock) and a.send:
            sent.append(a.k)
    assert s.waiting_host and s.k == 13 and sent == [0]  # went on from 9 to 12 while waiting
    hosts.heard("metrics", 12 * MS, 12 * MS)
    resumed = s.host_progress()
    assert resumed is not None and resumed.send and resumed.k == 13


# -- overload (protocol/overload.py) ---------------------------------------------------------
def test_a_stall_over_the_threshold_marks_the_run_and_halt_halts_once():
    from ehfls_ros.protocol.overload import OverloadReport, OverloadWatch

    w = OverloadWatch(0.010, "continue")
    assert not w.period(5, 0.010)  # at the threshold: no overload
    assert not w.report().overloaded and w.report().describe() == ""
    assert not w.period(9, 0.0105)
    assert not w.period(30, 0.050)
    r = w.report()
    assert (r.overloaded, r.stalls_over, r.first_sample, r.longest_stall_s, r.halted) == (
        True, 2, 9, 0.050, False)
    assert r.describe() == ("OVERLOADED: 2 stalls of the plant's ticks over 10 ms, the longest "
                            "50.0 ms, the first at sample 9")
    assert OverloadReport.from_dict(r.as_dict()) == r
    h = OverloadWatch(0.010, "halt")
    assert not h.period(3, 0.002)
    assert h.period(4, 0.011)  # the first: halt
    assert not h.period(5, 0.020)  # said once
    assert h.report().halted and h.report().describe().startswith("HALTED by overload: 2 stalls")


@pytest.mark.parametrize("threshold, action", [(0.0, "continue"), (-1.0, "halt"),
                                               (0.01, "stop")])
def test_an_overload_watch_refuses_a_bad_threshold_or_action(threshold, action):
    from ehfls_ros.protocol.overload import OverloadWatch

    with pytest.raises(ValueError, match="overload"):
        OverloadWatch(threshold, action)


# -- one writer per per-sample topic (protocol/writers.py) -----------------------------------
def test_a_second_writer_of_a_topic_is_rejected_by_stamp_and_reported():
    from ehfls_ros.protocol.writers import SampleGuard

    g = SampleGuard()
    assert g.accept("force", 1 * MS) and g.accept("force", 2 * MS)
    assert not g.accept("force", 2 * MS)  # a second writer's message of the current sample
    assert not g.accept("force", 1 * MS)  # an older one
    assert g.accept("force", 3 * MS) and g.accept("reference", 1 * MS)  # topics apart
    assert not g.accept("reference", 2 * MS, finite=False)
    assert g.conflicted == ["force"]
    assert g.report() == {
        "force": {"writers": [], "seen_writers": [], "rejected": 2, "nonfinite": 0,
                  "conflicts": 0, "first_rejected_ns": 2 * MS},
        "reference": {"writers": [], "seen_writers": [], "rejected": 0, "nonfinite": 1,
                      "conflicts": 0, "first_rejected_ns": None}}
    # the graph: a conflict starts when a second writer shows, once per episode
    assert not g.graph("force", ["/ehfls/plant_sim"])
    assert g.graph("force", ["/ehfls/plant_sim", "/stray"])
    assert not g.graph("force", ["/stray", "/ehfls/plant_sim"])
    assert g.topics["force"].writers == ("/ehfls/plant_sim", "/stray")
    assert not g.graph("force", ["/ehfls/plant_sim"])
    assert g.graph("force", ["/ehfls/plant_sim", "?"]) and g.topics["force"].conflicts == 2
    assert g.report()["force"]["seen_writers"] == ["/ehfls/plant_sim", "/stray"]


def test_a_guard_that_outlives_runs_takes_a_much_older_stamp_as_a_new_run():
    from ehfls_ros.protocol.writers import SampleGuard

    g = SampleGuard(restart_ns=100 * MS)
    assert g.accept("force", 5000 * MS)
    assert not g.accept("force", 4900 * MS)  # within 0.1 s: a second writer's
    assert g.accept("force", 4899 * MS)  # older by more: a new run starts
    assert g.accept("force", 4900 * MS) and not g.accept("force", 4900 * MS)
    assert SampleGuard().accept("force", 0) and not SampleGuard(restart_ns=None).topics


def test_the_monitors_signal_log_spills_to_disk_and_reads_back_whole(tmp_path):
    import numpy as np

    from ehfls_ros.protocol.monitor import SignalLog

    log = SignalLog(str(tmp_path / "rec.log"), 4, chunk=1000)
    rows = np.arange(10_500 * 4, dtype=float).reshape(10_500, 4)
    for row in rows:
        log.append(*row)
    assert len(log) == 10_500 and log.written == 10_000  # ten chunks on disk, the rest held
    assert log._buf.shape == (1000, 4) and log.last == list(rows[-1])
    cols = log.arrays()
    for i, c in enumerate(cols):
        np.testing.assert_array_equal(c, rows[:, i])
    assert (tmp_path / "rec.log").stat().st_size == 10_500 * 4 * 8
    log.remove()
    assert not (tmp_path / "rec.log").exists()
    empty = SignalLog(str(tmp_path / "none.log"), 2)
    assert [c.size for c in empty.arrays()] == [0, 0]

"""Bags: recording without loss, both storages, both readers, evaluate = online metrics,
resim, recovery after SIGKILL, play feeding a metrics node, bad bags."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ehfls_ros.bag import BagError, read_signals, recover
from ehfls_ros.experiments import bag_info, evaluate_bag, resim_bag
from ehfls_ros.interface import DEFAULT_LAYOUT, SIGNAL_TOPICS
from ehfls_ros.launch.topology import groups

from .rosutil import (
    Background,
    machine_overloaded,
    opts,
    pid_of,
    ros_domain,
    wait_for_recording,
    wait_for_sample,
    wait_for_status,
)

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, check=True, env=None, timeout=240):
    e = dict(os.environ if env is None else env)
    e["PYTHONPATH"] = str(ROOT)
    p = subprocess.run([sys.executable, "-m", "ehfls_ros", *args], capture_output=True,
                       text=True, env=e, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"ehfls {' '.join(args)} -> {p.returncode}: {p.stderr}")
    return p


@pytest.fixture(scope="module")
def lockstep_bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bag")
    with ros_domain(121):
        res = Background(opts(tmp, algorithm="backstepping", scenario="step", seed=5,
                              duration=2.0, bag=str(tmp / "b"))).join()
    return tmp / "b", res


def test_lockstep_bag_holds_every_sample_and_equals_the_online_metrics(lockstep_bag):
    bag, res = lockstep_bag
    sig = read_signals(bag)
    for topic in SIGNAL_TOPICS:
        stamps = sig.stamps[topic]
        assert np.unique(stamps).size == stamps.size  # each sample once
        assert np.all(np.diff(stamps) == 1_000_000), topic  # no gap: every sample is there
        assert stamps.size >= 2000, topic
    assert sig.config["algorithm"] == "backstepping" and sig.config["seed"] == 5
    ev = evaluate_bag(bag)
    assert ev.metrics.as_dict() == res.summary["metrics"]  # exactly what the monitor published


def test_bag_opens_in_the_mcap_ecosystems_own_reader(lockstep_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, _ = lockstep_bag
    (mcap_file,) = bag.glob("*.mcap")
    counts: dict[str, int] = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        first_force = None
        latest: dict[str, int] = {}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            latest[channel.topic] = max(latest.get(channel.topic, 0), message.log_time)
            if channel.topic == "/ehfls/force" and first_force is None:
                first_force = decoded.wrench.force.x
    assert counts["/ehfls/force"] == 2000
    assert first_force == read_signals(bag).values["force"]["value"][0]
    # a lockstep bag is on the sim timeline, status and metrics too (they were once logged
    # at the wall clock: a 2 s bag then lasted 57 years, and a replay waited for that)
    assert counts["/ehfls/status"] >= 1 and counts["/ehfls/metrics"] >= 1
    assert all(t <= 3_000_000_000 for t in latest.values()), latest


def test_resim_with_the_recorded_controller_reproduces_the_recording(lockstep_bag):
    bag, _ = lockstep_bag
    res, sig = resim_bag(bag, "backstepping")
    np.testing.assert_array_equal(res.trace["force"], sig.values["force"]["value"])
    other, _ = resim_bag(bag, "pid_vf")
    assert other.metrics.rmse > res.metrics.rmse  # and another controller does differ


def test_cli_bag_info_evaluate_resim(lockstep_bag, tmp_path):
    bag, res = lockstep_bag
    info = _cli("bag", "info", str(bag)).stdout
    assert "geometry_msgs/msg/WrenchStamped" in info and "2000 messages" in info
    out = _cli("evaluate", str(bag), "--json", str(tmp_path / "e.json")).stdout
    assert "backstepping" in out
    rows = json.loads((tmp_path / "e.json").read_text())["runs"]
    assert rows[0]["rmse"] == res.summary["metrics"]["rmse"]
    assert "resim    nafbc" in _cli("resim", str(bag), "--algorithm", "nafbc").stdout
    # a bag's storage file names the bag, as with `ros2 bag info` (it used to be refused as
    # "not a rosbag2 bag"); the configuration as lines, not a 600-character dict
    mcap = next(bag.glob("*.mcap"))
    info = _cli("bag", "info", str(mcap)).stdout
    assert f"bag {bag}: " in info and "2000 messages" in info, info
    assert "  experiment: backstepping on step, lockstep, preset rig, seed 5, 2.0 s" in info
    assert "  plant: paper model, mismatch nominal" in info and "  faults: none" in info
    assert "{'" not in info  # no raw dict
    assert "backstepping" in _cli("evaluate", str(mcap)).stdout


def test_bad_bags_give_one_line_errors(tmp_path, lockstep_bag):
    bag, _ = lockstep_bag
    cases = {}
    cases["missing"] = tmp_path / "nope"
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "metadata.yaml").write_text((bag / "metadata.yaml").read_text())
    (corrupt / f"{bag.name}.mcap").write_bytes(b"not an mcap file at all")
    cases["corrupt"] = corrupt
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    (truncated / "metadata.yaml").write_text((bag / "metadata.yaml").read_text())
    data = next(bag.glob("*.mcap")).read_bytes()
    (truncated / f"{bag.name}.mcap").write_bytes(data[: len(data) // 2])
    cases["truncated"] = truncated
    cases["no metadata"] = tmp_path / "bare"
    cases["no metadata"].mkdir()
    for name, path in cases.items():
        for cmd in (["evaluate", str(path)], ["bag", "info", str(path)],
                    ["resim", str(path), "--algorithm", "abc"]):
            p = _cli(*cmd, check=False)
            assert p.returncode == 2, (name, cmd, p.stderr)
            assert "Traceback" not in p.stderr, (name, cmd, p.stderr)
            assert len(p.stderr.strip().splitlines()) == 1, (name, cmd, p.stderr)
            assert str(path) in p.stderr, (name, cmd, p.stderr)
            if name in ("truncated", "no metadata"):  # says what repairs it
                assert "ehfls bag recover" in p.stderr, (name, cmd, p.stderr)


def test_a_bag_cut_anywhere_is_recovered_to_its_complete_chunks_or_refused_in_one_line(tmp_path, lockstep_bag):
    from ehfls_ros.bag import BagError, recover

    bag, _ = lockstep_bag
    data = next(bag.glob("*.mcap")).read_bytes()
    recovered, recoverable = [], 0
    for i, cut in enumerate(range(9, len(data), len(data) // 23)):  # 24 cuts, in every kind of record
        d = tmp_path / f"cut{i}"
        d.mkdir()
        (d / f"{bag.name}.mcap").write_bytes(data[:cut])
        try:
            recovered.append(recover(d).messages)
            recoverable = cut
        except BagError as exc:
            assert "\n" not in str(exc) and str(d) in str(exc), exc
    assert recovered and recovered == sorted(recovered)  # the later the cut, the more is kept
    # the storage file `bag info` refused names the bag to recover as well
    d = tmp_path / "by_file"
    d.mkdir()
    (d / f"{bag.name}.mcap").write_bytes(data[:recoverable])
    assert recover(d / f"{bag.name}.mcap").path == d


def test_wrong_type_bag_is_rejected(tmp_path):
    from ehfls_ros.bag import BagWriter

    path = tmp_path / "wrong"
    with BagWriter(path, "mcap", {"namespace": "/ehfls"}) as w:
        w.add_topic("/ehfls/force", "std_msgs/msg/Float64")
        w.write("/ehfls/force", 1, b"\x00\x01\x00\x00" + b"\x00" * 8)
    with pytest.raises(BagError, match="has type std_msgs/msg/Float64, expected"):
        read_signals(path)


def test_a_bag_that_does_not_say_its_namespace_is_read_under_the_one_its_topics_have(tmp_path):
    """A bag recorded by another tool says no run configuration: it is read under the one
    namespace its rig topics have."""
    from ehfls_ros.bag import BagWriter
    from ehfls_ros.ros.wire import JointsEncoder, WrenchEncoder

    path = tmp_path / "rig2"
    force, dist = WrenchEncoder("load_cell"), JointsEncoder(("disturbance_cylinder",))
    with BagWriter(path, "mcap", {}) as w:
        w.add_topic("/rig2/force", "geometry_msgs/msg/WrenchStamped")
        w.add_topic("/rig2/disturbance/displacement", "sensor_msgs/msg/JointState")
        for k in range(3):
            w.write("/rig2/force", k, force.encode(k * 1_000_000, 100.0 * k, 0, 0, 0, 0, 0))
            w.write("/rig2/disturbance/displacement", k,
                    dist.encode(k * 1_000_000, (0.001 * k,), (0.0,), (0.0,)))
    sig = read_signals(path)
    np.testing.assert_array_equal(sig.values["force"]["value"], [0.0, 100.0, 200.0])
    assert sig.stamps["disturbance/displacement"].size == 3


def test_a_bag_with_a_second_writers_messages_is_read_one_sample_per_stamp(tmp_path):
    """A bag written by another recorder (ros2 bag record keeps every message): of each
    stamp the first recorded is the sample; the others are counted, never mixed in."""
    from ehfls_ros.bag import BagWriter
    from ehfls_ros.ros.wire import WrenchEncoder

    path = tmp_path / "two_writers"
    force = WrenchEncoder("load_cell")
    with BagWriter(path, "mcap", {"namespace": "/ehfls"}) as w:
        w.add_topic("/ehfls/force", "geometry_msgs/msg/WrenchStamped")
        for k in range(4):
            w.write("/ehfls/force", 2 * k, force.encode(k * 1_000_000, 100.0 * k, 0, 0, 0, 0, 0))
            if k % 2:  # the stray writer's copy, just after the real one
                w.write("/ehfls/force", 2 * k + 1,
                        force.encode(k * 1_000_000, float("nan"), 0, 0, 0, 0, 0))
    sig = read_signals(path)
    np.testing.assert_array_equal(sig.values["force"]["value"], [0.0, 100.0, 200.0, 300.0])
    assert sig.duplicates == {"force": 2} and sig.counts["force"] == 6


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkilled_recorder_leaves_a_bag_readable_to_the_last_second(tmp_path, storage):
    """A realtime run; the recorder is killed with SIGKILL mid-run."""
    with ros_domain(122 if storage == "mcap" else 123):
        bag = tmp_path / "killed"
        run = Background(opts(tmp_path, clock="realtime", duration=10.0, algorithm="pid_vf",
                              bag=str(bag), storage=storage, processes="per-node"))
        pid = pid_of(f"run bag_recorder.*{tmp_path}", 40.0)
        wait_for_recording(bag, 40.0)
        wait_for_sample(4000, within=60.0)  # mid-run
        os.kill(pid, signal.SIGKILL)
        killed_mono_ns = time.monotonic_ns()
        res = run.join()
        assert res.failed == {"bag_recorder": -9}  # reported; the rest ran and stopped cleanly
    # the plant waited for the dead recorder at the end (command_timeout), then gave it up;
    # that is no lockstep timeout (it used to be counted as one, in a realtime run)
    assert res.stats["plant_sim"]["hosts_given_up"] == 1
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    try:
        sig = read_signals(bag)
    except BagError:
        recover(bag)
        sig = read_signals(bag)
    # a SIGKILL loses at most what was taken in the last flush period (1 s): measured against
    # what the recorder last said it had taken (host_progress, every 20 ms), not against the
    # kill, since a recorder starved by an overloaded machine lags behind the rig (the run is
    # often marked overloaded; the recorder's losses in a healthy run are bench/graph.py's)
    last = sig.stamps["force"][-1] / 1e9
    taken = res.stats["plant_sim"]["hosts_taken_ns"]["bag_recorder"] / 1e9
    killed_at = res.on_graph_clock(killed_mono_ns) / 1e9  # on the stamps' clock
    assert taken <= killed_at
    assert taken - last <= 1.0 + 0.3, (
        f"lost {taken - last:.2f} s of what the recorder had taken (killed {killed_at - last:.2f}"
        f" s after the bag's last sample; overload: {res.overload})")
    assert sig.stamps["force"].size > 0 and np.all(np.diff(sig.stamps["force"]) > 0)
    if why := machine_overloaded(res):
        pytest.skip(why)
    # a recorder the machine left the CPU to keep up: nothing lost to lag either
    assert killed_at - last <= 1.0 + 0.3, f"lost {killed_at - last:.2f} s before the kill"


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_a_recorder_killed_before_it_is_matched_does_not_freeze_the_rig(tmp_path, clock):
    """The sources hold their first samples until every expected reader is matched, the
    recorder among them; one that dies before that is given up at the peer timeout."""
    timeout = {"peer_timeout": 3.0}
    extra = {n: timeout for n in ("plant_sim", "disturbance_actuator", "reference_generator",
                                  "controller")}
    with ros_domain(127 if clock == "realtime" else 128):
        run = Background(opts(tmp_path, clock=clock, duration=2.0, algorithm="pid_vf",
                              bag=str(tmp_path / "bag"), processes="per-node", extra=extra))
        # killed before its interpreter has got as far as importing rclpy
        os.kill(pid_of(f"run bag_recorder.*{tmp_path}", 30.0), signal.SIGKILL)
        res = run.join()
    assert res.failed == {"bag_recorder": -9}
    assert res.stats["plant_sim"]["samples"] == 2000
    assert res.summary["lost_samples"] == 0
    logs = "".join(p.read_text() for p in res.out_dir.glob("*.log"))
    assert "readers matched at the peer timeout; sending" in logs


@pytest.mark.parametrize("topics", [["reference", "metrics"], ["status"]])
def test_a_recorder_of_some_topics_paces_a_lockstep_run_by_them(tmp_path, topics):
    """The plant waits for the recorder's progress; one that records neither the force nor
    the command reports it by what it records (or, recording no per-sample topic, is never
    behind). It used to report none, and the plant waited for it for ever."""
    from ehfls_ros.bag import read_signals

    bag = tmp_path / "bag"
    with ros_domain(129):
        res = Background(opts(tmp_path, algorithm="pid_vf", duration=1.0, bag=str(bag),
                              extra={"bag_recorder": {"topics": topics}})).join()
    assert res.stats["plant_sim"]["samples"] == 1000
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    assert res.stats["plant_sim"]["lockstep_host_stalls"] == 0
    sig = read_signals(bag)
    assert sorted(t.rsplit("/", 1)[-1] for t in sig.stamps) == sorted(
        t for t in topics if t not in ("metrics", "status"))
    if "reference" in topics:
        assert np.unique(sig.stamps["reference"]).size >= 1000


def test_play_feeds_a_metrics_node(lockstep_bag, tmp_path):
    """Replay the recorded reference, force and command into a fresh metrics node."""
    bag, res = lockstep_bag
    with ros_domain(124):
        summary = tmp_path / "m.json"
        env = dict(os.environ)
        env["PYTHONPATH"] = str(ROOT)
        node = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "metrics", "--ros-args",
                                 "-p", f"summary_file:={summary}", "-p", "settle_time:=0.5"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_for_status("metrics", "/metrics", "paired_samples", 0, within=60.0)  # it is up
            # the topics as `bag info` shows them, relative to the bag's namespace
            played = _cli("play", str(bag), "--rate", "2.0", "--topics", "reference", "force",
                          "/ehfls/valve_command", env=env)
            # it says what it waits for, and what it found, before the first message
            counts = bag_info(bag)["topics"]
            n = sum(counts[t]["count"] for t in ("reference", "force", "valve_command"))
            assert played.stderr.splitlines()[0] == (
                "play: waiting up to 5 s for a subscriber of each of 3 topics (/ehfls/force, "
                "/ehfls/reference, /ehfls/valve_command)"), played.stderr
            assert re.fullmatch(rf"play: every topic has a subscriber; playing {n} messages of a "
                                r"\d+\.\d{3} s bag at rate 2",
                                played.stderr.splitlines()[1]), played.stderr
            # it has taken every played sample (it says so once a second)
            wait_for_status("metrics", "/metrics", "paired_samples", 2000, within=60.0)
        finally:
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)
    got = json.loads(summary.read_text())
    assert got["samples"] == 2000
    assert got["metrics"] == res.summary["metrics"]


def test_short_reproduce_writes_results_report_and_figures(tmp_path):
    from ehfls_ros.core.frequency import ResponseSettings
    from ehfls_ros.experiments import FrequencyPlan, reproduce

    short = dict(settle=0.3, measure=0.2, blocks=2)  # a short frequency response
    plan = FrequencyPlan(ResponseSettings(f_min=5.0, f_max=100.0, points=3, **short),
                         (ResponseSettings(frequencies=(5.0,), **short),
                          ResponseSettings(frequencies=(50.0,), disturbance_amplitude=1e-4,
                                           **short)))
    with ros_domain(125):
        result = reproduce(tmp_path / "rep", duration=1.0, progress=lambda _m: None,
                           robustness_draws=3, frequency=plan)
    runs = result["runs"]
    assert {(r["algorithm"], r["scenario"]) for r in runs} == {
        (a, s) for a in ("pid_vf", "backstepping", "abc", "nafbc") for s in ("random", "step")}
    saved = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert saved["runs"] == runs
    for r in runs:
        assert r["units"] == "N" and r["rmse"] > 0 and r["peak_error"] >= r["rmse"]
        assert (tmp_path / "rep" / r["bag"] / "metadata.yaml").exists()
        assert (tmp_path / "rep" / r["figure"]).stat().st_size > 10_000
        assert r["rmse"] == r["online_rmse"]  # from the bag == what the monitor computed
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "Table 3" in report and "Table 4" in report and "858.7" in report
    assert "## Robustness: the same laws on drawn plants" in report
    assert result["robustness"]["summary"]["per"]["step"]["nafbc"]["runs"] == 3
    assert "The plant's true parameters are the controllers' model" in report
    # the five built-in laws' frequency response, offline
    response = saved["frequency_response"]
    assert [r["algorithm"] for r in response["tracking"]] == [
        "pid_vf", "backstepping", "abc", "nafbc", "abc_beta"]
    assert "| law | −3 dB bandwidth | −90° | double ten (10 %, 10°) |" in report
    assert "| law | 5 Hz | 50 Hz (0.1 mm) |" in report and "| ABC + beta |" in report
    for figure in response["figures"].values():
        assert (tmp_path / "rep" / figure).stat().st_size > 10_000
        assert f"![]({figure})" in report


def _node_pids(out_dir: Path) -> list[int]:
    """The node processes of one launch (their command line names its params file)."""
    found = subprocess.run(["pgrep", "-f", f"ehfls_ros run .*{out_dir}"], capture_output=True,
                           text=True).stdout.split()
    return [int(p) for p in found]


def test_the_recorder_loses_nothing_when_the_whole_graph_stalls(tmp_path):
    """A stall of the whole machine (seen here: up to 126 ms) is followed by the plant's
    catch-up burst; with the default shared-memory queue that lost samples for good
    (config/fastdds.xml; without it this test failed in 2 runs of 3). Induced: every node
    process stopped for 150 ms, eight times."""
    bag = tmp_path / "b"
    out = tmp_path / "run"
    with ros_domain(126):
        run = Background(opts(tmp_path, clock="realtime", algorithm="pid_vf", scenario="step",
                              duration=14.0, bag=str(bag), out_dir=str(out)))
        wait_for_sample(1000, within=120.0)  # a second of the experiment under way
        pids = _node_pids(out)
        assert len(pids) == len(groups(run.options.processes, recorder=True)), pids
        for _ in range(8):
            for p in pids:
                os.kill(p, signal.SIGSTOP)
            time.sleep(0.15)
            for p in pids:
                os.kill(p, signal.SIGCONT)
            time.sleep(0.5)
        res = run.join()
    sig = read_signals(bag)
    # the end of the run is no fault: no safe command stamped after the last sample (the
    # recorder runs on after the plant has ended)
    assert sig.stamps["valve_command"].max() <= sig.stamps["force"].max()
    assert any(v.get("experiment_finished") == "true" for _, v, _ in sig.status), sig.status[-3:]
    # every per-sample topic connected in the seconds before sample 0, none on the loop at
    # its first message (the status topics' messages, seconds before sample 0, do not end
    # the recorder's preparation)
    late = res.stats["bag_recorder"]["connected_at_first_message"]
    assert all(t.endswith(("/status", "/metrics")) for t in late), late
    if why := machine_overloaded(res, induced=8):
        pytest.skip(why)
    # the induced stalls are seen as such, each longer than the overload threshold
    assert res.overload is not None and res.overload["stalls_over"] == 8, res.overload
    missing = {t: 14000 - int(np.unique(sig.stamps[t]).size) for t in ("force", "displacement", "pressure")}
    assert missing == {"force": 0, "displacement": 0, "pressure": 0}, (missing, _gaps(sig.stamps["force"]))
    assert res.summary["lost_samples"] == 0
    # the controller, stopped with everything else, then answering the plant's burst, is
    # alive: no watchdog trip (the watchdog tripped on the burst's backlog before)
    trips = [e for e in res.stats["plant_sim"]["safety_events"] if e["source"] == "watchdog"]
    assert not trips, trips
    _assert_open_loop_sources_match_the_offline_ones(sig, "step", 14000)


def _gaps(stamps: np.ndarray, dt_ns: int = 1_000_000) -> str:
    """Where samples are missing from a stamp sequence, and how many (for a failure message)."""
    s = np.unique(stamps)
    k = (s - s[0]) // dt_ns
    holes = [(int(a), int(b - a - 1)) for a, b in itertools.pairwise(k) if b - a > 1]
    return f"{s.size} samples, k 0-{int(k[-1])}; missing after (k, how many): {holes[:10]}"


def _assert_open_loop_sources_match_the_offline_ones(sig, scenario: str, n: int) -> None:
    """The sources do not depend on the loop: in realtime, catch-up bursts and all, they
    must send the offline sequence, each sample once, on its own stamp."""
    from ehfls_ros.core.config import load_experiment, load_rig
    from ehfls_ros.core.disturbance import DisturbanceActuator, PositionProfile
    from ehfls_ros.core.reference import Reference

    rig, experiment = load_rig("rig"), load_experiment(None)
    dt_ns = round(rig.integration.sample_time * 1e9)
    actuator = DisturbanceActuator(rig, PositionProfile(experiment.disturbance(scenario), 0), 0)
    reference = Reference(experiment.reference, 0)
    expected_dist = []
    for _ in range(n):
        d = actuator.sample()
        expected_dist.append((d.position, d.true.position, d.true.acceleration))
        actuator.advance()
    expected_ref = [reference.at_sample(k, rig.integration.sample_time)[0] for k in range(n)]
    for topic in ("disturbance/displacement", "reference"):
        stamps = sig.stamps[topic]
        assert np.unique(stamps).size == stamps.size, f"{topic}: a sample sent twice"
        np.testing.assert_array_equal(stamps[:n] - stamps[0], np.arange(n) * dt_ns)
    dist = sig.values["disturbance/displacement"]
    got = np.column_stack([dist["position"], dist["true_position"], dist["true_acceleration"]])
    np.testing.assert_array_equal(got[:n], np.array(expected_dist))
    np.testing.assert_array_equal(sig.values["reference"]["value"][:n], np.array(expected_ref))


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_disk_that_fills_ends_the_recording_with_a_clear_error_and_the_rig_goes_on(tmp_path):
    """The bag on a 1 MiB tmpfs (a lockstep run writes about 0.6 MB per emulated second):
    the recorder says why it stopped on status and in the launcher's output, the run ends as
    it would have, and what was flushed before is a bag once copied where there is room."""
    import shutil

    disk = tmp_path / "disk"
    disk.mkdir()
    # flushed every 0.1 s of wall time: a lockstep run faster than real time (3.4x here)
    # fills 1 MiB within the default 1 s, before its first flush
    params = tmp_path / "params.yaml"
    params.write_text("/ehfls/bag_recorder:\n  ros__parameters:\n    flush_period: 0.1\n")
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], check=True)
    try:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": "143",
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        r = subprocess.run([sys.executable, "-m", "ehfls_ros", "launch", "--algorithm", "pid_vf",
                            "--duration", "6", "--bag", str(disk / "bag"), "--out",
                            str(tmp_path / "run"), "--params-file", str(params)],
                           capture_output=True, text=True, env=env,
                           timeout=300)
        shutil.copytree(disk / "bag", tmp_path / "bag")
    finally:
        subprocess.run(["umount", str(disk)], check=False)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "ehfls launch: the recording stopped:" in r.stderr and "No space left" in r.stderr, \
        r.stderr
    assert "RMSE" in r.stdout  # the experiment ran to its end and was evaluated
    recorder = json.loads((tmp_path / "run" / "bag_recorder.stats.json").read_text())
    assert "No space left on device" in recorder["storage_error"] and recorder["dropped"] > 0
    plant = json.loads((tmp_path / "run" / "plant_sim.stats.json").read_text())
    assert plant["samples"] == 6000 and plant["hosts_given_up"] == 0
    bag = tmp_path / "bag"
    try:
        sig = read_signals(bag)
    except BagError:
        recover(bag)
        sig = read_signals(bag)
    stamps = sig.stamps["force"]
    assert stamps.size > 500 and np.all(np.diff(stamps) == 1_000_000)  # up to the stop, whole


def test_a_two_minute_lockstep_run_records_every_sample_and_its_processes_hold_their_memory(tmp_path):
    """The suite's soak (bench/soak.py runs 30 min): 120000 samples of every signal topic in
    the bag, no gap, and no node process's resident memory grows by more than 6 MB after the
    first third of the run: 75 bytes kept a sample would (the monitor's lists of floats kept
    128); the rig's nodes grow about 2 MB there as their statistics' rings fill."""
    from .rosutil import MemorySampler

    bag = tmp_path / "bag"
    with ros_domain(197):
        run = Background(opts(tmp_path, clock="lockstep", duration=120.0, algorithm="pid_vf",
                              bag=str(bag)))
        mem = MemorySampler(tmp_path / "run", period=2.0)
        t0 = time.monotonic()
        res = run.join(timeout=900.0)
        wall = time.monotonic() - t0
        samples = mem.stop()
    assert res.stats["plant_sim"]["samples"] == 120000
    sig = read_signals(bag)
    for topic in SIGNAL_TOPICS:
        stamps = sig.stamps[topic]
        assert stamps.size >= 120000 and np.all(np.diff(stamps) == 1_000_000), topic
    # every node in one process (single, the default)
    assert list(samples) == ["+".join(g) for g in groups(DEFAULT_LAYOUT, recorder=True)], samples.keys()
    for name, series in samples.items():
        _slope, _ci, grown = MemorySampler.growth(series, wall / 3.0)
        assert grown < 6.0, (name, grown, series)

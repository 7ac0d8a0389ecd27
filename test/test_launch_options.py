"""`ehfls launch` checks every option before a process starts: one line naming what is wrong."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ehfls_ros.launch import LaunchError, LaunchOptions, launch

ROOT = Path(__file__).resolve().parents[1]


def _bad_params(tmp_path, text):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("change, match", [
    ({"namespace": "bad//ns"}, r"--namespace '/bad//ns' is not a ROS namespace"),
    ({"namespace": "/rig/2nd"}, "is not a ROS namespace"),
    ({"duration": 0.0}, r"--duration must be a number of seconds in \(0, 1e6\], got 0.0"),
    ({"duration": float("nan")}, "--duration must be"),
    ({"scenario": "sine"}, "--scenario must be one of random, step, none, identify, sine_8hz, "
                           ".*, got 'sine'"),
    ({"preset": "real"}, "--preset must be one of"),
    ({"seed": -1}, "--seed must be 0 to 2147483647"),
    ({"storage": "db3"}, "--storage must be one of mcap, sqlite3"),
    ({"params_file": "/nonexistent/p.yaml"}, "--params-file /nonexistent/p.yaml: no such"),
    ({"out_dir": "/proc/ehfls"}, "--out /proc/ehfls: /proc is not writable"),
    ({"bag": "/proc/ehfls/bag"}, "--bag /proc/ehfls/bag: /proc is not writable"),
    ({"algorithm": "lqr"}, "lqr"),
    ({"mismatch": "bogus"}, "--mismatch/--plant-config/--model-config: mismatch must be one of nominal, "),
    ({"plant_config": "/nonexistent/rig.yaml"}, "--plant-config /nonexistent/rig.yaml: no such file"),
    ({"part": "target"}, "--part must be one of all, rig, host, got 'target'"),
    ({"part": "rig", "view": True}, "--view: the view runs on the host PC's part"),
])
def test_a_bad_option_is_one_line_before_anything_starts(tmp_path, change, match):
    out = tmp_path / "out"
    options = {"out_dir": str(out), **change}
    with pytest.raises(LaunchError, match=match) as info:
        launch(LaunchOptions(**options))
    assert "\n" not in str(info.value)
    assert not out.exists() or not list(out.glob("*.log"))  # no process was started


def test_the_commands_options_are_the_launch_options_fields():
    """`ehfls launch`'s arguments are LaunchOptions' fields by name, and its defaults theirs."""
    import dataclasses

    from ehfls_ros.cli import build_parser
    from ehfls_ros.cli.graph import launch_options

    parser = build_parser()
    args = parser.parse_args(["launch"])
    fields = {f.name for f in dataclasses.fields(LaunchOptions)}
    assert set(vars(args)) - fields == {"command", "func"}
    assert launch_options(args) == LaunchOptions()
    args = parser.parse_args(["launch", "--out", "o", "--faults", "f.yaml", "--processes",
                              "grouped", "--view-port", "9000", "--mismatch", "worn_rig"])
    assert launch_options(args) == LaunchOptions(out_dir="o", faults_file="f.yaml",
                                                 processes="grouped", view_port=9000,
                                                 mismatch="worn_rig")


def test_an_existing_bag_is_refused_before_anything_starts(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(LaunchError, match="already exists"):
        launch(LaunchOptions(out_dir=str(tmp_path / "out"), bag=str(tmp_path / "bag")))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, match", [
    ("/ehfls/plant_sim:\n  ros__parameters:\n    overload_action: stop\n",
     r"p.yaml:3: plant_sim: PlantParams.overload_action must be one of continue, halt"),
    ("/ehfls/controller:\n  ros__parameters:\n    stale_timeout: fast\n",
     r"p.yaml:3: controller.stale_timeout: expected a number, got 'fast'"),
    ("/ehfls/metrics:\n  ros__parameters:\n    publish_rate: 1000.0\n",
     r"p.yaml:3: metrics: MetricsParams.publish_rate must be"),
    # a law's gain, checked against its schema (it failed in the controller's process)
    ("/ehfls/controller:\n  ros__parameters:\n    abc.k2: -1.0\n",
     r"p.yaml:3: controller.abc: BacksteppingGains.k2 must be >= 0.001"),
    ("/ehfls/controller:\n  ros__parameters:\n    stale_timeout: 0.03\n    nafbc:\n      k1: fast\n",
     r"p.yaml:5: controller.nafbc.k1: expected a number, got 'fast'"),
    ("/ehfls/reference_generator:\n  ros__parameters:\n    reference.amplitude: -5.0\n",
     r"p.yaml:3: reference_generator.reference: ReferenceParams.amplitude must be >= 0"),
    # names no node has (they were silently ignored)
    ("/ehfls/controller:\n  ros__parameters:\n    stale_timout: 0.05\n",
     r"p.yaml:3: controller: unknown parameter 'stale_timout' \(did you mean 'stale_timeout'\?\)"),
    ("/**:\n  ros__parameters:\n    no_such_param: 1\n",
     r"p.yaml:3: /\*\*: unknown parameter 'no_such_param'"),
    ("/ehfls/controller:\n  ros__parameters:\n    nafbc:\n      kk2: 3.0\n",
     r"p.yaml:4: controller: unknown parameter 'nafbc.kk2' \(did you mean 'nafbc.k2'\?\)"),
    ("/ehfls/disturbance_actuator:\n  ros__parameters:\n    profile.amplitud: 0.001\n",
     r"did you mean 'profile.amplitude'"),
    ("/ehfls/controller:\n  ros__parameters:\n    profile.amplitude: 0.001\n",
     r"p.yaml:3: controller: unknown parameter 'profile.amplitude'"),
    # a file that is not a params file
    ("plant_sim:\n  seed: 3\n", r"p.yaml:1: plant_sim: the section has no ros__parameters"),
    ("plant_sim:\n  ros__parameters:\n    seed: [\n", r"p.yaml:4: expected the node content"),
    ("/other/plant_sim:\n  ros__parameters:\n    seed: 3\n",
     r"p.yaml:1: /other/plant_sim: the section is for namespace '/other'"),
    ("/ehfls/no_node:\n  ros__parameters:\n    seed: 3\n", r"p.yaml:1: /ehfls/no_node: no node 'no_node'"),
    ("/ehfls/no_node:\n  ros__parameters: {}\n", r"p.yaml:1: /ehfls/no_node: no node 'no_node'"),
    # a section given twice took the second's values for the first's names
    ("/ehfls/plant_sim:\n  ros__parameters:\n    seed: 3\n/ehfls/plant_sim:\n"
     "  ros__parameters:\n    duration: 2.0\n",
     r"p.yaml:4: /ehfls/plant_sim: given twice \(first at line 1\)"),
    ("/ehfls/controller:\n  ros__parameters:\n    controllers_config: /nonexistent.yaml\n",
     r"p.yaml:3: controller.controllers_config: no such file /nonexistent.yaml"),
    ("/ehfls/controller:\n  ros__parameters:\n    algorithm: bogus\n",
     r"p.yaml:3: controller: unknown algorithm 'bogus'"),
])
def test_a_bad_value_in_the_params_file_is_refused_before_anything_starts(tmp_path, text, match):
    with pytest.raises(LaunchError, match=match) as info:
        launch(LaunchOptions(out_dir=str(tmp_path / "out"), params_file=_bad_params(tmp_path, text)))
    assert "\n" not in str(info.value)
    assert not list((tmp_path / "out").glob("*.log"))  # no process was started


@pytest.mark.parametrize("text", [
    # a rule over two fields sees both (it refused the first line alone)
    "/ehfls/reference_generator:\n  ros__parameters:\n    reference.kind: stepped_sine\n"
    "    reference.stepped_frequencies: [5.0, 7.5, 10.0]\n    reference.stepped_periods: [3, 4, 5]\n",
    # section keys as rcl reads them: no leading slash, wildcards, nested namespaces
    "ehfls/plant_sim:\n  ros__parameters:\n    seed: 3\n",
    "/*/plant_sim:\n  ros__parameters:\n    seed: 3\n",
    "/ehfls/*:\n  ros__parameters:\n    seed: 3\n",
    "ehfls:\n  plant_sim:\n    ros__parameters:\n      seed: 3\n",
])
def test_a_valid_params_file_of_each_form_is_taken(tmp_path, text):
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    o = LaunchOptions(params_file=_bad_params(tmp_path, text))
    params = node_params(o, tmp_path, 0.0, groups("grouped", recorder=False))
    if "seed" in text:
        assert params["plant_sim"]["seed"] == 3
    else:
        assert params["reference_generator"]["reference.stepped_periods"] == [3, 4, 5]


def test_the_params_file_reaches_the_nodes_typed_as_they_declare_it(tmp_path):
    """A /** name lands on every node that has it; a nested mapping is a dotted name; an
    integer given for a double (a gain) becomes the double rclpy would otherwise refuse."""
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    o = LaunchOptions(params_file=_bad_params(tmp_path, (
        "/ehfls/controller:\n  ros__parameters:\n    nafbc:\n      k1: 2\n"
        "/**:\n  ros__parameters:\n    seed: 4\n    stale_timeout: 0.03\n")))
    params = node_params(o, tmp_path, 0.0, groups("grouped", recorder=False))
    assert params["controller"]["nafbc.k1"] == 2.0
    assert isinstance(params["controller"]["nafbc.k1"], float)
    assert params["plant_sim"]["seed"] == params["disturbance_actuator"]["seed"] == 4
    assert params["controller"]["stale_timeout"] == 0.03
    assert "stale_timeout" not in params["plant_sim"] and "seed" not in params["controller"]


def test_an_integer_for_a_float_in_the_params_file_is_taken_as_the_float(tmp_path):
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    o = LaunchOptions(params_file=_bad_params(
        tmp_path, "/ehfls/plant_sim:\n  ros__parameters:\n    command_timeout: 3\n"))
    params = node_params(o, tmp_path, 0.0, groups("grouped", recorder=False))
    assert params["plant_sim"]["command_timeout"] == 3.0
    assert isinstance(params["plant_sim"]["command_timeout"], float)


def test_a_reference_and_a_profile_of_the_launch_become_the_sources_parameters(tmp_path):
    """LaunchOptions.reference/profile (the frequency response's stepped sines): the source
    nodes' reference.* and scenario/profile.*, in the params file and the bag's record."""
    import yaml

    from ehfls_ros.core.disturbance import DisturbanceProfileParams
    from ehfls_ros.core.reference import ReferenceParams
    from ehfls_ros.launch.compose import node_params, params_document, run_config
    from ehfls_ros.launch.options import rigs
    from ehfls_ros.launch.topology import groups

    ref = ReferenceParams(kind="stepped_sine", amplitude=800.0, stepped_frequencies=(5.0, 7.5),
                          stepped_periods=(3, 4))
    prof = DisturbanceProfileParams(scenario="stepped_sine", amplitude=2e-4,
                                    stepped_frequencies=(5.0, 7.5), stepped_periods=(3, 4))
    o = LaunchOptions(scenario="none", reference=ref, profile=prof)
    params = node_params(o, tmp_path, 0.0, groups("grouped", recorder=True))
    gen, dist = params["reference_generator"], params["disturbance_actuator"]
    assert gen["reference.kind"] == "stepped_sine" and gen["reference.stepped_periods"] == [3, 4]
    assert dist["scenario"] == "stepped_sine" and dist["profile.amplitude"] == 2e-4
    assert dist["profile.stepped_frequencies"] == [5.0, 7.5] and "profile.scenario" not in dist
    doc = yaml.safe_load(params_document(params, "/ehfls"))
    assert doc["/ehfls/reference_generator"]["ros__parameters"][
        "reference.stepped_frequencies"] == [5.0, 7.5]
    recorded = run_config(o, rigs(o))
    assert recorded["scenario"] == "stepped_sine" and recorded["reference"]["amplitude"] == 800.0


def test_the_command_says_one_line_and_exits_non_zero(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "ehfls_ros", "launch", "--namespace", "bad//ns",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not a ROS namespace" in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def _counts(params: dict) -> tuple:
    return (tuple(params["plant_sim"]["expected_subscribers"]),
            tuple(params["plant_sim"]["expected_source_subscribers"]),
            params["controller"]["expected_subscribers"],
            params["reference_generator"]["expected_subscribers"])


def test_a_lockstep_rig_waits_for_the_view_a_realtime_one_does_not(tmp_path):
    """A lockstep run is faster than real time: its plant holds sample 0 until the view's
    process reads the topics it serves, one more middleware reader each; in realtime sample 0
    is at its time and the view joins when it can."""
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    g = groups("composed", recorder=False)
    alone = _counts(node_params(LaunchOptions(clock="lockstep"), tmp_path, 0.0, g))
    viewed = _counts(node_params(LaunchOptions(clock="lockstep", view=True), tmp_path, 0.0, g))
    assert viewed == (tuple(n + 1 for n in alone[0]), tuple(n + 1 for n in alone[1]),
                      alone[2] + 1, alone[3] + 1)
    realtime = LaunchOptions(clock="realtime", view=True)
    assert _counts(node_params(realtime, tmp_path, 0.0, g)) == _counts(
        node_params(LaunchOptions(clock="realtime"), tmp_path, 0.0, g))
    # a view given only the force by the user's params file: one more reader of it alone
    o = LaunchOptions(clock="lockstep", view=True, params_file=_bad_params(
        tmp_path, "/ehfls/view:\n  ros__parameters:\n    topics: [force]\n"))
    only_force = _counts(node_params(o, tmp_path, 0.0, g))
    assert only_force == ((alone[0][0] + 1, *alone[0][1:]), alone[1], alone[2], alone[3])


def test_the_hosts_end_with_the_plant_where_they_share_its_process(tmp_path):
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    for layout, ends in (("composed", False), ("single", True), ("grouped", False)):
        params = node_params(LaunchOptions(clock="realtime", bag=str(tmp_path / "b")), tmp_path,
                             0.0, groups(layout, recorder=True))
        assert params["metrics"]["end_with_plant"] is ends, layout
        assert params["bag_recorder"]["end_with_plant"] is ends, layout
        # its chunks closed every 50 ms beside the rig's loop, every second apart from it
        assert params["bag_recorder"]["flush_period"] == (0.05 if ends else 1.0), layout


def test_the_bags_run_configuration_records_the_faults_and_the_mismatch(tmp_path):
    from ehfls_ros.launch.compose import run_config
    from ehfls_ros.launch.options import rigs

    faults = tmp_path / "f.yaml"
    faults.write_text("- {target: force, kind: offset, value: 500.0, start: 1.0}\n")
    o = LaunchOptions(faults_file=str(faults), mismatch="worn_rig")
    c = run_config(o, rigs(o))
    assert c["faults_file"] == str(faults)
    assert c["faults"] == [{"target": "force", "kind": "offset", "value": 500.0, "start": 1.0}]
    assert c["mismatch"] == "worn_rig" and c["mismatch_factors"]["bulk_modulus"] == 0.5
    assert run_config(LaunchOptions(), rigs(LaunchOptions()))["faults"] == []


def test_peak_resident_memory_of_a_process():
    """What `ehfls launch` reports as each process's peak memory (LaunchResult.memory_peak_mb,
    bench/graph.py): the kernel's high-water mark, in MB; 0 for a process that is gone."""
    import time

    from ehfls_ros.launch.supervise import peak_resident_mb

    assert 10.0 < peak_resident_mb(os.getpid()) < 100_000.0
    p = subprocess.Popen([sys.executable, "-c", "b = bytearray(200 * 2**20); input()"],
                         stdin=subprocess.PIPE)
    try:
        for _ in range(200):  # until the child has touched its 200 MB
            if peak_resident_mb(p.pid) >= 200.0:
                break
            time.sleep(0.05)
        assert peak_resident_mb(p.pid) >= 200.0
    finally:
        p.communicate(b"\n")
    assert peak_resident_mb(p.pid) == 0.0

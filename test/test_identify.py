"""``ehfls identify`` (core/identify.py, docs/identify.md): the regressions recover the model
that made the data, bad inputs are refused in one line before any work, and the loop closed
through the lockstep graph: an identification bag of the worn rig, the identified model
against the truth, the model file a --model-config, a held-out bag predicted."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ehfls_ros.cli import main
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.identify import (
    IdentifyError,
    IdentifySettings,
    Record,
    check_record,
    identify,
    model_yaml,
)
from ehfls_ros.core.mismatch import load_rigs, values
from ehfls_ros.core.rig import LoadRig
from ehfls_ros.core.scenarios import names, resolve
from ehfls_ros.core.schema import load_yaml_text, read_yaml
from ehfls_ros.core.simulator import simulate
from ehfls_ros.interface import DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT, LOAD_JOINT

from .rosutil import Background, opts, ros_domain

ROOT = Path(__file__).resolve().parents[1]
IDENTIFIED = ("sensor_stiffness", "mass", "damping", "bulk_modulus", "leakage", "flow_gain")


def _run(preset: str, duration: float, seed: int = 0, clean: bool = False,
         mismatch: str = "worn_rig"):
    """The identify scenario offline with the tuned pid_vf on the worn rig's truth; ``clean``:
    without what the design model leaves out (sensor noise, A/D, drifts, friction,
    clearance), so that the data are the design model's own."""
    rigs = load_rigs(preset, mismatch_name=mismatch)
    truth = rigs.truth
    if clean:
        truth = dataclasses.replace(truth, effects=dataclasses.replace(
            truth.effects, sensor_noise=False, adc_quantization=False,
            time_varying_parameters=False, friction=False, joint_clearance=False))
    exp, kind = resolve("identify", load_experiment().with_duration(duration))
    res = simulate("pid_vf", kind, truth, load_controllers(), exp, seed, model=rigs.model)
    return res.trace, truth, rigs.model


def _record(trace, name: str = "") -> Record:
    return Record(1e-3, trace["force"], trace["position"], trace["pressure"],
                  trace["dist_position"], trace["command"], name=name)


# measured on these data (noise-free, 3 s): rig preset every estimate within 0.09 %, ideal
# preset within 0.21 % (the held command's steps, no spool to smooth them); the bounds are
# about five times that
@pytest.mark.parametrize(("preset", "tolerance"), [("rig", 5e-3), ("ideal", 1e-2)])
def test_the_regressions_recover_the_model_that_made_the_data(preset, tolerance):
    trace, truth, design = _run(preset, 3.0, clean=True)
    got = identify([_record(trace)], design, IdentifySettings(resamples=200))
    true = values(truth)
    for name in IDENTIFIED:
        e = got.estimates[name]
        assert e.value == pytest.approx(true[name], rel=tolerance), name
        assert e.low <= e.value <= e.high
    assert got.nuisance["coulomb_friction"].value == pytest.approx(0.0, abs=2.0)
    assert abs(got.nuisance["clearance"].value) < 1e-7


def test_a_scenario_named_identify_is_defined_as_the_others():
    assert "identify" in names()
    exp, kind = resolve("identify", load_experiment())
    assert kind == "random" and exp.reference.kind == "random"
    assert exp.reference.random_max_frequency == 30.0 and exp.reference.amplitude == 3000.0
    assert exp.random.amplitude == 1e-3 and exp.random.max_frequency == 20.0


def test_a_launch_gives_the_sources_the_named_scenarios_fields(tmp_path):
    """The reference generator gets the scenario's reference fields, the disturbance actuator
    its profile's and the kind it runs as; the bag records the scenario's name."""
    from ehfls_ros.launch import LaunchOptions
    from ehfls_ros.launch.compose import node_params
    from ehfls_ros.launch.topology import groups

    o = LaunchOptions(scenario="identify", out_dir=str(tmp_path), bag=str(tmp_path / "b"))
    params = node_params(o, tmp_path, 0.0, groups("composed", recorder=True))
    ref, dist = params["reference_generator"], params["disturbance_actuator"]
    assert ref["reference.kind"] == "random" and ref["reference.amplitude"] == 3000.0
    assert ref["reference.random_max_frequency"] == 30.0
    assert dist["scenario"] == "random" and dist["profile.max_frequency"] == 20.0
    assert isinstance(dist["profile.amplitude"], float)
    assert json.loads(params["bag_recorder"]["run_config"])["scenario"] == "identify"
    base = node_params(LaunchOptions(scenario="step", out_dir=str(tmp_path)), tmp_path, 0.0,
                       groups("composed", recorder=False))
    assert not any(k.startswith(("reference.", "profile."))
                   for k in {**base["reference_generator"], **base["disturbance_actuator"]})


def test_too_short_and_unexcited_records_are_refused():
    trace, _, design = _run("rig", 1.0)
    rec = _record(trace, "short")
    with pytest.raises(IdentifyError, match=r"short: 1\.000 s of samples, 0\.800 s after") as e:
        check_record(rec, IdentifySettings())
    assert "\n" not in str(e.value)
    z = np.zeros(1000)
    still = Record(1e-3, z, z, z, z, z, name="still")  # a rig at rest
    with pytest.raises(IdentifyError, match="do not excite"):
        identify([still], design, IdentifySettings(min_duration=0.5))


def _write_bag(path: Path, trace, n: int | None = None, topics: tuple[str, ...] | None = None,
               config: dict | None = None) -> Path:
    """A bag of a simulated run's signals, as the recorder writes them (stamps k ms)."""
    from ehfls_ros.bag import BagWriter
    from ehfls_ros.ros.wire import JointsEncoder, PressureEncoder, Vector3Encoder, WrenchEncoder

    n = len(trace["force"]) if n is None else n
    enc = {"force": WrenchEncoder("load_cell"), "displacement": JointsEncoder((LOAD_JOINT,)),
           "pressure": PressureEncoder("load"),
           "disturbance/displacement": JointsEncoder((DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT)),
           "valve_command": Vector3Encoder("builtin")}
    types = {"force": "geometry_msgs/msg/WrenchStamped",
             "displacement": "sensor_msgs/msg/JointState",
             "pressure": "sensor_msgs/msg/FluidPressure",
             "disturbance/displacement": "sensor_msgs/msg/JointState",
             "valve_command": "geometry_msgs/msg/Vector3Stamped"}
    topics = tuple(enc) if topics is None else topics
    with BagWriter(path, "mcap", {"namespace": "/ehfls", "preset": "rig", **(config or {})}) as w:
        for t in topics:
            w.add_topic(f"/ehfls/{t}", types[t])
        for k in range(n):
            stamp = k * 1_000_000
            msgs = {
                "force": lambda: enc["force"].encode(stamp, trace["force"][k]),
                "displacement": lambda: enc["displacement"].encode(
                    stamp, (trace["position"][k],), (trace["velocity"][k],), (0.0,)),
                "pressure": lambda: enc["pressure"].encode(stamp, trace["pressure"][k]),
                "disturbance/displacement": lambda: enc["disturbance/displacement"].encode(
                    stamp, (trace["dist_position"][k], trace["dist_position_true"][k]),
                    (trace["dist_velocity"][k], 0.0), (trace["dist_acceleration"][k], 0.0)),
                "valve_command": lambda: enc["valve_command"].encode(stamp, trace["command"][k]),
            }
            for t in topics:
                w.write(f"/ehfls/{t}", stamp, msgs[t]())
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """Bags of offline runs of the identify scenario (worn rig, pid_vf): 2 s of seed 0, and
    0.9 s; what the recorder writes."""
    tmp = tmp_path_factory.mktemp("identify")
    trace, truth, _ = _run("rig", 2.0)
    return (_write_bag(tmp / "id", trace), _write_bag(tmp / "short", trace, n=900),
            _write_bag(tmp / "force_only", trace, n=100, topics=("force",)), truth, tmp)


def _main(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(["identify", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_bad_inputs_give_one_line_and_exit_2_before_any_work(synthetic, capsys, tmp_path):
    good, short, force_only, _, _ = synthetic
    out = str(tmp_path / "m.yaml")
    (tmp_path / "file").write_text("")
    cases = [
        ((str(tmp_path / "nope"), "--out", out), "no such bag"),
        ((str(tmp_path), "--out", out), "not a complete rosbag2 bag"),
        ((str(force_only), "--out", out), "no displacement, pressure, disturbance/displacement,"
                                          " valve_command messages"),
        ((str(short), "--out", out), "0.700 s after leaving out 0.1 s at each end; identifying "
                                     "needs at least 1 s"),
        ((str(good), "--out", str(tmp_path / "file" / "m.yaml")), "--out"),
        ((str(good), "--out", "/proc/ehfls/m.yaml"), "--out /proc/ehfls/m.yaml"),
        ((str(good), "--out", out, "--validate", str(short)), "identifying needs at least"),
        ((str(good), "--out", out, "--block", "0"), "--block must be >= 0.01"),
    ]
    for args, message in cases:
        rc, stdout, stderr = _main(capsys, *args)
        assert rc == 2 and stdout == "", (args, stdout)
        assert stderr.count("\n") == 1 and message in stderr, (args, stderr)
    assert not Path(out).exists()


def test_the_model_file_is_the_design_file_with_the_estimates(synthetic, capsys, tmp_path):
    """Offline bags through the whole command: the model loads as a --model-config, equals
    the design file but for the six estimates, and the side file has the intervals."""
    good, _, _, truth, _ = synthetic
    out = tmp_path / "m.yaml"
    rc, stdout, _ = _main(capsys, str(good), "--out", str(out), "--resamples", "200")
    assert rc == 0, stdout
    model, design = load_rig("rig", out), load_rig("rig")
    got, nominal, true = values(model), values(design), values(truth)
    for name in got:
        if name not in IDENTIFIED:
            assert got[name] == nominal[name], name
    for name in ("bulk_modulus", "flow_gain"):
        assert got[name] == pytest.approx(true[name], rel=0.05), name
    data, source = read_yaml(out), read_yaml(ROOT / "config" / "rig.yaml")
    assert {k: v for k, v in data.items() if k not in ("load_cylinder", "valve",
                                                       "sensor_stiffness")} == \
        {k: v for k, v in source.items() if k not in ("load_cylinder", "valve",
                                                      "sensor_stiffness")}
    side = json.loads((tmp_path / "m.identify.json").read_text())
    e = side["estimates"]["bulk_modulus"]
    assert e["low"] <= e["value"] <= e["high"] and "block bootstrap" in side["interval"]
    assert main(["sim", "--algorithm", "backstepping", "--duration", "0.5", "--mismatch",
                 "worn_rig", "--model-config", str(out)]) == 0


def test_the_yaml_writer_marks_the_estimates_and_keeps_the_rest():
    trace, _, design = _run("rig", 1.5)
    got = identify([_record(trace)], design, IdentifySettings(resamples=50))
    text = model_yaml(read_yaml(ROOT / "config" / "rig.yaml"), got,
                      "config/rig.yaml", ["bag"])
    marked = [line for line in text.splitlines() if "# identified:" in line]
    assert len(marked) == 6 and any(line.startswith("sensor_stiffness:") for line in marked)
    assert load_yaml_text(text)["disturbance_cylinder"]["bulk_modulus"] == 1.0e9


# -- through the graph ---------------------------------------------------------------------
# Measured (lockstep, worn rig, 3 s bag of seed 0, 2 s held-out bag of seed 1): NRMS of the
# force 0.086, of the load pressure 0.059; the nominal design model 0.49 and 0.42. The bounds
# are 1.7x the measured ones.
NRMS_FORCE_BOUND = 0.15
NRMS_PRESSURE_BOUND = 0.10


def test_the_loop_closed_through_the_lockstep_graph(tmp_path, capsys):
    """One identification bag of the identify scenario through the graph (worn rig, the tuned
    pid_vf), ``ehfls identify`` on it: beta_e and the flow gain within 5 % of the truth, C_t
    within 25 % of the truth's mean over the record (the rig preset's C_t drifts +-50 % over
    45 s, so a 3 s record sees it where it is: at seed 0 about half the nominal), the model a
    --model-config, a held-out bag of another seed predicted within the measured bounds."""
    with ros_domain(201):
        for seed, duration in ((0, 3.0), (1, 2.0)):
            res = Background(opts(tmp_path, algorithm="pid_vf", scenario="identify",
                                  seed=seed, duration=duration, mismatch="worn_rig",
                                  out_dir=str(tmp_path / f"run{seed}"),
                                  bag=str(tmp_path / f"bag{seed}"))).join()
            assert not res.failed, res.failure_log
    out = tmp_path / "model.yaml"
    rc, _, stderr = _main(capsys, str(tmp_path / "bag0"), "--out", str(out),
                          "--validate", str(tmp_path / "bag1"))
    assert rc == 0, stderr
    side = json.loads((tmp_path / "model.identify.json").read_text())
    est = {k: e["value"] for k, e in side["estimates"].items()}
    rigs = load_rigs("rig", mismatch_name="worn_rig")
    true = values(rigs.truth)
    assert est["bulk_modulus"] == pytest.approx(true["bulk_modulus"], rel=0.05)
    assert est["flow_gain"] == pytest.approx(true["flow_gain"], rel=0.05)
    plant = LoadRig(rigs.truth, 0)
    window = np.arange(100, 2900) * 1e-3  # the samples regressed on
    leakage = float(np.mean([plant.true_leakage(t) for t in window]))
    assert est["leakage"] == pytest.approx(leakage, rel=0.25)
    model = load_rig("rig", out)
    assert values(model)["bulk_modulus"] == est["bulk_modulus"]
    v = side["validation"]
    assert v["identified"]["nrms_force"] < NRMS_FORCE_BOUND
    assert v["identified"]["nrms_pressure"] < NRMS_PRESSURE_BOUND
    assert v["identified"]["nrms_force"] < 0.5 * v["nominal"]["nrms_force"]
    assert main(["sim", "--algorithm", "backstepping", "--duration", "0.5", "--mismatch",
                 "worn_rig", "--model-config", str(out)]) == 0

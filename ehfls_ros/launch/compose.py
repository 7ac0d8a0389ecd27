"""The params file of a launch: one ``ros__parameters`` section per node, built from the
nodes' parameter dataclasses (``parameters.py``) and merged with the user's file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from ..core.config import load_experiment
from ..core.faults import DISTURBANCE_TARGETS, PLANT_TARGETS, Fault
from ..core.mismatch import Rigs
from ..core.scenarios import named
from ..core.schema import to_mapping
from ..interface import (
    CHAMBER_TOPICS,
    PLANT_OUTPUTS,
    PUBLISHER,
    RECORDED,
    SOURCE_OUTPUTS,
    VIEWER,
)
from ..parameters import (
    ControllerParams,
    DisturbanceParams,
    MetricsParams,
    PlantParams,
    RecorderParams,
    ReferenceParams,
    ViewParams,
    ros_values,
)
from .options import LaunchError, LaunchOptions, read_faults, rigs
from .topology import Groups, expected_readers, hosts, hosts_with_plant
from .user_params import EVERY_NODE, UserParam, apply, options_params, read_params_file

SHARED_FLUSH_PERIOD = 0.05  # s: the recorder's in the rig's own process (single)


def node_params(o: LaunchOptions, out: Path, start_time: float, groups: Groups
                ) -> dict[str, dict[str, Any]]:
    """Every node's parameters for options ``o`` (normalized), logs and statistics in
    ``out``, realtime sample 0 at ``start_time``."""
    start = start_time if o.clock == "realtime" else 0.0
    sim_time = {"use_sim_time": o.clock == "lockstep"}
    # the plant starts sample 0 once every subscriber is matched: its own topics' publisher
    # counts readers and in-process subscribers, the sources' topics it sees in the graph.
    # A view is waited for in lockstep only: a lockstep run, faster than real time, would
    # otherwise be over before the view's process is up; it paces nothing after sample 0.
    view = ViewParams(port=o.view_port) if o.view else None
    user = user_params(o)  # checked against the schemas once the launcher's are built
    viewed = _viewed(view, user) if view is not None and o.clock == "lockstep" else ()
    sensors = tuple(sum(expected_readers(t, groups, viewed)) for t in PLANT_OUTPUTS)
    sources = tuple(expected_readers(t, groups, viewed)[0] for t in SOURCE_OUTPUTS)
    # the other publishers hold their first samples until their own readers are matched
    readers = {t: sum(expected_readers(t, groups, viewed)) for t in PUBLISHER}
    n_hosts = hosts(groups)
    # a host on the other machine, or in the plant's process, ends with the plant
    shared = hosts_with_plant(groups)
    end_with_plant = o.part == "host" or shared
    truth = rigs(o)
    faults = read_faults(o.faults_file) if o.faults_file else ()
    plant_rig = str(Path(o.plant_config).resolve()) if o.plant_config else ""
    model_rig = str(Path(o.model_config).resolve()) if o.model_config else ""
    kind, reference, profile = scenario_params(o.scenario)
    try:
        built: dict[str, tuple[Any, dict[str, Any]]] = {
            # lockstep: paced by the host's readers so that their queues never overflow
            "plant_sim": (PlantParams(
                clock_mode=o.clock, preset=o.preset, seed=o.seed, duration=o.duration,
                expected_subscribers=sensors, expected_source_subscribers=sources,
                expected_hosts=n_hosts, stats_file=str(out / "plant_sim.stats.json"),
                start_time=start, faults=_faults(faults, PLANT_TARGETS), rig_config=plant_rig,
                plant_model=truth.truth.plant_model, design_config=model_rig,
                mismatch=json.dumps(dict(truth.mismatch.factors))), {}),
            "disturbance_actuator": (DisturbanceParams(
                clock_mode=o.clock, preset=o.preset, seed=o.seed, scenario=kind,
                duration=o.duration, expected_subscribers=readers["disturbance/displacement"],
                expected_hosts=n_hosts, stats_file=str(out / "disturbance_actuator.stats.json"),
                start_time=start, faults=_faults(faults, DISTURBANCE_TARGETS), rig_config=plant_rig),
                {**sim_time, **profile}),
            "reference_generator": (ReferenceParams(
                clock_mode=o.clock, seed=o.seed, duration=o.duration,
                expected_subscribers=readers["reference"], expected_hosts=n_hosts,
                stats_file=str(out / "reference_generator.stats.json"), start_time=start),
                {**sim_time, **reference}),
            "controller": (ControllerParams(
                clock_mode=o.clock, algorithm=o.algorithm, exclusive_check=0.0, rig_config=model_rig,
                preset=o.preset, chamber_pressures=truth.truth.plant_model == "hifi",
                expected_subscribers=readers["valve_command"],
                stats_file=str(out / "controller.stats.json")), sim_time),
            "metrics": (MetricsParams(
                clock_mode=o.clock, summary_file=str(out / "metrics.summary.json"),
                record_file=str(out / "metrics.record.npz"), end_with_plant=end_with_plant),
                sim_time),
        }
        if view is not None:
            built["view"] = (view, {})
        if o.bag:
            built["bag_recorder"] = (RecorderParams(
                output=o.bag, storage=o.storage, clock_mode=o.clock,
                topics=RECORDED + CHAMBER_TOPICS if truth.truth.plant_model == "hifi"
                else RECORDED,
                run_config=json.dumps(run_config(o, truth)),
                stats_file=str(out / "bag_recorder.stats.json"),
                end_with_plant=end_with_plant,
                # beside the rig's loop, a chunk of 1 s (6000 messages) takes 4-7 ms to close
                # with the loop at 0.6 s (rosbags' message index, per message in Python); of
                # 50 ms, 0.2-0.4 ms
                flush_period=SHARED_FLUSH_PERIOD if shared else RecorderParams.flush_period), {})
    except Exception as exc:  # a ConfigError from a dataclass: a bad option
        raise LaunchError(str(exc)) from None
    params = {name: {**ros_values(value), **extra} for name, (value, extra) in built.items()}
    if o.reference is not None:  # the reference node declares them under reference.*
        params["reference_generator"].update(
            {f"reference.{k}": v for k, v in to_mapping(o.reference).items()})
    if o.profile is not None:  # its kind is the node's scenario, its fields profile.*
        params["disturbance_actuator"].update(
            {"scenario": o.profile.scenario,
             **{f"profile.{k}": v for k, v in to_mapping(o.profile).items() if k != "scenario"}})
    apply(params, user + options_params(o.extra))
    return params


def scenario_params(scenario: str) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """A scenario as the nodes take it: the disturbance kind it runs as, and a named
    scenario's (core/scenarios.py) replaced fields as the reference generator's
    ``reference.*`` and the disturbance actuator's ``profile.*`` parameters (none for the
    base scenarios: the nodes' experiment config gives them)."""
    h = named(scenario)
    if h is None:
        return scenario, {}, {}
    exp = h.experiment(load_experiment())
    ref, prof = exp.reference, exp.disturbance(h.kind)
    # typed as the nodes declare them: from_mapping made a float of a number given as 3000
    return (h.kind, {f"reference.{k}": getattr(ref, k) for k in h.reference},
            {f"profile.{k}": getattr(prof, k) for k in h.disturbance if k != "scenario"})


def _faults(faults: tuple[Fault, ...], targets: tuple[str, ...]) -> str:
    """The faults of ``targets`` (one node's), as its parameter's JSON."""
    return json.dumps([f.as_dict() for f in faults if f.target in targets])


def _viewed(view: ViewParams, user: list[UserParam]) -> tuple[str, ...]:
    """The topics the view reads: its own, or those the user's params file gives it."""
    topics: Any = view.topics
    for p in user:
        if p.name == "topics" and p.node in (VIEWER, EVERY_NODE):
            topics = p.value
    return tuple(str(t) for t in topics) if isinstance(topics, (list, tuple)) else view.topics


def user_params(o: LaunchOptions) -> list[UserParam]:
    """The parameters of the user's params file (none without one)."""
    return read_params_file(Path(o.params_file), o.namespace) if o.params_file else []


def run_config(o: LaunchOptions, truth: Rigs) -> dict[str, Any]:
    """What a bag records of its run (custom metadata)."""
    out = {"algorithm": o.algorithm if o.controller == "builtin" else "external",
           "controller": o.controller,
           "scenario": o.profile.scenario if o.profile is not None else o.scenario,
           "preset": o.preset, "seed": o.seed, "duration": o.duration, "clock": o.clock,
           "namespace": o.namespace,
           # the injected faults: the file given and what it injects (core/faults.py)
           "faults_file": o.faults_file or "",
           "faults": [f.as_dict() for f in read_faults(o.faults_file)] if o.faults_file else [],
           **truth.describe()}
    if o.reference is not None:
        out["reference"] = to_mapping(o.reference)
    if o.profile is not None:
        out["profile"] = to_mapping(o.profile)
    return out


def params_document(params: dict[str, dict[str, Any]], namespace: str) -> str:
    ns = namespace.rstrip("/")
    doc = {f"{ns}/{name}": {"ros__parameters": values} for name, values in params.items()}
    return yaml.safe_dump(doc, sort_keys=False)

"""Offline closed loop: the same sample-by-sample loop the ROS graph runs in lockstep mode.

Timing (identical to lockstep): at sample k the plant and the disturbance cylinder are
sampled, the controller answers with u_k, and the D/A holds u_k over [t_k, t_(k+1)): like the
xPC target, which reads the A/D, computes and writes the D/A within one tick, the
computation time (well under 1 ms) is neglected; the zero-order hold is the only delay
(half a sample on average). In lockstep the plant waits for u_k before it integrates sample
k; in realtime it integrates with the newest command that has arrived (docs/architecture.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from librt.vecs import vec

from .config import ControllerConfig, ExperimentParams
from .controllers import CompiledLaw, Controller, ControlSample
from .disturbance import (
    DisturbanceActuator,
    DisturbanceProfileParams,
    DisturbanceSample,
    DisturbanceSource,
    PositionProfile,
)
from .errors import SimulationError
from .faults import DISTURBANCE_TARGETS, PLANT_TARGETS, Fault, FaultSet
from .hardware import LoadHardware
from .metrics import Metrics, compute_metrics
from .params import RigParams
from .records import doubles
from .reference import Reference
from .rig import DisturbanceMotion
from .safety import SafetyParams, SafetySupervisor, load_safety
from .valve import finite

TRACE_FIELDS: Final = (
    "t", "reference", "force", "force_true", "command", "valve_voltage", "position",
    "velocity", "pressure", "dist_position", "dist_velocity", "dist_acceleration",
    "dist_position_true", "pressure_a", "pressure_b",  # chamber pressures: NaN on the paper's
)


@dataclass
class Trace:
    """Per-sample signals of a run (SI units); arrays of equal length."""

    arrays: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]


@dataclass
class SimResult:
    algorithm: str
    scenario: str
    preset: str
    seed: int
    trace: Trace
    metrics: Metrics
    nonfinite_commands: int = 0  # samples the law returned NaN or inf at (0 V applied)
    trips: tuple[str, ...] = ()  # the interlocks' events in order: a channel or "watchdog"
    # the error detectors' largest statistic each (detectors.py), () when none ran
    detector_peaks: tuple[tuple[str, float], ...] = ()
    first_trips: tuple[tuple[str, int], ...] = ()  # each source's first event: (source, sample)
    # the interlock that latched (the valve at null or held from then on; "" when none), and
    # its sample
    latched: str = ""
    latched_sample: int = -1

    def row(self) -> dict[str, Any]:
        return {
            "algorithm": self.algorithm,
            "scenario": self.scenario,
            "preset": self.preset,
            "seed": self.seed,
            **self.metrics.as_dict(),
            # what happened besides the tracking: the interlock that latched (its metrics are
            # then the stopped or held rig's), and every source's first event (detectors
            # that only indicate included)
            "interlock": self.latched,
            "interlock_sample": self.latched_sample,
            "nonfinite_commands": self.nonfinite_commands,
            "first_events": dict(self.first_trips),
        }

    def what_happened(self) -> str:
        """One line of what stopped, held or flagged the run ('' when nothing did)."""
        parts = []
        if self.latched:
            parts.append(f"STOPPED: the {self.latched} interlock latched at sample "
                         f"{self.latched_sample} (the metrics are the stopped rig's)")
        others = [f"{src} at sample {k}" for src, k in self.first_trips if src != self.latched]
        if others:
            parts.append("events: " + ", ".join(others))
        if self.nonfinite_commands:
            parts.append(f"{self.nonfinite_commands} non-finite commands (0 V applied)")
        return "; ".join(parts)


class ClosedLoop:
    """Plant + disturbance actuator + reference + controller, advanced one sample per call.

    Used by the offline simulator and, piece by piece, by the ROS nodes, so the two compute
    the same numbers.
    """

    def __init__(self, rig: RigParams, experiment: ExperimentParams, scenario: str, seed: int,
                 controller: Controller, disturbance: DisturbanceSource | None = None,
                 reference: tuple[np.ndarray, ...] | None = None,
                 safety: SafetyParams | None = None, design: RigParams | None = None,
                 faults: Sequence[Fault] = ()):
        """``disturbance`` (a DisturbanceSource: sample() and advance()) and ``reference`` (r and
        its three derivatives per sample) replace the simulated ones, e.g. from a bag.
        ``design``: the rig's design model, for its error detectors (None: none run).
        ``faults`` (core/faults.py) act where the graph's nodes apply them: on the load side's
        readings, the valve and the cylinder (the plant's), on the disturbance LVDT (the
        disturbance actuator's, NaN while it drops out); a load-side reading that drops out
        is held here (in the graph its message is missing: the controller waits, the
        watchdog trips)."""
        self.rig = rig
        self.dt = rig.integration.sample_time
        self.reference = Reference(experiment.reference, seed)
        self.dist: DisturbanceSource = (
            disturbance if disturbance is not None else DisturbanceActuator(
                rig, PositionProfile(experiment.disturbance(scenario), seed), seed))
        self.hw = LoadHardware(rig, seed, SafetySupervisor(
            safety if safety is not None else load_safety(),
            piston_area=rig.load_cylinder.piston_area, design=design))
        self.plant, self.safety = self.hw.plant, self.hw.safety
        self.controller = controller
        self.controller.activate(None, 0.0)
        self._ref = 0.0  # sample k's reference, for the following-error detector
        self.k = 0
        self.nonfinite = 0
        self.applied = 0.0
        self.true_force = 0.0
        self._fixed_ref = tuple(doubles(a) for a in reference) if reference is not None else None
        self.hw.faults.replace([f for f in faults if f.target in PLANT_TARGETS])
        self.dist_faults = FaultSet(seed=seed)
        self.dist_faults.replace([f for f in faults if f.target in DISTURBANCE_TARGETS])

    def first_trips(self) -> tuple[tuple[str, int], ...]:
        first: dict[str, int] = {}
        for e in self.safety.events:
            first.setdefault(e.source, e.sample)
        return tuple(first.items())

    def detector_peaks(self) -> tuple[tuple[str, float], ...]:
        d = self.safety.detectors
        return tuple(d.peaks.items()) if d is not None else ()

    def reference_at(self, k: int) -> tuple[float, float, float, float]:
        if self._fixed_ref is not None:
            r = self._fixed_ref
            return r[0][k], r[1][k], r[2][k], r[3][k]
        return self.reference.at_sample(k, self.dt)

    def sense(self) -> tuple[ControlSample, DisturbanceSample]:
        """Sample the disturbance cylinder and the load side at t_k (what the A/D delivers)."""
        d = self.dist.sample()
        m = self.hw.read(self.k, d.true)  # (in the graph a dropped reading is no message)
        if self.dist_faults.faults:
            t = self.k * self.dt
            got = self.dist_faults.sensor("disturbance", t, d.position)
            d = (d._replace(position=math.nan, velocity=math.nan, acceleration=math.nan)
                 if got is None else
                 d._replace(position=got,
                            velocity=self.dist_faults.velocity(t, d.velocity, "disturbance")))
        self.true_force = self.hw.true_force
        r, r1, r2, r3 = self.reference_at(self.k)
        self._ref = r
        return ControlSample(self.k * self.dt, m.force, m.position, m.velocity, m.pressure,
                             d.position, d.velocity, d.acceleration, r, r1, r2, r3,
                             m.pressure_a, m.pressure_b), d

    def actuate(self, command: float, d: DisturbanceSample) -> float:
        """Hold ``command`` through the D/A and the interlocks (the plant's, identically) over
        [t_k, t_(k+1)) and integrate the sample."""
        self.hw.actuate_value(self.k, command, True, d, self._ref)
        self.applied = self.hw.held
        self.dist.advance()
        self.k += 1
        return self.applied


def run_loop(loop: ClosedLoop, n: int) -> dict[str, np.ndarray]:
    """``n`` samples of the closed loop; the per-sample signals of TRACE_FIELDS."""
    # one unboxed array per signal (librt's vec: compiled, an item is a C store of a double),
    # made from and into numpy arrays through the buffer protocol (a copy, no per-item work;
    # from a list of n floats, 4 % of a PID run's instructions)
    zeros = np.zeros(n)
    t, ref, force, force_true, command, valve = (
        vec[float](zeros), vec[float](zeros), vec[float](zeros), vec[float](zeros),
        vec[float](zeros), vec[float](zeros))
    pos, vel, pres, dpos, dvel, dacc = (
        vec[float](zeros), vec[float](zeros), vec[float](zeros), vec[float](zeros),
        vec[float](zeros), vec[float](zeros))
    dtrue, pa, pb = vec[float](zeros), vec[float](zeros), vec[float](zeros)
    controller = loop.controller
    compiled = controller if isinstance(controller, CompiledLaw) else None  # a direct call
    for k in range(n):
        s, d = loop.sense()
        u = compiled.update(s) if compiled is not None else controller.update(s)
        if not finite(u):  # as the controller node: 0 V, never NaN, to the valve
            u = 0.0
            loop.nonfinite += 1
        valve[k] = loop.actuate(u, d)
        t[k], ref[k], force[k], force_true[k], command[k] = (s.t, s.ref, s.force,
                                                             loop.true_force, u)
        pos[k], vel[k], pres[k] = s.position, s.velocity, s.pressure
        dpos[k], dvel[k], dacc[k] = s.dist_position, s.dist_velocity, s.dist_acceleration
        dtrue[k], pa[k], pb[k] = d.true.position, s.pressure_a, s.pressure_b
    cols = (t, ref, force, force_true, command, valve, pos, vel, pres, dpos, dvel, dacc, dtrue,
            pa, pb)
    return {name: np.array(memoryview(col)) for name, col in zip(TRACE_FIELDS, cols)}


def make_from_config(algorithm: str, rig: RigParams, gains: ControllerConfig) -> Controller:
    return gains.build(algorithm, rig)


def simulate(
    algorithm: str,
    scenario: str,
    rig: RigParams,
    gains: ControllerConfig,
    experiment: ExperimentParams,
    seed: int = 0,
    controller: Controller | None = None,
    model: RigParams | None = None,
    faults: Sequence[Fault] = (),
    profile: DisturbanceProfileParams | None = None,
) -> SimResult:
    """Run one experiment offline and return its trace and metrics. ``rig`` is the plant's
    truth; the controller is built from ``model`` (its nominal parameters; default: the
    truth, a controller that knows the plant exactly); ``faults`` injected as in the graph
    (ClosedLoop); ``profile``: the disturbance cylinder's instead of the experiment's for
    ``scenario`` (the frequency response's sine)."""
    if controller is None:
        controller = make_from_config(algorithm, model if model is not None else rig, gains)
    dist = (DisturbanceActuator(rig, PositionProfile(profile, seed), seed)
            if profile is not None else None)
    loop = ClosedLoop(rig, experiment, scenario, seed, controller, disturbance=dist,
                      design=model if model is not None else rig, faults=faults)
    n = round(experiment.duration / rig.integration.sample_time)
    if n < 2:
        raise SimulationError("duration must cover at least two samples")
    out = run_loop(loop, n)
    trace = Trace(out)
    metrics = compute_metrics(out["t"], out["reference"], out["force"], out["command"],
                              rig.valve.max_voltage, experiment.settle_time)
    latched = loop.safety.latched
    return SimResult(algorithm, scenario, rig.preset, seed, trace, metrics, loop.nonfinite,
                     tuple(e.source for e in loop.safety.events), loop.detector_peaks(),
                     loop.first_trips(), latched.source if latched is not None else "",
                     latched.sample if latched is not None else -1)


class _ReplayedDisturbance(DisturbanceSource):
    """Stands in for DisturbanceActuator: the recorded true and sensed motion, sample by sample."""

    def __init__(self, true: tuple[np.ndarray, np.ndarray, np.ndarray],
                 sensed: tuple[np.ndarray, np.ndarray, np.ndarray]):
        self._true = [doubles(a) for a in true]
        self._sensed = [doubles(a) for a in sensed]
        self._k = 0

    def sample(self) -> DisturbanceSample:
        k = self._k
        true, sensed = self._true, self._sensed
        return DisturbanceSample(DisturbanceMotion(true[0][k], true[1][k], true[2][k]),
                                 sensed[0][k], sensed[1][k], sensed[2][k])

    def advance(self) -> None:
        self._k += 1


def simulate_replay(
    algorithm: str,
    rig: RigParams,
    gains: ControllerConfig,
    settle_time: float,
    seed: int,
    reference: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    dist_true: tuple[np.ndarray, np.ndarray, np.ndarray],
    dist_sensed: tuple[np.ndarray, np.ndarray, np.ndarray],
    model: RigParams | None = None,
) -> SimResult:
    """Close the loop with ``algorithm`` on recorded conditions: the reference and the
    disturbance cylinder's motion come from a recording, the load side is the rig model
    (seeded as recorded, so its sensor noise is the recorded run's too)."""
    n = len(reference[0])
    controller = make_from_config(algorithm, model if model is not None else rig, gains)
    duration = n * rig.integration.sample_time
    experiment = ExperimentParams(duration=duration, settle_time=min(settle_time, duration / 2))
    loop = ClosedLoop(rig, experiment, "none", seed, controller,
                      disturbance=_ReplayedDisturbance(dist_true, dist_sensed), reference=reference,
                      design=model if model is not None else rig)
    out = run_loop(loop, n)
    metrics = compute_metrics(out["t"], out["reference"], out["force"], out["command"],
                              rig.valve.max_voltage, settle_time)
    return SimResult(algorithm, "replay", rig.preset, seed, Trace(out), metrics, loop.nonfinite)

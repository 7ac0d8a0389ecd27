"""The load side's hardware at one sample: the cylinder (the truth), its transducers with
their injected faults, the interlocks and error detectors, the D/A.

The offline loop (simulator.ClosedLoop) and the plant node run this one class, so a run
offline and a run through the graph in lockstep compute the same numbers: at sample k,
:meth:`LoadHardware.sample` gives what the A/D reads (and what each transducer publishes:
None where a fault drops it), :meth:`LoadHardware.actuate` puts the answer to sample k
through the D/A and the interlocks and integrates the sample.
"""

from __future__ import annotations

from .detectors import Sensed
from .disturbance import DisturbanceSample
from .faults import FaultSet
from .hifi import load_side
from .params import RigParams
from .rig import Dac, DisturbanceMotion, LoadMeasurement, LoadRig
from .safety import Event, Readings, SafetySupervisor


class LoadHardware:
    def __init__(self, rig: RigParams, seed: int, safety: SafetySupervisor):
        self.rig = rig
        self.dt = rig.integration.sample_time
        self.plant: LoadRig = load_side(rig, seed)
        self.dac = Dac(rig)
        self.safety = safety
        self.faults = FaultSet(seed=seed)  # on the readings, the valve and the cylinder
        self.reading: LoadMeasurement | None = None  # the last readings (a dropped one held)
        self.held = 0.0  # V, what the D/A holds (the interlocks' output)
        self.true_force = 0.0  # N, what the specimen takes at the last sample
        self.peak_true_force = 0.0  # N, its largest magnitude while faults were injected
        # the command's computation and transport delay (effects.command_delay): the commands
        # on their way, oldest first; and the sample before which none arrives in time
        fx = rig.effects
        self._in_transit: list[float | None] = [None] * fx.command_delay
        self._first_in_time = fx.command_start
        # what each transducer gave at the last sample under faults (None: dropped)
        self._given: tuple[float | None, float | None, float | None] = (None, None, None)

    @property
    def started(self) -> bool:
        """Sampled at least once."""
        return self.reading is not None

    def sample(self, k: int, dist: DisturbanceMotion
               ) -> tuple[LoadMeasurement, float | None, float | None, float | None]:
        """Sample k with the disturbance cylinder's true motion ``dist``: the readings (what
        the interlocks, the detectors and the controller take; a dropped one held) and the
        force, position and pressure each transducer gives (None: dropped, no message). The
        rig starts at rest, the sensor unloaded, wherever the disturbance cylinder is."""
        m = self.read(k, dist)
        if not self.faults.faults:
            return m, m.force, m.position, m.pressure
        return m, self._given[0], self._given[1], self._given[2]

    def read(self, k: int, dist: DisturbanceMotion) -> LoadMeasurement:
        """:meth:`sample`'s readings alone (the offline loop's: what each transducer gives
        matters only to the plant node, and boxes three floats a sample)."""
        plant = self.plant
        if self.reading is None:
            plant.reset(dist)
        plant.set_disturbance_position(dist.position)
        m = plant.measure()
        self.true_force = plant.true_force()
        if not self.faults.faults:
            self.reading = m
            return m
        if abs(self.true_force) > self.peak_true_force:
            self.peak_true_force = abs(self.true_force)
        reading, force, pos, pres = self.faults.load_readings(k * self.dt, m, self.reading or m)
        self.reading, self._given = reading, (force, pos, pres)
        return reading

    def actuate(self, k: int, command: float | None, dist: DisturbanceSample, reference: float,
                silent: float | None = None, lag: float | None = None) -> tuple[Event, ...]:
        """:meth:`actuate_value` with the command as an optional value (None: none came)."""
        return self.actuate_value(k, 0.0 if command is None else command, command is not None,
                                  dist, reference, silent, lag)

    def actuate_value(self, k: int, command: float, arrived: bool, dist: DisturbanceSample,
                      reference: float, silent: float | None = None, lag: float | None = None
                      ) -> tuple[Event, ...]:
        """The command answering sample k (V; ``arrived`` false when none came: a float and
        a flag, where a ``float | None`` is a Python float made a sample compiled) through
        the D/A and the interlocks, held over [t_k, t_(k+1)) while the sample integrates
        through the valve's and the cylinder's injected faults; the interlocks' events.
        With a command delay of n samples the D/A takes the command that answered sample
        k - n (none for the first n); the answers to the samples before ``command_start``
        never arrive, so the first reaches the D/A at command_start + n. ``reference``:
        sample k's force reference (N, for the following-error detector); ``silent``,
        ``lag``: the watchdog's accounting in realtime
        (:meth:`SafetySupervisor.step_value`)."""
        if k < self._first_in_time:
            arrived = False
        if self._in_transit:  # a command delay: the commands in transit, None for none
            self._in_transit.append(command if arrived else None)
            due = self._in_transit.pop(0)
            arrived = due is not None
            command = due if due is not None else 0.0
        m = self.reading
        readings = sensed = None
        if m is not None:
            readings = Readings(m.force, m.position, m.pressure, dist.true.position)
            sensed = Sensed(reference, m.force, m.position, m.pressure, m.pressure_a,
                            m.pressure_b, dist.position, dist.acceleration)
        self.held, events = self.safety.step_value(
            k, self.dac.output(command) if arrived else 0.0, arrived, self.held, readings,
            silent, lag, sensed)
        u = self.held
        t = k * self.dt
        if self.faults.faults:
            u = self.faults.valve(t, u)
        # every sample, so that a leak ends with the faults cleared (1.0 without any)
        self.plant.leak_factor = self.faults.leak_factor(t)
        self.plant.advance(u, dist.true)
        return events

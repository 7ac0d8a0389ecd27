"""The controller's protocols, without ROS: pairing a sample's inputs by stamp, and knowing
when the inputs have stopped.

- :class:`SamplePairing`: a command answers one sensor sample, so the controller computes
  it when the plant's three sensor messages of that stamp are in. In lockstep it also waits
  for the disturbance and reference samples of that stamp (the run is deterministic); in
  realtime it takes them when they are in (the sources run ahead) and else the newest,
  counted as inexact. With ``chambers`` (a plant with the two chamber transducers) the
  chamber pressures of that stamp are among the plant's messages it waits for.
- :class:`InputWatch`: realtime, no complete sample for ``stale_timeout`` means the plant
  is down: hold the safe command. The time this process itself stood still is not the
  plant's silence, and after the plant has said its experiment is over, silence is no
  fault.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

MAX_PENDING = 200  # unmatched inputs kept per topic (a lost message, a late peer)

Disturbance = tuple[float, float, float]  # sensed position m, velocity m/s, acceleration m/s^2
Ref = tuple[float, float, float, float]  # r N and its three derivatives


class Paired(NamedTuple):
    stamp_ns: int
    force: float
    position: float
    velocity: float
    pressure: float
    disturbance: Disturbance
    reference: Ref
    pressure_a: float = math.nan  # Pa, where the plant has the chamber transducers
    pressure_b: float = math.nan


class SamplePairing:
    """Feed it each input as it comes; an input that completes a sample returns it."""

    def __init__(self, lockstep: bool, max_pending: int = MAX_PENDING, chambers: bool = False):
        self.lockstep = lockstep
        self.chambers = chambers
        self.max_pending = max_pending
        self.pa: dict[int, float] = {}
        self.pb: dict[int, float] = {}
        self.force_: dict[int, float] = {}
        self.disp: dict[int, tuple[float, float]] = {}
        self.pres: dict[int, float] = {}
        self.dist: dict[int, Disturbance] = {}
        self.ref: dict[int, Ref] = {}
        self.latest_dist: Disturbance | None = None
        self.latest_ref: Ref | None = None
        self.inexact = 0  # realtime: answered with the newest, not the same-stamp, inputs

    def force(self, ns: int, value: float) -> Paired | None:
        self.force_[ns] = value
        return self._try(ns)

    def displacement(self, ns: int, position: float, velocity: float) -> Paired | None:
        self.disp[ns] = (position, velocity)
        return self._try(ns)

    def pressure(self, ns: int, value: float) -> Paired | None:
        self.pres[ns] = value
        return self._try(ns)

    def pressure_a(self, ns: int, value: float) -> Paired | None:
        self.pa[ns] = value
        return self._try(ns)

    def pressure_b(self, ns: int, value: float) -> Paired | None:
        self.pb[ns] = value
        return self._try(ns)

    def disturbance(self, ns: int, value: Disturbance) -> Paired | None:
        self.dist[ns] = value
        self.latest_dist = value
        return self._try(ns) if self.lockstep else None

    def reference(self, ns: int, value: Ref) -> Paired | None:
        self.ref[ns] = value
        self.latest_ref = value
        return self._try(ns) if self.lockstep else None

    def _try(self, ns: int) -> Paired | None:
        if ns not in self.force_ or ns not in self.disp or ns not in self.pres or (
                self.chambers and (ns not in self.pa or ns not in self.pb)):
            self.trim()
            return None
        d: Disturbance | None
        r: Ref | None
        if self.lockstep:
            if ns not in self.dist or ns not in self.ref:
                return None
            d, r = self.dist.pop(ns), self.ref.pop(ns)
        else:
            d, r = self.dist.pop(ns, None), self.ref.pop(ns, None)
            if d is None or r is None:
                if self.latest_dist is None or self.latest_ref is None:
                    return None
                self.inexact += 1
                d = d if d is not None else self.latest_dist
                r = r if r is not None else self.latest_ref
        (pos, vel) = self.disp.pop(ns)
        if self.chambers:
            return Paired(ns, self.force_.pop(ns), pos, vel, self.pres.pop(ns), d, r,
                          self.pa.pop(ns), self.pb.pop(ns))
        return Paired(ns, self.force_.pop(ns), pos, vel, self.pres.pop(ns), d, r)

    def trim(self) -> None:
        """Keep the unmatched inputs bounded."""
        for buf in (self.force_, self.disp, self.pres, self.pa, self.pb, self.dist, self.ref):
            _bound(buf, self.max_pending)


class InputWatch:
    """Realtime staleness of the controller's inputs. Times: monotonic seconds; stamps:
    graph-clock ns."""

    def __init__(self, check_period: float, now: float):
        self.check_period = check_period
        self.last_sample = now
        self.stale = False
        self.stale_count = 0  # times the sensor samples stopped for stale_timeout
        self.plant_finished_ns: int | None = None  # the instant after the plant's last sample
        self.newest_ns = 0
        self._last_check = 0.0
        self._not_running = 0.0  # how long this process stood still since the last sample

    def sample(self, stamp_ns: int, now: float) -> bool:
        """A complete sample came; True when the inputs were stale until now."""
        self.last_sample = now
        self.newest_ns = stamp_ns
        if self.plant_finished_ns is not None and stamp_ns >= self.plant_finished_ns:
            self.plant_finished_ns = None  # a new experiment
        self._not_running = 0.0
        was, self.stale = self.stale, False
        return was

    def plant_finished(self, end_ns: int) -> bool:
        """The plant says its experiment ended at ``end_ns``; True when this is news (not
        said already, nor an earlier experiment's)."""
        if self.plant_finished_ns is not None or end_ns <= self.newest_ns:
            return False
        self.plant_finished_ns = end_ns
        self.stale = False
        return True

    def check(self, now: float, limit: float, samples: int) -> str:
        """Periodic check: "" (inputs fine, or no run under way), "stale" (they just went
        stale), "still stale" (the safe command is due again)."""
        if self.plant_finished_ns is not None:
            self._last_check = now
            return ""
        if self._last_check:
            self._not_running += max(0.0, now - self._last_check - self.check_period)
        self._last_check = now
        if now - self.last_sample - self._not_running <= limit or samples == 0:
            return ""
        if not self.stale:
            self.stale = True
            self.stale_count += 1
            return "stale"
        return "still stale"


def _bound(buf: dict[int, Any], size: int) -> None:
    while len(buf) > size:
        buf.pop(next(iter(buf)))

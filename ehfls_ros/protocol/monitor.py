"""The monitor's accounting without ROS: samples missing from a per-sample topic."""

from __future__ import annotations


class StampGaps:
    """Samples missing from one per-sample topic: gaps between consecutive stamps (a reader
    gets a writer's samples in order) and, when sample 0's stamp is known (lockstep: 0),
    the samples before the first one received."""

    def __init__(self, period_ns: int, first_ns: int | None):
        self.period_ns = period_ns
        self.last_ns = None if first_ns is None else first_ns - period_ns
        self.missing = 0

    def seen(self, ns: int) -> None:
        if self.last_ns is not None and 2 * (ns - self.last_ns) > 3 * self.period_ns:
            self.missing += round((ns - self.last_ns) / self.period_ns) - 1
        if self.last_ns is None or ns > self.last_ns:
            self.last_ns = ns

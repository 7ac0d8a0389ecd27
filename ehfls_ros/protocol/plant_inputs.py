"""What the plant takes from its inputs, without ROS: the disturbance cylinder's sample from
its ``disturbance/displacement`` message, and the force reference by stamp."""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..core.disturbance import DisturbanceSample
from ..core.rig import DisturbanceMotion
from ..interface import DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT

REFERENCES_KEPT = 200  # the reference generator's lead is a dozen samples


def disturbance_sample(names: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float], effort: Sequence[float]
                       ) -> DisturbanceSample | str:
    """The true motion (the coupling into the load side) and what the rig's sensors read of
    it (for the error detectors; the true motion when the message has no sensed entry), or
    why the message is ignored."""
    try:
        i = list(names).index(DISTURBANCE_TRUE_JOINT)
        motion = DisturbanceMotion(float(position[i]), float(velocity[i]), float(effort[i]))
    except (ValueError, IndexError):
        return "disturbance/displacement without a true-motion entry; ignored"
    if not (math.isfinite(motion.position) and math.isfinite(motion.velocity)
            and math.isfinite(motion.acceleration)):
        return "non-finite disturbance motion ignored"
    try:
        j = list(names).index(DISTURBANCE_JOINT)
        return DisturbanceSample(motion, float(position[j]), float(velocity[j]),
                                 float(effort[j]))
    except (ValueError, IndexError):
        return DisturbanceSample(motion, motion.position, motion.velocity, motion.acceleration)


class ReferenceBuffer:
    """The force reference by stamp, for the following-error detector (the reference
    generator runs ahead of the plant). Sample k's reference is the one with its stamp, else
    the last one had: one that comes late in realtime (the detector's band and time span
    samples)."""

    def __init__(self, kept: int = REFERENCES_KEPT):
        self._by_stamp: dict[int, float] = {}
        self._kept = kept
        self.value = 0.0  # N, the reference last taken

    def __len__(self) -> int:
        return len(self._by_stamp)

    def add(self, stamp_ns: int, force: float) -> None:
        if not math.isfinite(force):
            return
        refs = self._by_stamp
        refs[stamp_ns] = force
        while len(refs) > self._kept:
            del refs[next(iter(refs))]

    def at(self, stamp_ns: int) -> float:
        refs = self._by_stamp
        while refs:
            first = next(iter(refs))
            if first > stamp_ns:
                break
            self.value = refs.pop(first)
        return self.value

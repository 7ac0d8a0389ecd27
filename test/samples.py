"""A controller input sample for the law tests (SI units, a plausible mid-run state)."""

from __future__ import annotations

from ehfls_ros.core.controllers import ControlSample


def control_sample(**kw: float) -> ControlSample:
    base = dict(t=0.1, force=1200.0, position=1e-4, velocity=0.01, pressure=2e5,
                dist_position=2e-4, dist_velocity=0.005, dist_acceleration=0.3,
                ref=2000.0, ref_d1=3e5, ref_d2=-1e7, ref_d3=-2e9)
    base.update(kw)
    return ControlSample(**base)

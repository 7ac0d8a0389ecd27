"""Servo-valve flow model, eqs. (2), (4), (44)-(48), and A/D, D/A converter models."""

from __future__ import annotations

import math
from typing import Final

from .params import ValveParams


def finite(x: float) -> bool:
    """math.isfinite(x) (inf - inf and NaN - NaN are NaN), as a compiled comparison where
    math.isfinite is a Python call."""
    return x - x == 0.0


def flow_gain(valve: ValveParams) -> float:
    """K_q in m^3/(s V sqrt(Pa)) from the rated-flow calibration (45): Q_r = K_q u_max sqrt(dP_r)."""
    return valve.rated_flow / (valve.max_voltage * math.sqrt(valve.rated_pressure_drop))


def load_flow(u: float, load_pressure: float, supply_pressure: float, kq: float) -> float:
    """Load flow Q_L of eq. (44) for an effective spool input ``u`` (V).

    The square root takes the sign of its argument so that a load pressure beyond the supply
    reverses the flow (physically right) instead of producing NaN.
    """
    if u > 0.0:
        drop = supply_pressure - load_pressure
    elif u < 0.0:
        drop = supply_pressure + load_pressure
    else:
        return 0.0
    root = math.sqrt(drop) if drop >= 0.0 else -math.sqrt(-drop)
    return kq * u * root


def voltage_for_flow(
    flow: float,
    load_pressure: float,
    valve: ValveParams,
    supply_pressure: float,
    min_drop_fraction: float = 0.05,
) -> float:
    """Eq. (48): the voltage that gives load flow ``flow`` at ``load_pressure``, saturated.

    When the available drop P_s - sgn(Q) P_L falls below ``min_drop_fraction`` P_s (the valve
    cannot deliver that flow), the drop is floored there instead of dividing by ~0.
    """
    return flow_voltage(flow, load_pressure, valve.rated_flow, valve.rated_pressure_drop,
                        valve.max_voltage, supply_pressure, min_drop_fraction)


def flow_voltage(flow: float, load_pressure: float, rated_flow: float, rated_drop: float,
                 max_voltage: float, supply_pressure: float,
                 min_drop_fraction: float = 0.05) -> float:
    """:func:`voltage_for_flow` with the valve's ratings as numbers (what a law that runs
    every sample keeps, instead of reading the parameter dataclass)."""
    if flow == 0.0:
        return 0.0
    sign = 1.0 if flow > 0.0 else -1.0
    drop = max(supply_pressure - sign * load_pressure, min_drop_fraction * supply_pressure)
    u = flow / (rated_flow * math.sqrt(drop / rated_drop)) * max_voltage
    return saturate(u, max_voltage)


def saturate(value: float, limit: float) -> float:
    return limit if value > limit else (-limit if value < -limit else value)


def quantize(value: float, full_scale: float, bits: int) -> float:
    """Mid-tread converter over [-full_scale, full_scale] with 2**bits codes, clipped at the
    ends (one reading; a converter read every sample is a :class:`Converter`)."""
    return Converter(full_scale, bits).read(value)


_ROUND: Final = 6755399441055744.0  # 1.5 * 2^52: a double's integers' spacing is 1 there


class Converter:
    """A mid-tread converter, its step and code range worked out once (compiled: the integer
    shifts and the step's division were most of a call, seven a sample). The code is
    floor(value / lsb + 0.5) as an integer-valued float, exact: the value an integer code
    gives, to the bit (test_valve_sensors), clipped to the end codes (also a finite value so
    far beyond them that value / lsb overflows); NaN and inf raise as math.floor does.
    Within the code range (|code| <= 2^31) the floor stays in floats: math.floor makes a
    Python int, and it and its conversion back were half a call compiled."""

    def __init__(self, full_scale: float, bits: int):
        self.lsb = 2.0 * full_scale / (1 << bits)
        self.top = float((1 << (bits - 1)) - 1)
        self.bottom = -float(1 << (bits - 1))

    def read(self, value: float) -> float:
        y = value / self.lsb + 0.5
        top, bottom = self.top, self.bottom
        if bottom <= y <= top:  # floor(y) in floats (|y| < 2^51): y rounded to an integer
            r = (y + _ROUND) - _ROUND  # by adding and taking away 1.5 * 2^52, then one less
            code = r - 1.0 if r > y else r  # where that rounded up
        elif finite(value):  # beyond the range (y may overflow to inf): clipped
            code = top if y > top else bottom
        else:  # NaN and inf raise, as math.floor does
            code = float(math.floor(y))
        return code * self.lsb

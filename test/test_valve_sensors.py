"""Valve conversion (44)-(48), converters and sensor noise statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehfls_ros.core.rig import Dac, DisturbanceMotion, LoadRig, NoiseSource
from ehfls_ros.core.valve import Converter, flow_gain, load_flow, quantize, voltage_for_flow


@pytest.mark.parametrize("u", [-9.7, -3.0, -0.01, 0.02, 1.0, 6.5, 9.99])
@pytest.mark.parametrize("pl", [-6e6, -1e6, 0.0, 2.5e6, 7e6])
def test_flow_to_voltage_round_trip(ideal_rig, u, pl):
    valve, ps = ideal_rig.valve, ideal_rig.load_cylinder.supply_pressure
    q = load_flow(u, pl, ps, flow_gain(valve))
    np.testing.assert_allclose(voltage_for_flow(q, pl, valve, ps), u, rtol=1e-12)


def test_rated_flow_calibration(ideal_rig):
    # eq. (45): full input at the rated drop gives the rated flow
    valve = ideal_rig.valve
    q = load_flow(valve.max_voltage, 0.0, valve.rated_pressure_drop, flow_gain(valve))
    np.testing.assert_allclose(q, 38e-3 / 60, rtol=1e-4)


def test_voltage_saturates_and_survives_a_dead_drop(ideal_rig):
    valve, ps = ideal_rig.valve, ideal_rig.load_cylinder.supply_pressure
    assert voltage_for_flow(1.0, 0.0, valve, ps) == valve.max_voltage
    assert voltage_for_flow(-1.0, 0.0, valve, ps) == -valve.max_voltage
    u = voltage_for_flow(1e-5, ps, valve, ps)  # no drop left: floored, finite
    assert math.isfinite(u) and 0 < u <= valve.max_voltage


def test_reverse_flow_beyond_supply_is_finite(ideal_rig):
    q = load_flow(5.0, 1.2 * 9e6, 9e6, flow_gain(ideal_rig.valve))
    assert math.isfinite(q) and q < 0


def test_quantizer_is_mid_tread_and_clips():
    lsb = 20.0 / 4096
    assert quantize(0.4 * lsb, 10.0, 12) == 0.0
    np.testing.assert_allclose(quantize(0.6 * lsb, 10.0, 12), lsb)
    assert quantize(1e3, 10.0, 12) == 10.0 - lsb
    assert quantize(-1e3, 10.0, 12) == -10.0
    x = np.random.default_rng(0).uniform(-9, 9, 2000)
    err = np.array([quantize(v, 10.0, 12) for v in x]) - x
    assert np.max(np.abs(err)) <= lsb / 2 + 1e-15
    np.testing.assert_allclose(np.std(err), lsb / math.sqrt(12), rtol=0.1)


def _integer_code(value: float, full_scale: float, bits: int) -> float:
    """The converter with an integer code, as the rig's A/D gives it."""
    lsb = 2.0 * full_scale / (1 << bits)
    y = value / lsb + 0.5  # (inf for 1e300 at 32 bits: beyond every code)
    code = math.floor(y) if math.isfinite(y) else (1 << 64 if y > 0 else -(1 << 64))
    code = min(max(code, -(1 << (bits - 1))), (1 << (bits - 1)) - 1)
    return code * lsb


def test_a_converter_reads_what_an_integer_code_gives_to_the_bit():
    rng = np.random.default_rng(1)
    for full_scale, bits in ((10.0, 12), (4e7, 16), (0.05, 18), (1e5, 14), (10.0, 1),
                             (10.0, 32)):  # (1 and 32: the schema's ends)
        conv, lsb = Converter(full_scale, bits), 2.0 * full_scale / (1 << bits)
        ties = (rng.integers(-(1 << bits), 1 << bits, 300) + 0.5) * lsb
        x = np.concatenate([rng.uniform(-2 * full_scale, 2 * full_scale, 3000), ties,
                            np.nextafter(ties, np.inf), np.nextafter(ties, -np.inf),
                            [0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300]]).tolist()  # floats
        want = np.array([_integer_code(v, full_scale, bits) for v in x]).tobytes()
        assert np.array([conv.read(v) for v in x]).tobytes() == want
        assert np.array([quantize(v, full_scale, bits) for v in x]).tobytes() == want
    for bad in (math.nan, math.inf):
        with pytest.raises((ValueError, OverflowError)):
            Converter(10.0, 12).read(bad)


def test_dac_never_passes_nan(real_rig):
    dac = Dac(real_rig)
    assert dac.output(float("nan")) == 0.0
    assert dac.output(float("inf")) == 0.0
    assert dac.output(50.0) <= real_rig.valve.max_voltage


def test_noise_source_is_seeded_standard_normal():
    first, second = NoiseSource([1, 2]), NoiseSource([1, 2])
    a = np.array([first.draw() for _ in range(20000)])
    b = np.array([second.draw() for _ in range(10)])
    np.testing.assert_array_equal(a[:10], b)
    assert abs(a.mean()) < 0.03 and abs(a.std() - 1) < 0.02


def test_noise_is_the_generators_whether_its_blocks_are_kept_or_drawn_anew():
    import ehfls_ros.core.rig as rig_module

    kept_blocks = rig_module.NOISE_KEPT_BLOCKS
    n = (kept_blocks + 1) * rig_module.NOISE_BLOCK + 7  # two blocks past the kept ones
    want = np.random.default_rng([9, 100]).standard_normal(n)
    rig_module._noise_blocks.clear()
    first = NoiseSource([9, 100])
    drawn = np.array([first.draw() for _ in range(n)])
    kept = NoiseSource([9, 100])  # its first NOISE_KEPT_BLOCKS kept now
    assert {k for s, k in rig_module._noise_blocks if s == (9, 100)} == set(range(kept_blocks))
    again = np.array([kept.draw() for _ in range(n)])
    del rig_module._noise_blocks[((9, 100), 2)]  # one block let go: drawn again from the seed
    gap = NoiseSource([9, 100])
    regained = np.array([gap.draw() for _ in range(n)])
    for got in (drawn, again, regained):
        np.testing.assert_array_equal(got, want)


def test_force_sensor_noise_and_quantization_statistics(real_rig):
    rig = LoadRig(real_rig, seed=4)
    still = DisturbanceMotion(0.0, 0.0, 0.0)
    rig.reset(still, force=1234.0)
    samples = np.array([rig.measure().force for _ in range(20000)])
    ch = real_rig.sensors.force
    assert np.all(np.abs(np.round(samples / ch.lsb) * ch.lsb - samples) < 1e-9)  # on the grid
    np.testing.assert_allclose(samples.mean(), 1234.0, atol=0.1)
    expected = math.sqrt(ch.noise_std**2 + ch.lsb**2 / 12)
    np.testing.assert_allclose(samples.std(), expected, rtol=0.05)

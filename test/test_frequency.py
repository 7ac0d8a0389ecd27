"""The frequency response (core/frequency.py, `ehfls frequency-response`): the fitter, the
figures, the chirp, the CLI's input checks, and the measured response of a proportional loop
on the ideal preset against the linearised model built here, independently of the simulator,
from the equations of docs/model.md (derivation: docs/frequency.md)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.signal as sg

from ehfls_ros import cli, experiments
from ehfls_ros.cli.frequency import SETTINGS
from ehfls_ros.core import frequency as fr
from ehfls_ros.core.disturbance import DisturbanceProfileParams

KP = 1e-5  # V/N: a proportional loop the 52 Hz load mode leaves stable (ZOH-closed, |z| < 0.994)


def p_law(gains):
    """pid_vf as a pure proportional law: u = kp (r - F) (no integral, derivative or
    feedforward term; the output far from the 10 V saturation)."""
    return gains.with_gains("pid_vf", kp=KP, ki=0.0, kd=0.0, kvf=0.0, krf=0.0)


def with_spool(rig, on):
    return dataclasses.replace(rig, effects=dataclasses.replace(rig.effects, spool_dynamics=on))


# -- the linearised model, from the equations ------------------------------------------------
def linear_model(rig, spool):
    """State space of the load side linearised at rest (P_L = 0, s = 0), x_ex = 0:
    state [x, v, P_L] (+ [s, s_dot] with the spool), input u (V), disturbance x_ex (m), output
    F = k_f (x + x_ex). At null the flow is Q = K_q sqrt(P_s) s: dQ/dP_L = 0 there."""
    c = rig.load_cylinder
    m, b, a, kf = c.moving_mass, c.viscous_damping, c.piston_area, rig.sensor_stiffness
    hyd = 4.0 * c.bulk_modulus / c.total_volume
    v = rig.valve
    kq = v.rated_flow / (v.max_voltage * math.sqrt(v.rated_pressure_drop)) * math.sqrt(
        c.supply_pressure)
    wn, zeta = 2 * math.pi * v.spool_natural_frequency, v.spool_damping_ratio
    n = 5 if spool else 3
    am, bu, be, cm = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((n, 1)), np.zeros((1, n))
    am[0, 1] = 1.0
    am[1, :3] = (-kf / m, -b / m, a / m)
    be[1, 0] = -kf / m
    am[2, 1:3] = (-hyd * a, -hyd * c.leakage_coefficient)
    if spool:
        am[2, 3] = hyd * kq
        am[3, 4] = 1.0
        am[4, 3:5] = (-wn * wn, -2 * zeta * wn)
        bu[4, 0] = wn * wn
    else:
        bu[2, 0] = hyd * kq
    cm[0, 0] = kf
    return am, bu, be, cm, kf


def model_tracking(rig, spool, freqs):
    """F_k / r_k of u_k = kp (r_k - F_k) held by the D/A: the plant discretised with a zero-order
    hold (scipy.signal.cont2discrete), the loop closed in discrete time."""
    am, bu, _, cm, _ = linear_model(rig, spool)
    dt = rig.integration.sample_time
    phi, gam, _, _, _ = sg.cont2discrete((am, bu, cm, np.zeros((1, 1))), dt, method="zoh")
    eye = np.eye(len(am))
    out = []
    for f in freqs:
        z = np.exp(2j * math.pi * f * dt)
        out.append((cm @ np.linalg.solve(z * eye - phi + KP * gam @ cm, KP * gam))[0, 0])
    return np.array(out)


def model_disturbance(rig, spool, freqs):
    """F_k / x_ex,k with r = 0 and x_ex(t) = X e^(j w t) continuous (not held): over a
    sample it adds (j w I - A)^-1 (z I - Phi) B_e X e^(j w t_k) to the state."""
    am, bu, be, cm, kf = linear_model(rig, spool)
    dt = rig.integration.sample_time
    phi, gam, _, _, _ = sg.cont2discrete((am, bu, cm, np.zeros((1, 1))), dt, method="zoh")
    eye = np.eye(len(am))
    out = []
    for f in freqs:
        w = 2 * math.pi * f
        z = np.exp(1j * w * dt)
        ge = np.linalg.solve(1j * w * eye - am, (z * eye - phi) @ be)
        x = np.linalg.solve(z * eye - phi + KP * gam @ cm, ge - KP * kf * gam)
        out.append((cm @ x)[0, 0] + kf)
    return np.array(out)


def errors(points, model):
    db = max(abs(p.gain_db - 20 * math.log10(abs(h))) for p, h in zip(points, model))
    deg = max(abs(math.degrees(np.angle(np.exp(1j * math.radians(p.phase_deg)) / h)))
              for p, h in zip(points, model))
    return db, deg


VALIDATION = fr.ResponseSettings(f_min=1.0, f_max=100.0, points=9, amplitude=500.0,
                                 disturbance_amplitude=1e-4, settle=1.0, measure=0.5)


@pytest.mark.parametrize("spool", [False, True], ids=["ideal", "ideal+spool"])
def test_the_measured_response_of_a_proportional_loop_is_the_linearised_models(
        ideal_rig, gains, spool):
    """Sine dwell, 1-100 Hz, against the ZOH-discretised linear model: within 1 dB and 5 deg
    (measured here: tracking 0.02 dB, 0.1 deg; disturbance 0.07 dB, 0.9 deg)."""
    rig = with_spool(ideal_rig, spool)
    for mode, model in (("tracking", model_tracking), ("disturbance", model_disturbance)):
        res = fr.sine_dwell("pid_vf", rig, p_law(gains), rig, VALIDATION, mode)
        freqs = [p.frequency for p in res.points]
        db, deg = errors(res.points, model(rig, spool, freqs))
        assert db < 1.0 and deg < 5.0, (mode, db, deg)
        assert db < 0.2 and deg < 2.0, (mode, db, deg)  # what it is, with a margin
        assert not any(p.interlock for p in res.points)


def test_the_chirp_h1_agrees_with_the_dwell_where_coherent(ideal_rig, gains):
    grid = (2.0, 5.0, 10.0, 20.0, 40.0, 80.0)  # on the chirp's 0.25 Hz grid
    settings = dataclasses.replace(VALIDATION, frequencies=grid, f_max=100.0, sweep=4.0,
                                   sweeps=2)
    dwell = fr.sine_dwell("pid_vf", ideal_rig, p_law(gains), ideal_rig, settings)
    chirp = fr.chirp_response("pid_vf", ideal_rig, p_law(gains), ideal_rig, settings)
    assert chirp.f_max == pytest.approx(100.0) and chirp.sweep == pytest.approx(4.0)
    f = np.asarray(chirp.frequency)
    compared = 0
    for p in dwell.points:
        i = int(np.argmin(abs(f - p.frequency)))
        assert f[i] == pytest.approx(p.frequency)
        if chirp.coherence[i] > fr.COHERENT:
            compared += 1
            assert chirp.gain_db[i] == pytest.approx(p.gain_db, abs=1.0)
            assert (chirp.phase_deg[i] - p.phase_deg + 180) % 360 - 180 == pytest.approx(0, abs=5)
    assert compared == len(grid)


def test_the_stepped_run_measures_what_a_run_per_frequency_does_on_a_linear_loop(ideal_rig, gains):
    """One run dwelling at each frequency in turn (the graph's experiment) against a run of
    its own per frequency: the first dwell is that run to the bit (both from rest); the
    later ones start from the dwell before and are within 0.01 dB and 0.05 deg (measured on
    the 9-point grid: 0.0013 dB, 0.004 deg)."""
    settings = dataclasses.replace(VALIDATION, frequencies=(2.0, 10.0, 31.6, 100.0))
    plan = fr.stepped_plan(settings, ideal_rig.integration.sample_time)
    assert plan.starts[0] == 0.0 and plan.cycles == tuple(
        s + p for s, p in zip(plan.settle, plan.periods))
    np.testing.assert_allclose(np.diff(plan.starts), np.array(plan.cycles) / plan.frequencies)
    for mode in fr.MODES:
        apart = fr.sine_dwell("pid_vf", ideal_rig, p_law(gains), ideal_rig, settings, mode)
        stepped = fr.stepped_dwell("pid_vf", ideal_rig, p_law(gains), ideal_rig, settings, mode)
        assert stepped.points[0] == apart.points[0]
        for a, b in zip(apart.points, stepped.points):
            assert abs(a.gain_db - b.gain_db) < 0.01 and abs(a.phase_deg - b.phase_deg) < 0.05
        # the load cell reads the true force on the ideal preset (no noise, no A/D)
        cell = fr.stepped_dwell("pid_vf", ideal_rig, p_law(gains), ideal_rig, settings, mode,
                                output="load cell")
        assert [p.gain for p in cell.points] == [p.gain for p in stepped.points]
        assert cell.output == "load cell" and stepped.output == "true"


# -- the fitter and the figures --------------------------------------------------------------
def test_the_fitter_recovers_a_known_sinusoid():
    dt, f = 1e-3, 7.3  # 137 samples a period, not whole
    periods = 8
    t = np.arange(round(periods / f / dt)) * dt + 0.25
    x = 3.0 * np.sin(2 * np.pi * f * t + 0.2) + 1.0
    y = 6.0 * np.sin(2 * np.pi * f * t + 0.2 - 0.5) - 4.0
    p = fr.dwell_point(t, x, y, f, periods, 8)
    assert p.gain == pytest.approx(2.0, rel=1e-3)
    assert p.phase_deg == pytest.approx(math.degrees(-0.5), abs=0.05)
    assert p.input_amplitude == pytest.approx(3.0, rel=1e-3)
    # with noise: the standard error covers the error
    rng = np.random.default_rng(1)
    noisy = y + rng.normal(0.0, 0.5, y.size)
    q = fr.dwell_point(t, x, noisy, f, periods, 8)
    assert abs(q.gain - 2.0) < 4 * q.gain_se and q.gain_se > 0
    assert abs(q.phase_deg - math.degrees(-0.5)) < 4 * q.phase_se_deg


def test_the_figures_of_first_and_second_order_responses_are_the_analytic_ones():
    tau = 1.0 / (2 * math.pi * 20.0)
    f = np.geomspace(0.5, 500.0, 60)
    h = 1.0 / (1.0 + 2j * np.pi * f * tau)
    figs = fr.figures(f, abs(h), np.degrees(np.angle(h)))
    assert figs.bandwidth.value == pytest.approx(20.0, rel=0.01)  # 1 / (2 pi tau)
    assert figs.phase_90.value is None and "not reached" in figs.phase_90.note
    # phase 10 deg at w tau = tan(10 deg) (the gain is 0.985 there, inside 10 %)
    assert figs.double_ten.value == pytest.approx(
        math.tan(math.radians(10.0)) / (2 * math.pi * tau), rel=0.01)
    wn, zeta = 30.0, 0.3
    s = 1j * f / wn
    h2 = 1.0 / (s * s + 2 * zeta * s + 1.0)
    assert fr.figures(f, abs(h2), np.degrees(np.angle(h2))).phase_90.value == pytest.approx(
        wn, rel=0.01)


def test_a_figure_outside_the_measured_range_is_none_and_says_so():
    f = np.geomspace(10.0, 100.0, 5)
    low = fr.figures(f, np.full(5, 0.5), np.full(5, -100.0))
    assert low.bandwidth.value is None and "below the measured range" in low.bandwidth.note
    assert "not met at the lowest frequency" in low.double_ten.note
    flat = fr.figures(f, np.ones(5), np.zeros(5))
    assert flat.bandwidth.value is None and "not reached up to 100 Hz" in flat.bandwidth.note
    assert "met over the whole range" in flat.double_ten.note


def test_a_point_an_interlock_stopped_is_left_out_of_the_figures():
    ok = fr.dwell_point(np.arange(1000) * 1e-3, np.sin(2 * np.pi * 4 * np.arange(1000) * 1e-3),
                        np.sin(2 * np.pi * 4 * np.arange(1000) * 1e-3), 4.0, 4, 4)
    stopped = dataclasses.replace(ok, frequency=8.0, gain=0.1, interlock="force",
                                  interlock_time=0.02)
    figs = fr.DwellResponse("x", "tracking", "N/N", (ok, stopped)).figures()
    assert figs.bandwidth.value is None and "force interlock" in figs.bandwidth.note


def test_the_simulator_reports_the_interlock_that_stopped_a_run(real_rig, gains):
    """0.5 mm at 100 Hz of the disturbance cylinder: the load side's mass cannot follow, the
    force passes the 18 kN limit within milliseconds and the interlock stops the valve."""
    from ehfls_ros.core.config import ExperimentParams
    from ehfls_ros.core.reference import ReferenceParams
    from ehfls_ros.core.simulator import simulate

    exp = ExperimentParams(duration=0.1, settle_time=0.05,
                           reference=ReferenceParams(kind="sine", amplitude=0.0))
    res = simulate("pid_vf", "none", real_rig, gains, exp, profile=DisturbanceProfileParams(
        scenario="sine", amplitude=5e-4, sine_frequency=100.0))
    assert res.latched == "force" and 0 < res.latched_sample < 20
    calm = simulate("pid_vf", "none", real_rig, gains, exp, profile=DisturbanceProfileParams(
        scenario="sine", amplitude=1e-4, sine_frequency=5.0))
    assert calm.latched == "" and calm.latched_sample == -1
    x = calm.trace["dist_position_true"]  # the cylinder's servo follows 5 Hz
    assert x == pytest.approx(1e-4 * np.sin(2 * np.pi * 5.0 * calm.trace["t"]), abs=1e-5)


# -- the command -------------------------------------------------------------------------------
def test_the_commands_options_set_the_settings_fields_and_default_to_theirs():
    import dataclasses

    fields = {f.name for f in dataclasses.fields(fr.ResponseSettings)}
    assert set(SETTINGS) == fields - {"frequencies"}
    args = cli.build_parser().parse_args(["frequency-response", "--algorithm", "pid_vf"])
    assert args.frequencies is None
    assert fr.ResponseSettings(**{k: getattr(args, k) for k in SETTINGS}) == fr.ResponseSettings()


@pytest.mark.parametrize("argv, says", [
    (["--f-max", "500"], "Nyquist"),
    (["--frequencies", "10", "600"], "Nyquist"),
    (["--amplitude", "-5"], "--amplitude must be > 0 N"),
    (["--disturbance", "--disturbance-amplitude", "0"], "--disturbance-amplitude must be > 0"),
    (["--f-min", "50", "--f-max", "10"], "--f-min (50 Hz) must be below f_max"),
    (["--algorithm", "no_such_law"], "no_such_law"),
    (["--json", "{file}/such.json"], "cannot create it in"),
    (["--plot", "/"], "is a directory"),
    (["--chirp", "--disturbance"], "--chirp estimates the tracking response"),
    (["--chirp", "--f-max", "499.9", "--sweep", "1.3"], "the chirp, made whole cycles"),
    (["--graph", "--stepped"], "give one of them"),
    (["--graph", "--chirp"], "leave out --graph and --stepped"),
    (["--stepped", "--out", "x"], "--out is where --graph puts"),
    (["--graph", "--out", "{file}/x"], "--out {file}/x: cannot create it"),
    (["--graph", "--frequencies", "10", "600"], "Nyquist"),
])
def test_bad_input_is_one_line_and_nothing_runs(monkeypatch, capsys, tmp_path, argv, says):
    def must_not_run(*_a, **_k):
        raise AssertionError("ran")

    (tmp_path / "a_file").write_text("")
    argv = [a.replace("{file}", str(tmp_path / "a_file")) for a in argv]
    monkeypatch.setattr(fr, "sine_dwell", must_not_run)
    monkeypatch.setattr(fr, "chirp_response", must_not_run)
    monkeypatch.setattr(fr, "stepped_dwell", must_not_run)
    monkeypatch.setattr(experiments, "graph_response", must_not_run)
    if "--algorithm" not in argv:
        argv = ["--algorithm", "pid_vf", *argv]
    assert cli.main(["frequency-response", *argv]) == 2
    err = capsys.readouterr().err.strip()
    says = says.replace("{file}", str(tmp_path / "a_file"))
    assert len(err.splitlines()) == 1 and says in err, err
    assert err.startswith("ehfls frequency-response: ")


def test_the_command_prints_the_table_and_writes_json_and_a_bode_plot(tmp_path, capsys):
    out, png = tmp_path / "fr.json", tmp_path / "sub" / "bode.png"
    argv = ["frequency-response", "--algorithm", "pid_vf", "--preset", "ideal", "--frequencies",
            "5", "40", "--settle", "0.5", "--measure", "0.2", "--chirp", "--f-max", "50",
            "--sweep", "1", "--sweeps", "1", "--json", str(out), "--plot", str(png)]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "PID + VF: true force / reference" in text and "-3 dB bandwidth:" in text
    data = json.loads(out.read_text())
    (law,) = data["laws"]
    assert [p["frequency"] for p in law["dwell"]] == [5.0, 40.0]
    assert set(law["figures"]) == {"bandwidth_hz", "phase_90_hz", "double_ten_hz"}
    assert len(law["chirp"]["coherence"]) == len(law["chirp"]["frequency"]) > 10
    assert data["rigs"]["plant_model"] == "paper" and png.stat().st_size > 10_000


def test_stepped_prints_the_load_cells_response_and_says_so(tmp_path, capsys):
    out = tmp_path / "fr.json"
    argv = ["frequency-response", "--algorithm", "pid_vf", "--preset", "ideal", "--stepped",
            "--frequencies", "5", "40", "--settle", "0.5", "--measure", "0.2", "--json",
            str(out)]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "in turn in one run of 2.102 s" in text and "the bag has no true force" in text
    assert "PID + VF: load cell force / reference" in text
    data = json.loads(out.read_text())
    assert data["run"] == "stepped" and data["laws"][0]["output"] == "load cell"

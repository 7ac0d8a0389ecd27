"""`ehfls frequency-response --graph`: the stepped-sine dwell run through the real ROS graph in
lockstep, recorded to a bag and fitted from it, against the same stepped run offline
(core/frequency.stepped_dwell): the recorded signals and the fitted response to the bit."""

from __future__ import annotations

import numpy as np

from ehfls_ros.bag import aligned, read_signals
from ehfls_ros.core import frequency as fr
from ehfls_ros.core.config import ExperimentParams
from ehfls_ros.core.mismatch import load_rigs
from ehfls_ros.core.simulator import simulate
from ehfls_ros.experiments import graph_response

from .rosutil import ros_domain

# three dwell frequencies in turn, 1.8 s of experiment
SHORT = fr.ResponseSettings(frequencies=(5.0, 20.0, 50.0), settle=0.2, measure=0.2, blocks=2)


def test_the_graphs_stepped_dwell_is_the_offline_one_to_the_bit(tmp_path, gains):
    with ros_domain(187):
        graph, bag = graph_response("nafbc", SHORT, "tracking", tmp_path)
    rigs = load_rigs("rig", None, None, "nominal", None)
    dt = rigs.truth.integration.sample_time
    plan = fr.stepped_plan(SHORT, dt)
    sig = read_signals(bag)
    assert sig.config["reference"]["kind"] == "stepped_sine"
    assert tuple(sig.config["reference"]["stepped_periods"]) == plan.cycles == (5, 8, 20)
    # the recorded signals are the offline run's
    reference, profile = fr.stepped_excitation(SHORT, plan, "tracking")
    off = simulate("nafbc", "none", rigs.truth, gains,
                   ExperimentParams(duration=plan.duration, settle_time=0.2, reference=reference),
                   SHORT.seed, model=rigs.model, profile=profile).trace
    stamps, idx = aligned(sig, "reference", "force", "valve_command")
    assert stamps.size == off["t"].size == round(plan.duration / dt)
    for topic, key in (("reference", "reference"), ("force", "force"),
                       ("valve_command", "command")):
        np.testing.assert_array_equal(sig.values[topic]["value"][idx[topic]], off[key])
    # and so the fitted response: the load cell's force, to the bit
    offline = fr.stepped_dwell("nafbc", rigs.truth, gains, rigs.model, SHORT, "tracking",
                               output="load cell")
    assert graph.output == offline.output == "load cell"
    for g, o in zip(graph.points, offline.points, strict=True):
        assert (g.frequency, g.gain, g.phase_deg, g.gain_se, g.phase_se_deg, g.distortion,
                g.saturation) == (o.frequency, o.gain, o.phase_deg, o.gain_se,
                                  o.phase_se_deg, o.distortion, o.saturation)
        assert not g.interlock and not o.interlock
    assert graph.figures() == offline.figures()
    # the true force, which the bag does not have, differs by the load cell's noise only
    true = fr.stepped_dwell("nafbc", rigs.truth, gains, rigs.model, SHORT, "tracking")
    for g, t in zip(graph.points, true.points):
        assert abs(g.gain_db - t.gain_db) < 0.05 and abs(g.phase_deg - t.phase_deg) < 0.5

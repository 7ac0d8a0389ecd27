"""A stray writer on a sensor topic (a small rclpy node started by mistake) publishes NaN on
/ehfls/force with the stamps of the current samples: every reader keeps the plant's samples,
reports the second writer on status, and the bag's force stream has one message per sample.
Real processes over DDS, each test in its own domain."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ehfls_ros.bag import read_signals
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate
from ehfls_ros.interface import PLANT_OUTPUTS
from ehfls_ros.launch.topology import expected_readers, groups

from .rosutil import Background, machine_overloaded, opts, ros_domain, wait_for_recording
from .test_sched import fifo_permitted

ROOT = Path(__file__).resolve().parents[1]

STRAY = """
import math, sys, time, rclpy
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = rclpy.create_node("stray", namespace="/ehfls")
pub = node.create_publisher(WrenchStamped, "force", 200)
sent = 0
def echo(msg):
    global sent
    if math.isnan(msg.wrench.force.x):
        return  # its own echo
    msg.wrench.force.x = math.nan
    pub.publish(msg)
    sent += 1
sub = node.create_subscription(WrenchStamped, "force", echo, 200)
print("ready", flush=True)
deadline = time.monotonic() + 60.0  # matched first (a normal-priority process, starting)
while sub.get_publisher_count() < 2 and time.monotonic() < deadline:  # itself and the plant
    time.sleep(0.01)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end and sub.get_publisher_count() >= 2:  # to the plant's end
    rclpy.spin_once(node, timeout_sec=0.01)
print(sent)
node.destroy_node()
rclpy.try_shutdown()
"""


def _start_stray(domain: int, seconds: float, realtime: bool = False) -> subprocess.Popen:
    """The stray writer, echoing for ``seconds`` once matched with the plant or until the
    plant's writer is gone; ``realtime``: at the rig's SCHED_FIFO priority where permitted,
    or the rig's real-time processes on two cores leave a normal-priority echo of 1 kHz too
    little CPU to write at all. Returns once its node is up."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.pop("PYTHONPATH", None)
    prefix = ["chrt", "-f", "50"] if realtime and fifo_permitted() else []
    proc = subprocess.Popen([*prefix, sys.executable, "-c", STRAY, str(seconds)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready", proc.stderr
    return proc


def _sent(proc: subprocess.Popen) -> int:
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return int(out.split()[-1])


def _stray(domain: int, seconds: float, realtime: bool = False) -> int:
    return _sent(_start_stray(domain, seconds, realtime))


def _writers_in_bag(sig) -> list[dict[str, str]]:
    """The readers' <node>/writers diagnostics recorded in the bag (the recorder's own
    among them) that report rejected force messages."""
    return [values for _topic, values, _message in sig.status
            if int(values.get("force.rejected", "0")) > 0]


def test_a_stray_force_writer_in_lockstep_leaves_the_run_exactly_the_offline_one(tmp_path):
    """Lockstep is deterministic: with the stray's messages rejected by every reader, the
    run is the offline simulation, sample for sample."""
    bag = tmp_path / "bag"
    with ros_domain(194):
        # up before the rig: a lockstep run may be over in a second, and the stray echoes
        # from the plant's first sample to its last
        stray = _start_stray(194, 600.0)
        # and the plant holds sample 0 until the stray's reader of force is matched too, by
        # when the readers have found the stray's writer
        sensors = [sum(expected_readers(t, groups("per-node", recorder=True)))
                   for t in PLANT_OUTPUTS]
        sensors[PLANT_OUTPUTS.index("force")] += 1
        run = Background(opts(tmp_path, clock="lockstep", duration=6.0, algorithm="pid_vf",
                              bag=str(bag), processes="per-node",
                              extra={"plant_sim": {"expected_subscribers": sensors}}))
        res = run.join()
        sent = _sent(stray)
    assert sent > 100, sent  # the stray did write
    off = simulate("pid_vf", "random", load_rig("rig"), load_controllers(),
                   load_experiment().with_duration(6.0), 0)
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    assert res.summary["metrics"] == off.metrics.as_dict()
    record = np.load(res.out_dir / "metrics.record.npz")
    np.testing.assert_array_equal(record["force"], off.trace["force"])
    sig = read_signals(bag)
    assert sig.stamps["force"].size == 6000 and sig.counts["force"] == 6000, sig.counts
    assert np.all(np.isfinite(sig.values["force"]["value"]))
    assert not sig.duplicates
    reported = _writers_in_bag(sig)
    assert reported and any("/ehfls/stray" in v.get("force.writers", "") for v in reported)
    # rejected by stamp, or first as not finite (the monitor checks values first), by each
    # reader that had matched the stray's writer before the run was over (a lockstep run
    # can be over in a second, before the last of them has): at least the recorder's
    took = {}
    for who in ("metrics.summary.json", "controller.stats.json", "bag_recorder.stats.json"):
        found = json.loads((res.out_dir / who).read_text())["writers"].get("force")
        if found is not None:
            assert "/ehfls/stray" in found["seen_writers"], (who, found)
            took[who] = found["rejected"] + found["nonfinite"]
    assert took.get("bag_recorder.stats.json", 0) > 0, took


def test_a_stray_force_writer_in_realtime_is_reported_and_mixes_nothing_in(tmp_path):
    """The issue's scenario, 4 s of a 16 s realtime run."""
    bag = tmp_path / "bag"
    with ros_domain(195):
        run = Background(opts(tmp_path, clock="realtime", duration=16.0, algorithm="pid_vf",
                              bag=str(bag), processes="composed"))
        wait_for_recording(bag, 60.0)
        sent = _stray(195, 4.0, realtime=True)
        res = run.join()
    assert sent > 100, sent
    m = res.summary["metrics"]
    assert np.isfinite(m["rmse"]) and np.isfinite(m["peak_error"]), m
    sig = read_signals(bag)
    stamps = sig.stamps["force"]
    assert sig.counts["force"] == stamps.size == np.unique(stamps).size  # one per sample
    # the bag's own evaluation leaves out what is not a measurement
    from ehfls_ros.experiments import evaluate_bag

    ev = evaluate_bag(bag)
    assert np.isfinite(ev.metrics.rmse)
    # the readers see the stray in the graph and say so on status, in the bag
    assert any("/ehfls/stray" in v.get("force.writers", "") for _, v, _ in sig.status)
    # the controller sees the stray writer in the graph too; composed with the plant, it takes
    # the plant's force within the process, and no stray message reaches it (the lockstep
    # test above has the per-node layout, where the controller rejects them)
    found = json.loads((res.out_dir / "controller.stats.json").read_text())["writers"]
    assert "/ehfls/stray" in found["force"]["seen_writers"]
    assert found["force"]["rejected"] + found["force"]["nonfinite"] == 0, (found, sent)
    if why := machine_overloaded(res):
        # a reader's queue that overflowed has the plant's sample sent again, after the
        # stray's copy of it: then the stray's is the first of its stamp (docs/safety.md);
        # and the host's readers, at normal priority beside the rig and the stray at
        # SCHED_FIFO 50, may have taken none of the stray's messages
        pytest.skip(why)
    assert _writers_in_bag(sig), "no reader reported the second writer's messages in the bag"
    assert np.all(np.isfinite(sig.values["force"]["value"])) and ev.nonfinite == 0

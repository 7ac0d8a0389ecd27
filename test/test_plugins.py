"""Controller laws as plugins (core/laws.py): the example package examples/ehfls_smc, installed
by the test command (scripts/bootstrap.sh), runs through every path a built-in law does;
broken plugins are named in one line and take nothing else down."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ehfls_ros.core import laws
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.errors import ControllerError
from ehfls_ros.core.simulator import simulate

from .rosutil import LONG_LOCKSTEP_S, Background, opts, ros_domain, stop_rig, wait_for_sample

ROOT = Path(__file__).resolve().parents[1]
SMC = "sliding_mode"


def _cli(*args, env=None, timeout=300):
    e = dict(os.environ if env is None else env)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "ehfls_ros", *args], capture_output=True,
                          text=True, env=e, timeout=timeout)


def test_the_builtin_laws_and_the_example_register_through_entry_points():
    found = laws.discover()
    assert list(found)[:4] == ["pid_vf", "backstepping", "abc", "nafbc"]
    assert found["nafbc"].package.startswith("ehfls-ros ")
    assert found[SMC].package.startswith("ehfls-smc "), found[SMC]
    assert all(i.spec is not None for i in found.values())
    out = _cli("controllers")
    assert out.returncode == 0, out.stderr
    lines = {ln.split()[0]: ln for ln in out.stdout.splitlines()}
    assert {"pid_vf", "backstepping", "abc", "nafbc", SMC} <= set(lines)
    assert "ehfls-smc 0.1.0" in lines[SMC] and "boundary layer" in lines[SMC]


def test_the_example_runs_offline_from_the_command_line(tmp_path):
    out = _cli("sim", "--algorithm", SMC, "--scenario", "step", "--duration", "2",
               "--json", str(tmp_path / "s.json"))
    assert out.returncode == 0, out.stderr
    run = json.loads((tmp_path / "s.json").read_text())["runs"][0]
    assert run["algorithm"] == SMC and 0 < run["rmse"] < 3000
    out = _cli("sim", "--all", "--algorithms", "pid_vf", SMC, "--duration", "1")
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("SMC") == 2 and out.stdout.count("PID + VF") == 2


def test_the_example_is_tuned_by_the_common_procedure(tmp_path):
    out = _cli("tune", SMC, "--budget", "130", "--duration", "0.5", "--jobs", "1",
               "--out", str(tmp_path / "g.yaml"), "--report", str(tmp_path / "r.json"))
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "r.json").read_text())["results"][0]
    assert result["algorithm"] == SMC and result["evaluations"] == 130
    assert result["best_objective"] <= result["start_objective"]
    tuned = load_controllers(tmp_path / "g.yaml")
    assert set(tuned.by_law) == {"pid_vf", "backstepping", "abc", "nafbc", SMC}
    assert tuned.gains(SMC).lam == pytest.approx(result["best_gains"]["lam"])


def test_the_example_in_lockstep_is_its_offline_run_and_resim_takes_it(tmp_path):
    with ros_domain(171):
        res = Background(opts(tmp_path, algorithm=SMC, scenario="step", seed=3, duration=1.5,
                              bag=str(tmp_path / "bag"))).join()
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    rec = np.load(res.out_dir / "metrics.record.npz")
    exp = load_experiment().with_duration(1.5)
    off = simulate(SMC, "step", load_rig("rig"), load_controllers(), exp, 3)
    np.testing.assert_array_equal(rec["command"], off.trace["command"])
    np.testing.assert_array_equal(rec["force"], off.trace["force"])
    out = _cli("resim", str(tmp_path / "bag"), "--algorithm", SMC)
    assert out.returncode == 0 and "resim    sliding_mode" in out.stdout, out.stderr
    rep = _cli("reproduce", "--out", str(tmp_path / "rep"), "--duration", "1.0",
               "--algorithms", SMC, "--no-frequency-response",
               env={**os.environ, "ROS_DOMAIN_ID": "172"})
    assert rep.returncode == 0, rep.stderr
    runs = json.loads((tmp_path / "rep" / "results.json").read_text())["runs"]
    assert [(r["algorithm"], r["scenario"]) for r in runs] == [(SMC, "random"), (SMC, "step")]
    assert "| SMC |" in (tmp_path / "rep" / "report.md").read_text()


def test_the_example_is_swapped_in_at_run_time_with_its_gains_as_parameters(tmp_path):
    from ehfls_ros.tools import GraphClient

    with ros_domain(173):
        run = Background(opts(tmp_path, algorithm="backstepping", duration=LONG_LOCKSTEP_S,
                              scenario="random"))
        try:  # ended by the test a second after the swap
            with GraphClient() as g:
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:
                    try:
                        g.param_get("/ehfls/controller", "algorithm")
                        break
                    except Exception:
                        time.sleep(0.3)
                assert g.echo("/ehfls/valve_command", 1, timeout=30.0)
                assert g.param_get("/ehfls/controller", f"{SMC}.lam") == 150.0
                ok, reason = g.param_set("/ehfls/controller", f"{SMC}.phi", -1.0)
                assert not ok and f"{SMC}.phi" in reason, reason
                ok, reason = g.param_set("/ehfls/controller", f"{SMC}.lam", 120.0)
                assert ok, reason
                ok, reason = g.param_set("/ehfls/controller", "algorithm", SMC)
                assert ok, reason
            wait_for_sample(1000, within=60.0, after_now=True)
        finally:
            stop_rig(tmp_path)
        res = run.join()
    assert [a for _, a in res.summary["switches"]] == ["backstepping", SMC]
    rec = np.load(res.out_dir / "metrics.record.npz")
    t_swap = next(t for t, a in res.summary["switches"] if a == SMC)
    k = int(np.searchsorted(rec["t"], t_swap))
    jump = abs(rec["command"][k] - rec["command"][k - 1])
    assert jump < 0.5, f"bump of {jump:.3f} V at the swap"
    assert np.isfinite(res.summary["metrics"]["rmse"]) and res.summary["lost_samples"] == 0


BROKEN = {
    "imports_badly": ("does not import", "import nonexistent_module_xyz\n"),
    "not_a_spec": ("is not a LawSpec", "LAW = object()\n"),
    "bad_gains": ("default gains do not validate", textwrap.dedent("""
        from dataclasses import dataclass
        from ehfls_ros.core.laws import LawSpec
        from ehfls_ros.core.schema import param, validate_fields

        @dataclass(frozen=True)
        class G:
            k: float = param(-1.0, "1/s", "a gain", 0.0, 10.0)
            def __post_init__(self):
                validate_fields(self)

        LAW = LawSpec("bad_gains", G, lambda rig, g: None, "gains out of range")
        """)),
    "no_update": ("has no update() method", textwrap.dedent("""
        from dataclasses import dataclass
        from ehfls_ros.core.laws import LawSpec
        from ehfls_ros.core.schema import param

        @dataclass(frozen=True)
        class G:
            k: float = param(1.0, "1/s", "a gain", 0.0, 10.0)

        class L:
            algorithm = "no_update"
            def activate(self, sample, previous_command):
                pass

        LAW = LawSpec("no_update", G, lambda rig, g: L(), "no update method")
        """)),
    "nan_output": ("non-finite command", textwrap.dedent("""
        from dataclasses import dataclass
        from ehfls_ros.core.laws import LawSpec
        from ehfls_ros.core.schema import param

        @dataclass(frozen=True)
        class G:
            k: float = param(1.0, "1/s", "a gain", 0.0, 10.0)

        class L:
            algorithm = "nan_output"
            def activate(self, sample, previous_command):
                pass
            def update(self, sample):
                return float("nan")

        LAW = LawSpec("nan_output", G, lambda rig, g: L(), "returns NaN")
        """)),
}


@pytest.fixture(scope="module")
def broken_plugins(tmp_path_factory):
    """A distribution on the path whose entry points are broken in every way a plugin can be."""
    site = tmp_path_factory.mktemp("site")
    dist = site / "broken_laws-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-laws\nVersion: 0.1\n")
    lines = ["[ehfls_ros.controllers]"]
    for name, (_, source) in BROKEN.items():
        (site / f"broken_{name}.py").write_text(source)
        lines.append(f"{name} = broken_{name}:LAW")
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return {**os.environ, "PYTHONPATH": str(site)}


def test_broken_plugins_are_listed_with_their_reason_and_the_others_still_work(broken_plugins):
    out = _cli("controllers", env=broken_plugins)
    assert out.returncode == 0, out.stderr
    lines = {ln.split()[0]: ln for ln in out.stdout.splitlines()}
    for name in ("imports_badly", "not_a_spec", "bad_gains"):
        assert "BROKEN" in lines[name] and BROKEN[name][0] in lines[name], lines[name]
    assert "BROKEN" not in lines["nafbc"] and "BROKEN" not in lines[SMC]
    ok = _cli("sim", "--algorithm", "nafbc", "--duration", "1", env=broken_plugins)
    assert ok.returncode == 0, ok.stderr


@pytest.mark.parametrize("name", list(BROKEN))
def test_a_broken_plugin_asked_for_is_a_one_line_error(broken_plugins, name):
    out = _cli("sim", "--algorithm", name, "--duration", "1", env=broken_plugins)
    lines = out.stderr.strip().splitlines()
    assert out.returncode in (1, 2) and len(lines) == 1, out.stderr
    assert BROKEN[name][0] in lines[0] and name in lines[0], lines[0]


def test_an_unknown_law_is_a_one_line_error_naming_the_installed_ones():
    with pytest.raises(ControllerError, match=r"unknown algorithm .lqr. .installed: pid_vf"):
        laws.law("lqr")
    out = _cli("launch", "--algorithm", "lqr", "--duration", "1")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "lqr" in out.stderr

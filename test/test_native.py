"""The compiled (mypyc) core: in use, keyed to its sources, and the same numbers as Python."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ehfls_ros.core as core
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import TRACE_FIELDS, simulate

ROOT = Path(__file__).resolve().parents[1]
# (law, scenario, plant model, the fuzzy weights' rates: None for the tuned gains, which
# adapt none; 1/s, fast enough that the weights reach their bound within the run)
RUNS = [(a, s, "paper", None) for a in ("pid_vf", "backstepping", "abc", "nafbc")
        for s in ("random", "step")] + [("nafbc", "step", "hifi", None),
                                        ("abc_beta", "random", "hifi", None),
                                        ("nafbc", "random", "paper", 5.0)]
PURE_RUN = """
import sys, numpy as np
import ehfls_ros.core as core
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate
assert not core.native_active()
out = {}
for a, s, m, x in %r:
    g = load_controllers()
    if x is not None:
        g = g.with_gains(a, rate_xi1=x, rate_xi2=x, rate_xi3=x)
    r = simulate(a, s, load_rig("rig").with_plant_model(m), g,
                 load_experiment().with_duration(1.0), seed=5, model=load_rig("rig"))
    out.update({f"{a}/{s}/{m}/{x}/{k}": v for k, v in r.trace.arrays.items()})
np.savez(sys.argv[1], **out)
"""


def _python(code: str, *args: str, path: Path = ROOT, **env: str) -> str:
    run_env = {**os.environ, "PYTHONPATH": str(path), **env}
    # run from `path`: -c puts the working directory first on sys.path
    done = subprocess.run([sys.executable, "-c", code, *args], env=run_env, cwd=path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.skipif(core.pure_python_requested(), reason="EHFLS_PURE_PYTHON is set")
def test_the_core_runs_compiled():
    assert core.native_active(), (
        f"no compiled build of these sources in {core.native_build_dir()}: "
        "run scripts/bootstrap.sh (or scripts/build_native.py)")


@pytest.mark.skipif(core.pure_python_requested(), reason="EHFLS_PURE_PYTHON is set")
@pytest.mark.skipif(os.environ.get("EHFLS_NATIVE_PGO", "1") in ("0", ""),
                    reason="EHFLS_NATIVE_PGO=0: built without a profile")
def test_the_compiled_core_is_profile_guided():
    # a training that fails leaves a working build without the profile: the same bits,
    # 0.8-0.9x the speed, which only this says
    assert core.native_build() == "profile-guided", core.native_build()


def test_compiled_and_pure_python_runs_are_bit_identical(tmp_path):
    pure = tmp_path / "pure.npz"
    _python(PURE_RUN % (RUNS,), str(pure), EHFLS_PURE_PYTHON="1")
    expected = np.load(pure)
    for algorithm, scenario, model, rate in RUNS:
        gains = load_controllers()
        if rate is not None:
            gains = gains.with_gains(algorithm, rate_xi1=rate, rate_xi2=rate, rate_xi3=rate)
        got = simulate(algorithm, scenario, load_rig("rig").with_plant_model(model), gains,
                       load_experiment().with_duration(1.0), seed=5, model=load_rig("rig")).trace
        key = f"{algorithm}/{scenario}/{model}/{rate}"
        for field in TRACE_FIELDS:
            np.testing.assert_array_equal(got[field], expected[f"{key}/{field}"],
                                          err_msg=f"{key} {field}")
    # the adapting weights change the run (they are stepped, and clipped, every sample)
    assert (expected["nafbc/random/paper/5.0/command"]
            != expected["nafbc/random/paper/None/command"]).any()


@pytest.mark.skipif(not core.native_active(), reason="the core is not compiled here")
def test_an_edited_source_is_never_shadowed_by_an_old_build(tmp_path):
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "ehfls_ros", copy / "ehfls_ros",
                    ignore=shutil.ignore_patterns("__pycache__"))
    probe = "import ehfls_ros.core as c; print(c.native_active())"
    assert _python(probe, path=copy) == "True"  # the same sources: the same build
    rig = copy / "ehfls_ros" / "core" / "rig.py"
    rig.write_text(rig.read_text() + "\n# edited\n")
    assert _python(probe, path=copy) == "False"


def _build_native(monkeypatch):  # type: ignore[no-untyped-def]
    """scripts/build_native.py with the C compiler and mypyc replaced: its order of builds."""
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    import build_native
    import mypyc.build

    monkeypatch.setattr(mypyc.build, "mypycify", lambda *args, **kwargs: [])
    monkeypatch.setattr(build_native, "_register_c_math", lambda: None)
    return build_native


@pytest.mark.parametrize("fails", ["nothing", "instrumented", "training", "with the profile"])
def test_a_profile_guided_build_that_cannot_be_made_is_made_in_one_pass(monkeypatch, tmp_path, fails):
    build_native = _build_native(monkeypatch)
    monkeypatch.delenv("EHFLS_NATIVE_PGO", raising=False)
    builds: list[tuple[str, tuple[str, ...]]] = []

    def build(extensions, work, lib, flags):  # type: ignore[no-untyped-def]
        builds.append((lib, flags))
        if ((fails == "instrumented" and "-fprofile-generate" in flags)
                or (fails == "with the profile" and "-fprofile-use" in flags)):
            raise RuntimeError("gcc: error: unrecognized command-line option")

    monkeypatch.setattr(build_native, "_build", build)
    monkeypatch.setattr(build_native, "_train",
                        lambda path: "no module named yaml" if fails == "training" else "")
    how = build_native._compile(core.NATIVE_MODULES, "g", tmp_path)
    profile = f"-fprofile-dir={tmp_path / 'profile'}"
    generate = ("instrumented", (*core.NATIVE_PGO_GENERATE, profile))
    if fails == "nothing":
        assert how == "profile-guided"
        assert builds == [generate, ("lib", (*core.NATIVE_PGO_USE, profile))]
        return
    assert how.startswith("without a profile ("), how
    assert {"instrumented": "the instrumented build failed: gcc: error",
            "training": "its training failed: no module named yaml",
            "with the profile": "the build with it failed: gcc: error"}[fails] in how
    assert builds[0] == generate and builds[-1] == ("lib", ())


def test_a_training_without_its_instrumented_build_says_so(monkeypatch, tmp_path):
    build_native = _build_native(monkeypatch)
    assert build_native._train(tmp_path) == "the instrumented build did not load"
    monkeypatch.setenv("EHFLS_NATIVE_PGO", "0")
    builds: list[str] = []
    monkeypatch.setattr(build_native, "_build", lambda e, w, lib, flags: builds.append(lib + str(flags)))
    assert build_native._compile(core.NATIVE_MODULES, "g", tmp_path) == (
        "without a profile (EHFLS_NATIVE_PGO=0)")
    assert builds == ["lib()"]

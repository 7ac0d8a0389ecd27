"""Compile the numeric core's per-sample modules with mypyc: for the source checkout's venv
(run by scripts/bootstrap.sh), and into an installed package (``compile_into``, called by
setup.py's build for a pip install or a colcon build).

Idempotent: does nothing when a build of the current sources exists for this interpreter.
The build goes to a temporary directory and is renamed into place when complete, so a
concurrent or interrupted run never leaves a half build that would be imported. Exit status
0 also when the compiler is missing: the core then runs as plain Python (said on stderr).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
KEEP_OLD_BUILDS = 3


def main() -> int:
    os.environ["EHFLS_PURE_PYTHON"] = "1"  # importing the core must not load an old build
    sys.path.insert(0, str(ROOT))
    from ehfls_ros.core import NATIVE_GROUP, NATIVE_MODULES, native_build_dir

    target = native_build_dir()
    if (target / "ehfls_ros" / "core" / ".complete").exists():
        return 0
    target.parent.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    print(f"build_native: compiling {len(NATIVE_MODULES)} core modules with mypyc", file=sys.stderr)
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
    try:
        how = _compile(NATIVE_MODULES, f"ehfls_ros.core.{NATIVE_GROUP}", work)
    except (Exception, SystemExit) as exc:  # any build failure: run the pure Python
        shutil.rmtree(work, ignore_errors=True)
        print(f"build_native: compilation failed ({exc}); the core runs as plain Python",
              file=sys.stderr)
        return 0
    (work / "lib" / "ehfls_ros" / "core" / ".complete").write_text(how + "\n")
    with contextlib.suppress(OSError):  # a concurrent build finished first: the same result
        os.rename(work / "lib", target)
    shutil.rmtree(work, ignore_errors=True)
    _prune(target)
    print(f"build_native: done in {time.monotonic() - started:.0f} s, {how} ({target})",
          file=sys.stderr)
    return 0


def compile_into(build_lib: Path) -> str:
    """Compile the core into a build of the package (``build_lib/ehfls_ros/core/_native/``,
    core.installed_build_dir); what happened, one line. Never raises: where it cannot be
    compiled, the installed package runs the plain Python."""
    os.environ["EHFLS_PURE_PYTHON"] = "1"
    sys.path.insert(0, str(ROOT))
    from ehfls_ros.core import NATIVE_GROUP, NATIVE_MODULES, installed_build_dir

    target = installed_build_dir(build_lib / "ehfls_ros" / "core")
    if (target / ".complete").exists():
        return f"the per-sample core is compiled ({target.name})"
    started = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="ehfls-native-"))
    try:
        how = _compile(NATIVE_MODULES, f"ehfls_ros.core.{NATIVE_GROUP}", work)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(target, ignore_errors=True)
        shutil.move(str(work / "lib" / "ehfls_ros" / "core"), str(target))
        (target / ".complete").write_text(how + "\n")
    except (Exception, SystemExit) as exc:  # no compiler, no mypy: the pure Python
        return (f"the per-sample core could not be compiled ({type(exc).__name__}: {exc}); "
                "it runs as plain Python, 2.7-4.3x slower")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return (f"compiled the per-sample core with mypyc in {time.monotonic() - started:.0f} s, "
            f"{how} ({target.name})")


def _register_c_math() -> None:
    """Calls of the math functions core.NATIVE_C_MATH names compile to calls of the C
    library's (double -> double, no error), as mypyc's own primitives do for sqrt or fabs;
    without this each is a Python call with a boxed float either side. The registry is
    mypyc's internal API (mypy is pinned in requirements-dev.txt and pyproject.toml): where
    it differs, the build goes on without them, the same numbers a little slower."""
    from ehfls_ros.core import NATIVE_C_MATH

    try:
        from mypyc.ir.ops import ERR_NEVER
        from mypyc.ir.rtypes import float_rprimitive
        from mypyc.primitives.registry import function_op, function_ops

        for name in NATIVE_C_MATH:
            if any(op.c_function_name == name for op in function_ops.get(f"math.{name}", [])):
                continue  # registered by an earlier build in this process
            function_op(name=f"math.{name}", arg_types=[float_rprimitive],
                        return_type=float_rprimitive, c_function_name=name,
                        error_kind=ERR_NEVER)
    except (ImportError, AttributeError, TypeError) as exc:
        print(f"build_native: math.{', math.'.join(NATIVE_C_MATH)} stay Python calls "
              f"(mypyc's primitive registry: {type(exc).__name__}: {exc})", file=sys.stderr)


TRAINING = """
import sys
import ehfls_ros.core as core
core.__path__.insert(0, sys.argv[1])  # the instrumented build, before the sources
from ehfls_ros.core import laws, native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.params import PLANT_MODELS
from ehfls_ros.core.simulator import simulate
if not native_active():
    sys.exit("the instrumented build did not load")
model, gains = load_rig("rig"), load_controllers()
experiment = load_experiment().with_duration(1.0)
for plant_model in PLANT_MODELS:
    rig = model.with_plant_model(plant_model)
    for law in laws.BUILTIN:
        for scenario in ("random", "step"):
            simulate(law, scenario, rig, gains, experiment, seed=0, model=model)
"""
TRAINING_TIMEOUT_S = 300


def _compile(modules: tuple[str, ...], group: str, work: Path) -> str:
    """Compile into ``work / "lib"``; what was done, a few words: profile-guided
    (:func:`_profile_guided`), or in one pass where that cannot be, and why."""
    from mypyc.build import mypycify

    _register_c_math()

    cwd = os.getcwd()
    os.chdir(ROOT)  # mypyc reads the mypy configuration in pyproject.toml from here
    try:
        extensions = mypycify(
            [f"ehfls_ros/core/{name}.py" for name in modules],
            opt_level="3",
            group_name=group,
            target_dir=str(work / "c"),
        )
        try:
            _profile_guided(extensions, work)
        except _NoProfileError as reason:  # the same sources in one pass
            _build(extensions, work, "lib", ())
            return f"without a profile ({reason})"
        return "profile-guided"
    finally:
        os.chdir(cwd)


class _NoProfileError(Exception):
    """Why the build is made without a profile."""


def _profile_guided(extensions: list[Any], work: Path) -> None:
    """Build ``extensions`` into ``work / "lib"`` with a profile: the instrumented build, the
    training on it, the build with the profile it wrote; or raise _NoProfileError saying why
    not (a compiler without GCC's profile flags fails a build)."""
    from ehfls_ros.core import NATIVE_PGO_GENERATE, NATIVE_PGO_USE

    if os.environ.get("EHFLS_NATIVE_PGO", "1") in ("0", ""):
        raise _NoProfileError("EHFLS_NATIVE_PGO=0")
    profile = f"-fprofile-dir={work / 'profile'}"
    # the same objects' paths in both builds: the profile is found by them
    try:
        _build(extensions, work, "instrumented", (*NATIVE_PGO_GENERATE, profile))
    except (Exception, SystemExit) as exc:
        raise _NoProfileError(f"the instrumented build failed: {exc}") from exc
    failed = _train(work / "instrumented" / "ehfls_ros" / "core")
    if failed:
        raise _NoProfileError(f"its training failed: {failed}")
    try:
        _build(extensions, work, "lib", (*NATIVE_PGO_USE, profile))
    except (Exception, SystemExit) as exc:
        raise _NoProfileError(f"the build with it failed: {exc}") from exc


def _build(extensions: list[Any], work: Path, lib: str, flags: tuple[str, ...]) -> None:
    from setuptools import Distribution

    from ehfls_ros.core import NATIVE_CFLAGS

    for ext in extensions:  # core.NATIVE_CFLAGS says why each
        if not hasattr(ext, "ehfls_base_args"):
            ext.ehfls_base_args = (list(ext.extra_compile_args), list(ext.extra_link_args))
        compile_args, link_args = ext.ehfls_base_args
        ext.extra_compile_args = [*compile_args, *NATIVE_CFLAGS, *flags]
        ext.extra_link_args = [*link_args, *(f for f in flags if f.startswith("-fprofile-gen"))]
    dist = Distribution({"name": "ehfls_ros_native", "ext_modules": extensions})
    build = dist.get_command_obj("build_ext")
    build.build_lib = str(work / lib)
    build.build_temp = str(work / "obj")
    build.parallel = os.cpu_count() or 1
    build.force = True  # the second build compiles the same objects anew
    dist.verbose = 0
    dist.run_command("build_ext")


def _train(instrumented: Path) -> str:
    """Run TRAINING on the instrumented build (it writes the profile as it exits); what went
    wrong, or ''."""
    env = dict(os.environ, EHFLS_PURE_PYTHON="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    try:
        run = subprocess.run([sys.executable, "-c", TRAINING, str(instrumented)], env=env,
                             cwd=ROOT, capture_output=True, text=True, timeout=TRAINING_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{type(exc).__name__}: {exc}"
    if run.returncode != 0:
        lines = (run.stderr or run.stdout).strip().splitlines()
        return lines[-1] if lines else f"exit status {run.returncode}"
    return ""


def _prune(keep: Path) -> None:
    builds = sorted((p for p in keep.parent.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    for old in builds[KEEP_OLD_BUILDS:]:
        if old != keep:
            shutil.rmtree(old, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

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
import sys
import tempfile
import time
from pathlib import Path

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
        _compile(NATIVE_MODULES, f"ehfls_ros.core.{NATIVE_GROUP}", work)
    except (Exception, SystemExit) as exc:  # any build failure: run the pure Python
        shutil.rmtree(work, ignore_errors=True)
        print(f"build_native: compilation failed ({exc}); the core runs as plain Python",
              file=sys.stderr)
        return 0
    (work / "lib" / "ehfls_ros" / "core" / ".complete").write_text("")
    with contextlib.suppress(OSError):  # a concurrent build finished first: the same result
        os.rename(work / "lib", target)
    shutil.rmtree(work, ignore_errors=True)
    _prune(target)
    print(f"build_native: done in {time.monotonic() - started:.0f} s ({target})", file=sys.stderr)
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
        _compile(NATIVE_MODULES, f"ehfls_ros.core.{NATIVE_GROUP}", work)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(target, ignore_errors=True)
        shutil.move(str(work / "lib" / "ehfls_ros" / "core"), str(target))
        (target / ".complete").write_text("")
    except (Exception, SystemExit) as exc:  # no compiler, no mypy: the pure Python
        return (f"the per-sample core could not be compiled ({type(exc).__name__}: {exc}); "
                "it runs as plain Python, 2.7-4.3x slower")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return (f"compiled the per-sample core with mypyc in {time.monotonic() - started:.0f} s "
            f"({target.name})")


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


def _compile(modules: tuple[str, ...], group: str, work: Path) -> None:
    from mypyc.build import mypycify
    from setuptools import Distribution

    from ehfls_ros.core import NATIVE_CFLAGS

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
        for ext in extensions:  # core.NATIVE_CFLAGS says why each
            ext.extra_compile_args = [*ext.extra_compile_args, *NATIVE_CFLAGS]
        dist = Distribution({"name": "ehfls_ros_native", "ext_modules": extensions})
        build = dist.get_command_obj("build_ext")
        build.build_lib = str(work / "lib")
        build.build_temp = str(work / "obj")
        build.parallel = os.cpu_count() or 1
        dist.verbose = 0
        dist.run_command("build_ext")
    finally:
        os.chdir(cwd)


def _prune(keep: Path) -> None:
    builds = sorted((p for p in keep.parent.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    for old in builds[KEEP_OLD_BUILDS:]:
        if old != keep:
            shutil.rmtree(old, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

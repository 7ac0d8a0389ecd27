"""The numeric core: rig model, disturbance actuator, references, controllers, metrics,
offline simulator. No ROS imports.

The per-sample modules (``NATIVE_MODULES``) also exist compiled by mypyc from this very
source (``scripts/build_native.py``, run by the bootstrap): the same code, 2.7-4.3x faster. The
compiled build is keyed by a digest of this directory's sources and lives in the running
environment (``sys.prefix/ehfls-native/<digest>-<tag>/``), so an edited source is never
shadowed by a stale build: without a build for exactly these sources, or with
``EHFLS_PURE_PYTHON=1``, the plain Python runs (docs/performance.md). A pip install or a
colcon build compiles them into the installed package instead (``_native/``, setup.py).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

NATIVE_MODULES = ("records", "valve", "rig", "hifi", "disturbance", "reference", "controllers",
                  "detectors", "faults", "safety", "hardware", "simulator")
NATIVE_GROUP = "native"  # the shared library mypyc builds: ehfls_ros.core.native__mypyc
# math functions mypyc has no primitive for, which the compiled core calls as the C library's
# function of the same name (scripts/build_native.py registers them; the plain Python calls
# the math module's, which is that C function behind a Python call). Only functions for
# which CPython's math module raises for no float argument: C's result is then math's to
# the bit. math.tanh through Python cost every law about 900 of its 10 000-15 000
# instructions a sample (the plant's Coulomb friction, four calls; callgrind).
NATIVE_C_MATH = ("tanh",)
# what the C compiler is told beyond mypyc's -O3 (part of the sources' digest: other flags,
# another build). No multiply and add fused into one rounding (an FMA, GCC's default outside
# ISO C where the target has one): the compiled arithmetic rounds as the plain Python's does,
# operation by operation. The rest changes no rounding, only what is inlined: mypyc makes each
# method a global C function of one shared library, which -fPIC would call through the PLT
# and never inline unless no other library may interpose it (-fno-semantic-interposition)
# and nothing outside needs it (-fvisibility=hidden: the modules reach it through mypyc's
# capsule); a higher limit then inlines the small per-sample methods (a ring's push, a
# clip): 0.87-0.92 of the instructions a sample of every law on both plants (NAFBC on the
# paper plant 13 961 -> 12 846, bench/sim_instructions.py), the same bits (test_native.py).
NATIVE_CFLAGS = ("-ffp-contract=off", "-fno-semantic-interposition", "-fvisibility=hidden",
                 "-finline-limit=1000")
# profile-guided optimisation (scripts/build_native.py; EHFLS_NATIVE_PGO=0 builds in one pass
# without it): a build instrumented for the profile, a training run of simulations on it, the
# build again with the profile (which branches are taken, which calls are hot) for layout and
# inlining. It changes no rounding (the flags above hold; test_native.py): NAFBC on the paper
# plant 0.86 of the instructions a sample and 1.19x the speed (decision 019).
NATIVE_PGO_GENERATE = ("-fprofile-generate", "-fprofile-update=single")
NATIVE_PGO_USE = ("-fprofile-use", "-fprofile-partial-training", "-Wno-missing-profile")


def source_digest(core_dir: Path | None = None) -> str:
    """Digest of every source file of the core (a compiled module depends on the types of
    the modules it imports, so all of them count); of this package's, or of ``core_dir``."""
    digest = hashlib.sha256()
    for path in sorted((core_dir or Path(__file__).parent).glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


def build_key(core_dir: Path | None = None) -> str:
    """A build's name: the sources' digest and the interpreter's tag."""
    return f"{source_digest(core_dir)}-{sys.implementation.cache_tag}"


def native_build_dir() -> Path:
    """Where the bootstrap's compiled build of these exact sources lives for this interpreter
    (a source checkout; its modules in ``ehfls_ros/core/`` under it)."""
    return Path(sys.prefix) / "ehfls-native" / build_key()


def installed_build_dir(core_dir: Path | None = None) -> Path:
    """Where a pip install or a colcon build puts the compiled modules of these sources:
    inside the installed package (setup.py)."""
    core = core_dir or Path(__file__).parent
    return core / "_native" / build_key(core)


def pure_python_requested() -> bool:
    return os.environ.get("EHFLS_PURE_PYTHON", "") not in ("", "0")


def native_active() -> bool:
    """True when the per-sample modules run compiled."""
    from . import rig

    return not (rig.__file__ or "").endswith(".py")


def native_build() -> str:
    """How the compiled core in use was built, as scripts/build_native.py said it
    ('profile-guided', or 'without a profile (...)' and why); '' where it runs as plain
    Python."""
    if not native_active() or _native_dir is None:
        return ""
    try:
        return (_native_dir / ".complete").read_text().strip() or "without a profile"
    except OSError:
        return "without a profile"


_native_dir: Path | None = None  # the build _use_native_build() put first on __path__


def _use_native_build() -> None:
    if pure_python_requested():
        return
    for package_dir in (installed_build_dir(), native_build_dir() / "ehfls_ros" / "core"):
        if (package_dir / ".complete").exists():
            # searched before the source directory: its extension modules win over the .py
            __path__.insert(0, str(package_dir))
            global _native_dir
            _native_dir = package_dir
            return


_use_native_build()

import os
import sys
from glob import glob
from pathlib import Path

from setuptools import Distribution, find_packages, setup
from setuptools.command.build_py import build_py

PACKAGE = "ehfls_ros"
HERE = Path(__file__).resolve().parent


class BuildPyWithCompiledCore(build_py):
    """The package's files, then its per-sample core compiled by mypyc into the build, as
    scripts/bootstrap.sh does for a source checkout (docs/performance.md). Where that cannot
    be done (no compiler, no mypy) or EHFLS_PURE_PYTHON=1, the plain Python is installed,
    and the output says so."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):  # an editable install: the bootstrap's build
            return
        if os.environ.get("EHFLS_PURE_PYTHON", "") not in ("", "0"):
            message = "EHFLS_PURE_PYTHON is set: the per-sample core is installed as plain Python"
        else:
            sys.path.insert(0, str(HERE / "scripts"))
            from build_native import compile_into

            message = compile_into(Path(self.build_lib))
        print(f"ehfls_ros: {message}", file=sys.stderr)
# A colcon build (setup.py install / develop) installs the console scripts into lib/ehfls_ros
# (setup.cfg), where `ros2 run` finds the nodes; `ehfls` is also put in bin/, which a sourced
# install puts on the PATH. A pip install (a wheel, or editable) puts its console scripts in
# bin/ itself, on the PATH, where nodes named `view`, `controller` and `metrics` would shadow
# other commands (vim's `view`): there only `ehfls` is installed, and a node is `ehfls run
# NODE`.
COLCON = bool({"install", "develop"} & set(sys.argv[1:]))
COLCON_BIN = [("bin", ["resource/bin/ehfls"])] if COLCON else []
NODE_SCRIPTS = [f"{name} = ehfls_ros.nodes.{name}:main" for name in (
    "plant_sim", "view", "disturbance_actuator", "reference_generator", "controller", "metrics",
    "bag_recorder")]


class PlatformDistribution(Distribution):
    """A wheel of this package holds the compiled core: tagged for this platform."""

    def has_ext_modules(self) -> bool:
        return True


setup(
    name=PACKAGE,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")
         + glob("config/*.json")),
        *COLCON_BIN,
    ],
    package_data={PACKAGE: ["py.typed"]},
    install_requires=["setuptools", "numpy", "librt", "mypy_extensions", "scipy", "PyYAML",
                      "rosbags", "matplotlib", "mcap", "foxglove-sdk", "threadpoolctl"],
    # ehfls robustness --scheduler ADDRESS: a study on a Dask cluster
    extras_require={"dask": ["distributed"]},
    cmdclass={"build_py": BuildPyWithCompiledCore},
    distclass=PlatformDistribution,
    # `colcon test` (and setup.py's own test runners) run the suite with pytest
    tests_require=["pytest"],
    zip_safe=False,  # the compiled core's extension modules are loaded from the package
    maintainer="ehfls developers",
    maintainer_email="dev@ehfls.local",
    description="Emulated electro-hydraulic force loading test rig on ROS 2",
    license="Apache-2.0",
    entry_points={
        # the nodes, for `ros2 run ehfls_ros NODE`, in a colcon build only (lib/ehfls_ros)
        "console_scripts": ["ehfls = ehfls_ros.cli:main", *(NODE_SCRIPTS if COLCON else [])],
        # the force control laws: the paper's four and abc_beta register as any plugin does
        # (core/laws.py)
        "ehfls_ros.controllers": [
            "pid_vf = ehfls_ros.core.builtin_laws:PID_VF",
            "backstepping = ehfls_ros.core.builtin_laws:BACKSTEPPING",
            "abc = ehfls_ros.core.builtin_laws:ABC",
            "nafbc = ehfls_ros.core.builtin_laws:NAFBC",
            "abc_beta = ehfls_ros.core.builtin_laws:ABC_BETA",
        ],
    },
)

"""The installable package: every subpackage is found, every node has an executable."""

from __future__ import annotations

import re
from pathlib import Path

from setuptools import find_packages

from ehfls_ros.nodes.registry import NODES

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_packaged():
    found = set(find_packages(str(ROOT), exclude=["test"]))
    dirs = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "ehfls_ros").rglob("*.py")}
    assert dirs <= found, f"missing __init__.py in {sorted(dirs - found)}"


def test_every_node_is_an_executable_for_ros2_run():
    """In a colcon build (lib/ehfls_ros, test_install runs each); a pip install has `ehfls`."""
    setup = (ROOT / "setup.py").read_text()
    m = re.search(r'NODE_SCRIPTS = \[f"\{name\} = ehfls_ros\.nodes\.\{name\}:main" for name '
                  r'in \((.*?)\)\]', setup, re.S)
    assert m, "setup.py: NODE_SCRIPTS"
    listed = re.findall(r'"(\w+)"', m.group(1))
    for name, (module, _cls) in NODES.items():
        assert name in listed and module == f"ehfls_ros.nodes.{name}", name
    assert '"ehfls = ehfls_ros.cli:main"' in setup
    assert "install_scripts=$base/lib/ehfls_ros" in (ROOT / "setup.cfg").read_text()
    assert (ROOT / "resource" / "ehfls_ros").exists()


# the third-party top-level modules the package imports, by the names package.xml (rosdep
# keys and ROS packages) and setup.py (PyPI) declare them under
DECLARED_AS = {
    "rclpy": ("rclpy", None), "std_msgs": ("std_msgs", None), "std_srvs": ("std_srvs", None),
    "geometry_msgs": ("geometry_msgs", None), "sensor_msgs": ("sensor_msgs", None),
    "diagnostic_msgs": ("diagnostic_msgs", None), "rosgraph_msgs": ("rosgraph_msgs", None),
    "rcl_interfaces": ("rcl_interfaces", None), "builtin_interfaces": ("builtin_interfaces", None),
    "ament_index_python": ("ament_index_python", None),
    "numpy": ("python3-numpy", "numpy"), "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "PyYAML"), "matplotlib": ("python3-matplotlib", "matplotlib"),
    "rosbags": ("python3-rosbags-pip", "rosbags"), "mcap": ("python3-mcap-pip", "mcap"),
    "foxglove": ("python3-foxglove-sdk-pip", "foxglove-sdk"),
    "threadpoolctl": ("python3-threadpoolctl", "threadpoolctl"),
    "setuptools": (None, "setuptools"),
    # mypyc's runtime library (vec[float]) and the types it compiles (i64, trait)
    "librt": ("python3-librt-pip", "librt"),
    "mypy_extensions": ("python3-mypy-extensions", "mypy_extensions"),
}
# imported only by the build step of the compiled core or by type checking, not at run time
BUILD_ONLY = {"mypy", "mypyc"}
# imported only where an option asks for it, declared as a setup.py extra: module -> extra
OPTIONAL = {"distributed": "dask"}


def _imports() -> set[str]:
    import ast
    import sys

    found: set[str] = set()
    for path in (ROOT / "ehfls_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != "ehfls_ros"}


def test_every_import_is_a_declared_dependency():
    import xml.etree.ElementTree as ET

    xml = ET.parse(ROOT / "package.xml").getroot()
    ros_deps = {e.text for tag in ("depend", "exec_depend") for e in xml.iter(tag)}
    setup = (ROOT / "setup.py").read_text()
    pypi = set(re.findall(r'"([A-Za-z0-9_.-]+)"',
                          setup.split("install_requires=[")[1].split("]")[0]))
    imported = _imports() - BUILD_ONLY
    extras = setup.split("extras_require=")[1].split("}")[0]
    for module, extra in OPTIONAL.items():
        assert f'"{extra}": ["{module}"]' in extras, f"{module}: setup.py extras_require lacks {extra}"
    imported -= set(OPTIONAL)
    unknown = imported - set(DECLARED_AS)
    assert not unknown, f"imported but not in DECLARED_AS (add it and declare it): {unknown}"
    for module in sorted(imported):
        ros, pip = DECLARED_AS[module]
        assert ros is None or ros in ros_deps, f"{module}: package.xml lacks {ros}"
        assert pip is None or pip in pypi, f"{module}: setup.py install_requires lacks {pip}"
    # and nothing declared that the package does not import
    unused = {DECLARED_AS[m][0] for m in DECLARED_AS if m not in imported} & ros_deps
    assert not unused, f"declared in package.xml but not imported: {unused}"


def test_the_package_has_a_license_and_a_changelog_of_its_version():
    import xml.etree.ElementTree as ET

    version = ET.parse(ROOT / "package.xml").getroot().findtext("version")
    assert f'version="{version}"' in (ROOT / "setup.py").read_text()
    assert f'__version__ = "{version}"' in (ROOT / "ehfls_ros" / "__init__.py").read_text()
    assert f"\n{version} (" in (ROOT / "CHANGELOG.rst").read_text()
    assert "Apache License" in (ROOT / "LICENSE").read_text()


def test_every_node_executable_answers_help_with_its_parameters_and_exits():
    import os
    import subprocess
    import sys

    from ehfls_ros.parameters import NODE_PARAMS

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for name, (module, _cls) in NODES.items():
        r = subprocess.run([sys.executable, "-c", f"import sys; from {module} import main; "
                            "sys.argv = [sys.argv[0], '--help']; raise SystemExit(main())"],
                           capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 0, (name, r.stderr)
        assert r.stdout.startswith(f"{name}: an ehfls_ros node."), r.stdout[:200]
        import dataclasses

        for f in dataclasses.fields(NODE_PARAMS[name]):
            assert f"\n  {f.name} (default " in r.stdout, (name, f.name)


def test_ehfls_run_node_help_prints_the_parameters_and_starts_nothing():
    """`ehfls run plant_sim --help` used to start the node (realtime, domain 0) until killed."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def ehfls(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "ehfls_ros", *args], capture_output=True,
                              text=True, env=env, timeout=30)

    r = ehfls("run", "plant_sim", "--help")
    assert r.returncode == 0 and r.stdout.startswith("plant_sim: an ehfls_ros node."), r
    assert "\n  clock_mode (default 'realtime'): one of realtime, lockstep;" in r.stdout
    r = ehfls("run", "controller+reference_generator", "-h", "--ros-args", "-p", "x:=1")
    assert r.returncode == 0 and "controller: an ehfls_ros node." in r.stdout
    assert "\n\nreference_generator: an ehfls_ros node." in r.stdout
    r = ehfls("run", "--help")
    assert r.returncode == 0 and "joined by '+'" in r.stdout
    assert "nodes: " + ", ".join(NODES) in " ".join(r.stdout.split())
    r = ehfls("run", "no_such_node", "--help")
    assert r.returncode != 0 and "unknown node 'no_such_node'" in r.stderr


def test_every_option_of_every_command_shows_its_default():
    import argparse

    from ehfls_ros.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and "sim" in a.choices)
    for name, p in sub.choices.items():
        text = " ".join(p.format_help().split())
        for a in p._actions:
            d = a.default
            if a.option_strings and not (d is None or d is False or d == [] or d == argparse.SUPPRESS):
                assert f"default: {d}" in text, (name, a.option_strings, d)
            # said once: a help that names its default in words too reads it twice
            own = (p.formatter_class(prog=name)._get_help_string(a) or "").replace(
                "%(default)s", "")
            assert own.count("default") <= 1, (name, a.option_strings, own)


def test_a_run_stopped_by_an_interlock_says_so_in_every_result(tmp_path, capsys):
    """The start gains trip the force limit (action stop) at sample 40: sim used to report
    it as a plain RMSE."""
    import json

    from ehfls_ros.cli import main

    start = str(ROOT / "config" / "controllers.start.yaml")
    out = tmp_path / "r.json"
    assert main(["sim", "--algorithm", "pid_vf", "--scenario", "step", "--duration", "0.6",
                 "--controllers", start, "--json", str(out)]) == 0
    said = capsys.readouterr().out
    assert "STOPPED: the force interlock latched at sample 40" in said, said
    run = json.loads(out.read_text())["runs"][0]
    assert (run["interlock"], run["interlock_sample"]) == ("force", 40)
    assert run["first_events"]["force"] == 40
    assert main(["sim", "--all", "--duration", "0.6", "--controllers", start]) == 0
    table = capsys.readouterr().out
    assert "STOPPED: force at sample 40" in table  # pid_vf's row of the paper-style table
    assert "pid_vf / random: STOPPED" in table
    # a run nothing stopped says nothing more
    assert main(["sim", "--algorithm", "nafbc", "--duration", "0.6"]) == 0
    assert "STOPPED" not in capsys.readouterr().out


def test_bad_fault_inputs_are_one_line_before_anything_starts(tmp_path):
    """`fault inject force bogus` used to ask the graph first (6.6 s, then 'no service');
    `launch --faults notyaml.yaml` printed a 57-line YAMLError traceback."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    bad = tmp_path / "notyaml.yaml"
    bad.write_text("a: [1, 2\n")
    for args, said in (
            (["fault", "inject", "force", "bogus"],
             "fault kind for force must be one of offset, gain"),
            (["fault", "inject", "spool", "stuck"], "fault target must be one of"),
            (["launch", "--faults", str(bad), "--duration", "1"],
             f"--faults {bad}: not valid YAML at line 2")):
        r = subprocess.run([sys.executable, "-m", "ehfls_ros", *args], capture_output=True,
                           text=True, env=env, timeout=60)
        assert r.returncode == 2 and r.stdout == "", (args, r)
        assert len(r.stderr.strip().splitlines()) == 1 and said in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr and "no service" not in r.stderr  # graph not asked


def test_an_output_path_that_cannot_be_written_is_one_line_before_the_run(tmp_path, capsys):
    """sim --json/--plot to an unwritable path printed a traceback after the run; as root,
    os.access says /proc is writable, so the check makes the file (or one in its directory)."""
    from ehfls_ros.cli import main

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for args, said in (
            (["sim", "--algorithm", "pid_vf", "--json", "/proc/ehfls.json"],
             "--json /proc/ehfls.json: cannot be written"),
            (["sim", "--algorithm", "pid_vf", "--plot", str(tmp_path)], "is a directory"),
            (["evaluate", "nope", "--plot", str(blocker)], "not a directory"),
            (["frequency-response", "--algorithm", "pid_vf", "--json", "/proc/x.json"],
             "cannot be written")):
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1, (args, err)

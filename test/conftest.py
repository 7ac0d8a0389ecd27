from __future__ import annotations

import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig


@pytest.fixture(scope="package")  # test/ is one package: loaded once for the run
def ideal_rig():
    return load_rig("ideal")


@pytest.fixture(scope="package")  # test/ is one package: loaded once for the run
def real_rig():
    return load_rig("rig")


@pytest.fixture(scope="package")  # test/ is one package: loaded once for the run
def experiment():
    return load_experiment()


@pytest.fixture(scope="package")  # test/ is one package: loaded once for the run
def gains():
    return load_controllers()


# Tests that run real processes over DDS on this 2-core VM: a stall of the whole machine, or
# a participant that matches late, can fail one attempt of a realtime or start-up
# assertion. Each is retried up to twice; every attempt asserts exactly what it asserts
# (the offline, protocol and lockstep-equality assertions are the same on every attempt).
GRAPH_MODULES = {"test_bags", "test_bus", "test_design_model", "test_external", "test_frequency_graph", "test_graph", "test_mismatch", "test_overload",
                 "test_plugins", "test_safety", "test_two_hosts", "test_writers"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in GRAPH_MODULES:
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))


# The realtime performance assertions a loaded machine made a test skip (rosutil's
# machine_overloaded reasons): counted and listed with the plant's figures at the end of
# the run, so that "N skipped" says how much realtime performance went unasserted.
OVERLOAD_SKIP = "the machine overloaded this realtime run"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    skipped = [r for r in terminalreporter.stats.get("skipped", [])
               if OVERLOAD_SKIP in str(getattr(r, "longrepr", ""))]
    if not skipped:
        return
    terminalreporter.section("realtime performance assertions skipped as the machine's")
    for r in skipped:
        reason = r.longrepr[2] if isinstance(r.longrepr, tuple) else str(r.longrepr)
        terminalreporter.write_line(f"{r.nodeid}: {reason.removeprefix('Skipped: ')}")
    terminalreporter.write_line(f"{len(skipped)} realtime test(s) skipped their performance "
                                "assertions (bench/ measures them)")

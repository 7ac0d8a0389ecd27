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


def _reason(report) -> str:
    """A report's failure (its error lines, the assertion with its values) in one line."""
    text = str(getattr(report, "longrepr", "") or "").strip()
    lines = [line.strip()[1:].strip() for line in text.splitlines()
             if line.strip().startswith("E ")]
    return (" | ".join(lines) if lines else text.splitlines()[-1] if text else "")[:400]


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    # a retried attempt's failure is otherwise not printed: a CI log that says "2 rerun"
    # then says which assertion failed, so that a flake is found from the log it left
    reruns = terminalreporter.stats.get("rerun", [])
    if reruns:
        terminalreporter.section("attempts that failed and were retried")
        for r in reruns:
            terminalreporter.write_line(f"{r.nodeid}: {_reason(r)}")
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

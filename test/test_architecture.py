"""The package's architecture: one interface contract, generated docs, pure topology, no
private names across modules, and docs that describe the product (no development journal).
The import layering itself is import-linter's contract in pyproject.toml (scripts/test)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from ehfls_ros import interface, parameters
from ehfls_ros.launch.topology import GROUPED, PER_NODE, expected_readers, groups, hosts

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ehfls_ros"


def test_the_architecture_doc_has_the_interface_table_of_the_contract():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    assert interface.markdown_table() in doc, (
        "docs/architecture.md's topic table differs from interface.markdown_table()")


def test_the_parameter_doc_is_generated_from_the_parameter_dataclasses():
    doc = (ROOT / "docs" / "parameters.md").read_text()
    assert doc == parameters.markdown(), "run: python -m ehfls_ros.parameters > docs/parameters.md"


def test_every_node_has_a_parameter_schema_and_every_topic_a_known_node():
    assert set(parameters.NODE_PARAMS) == set(interface.NODES)
    for t in interface.TOPICS:
        named = {n.strip() for n in t.publisher.split(",")} | set(t.subscribers)
        assert named <= set(interface.NODES), t.name
    assert set(interface.TOPIC_TYPES) == set(interface.RECORDED + interface.CHAMBER_TOPICS)


@pytest.mark.parametrize("layout,recorder,want", [
    ("composed", True, {"force": (1, 1), "displacement": (1, 1), "pressure": (1, 1),
                        "disturbance/displacement": (1, 2), "reference": (1, 2),
                        "valve_command": (1, 1)}),
    ("composed", False, {"force": (1, 1), "displacement": (0, 1), "pressure": (0, 1),
                         "disturbance/displacement": (0, 2), "reference": (1, 2),
                         "valve_command": (1, 1)}),
    ("single", True, {"force": (0, 3), "displacement": (0, 2), "pressure": (0, 2),
                      "disturbance/displacement": (0, 3), "reference": (0, 4),
                      "valve_command": (0, 3)}),
    ("grouped", True, {"force": (2, 0), "displacement": (2, 0), "pressure": (2, 0),
                       "disturbance/displacement": (2, 1), "reference": (2, 1),
                       "valve_command": (2, 0)}),
    ("grouped", False, {"force": (2, 0), "displacement": (1, 0), "pressure": (1, 0),
                        "disturbance/displacement": (1, 1), "reference": (2, 1),
                        "valve_command": (2, 0)}),
    ("per-node", True, {"force": (3, 0), "displacement": (2, 0), "pressure": (2, 0),
                        "disturbance/displacement": (3, 0), "reference": (4, 0),
                        "valve_command": (3, 0)}),
])
def test_the_topology_counts_one_reader_per_other_process(layout, recorder, want):
    g = groups(layout, recorder)
    # the chamber pressures have the load pressure's readers
    want = {**want, **{t: want["pressure"] for t in interface.CHAMBER_TOPICS}}
    assert {t: expected_readers(t, g) for t in interface.PUBLISHER} == want
    assert hosts(g) == (2 if recorder else 1)


def test_only_a_process_of_the_hosts_nodes_alone_runs_at_normal_priority():
    from ehfls_ros.launch.topology import hosts_with_plant, priority

    for layout in interface.LAYOUTS:
        g = groups(layout, recorder=True)
        prios = {"+".join(p): priority("realtime", p, None) for p in g}
        alone = {"+".join(p) for p in g if set(p) <= set(interface.HOST_NODES)}
        assert {n for n, v in prios.items() if v == 0} == alone, layout
        assert all(v == 50 for n, v in prios.items() if n not in alone), layout
        # the hosts end with the plant when they share its process
        assert hosts_with_plant(g) == (layout == "single"), layout
    # single over two hosts: one process on each machine
    for part in ("rig", "host"):
        assert groups("single", True, part=part) == groups("composed", True)


def test_the_layouts_put_the_plant_and_the_controller_apart():
    for layout in (GROUPED, PER_NODE):
        for g in layout:
            assert not (interface.PLANT in g and interface.CONTROLLER in g)


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_no_private_name_is_imported_from_another_module():
    offences = []
    for path in _modules():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        offences.append(f"{path.relative_to(ROOT)}: {node.module}.{alias.name}")
    assert not offences, offences


def test_the_default_namespace_is_written_once():
    hits = [str(p.relative_to(ROOT)) for p in _modules() if '"/ehfls"' in p.read_text()]
    assert hits == ["ehfls_ros/interface.py"], hits


def _name_lists() -> dict[frozenset[str], set[str]]:
    """Every literal tuple, list or set of two or more strings in the package, and every
    dict literal's keys of that kind: the modules that write each set of names."""
    found: dict[frozenset[str], set[str]] = {}
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            elts = (node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set))
                    else node.keys if isinstance(node, ast.Dict) else [])
            if len(elts) >= 2 and all(isinstance(e, ast.Constant) and isinstance(e.value, str)
                                      for e in elts):
                names = frozenset(e.value for e in elts if isinstance(e, ast.Constant))
                found.setdefault(names, set()).add(str(path.relative_to(ROOT)))
    return found


def _homes() -> list[tuple[tuple[str, ...], set[str]]]:
    from ehfls_ros.core import scenarios
    from ehfls_ros.core.params import PLANT_MODELS, PRESETS
    from ehfls_ros.core.tuning import ROBUST_STATISTICS
    from ehfls_ros.launch.options import CONTROLLER_KINDS, PARTS

    i, core = "ehfls_ros/interface.py", "ehfls_ros/core/"
    return [(interface.CLOCK_MODES, {i}), (interface.STORAGES, {i}), (interface.LAYOUTS, {i}),
            (interface.OVERLOAD_ACTIONS, {i}), (interface.NODES, {i}),
            (PRESETS, {core + "params.py"}), (PLANT_MODELS, {core + "params.py"}),
            (CONTROLLER_KINDS, {"ehfls_ros/launch/options.py"}),
            (PARTS, {"ehfls_ros/launch/options.py"}),
            # the core's own copies: disturbance.SCENARIOS, tuning's objective, paper's tables
            (scenarios.BASE, {core + "scenarios.py", core + "disturbance.py"}),
            (scenarios.PAPER, {core + "scenarios.py", core + "tuning.py", core + "paper.py"}),
            (ROBUST_STATISTICS, {core + "tuning.py", "ehfls_ros/cli/tuning.py"})]


def test_each_list_of_names_is_written_in_its_home_only():
    """The clock modes, storages, layouts, nodes, presets, ... are imported from their home,
    not restated (the CLI's choices, the parameters' keys, the registry's)."""
    found = _name_lists()
    for names, homes in _homes():
        assert found.get(frozenset(names), set()) <= homes, (names, found[frozenset(names)])


def test_tunes_robust_statistics_are_the_tunings():
    """cli/tuning.py restates them: their home, core/tuning.py, imports scipy (1 s)."""
    from ehfls_ros.cli import build_parser
    from ehfls_ros.core.tuning import ROBUST_STATISTICS

    sub = next(a for a in build_parser()._actions if a.choices and "tune" in a.choices)
    (option,) = [a for a in sub.choices["tune"]._actions if "--robust-statistic" in a.option_strings]
    assert tuple(option.choices) == ROBUST_STATISTICS


JOURNAL = re.compile(r"(?i:\bsessions?\b)|\b(?:[Rr]uns?) [A-Z]{1,2}\b|\b[A-Z]{1,2}-[A-Z]{1,2}\b"
                     r"|\b20\d\d-\d\d-\d\d\b|(?i:\bCI run\b|\bwas tried\b)"
                     # how a figure was found or when: an hour, an earlier run, a re-tune
                     r"|(?i:quiet-hour|quieter (?:hour|one)|\bthis hour\b"
                     r"|\bbefore the re-?tune\b|\bearlier runs?\b|\blast stop\b)")


def _prose() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "bench" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    tests = sorted(p for p in (ROOT / "test").glob("*.py") if p.name != "test_architecture.py")
    return files + _modules() + tests


def test_no_line_of_the_docs_or_the_code_tells_the_development_story():
    offences = []
    for path in _prose():
        for i, line in enumerate(path.read_text().splitlines(), 1):
            m = JOURNAL.search(line)
            if m and not re.search(r"\bPID\b|\bRMSE\b", m.group(0)):
                offences.append(f"{path.relative_to(ROOT)}:{i}: {m.group(0)!r}: {line.strip()[:90]}")
    assert not offences, "\n".join(offences[:40])


@pytest.mark.parametrize("layout", ["grouped", "per-node"])
def test_an_external_controller_is_a_process_of_its_own_the_launcher_does_not_start(layout):
    from ehfls_ros.launch.topology import started

    g = groups(layout, recorder=True, external_controller=True)
    assert g[-1] == ["controller"] and sum("controller" in p for p in g) == 1
    host = next(p for p in g if "metrics" in p)
    assert ("bag_recorder" in host) == (layout == "grouped")
    assert ["controller"] not in started(g, external_controller=True)
    # the external controller's process reads the plant's topics as the built-in one's does
    assert expected_readers("force", g) == expected_readers("force", groups(layout, True))


@pytest.mark.parametrize("line", ["One quiet-hour run gave 0.87 cores", "That run had the gains "
                                  "before the re-tune", "a figure from a quieter one",
                                  "measured in a quieter hour", "as in earlier runs"])
def test_the_journal_guard_catches_the_phrases_a_reader_objected_to(line):
    assert JOURNAL.search(line), line

"""The house's layout: import arrows that run one way, no cycles, modules of a readable size.

The graph is read from the source with ``ast`` (every import, at module level or
inside a function), so it holds for lazy imports too. Run this file as a script
to print the graph between packages.
"""

from __future__ import annotations

import ast
import functools
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOP = ("robot", "environment", "orchestrator")
# orchestrator's rooms, lowest first: a room imports only rooms below it (never a sibling)
LAYERS = (
    ("orchestrator.config", "orchestrator.stats", "orchestrator.provenance"),
    ("orchestrator.sim",),
    ("orchestrator.analysis", "orchestrator.emulate"),
    ("orchestrator.experiments",),
    ("orchestrator.cli",),
)
PURE_CORE = (
    "environment.world",
    "environment.streams",
    "environment.oracle",
    "environment.membership",
    "environment.feedback",
    "environment.counters",
    "environment.commitments",
    "environment.timing",
    "environment.faults",
    "environment.injection",
    "environment.records",
    "robot.threshold",
    "robot.automata",
    "robot.ant",
    "robot.policy",
    "robot.selection",
    "robot.testbed",
)
IMPURE = ("zenoh", "msgpack", "mcap", "typer", "rich", "matplotlib", "orjson", "socket", "time")
MAX_LINES = 400


@functools.cache
def modules() -> dict[str, Path]:
    found = {}
    for top in TOP:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def imports(path: Path) -> set[str]:
    """Every absolute module name ``path`` imports (relative imports resolved).

    ``from pkg import name`` counts as an import of ``pkg.name`` where that is a
    module of the project, else of ``pkg``.
    """
    known = modules()
    tree = ast.parse(path.read_text(), filename=str(path))
    here = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    package = here if path.name == "__init__.py" else here.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.add(full if full in known else base)
    return out


def room(module: str) -> str:
    """The unit of the package graph: orchestrator's sub-packages and base modules, and
    the two core packages as wholes."""
    parts = module.split(".")
    if parts[0] == "orchestrator" and len(parts) > 1:
        return ".".join(parts[:2])
    return parts[0]


def graph() -> dict[str, set[str]]:
    mods = modules()
    edges: dict[str, set[str]] = defaultdict(set)
    for name, path in mods.items():
        for target in imports(path):
            if target in mods and room(target) != room(name):
                edges[room(name)].add(room(target))
    return edges


def layer(name: str) -> int | None:
    for i, members in enumerate(LAYERS):
        if name in members:
            return i
    return None


def test_every_orchestrator_room_has_a_layer():
    rooms = {room(m) for m in modules() if m.startswith("orchestrator.")}
    assert {r for r in rooms if layer(r) is None} == set()


def test_imports_run_down_the_layers_only():
    wrong = []
    for source, targets in graph().items():
        for target in targets:
            if target.startswith("orchestrator") and not source.startswith("orchestrator"):
                wrong.append(f"{source} -> {target} (the core never imports the orchestrator)")
            elif (
                source.startswith("orchestrator.")
                and target.startswith("orchestrator.")
                and layer(target) >= layer(source)
            ):
                wrong.append(f"{source} -> {target} (same or higher layer)")
    assert wrong == []


def test_no_cycles_between_packages_or_modules():
    edges = graph()
    mods = modules()
    module_edges = {m: {t for t in imports(p) if t in mods and t != m} for m, p in mods.items()}
    for name, g in (("packages", edges), ("modules", module_edges)):
        cycle = _find_cycle(g)
        assert cycle is None, f"import cycle between {name}: {' -> '.join(cycle)}"


def _find_cycle(edges) -> list[str] | None:
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt] if nxt in stack else [node, nxt]
            if nxt not in state and (found := visit(nxt, [*stack, nxt])):
                return found
        state[node] = 2
        return None

    for start in sorted(edges):
        if start not in state and (found := visit(start, [start])):
            return found
    return None


def test_analysis_never_imports_the_launcher_and_the_core_never_the_cli():
    mods = modules()
    for name, path in mods.items():
        targets = imports(path)
        if name.startswith("orchestrator.analysis"):
            assert not any(t.startswith("orchestrator.emulate") for t in targets), name
        if not name.startswith("orchestrator.cli"):
            assert not any(t.startswith("orchestrator.cli") for t in targets), name


def test_the_robot_process_and_the_environment_stay_apart():
    """The environment never imports the robot package; a robot only the wire and the core."""
    allowed_for_robot = {"environment", "environment.streams", "environment.protocol"}
    allowed_for_robot |= {"environment.bus", "environment.fifo", "environment.errors"}
    allowed_for_robot |= {"environment.pki", "environment.acl"}  # file paths; no crypto on import
    allowed_for_robot |= {"environment.alarm"}  # a session-local wake: zenoh and threading only
    for name, path in modules().items():
        targets = {t for t in imports(path) if t.split(".")[0] in TOP}
        if name.startswith("environment"):
            assert not any(t.startswith("robot") for t in targets), name
        if name.startswith("robot"):
            assert {t for t in targets if t.startswith("environment")} <= allowed_for_robot, name


@pytest.mark.parametrize("name", PURE_CORE)
def test_the_core_is_pure(name):
    """No bus, no log, no clock: the same call serves the simulator and a robot process."""
    heavy = {t.split(".")[0] for t in imports(modules()[name])} & set(IMPURE)
    assert heavy == set(), f"{name} imports {sorted(heavy)}"


def test_modules_stay_readable_and_packages_say_what_they_own():
    long = {}
    undocumented = []
    for name, path in modules().items():
        lines = len(path.read_text().splitlines())
        if lines > MAX_LINES:
            long[name] = lines
        if path.name == "__init__.py" and not ast.get_docstring(ast.parse(path.read_text())):
            undocumented.append(name)
    assert long == {}, f"modules over {MAX_LINES} lines: {long}"
    assert undocumented == []


def test_every_package_is_installed_by_pyproject():
    """`pip install .` (a wheel) must carry every sub-package, not only the top three."""
    import tomllib

    from setuptools import find_packages

    find = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = find["packages"]["find"]["include"]
    shipped = set(find_packages(str(ROOT), include=patterns))
    packages = {m for m, p in modules().items() if p.name == "__init__.py"}
    assert packages <= shipped, f"not in the wheel: {sorted(packages - shipped)}"
    assert not {p for p in shipped if p.split(".")[0] not in TOP}, shipped


if __name__ == "__main__":
    width = max(len(k) for k in graph())
    for source, targets in sorted(graph().items()):
        print(f"{source:<{width}} -> {', '.join(sorted(targets))}")
    sys.exit(0)

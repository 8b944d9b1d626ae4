"""The package layout keeps its design: layers, no import cycles, small files, public seams.

Read from the source (``ast``), not by importing it, so the checks cost milliseconds and see
imports inside functions too. The rules (``docs/architecture.md``):

* ``emp_core`` <- ``emp_perception`` <- ``emp_ros``: a package imports only the ones below it.
  ``sim`` imports ``emp_core`` and ``emp_perception`` (the tag bodies it renders are the ones
  perception detects); only its node module, ``sim.sim_node``, imports ``emp_ros``.
  ``benchmarks`` and ``tools`` may import every package, never ``tests``.
* No import cycle between modules (with the imports inside functions, which hide cycles).
* No package source file over 800 lines.
* No private name (``_x``) imported from another module.
* ``emp_ros`` holds rclpy code (nodes, CLIs that start nodes, the test harness) and message
  conversions: every module of it imports rclpy or a ROS message package, converts message
  objects, or is a command line.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("emp_core", "emp_perception", "emp_ros", "sim", "benchmarks", "tools")
SOURCE_PACKAGES = ("emp_core", "emp_perception", "emp_ros", "sim")
MAX_LINES = 800
#: package -> the packages it may import (besides itself)
ALLOWED = {
    "emp_core": set(),
    "emp_perception": {"emp_core"},
    "emp_ros": {"emp_core", "emp_perception"},
    "sim": {"emp_core", "emp_perception"},
    "benchmarks": {"emp_core", "emp_perception", "emp_ros", "sim"},
    "tools": {"emp_core", "emp_perception", "emp_ros", "sim", "benchmarks"},
}
#: module -> extra packages it may import (the simulator's node is a ROS node)
EXCEPTIONS = {"sim.sim_node": {"emp_ros"}}
ROS_IMPORTS = ("rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "visualization_msgs")
#: modules of emp_ros that work on ROS message objects without importing a message package
MESSAGE_MODULES = {"emp_ros.conversions"}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = path
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> Iterator[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) for every import in the file."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                yield module, alias.name, node.lineno


def _resolve(module: str, name: str | None) -> str | None:
    """The project module an import refers to (``from pkg import mod`` -> ``pkg.mod``)."""
    if name is not None and f"{module}.{name}" in MODULES:
        return f"{module}.{name}"
    return module if module in MODULES else None


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for mod, path in MODULES.items():
        for module, name, _ in _imports(mod, path):
            target = _resolve(module, name)
            if target is not None and target != mod:
                graph[mod].add(target)
    return graph


def test_layers_point_down() -> None:
    bad = []
    for mod, path in MODULES.items():
        pkg = mod.split(".")[0]
        allowed = ALLOWED[pkg] | EXCEPTIONS.get(mod, set()) | {pkg}
        for module, _, line in _imports(mod, path):
            top = module.split(".")[0]
            if top in PACKAGES + ("tests",) and top not in allowed:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_import_cycles() -> None:
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


@pytest.mark.parametrize("pkg", SOURCE_PACKAGES)
def test_no_source_file_over_800_lines(pkg: str) -> None:
    long = {
        str(p.relative_to(ROOT)): n
        for m, p in MODULES.items()
        if m.split(".")[0] == pkg and (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"files over {MAX_LINES} lines: {long}"


def test_no_private_name_imported_from_another_module() -> None:
    bad = []
    for mod, path in MODULES.items():
        for module, name, line in _imports(mod, path):
            if module.split(".")[0] not in PACKAGES or name is None:
                continue
            private = name.startswith("_") and not name.startswith("__")
            if private and _resolve(module, name) != f"{module}.{name}":
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}.{name}")
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


def test_emp_ros_holds_ros_code_only() -> None:
    """A module in emp_ros imports rclpy or a ROS message package, or is a command line."""
    bad = []
    for mod, path in MODULES.items():
        if mod.split(".")[0] != "emp_ros" or mod in ("emp_ros", *MESSAGE_MODULES):
            continue
        tops = {module.split(".")[0] for module, _, _ in _imports(mod, path)}
        is_cli = "def main(" in path.read_text()
        if not (tops & set(ROS_IMPORTS)) and not is_cli:
            bad.append(mod)
    assert not bad, f"modules without ROS in emp_ros (they belong in emp_core/emp_perception): {bad}"

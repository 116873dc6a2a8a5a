"""The structure the code keeps: no import circle, a leaf settings module, short functions and files."""

from __future__ import annotations

import ast

from common.task import ROOT

PACKAGES = ("common", "path2d", "franka_pick", "bench")


def project_imports() -> dict[str, set[str]]:
    """Each project module and the project modules it imports anywhere: at the top, in a function or
    under TYPE_CHECKING alike."""
    graph = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).glob("*.py")):
            name = f"{package}.{path.stem}".removesuffix(".__init__")
            imported = set()
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    imported |= {alias.name for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    imported |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names}
            graph[name] = imported
    return {name: {m for m in imported if m in graph and m != name} for name, imported in graph.items()}


def cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle of `graph`, as the modules along it, or [] when there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(name: str) -> list[str]:
        state[name] = 1
        path.append(name)
        for other in sorted(graph[name]):
            if state.get(other) == 1:
                return [*path[path.index(other) :], other]
            if other not in state and (found := visit(other)):
                return found
        state[name] = 2
        path.pop()
        return []

    for name in sorted(graph):
        if name not in state and (found := visit(name)):
            return found
    return []


def test_the_cycle_finder_finds_a_circle_and_accepts_a_tree() -> None:
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_no_module_imports_itself_through_others_not_even_for_types_alone() -> None:
    assert cycle(project_imports()) == []


def test_the_settings_module_imports_only_leaves() -> None:
    graph = project_imports()
    assert graph["common.settings"], "the settings build on the flag helpers"
    assert {name: graph[name] for name in graph["common.settings"] if graph[name]} == {}


MAX_FUNCTION_LINES = 50  # docstrings and decorators counted
MAX_FILE_LINES = 400


def test_no_function_and_no_file_is_longer_than_the_limits() -> None:
    too_long = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).glob("*.py")):
            source = path.read_text()
            if len(source.splitlines()) > MAX_FILE_LINES:
                too_long.append(f"{package}/{path.name}: {len(source.splitlines())} lines")
            for node in ast.walk(ast.parse(source)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    start = min([d.lineno for d in node.decorator_list] + [node.lineno])
                    if node.end_lineno - start + 1 > MAX_FUNCTION_LINES:
                        too_long.append(f"{package}/{path.name}:{node.name}: {node.end_lineno - start + 1} lines")
    assert too_long == []

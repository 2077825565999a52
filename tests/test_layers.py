"""The architecture, checked on the source: imports point down, no cycles, a thin CLI."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("worlds", "quality", "planners", "testbed")
# What each package may import of the others (ARCHITECTURE.md, "Layers").
ALLOWED = {
    "worlds": set(),
    "quality": {"worlds"},
    "planners": {"worlds"},
    "testbed": {"worlds", "quality", "planners"},
}
# Modules may not exceed this many lines (split by concern instead).
MAX_MODULE_LINES = 500


def _modules(*folders: str) -> list[Path]:
    return sorted(p for folder in folders for p in (REPO / folder).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """First-party modules ``path`` imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``):
    at the top, inside functions and under ``if TYPE_CHECKING`` alike."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in found if m.split(".")[0] in PACKAGES}


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_down_only(package):
    for path in _modules(package):
        for name in _imports(path):
            other = name.split(".")[0]
            assert other == package or other in ALLOWED[package], (path, name)


def test_nothing_outside_the_cli_imports_the_cli():
    for path in _modules(*PACKAGES, "scripts", "benchmarks"):
        if "cli" in path.relative_to(REPO).parts[:2]:
            continue
        bad = [m for m in _imports(path) if m == "testbed.cli" or m.startswith("testbed.cli.")]
        assert not bad, (path, bad)


def _first_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of ``graph`` (``[a, b, ..., a]``), or ``None`` when it has none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(name: str, trail: list[str]) -> list[str] | None:
        state[name] = 1
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                return [*trail[trail.index(dep) :], dep]
            if dep not in state and (cycle := visit(dep, [*trail, dep])):
                return cycle
        state[name] = 2
        return None

    for name in sorted(graph):
        if name not in state and (cycle := visit(name, [name])):
            return cycle
    return None


def test_the_cycle_finder_finds_a_circle_and_only_a_circle():
    assert _first_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _first_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycles_between_modules():
    """Not even through a function's import or a type hint's: a circle there is two modules
    that each need the other, whichever one Python happens to load first."""
    paths = {_module_name(p): p for p in _modules(*PACKAGES)}
    graph = {
        name: {m for m in _imports(path) if m in paths and m != name}
        for name, path in paths.items()
    }
    cycle = _first_cycle(graph)
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"


def test_modules_stay_small():
    big = {
        str(p.relative_to(REPO)): n
        for p in _modules(*PACKAGES)
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not big


def test_no_figure_code_selects_a_backend_or_uses_pyplot():
    for path in _modules(*PACKAGES, "scripts"):
        assert "matplotlib.pyplot" not in _imports_any(path), path
        assert "matplotlib.use(" not in path.read_text(), path


def _imports_any(path: Path) -> set[str]:
    """Every module ``path`` imports, any package."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
    return found

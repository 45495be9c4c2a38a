"""The import graph of the package has no circle, counting every import: module level,
inside functions and under ``TYPE_CHECKING`` (grimp reads them all). So no function-level
import is there to break a cycle: the lazy ones that remain are for start-up time or an
optional dependency. The floors themselves are import-linter's contracts in
pyproject.toml (``make lint``), drawn in docs/design/architecture.md."""

from __future__ import annotations

import sys

import pytest

grimp = pytest.importorskip("grimp")


def _circles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    modules = set(graph.modules)
    edges = {m: sorted(set(graph.find_modules_directly_imported_by(m)) & modules) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(modules)))
    try:
        for m in sorted(modules):
            if m not in index:
                visit(m)
    finally:
        sys.setrecursionlimit(limit)
    return found


@pytest.mark.parametrize("package", ["gyroservice", "gyroservice_drivers"])
def test_no_import_circle_anywhere(package):
    graph = grimp.build_graph(package)
    assert len(graph.modules) > 5
    assert _circles(graph) == []


def test_the_circle_finder_finds_a_circle():
    class Graph:  # a -> b -> c -> a, and d alone
        modules = frozenset({"a", "b", "c", "d"})

        @staticmethod
        def find_modules_directly_imported_by(m):
            return {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}[m]

    assert _circles(Graph) == [["a", "b", "c"]]


@pytest.mark.checkout(reason="reads the import-linter contract in the checkout's pyproject.toml")
def test_every_module_of_the_package_sits_on_a_floor():
    """A module outside the layers contract would escape it: every top-level module and
    subpackage of gyroservice is on one floor (the package face and ``__main__`` aside)."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    contracts = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c["layers"] for c in contracts if c["type"] == "layers")
    on_a_floor = {m.strip() for layer in layers for m in layer.replace("|", ":").split(":")}
    pkg = root / "gyroservice"
    tops = {f"gyroservice.{p.stem}" for p in pkg.glob("*.py") if p.stem not in ("__init__", "__main__")}
    tops |= {f"gyroservice.{p.name}" for p in pkg.iterdir() if (p / "__init__.py").exists()}
    assert len(tops) > 20
    assert sorted(tops - on_a_floor) == []

"""The import graph of the project's packages, read from the source with `ast` (nothing is imported): no
cycles, and each package depends only on what README.md says it may (study never on torch, librosa or the
generator; analysis never on flask or the study; contracts on the standard library and jsonschema alone), and
no function-level imports in study/ (which would hide a cycle).
"""

from __future__ import annotations

import ast
import sys
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("generator", "study", "analysis", "contracts", "bench")
FORBIDDEN = {  # package -> top-level modules it must not reach, directly or through the project's modules
    "study": {"torch", "librosa", "generator"},
    "analysis": {"flask", "study"},
}
CONTRACTS_MAY_USE = {"jsonschema", "contracts"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _sources() -> dict[str, tuple[Path, ast.Module]]:
    out = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            out[_module_name(path)] = (path, ast.parse(path.read_text(encoding="utf-8"), str(path)))
    return out


def _imported(module: str, node: ast.Import | ast.ImportFrom, is_package: bool) -> list[str]:
    """The modules an import statement names: `from a import b` is a.b when that is a module, else a."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        parent = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
        base = ".".join([*parent, base] if base else parent)
    known = _sources()
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]


@cache
def _graph() -> dict[str, set[str]]:
    """Module -> every module it imports (the project's and third-party ones, by full name)."""
    graph = {}
    for module, (path, tree) in _sources().items():
        is_package = path.name == "__init__.py"
        graph[module] = {
            name
            for node in ast.walk(tree)
            if isinstance(node, ast.Import | ast.ImportFrom)
            for name in _imported(module, node, is_package)
        }
    return graph


def _internal(name: str) -> str | None:
    """The project module `name` is, or lies in (a.b.c -> a.b when only a.b is a file); None if outside."""
    known = _sources()
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (or a module importing itself): Tarjan."""
    graph = {m: {i for n in names if (i := _internal(n))} for m, names in _graph().items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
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
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph[v]:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _reaches(package: str) -> dict[str, list[str]]:
    """Every top-level module that `package`'s modules import, directly or through the project's modules,
    with one import chain that leads there."""
    chains: dict[str, list[str]] = {}
    todo = [(m, [m]) for m in _graph() if m.split(".")[0] == package]
    seen = {m for m, _ in todo}
    while todo:
        module, chain = todo.pop()
        for name in sorted(_graph()[module]):
            top = name.split(".")[0]
            chains.setdefault(top, [*chain, name])
            inner = _internal(name)
            if inner and inner not in seen:
                seen.add(inner)
                todo.append((inner, [*chain, inner]))
    return chains


def test_the_graph_is_read():
    graph = _graph()
    assert {"study", "study.participant", "contracts", "contracts.manifest"} <= set(graph)
    assert "contracts" in graph["study.manifest"] or "contracts.manifest" in graph["study.manifest"]


def test_no_import_cycles():
    assert _cycles() == []


def test_packages_import_only_what_they_may():
    for package, forbidden in FORBIDDEN.items():
        reached = _reaches(package)
        bad = {name: " -> ".join(reached[name]) for name in sorted(forbidden & set(reached))}
        assert not bad, f"{package} reaches {bad}"


def test_contracts_use_only_the_standard_library_and_jsonschema():
    reached = _reaches("contracts")
    other = {
        name: " -> ".join(chain)
        for name, chain in reached.items()
        if name not in sys.stdlib_module_names and name not in CONTRACTS_MAY_USE and name != "__future__"
    }
    assert not other, other


def test_no_function_level_imports_in_study():
    found = []
    for module, (path, tree) in _sources().items():
        if module.split(".")[0] != "study":
            continue
        for func in ast.walk(tree):
            if isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                for node in ast.walk(func):
                    if isinstance(node, ast.Import | ast.ImportFrom):
                        found.append(f"{path.relative_to(REPO)}:{node.lineno} in {func.name}()")
    assert not found, found

"""The layout's rules, read from the source: dependencies point one way (app → robot →
localisation), no module imports another that imports it back, and no import is put inside a
function to dodge such a cycle (a deferred import is fine for a heavy or optional library, not
to hide that two modules need each other)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("localisation", "robot", "app")
RANK = {name: i for i, name in enumerate(PACKAGES)}  # a package may import those before it


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            if "migrations" in path.parts:
                continue
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` refers to (``a.b.C`` → ``a.b``), or None for a library."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str) -> tuple[set[str], set[str]]:
    """(imported at module level, imported inside a function) project modules of ``module``."""
    tree = ast.parse(MODULES[module].read_text())
    top, deferred = set(), set()

    def visit(node, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                continue  # annotations only
            names = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                names = [f"{child.module}.{a.name}" for a in child.names]
            for n in names:
                target = _resolve(n)
                if target and target != module:
                    (deferred if in_function else top).add(target)
            visit(child, nested)

    visit(tree, False)
    return top, deferred


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


GRAPH = {m: _imports(m) for m in MODULES}


def _reaches(start: str, goal: str) -> list[str] | None:
    """A chain of module-level imports from ``start`` to ``goal``, or None."""
    seen, stack = {start}, [[start]]
    while stack:
        chain = stack.pop()
        for nxt in GRAPH[chain[-1]][0]:
            if nxt == goal:
                return [*chain, nxt]
            if nxt not in seen:
                seen.add(nxt)
                stack.append([*chain, nxt])
    return None


def test_dependencies_point_one_way():
    wrong = [
        f"{m} imports {t}"
        for m, (top, deferred) in GRAPH.items()
        for t in top | deferred
        if RANK[t.split(".")[0]] > RANK[m.split(".")[0]]
    ]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_one_that_imports_it_back(module):
    for target in GRAPH[module][0]:
        back = _reaches(target, module)
        assert back is None, f"{module} → {' → '.join(back)}"


def test_no_import_inside_a_function_dodges_a_cycle():
    dodges = []
    for module, (_, deferred) in GRAPH.items():
        for target in deferred:
            back = _reaches(target, module) if target != module else None
            if back is not None:
                dodges.append(f"{module} defers {target}, which imports it: {' → '.join(back)}")
    assert not dodges, "\n".join(dodges)

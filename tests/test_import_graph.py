"""The package's import graph: no cycles, no private names imported across modules.

Every ``import`` in every module counts, at module level or inside a function
(a function-level import that hides a cycle is still a cycle). Run it as a
script to print the graph's cycles::

    python tests/test_import_graph.py
"""

from __future__ import annotations

import ast
import functools
import re
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "masterhelper"

#: Cycles allowed: none.
KNOWN: set[frozenset] = set()


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> list[tuple[str, list[str], int]]:
    """``(module imported, names taken from it, line)`` for every import in ``path``."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [a.name for a in node.names]
            # ``from . import x`` with x a module: an edge to that module.
            subs = [n for n in names if f"{target}.{n}" in modules]
            out += [(f"{target}.{n}", [], node.lineno) for n in subs]
            rest = [n for n in names if n not in subs]
            if rest or not subs:
                out.append((target, rest, node.lineno))
    return out


@functools.cache
def _extensions() -> frozenset[str]:
    """Compiled modules, by module name: those CMakeLists.txt declares (built elsewhere
    in an editable install) and any ``masterhelper/_*.so`` in the tree."""
    cmake = PACKAGE.parent / "CMakeLists.txt"
    declared = set(re.findall(r"nanobind_add_module\(\s*(\w+)", cmake.read_text())
                   if cmake.is_file() else ())
    return frozenset({f"masterhelper.{n}" for n in declared}
                     | {module_name(p.with_name(p.name.split(".")[0] + ".py"))
                        for p in PACKAGE.rglob("*.so")})


def import_graph() -> dict[str, set[str]]:
    """Each masterhelper module -> the masterhelper modules it imports."""
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules = set(files) | _extensions()
    return {m: {t for t, _, _ in _imports(p, modules) if t in modules and t != m}
            for m, p in files.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def elementary_cycles(graph: dict[str, set[str]], component: list[str]) -> list[list[str]]:
    """Every simple cycle inside one component, each from its smallest module."""
    found = []
    members = set(component)

    def walk(start: str, v: str, path: list[str]) -> None:
        for w in sorted(graph[v] & members):
            if w == start:
                found.append(path[:])
            elif w > start and w not in path:
                walk(start, w, path + [w])

    for s in sorted(component):
        walk(s, s, [s])
    return found


@functools.cache
def _exported(path: Path | None) -> frozenset[str]:
    """The names a module lists in ``__all__`` (its declared interface)."""
    if path is None:
        return frozenset()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return frozenset(e.value for e in getattr(node.value, "elts", [])
                             if isinstance(e, ast.Constant))
    return frozenset()


def private_imports() -> list[str]:
    """``file:line: from X import _name`` for every private name taken across modules."""
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    bad = []
    for m, p in sorted(files.items()):
        for target, names, line in _imports(p, set(files) | _extensions()):
            if target.startswith("masterhelper") and target != m:
                public = _exported(files.get(target))
                bad += [f"{p.relative_to(PACKAGE.parent)}:{line}: from {target} import {n}"
                        for n in names
                        if n.startswith("_") and not n.startswith("__") and n not in public]
    return bad


def test_the_import_graph_has_no_cycles():
    found = {frozenset(c) for c in cycles(import_graph())}
    assert found <= KNOWN, [sorted(c) for c in found - KNOWN]


def test_no_module_imports_another_modules_private_names():
    assert private_imports() == []


def test_the_cycle_finder_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert elementary_cycles(graph, ["a", "b", "c"]) == [["a", "b", "c"]]


if __name__ == "__main__":
    g = import_graph()
    comps = cycles(g)
    print(f"{len(g)} modules, {sum(len(v) for v in g.values())} imports, "
          f"{len(comps)} cyclic component(s)")
    for comp in comps:
        print("component:", ", ".join(comp))
        for c in elementary_cycles(g, comp):
            print("  cycle:", " -> ".join(c + [c[0]]))
    for line in private_imports():
        print("private:", line)
    sys.exit(1 if comps else 0)

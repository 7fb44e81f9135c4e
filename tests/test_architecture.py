"""The package's import graph follows ARCHITECTURE.md: no cycle, no import against the layers.

The graph is built with ``ast`` from every import statement of every module, those inside
functions included, so a lazy import cannot hide an arrow.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "lcfact"

CORE = {"lcfact.errors", "lcfact.types", "lcfact.conventions", "lcfact.scene",
        "lcfact.progress", "lcfact.words"}
RANKS = {"geometry": 1, "kernels": 2, "io": 3, "reports": 4, "api": 5, "cli": 6, "__main__": 6}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def rank(module: str) -> int:
    if module == "lcfact":  # the package's __init__: the public API
        return 5
    if module in CORE:
        return 0
    return RANKS[module.split(".")[1]]


def imports(path: Path, modules: set[str]) -> set[str]:
    """The lcfact modules ``path`` imports: ``from a import b`` counts ``a.b`` where that is a
    module, else ``a``; a name that is no module counts as its nearest enclosing module."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]

    def nearest(name: str) -> str:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found = [nearest(a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found = [nearest(f"{base}.{a.name}") for a in node.names]
        else:
            continue
        out |= {m for m in found if m.startswith("lcfact") and m != me}
    return out


def graph() -> dict[str, set[str]]:
    files = sorted(PACKAGE.rglob("*.py"))
    modules = {module_name(f) for f in files}
    return {module_name(f): imports(f, modules) for f in files}


def test_every_module_has_a_layer():
    """A new top-level module or folder must be given its place in the order first."""
    for module in graph():
        assert module == "lcfact" or module in CORE or module.split(".")[1] in RANKS, module


def test_geometry_imports_only_numpy_and_the_standard_library():
    """The maths loads no compiler, no console, no pycolmap, even lazily."""
    allowed = {"numpy", "scipy", "lcfact", "__future__"} | set(sys.stdlib_module_names)
    for path in sorted((PACKAGE / "geometry").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                roots = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                roots = [node.module.split(".")[0]]
            else:
                continue
            assert set(roots) <= allowed, (path.name, roots)


def test_no_import_against_the_layers():
    bad = [(a, b) for a, targets in graph().items() for b in targets if rank(b) > rank(a)]
    assert bad == []


def test_geometry_knows_no_formats_and_no_compiler():
    for module, targets in graph().items():
        if module.startswith("lcfact.geometry"):
            assert all(rank(t) <= 1 for t in targets), (module, targets)


def test_no_import_cycle():
    g = graph()
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, path: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(g[node]):
            if state.get(nxt) == 1:
                cycle.extend(path[path.index(nxt):] + [node, nxt] if nxt in path else
                             [node, nxt])
                return True
            if state.get(nxt) is None and visit(nxt, [*path, node]):
                return True
        state[node] = 2
        return False

    for node in sorted(g):
        if state.get(node) is None and visit(node, []):
            break
    assert cycle == []


def test_the_core_pulls_in_no_interface():
    """Reading and the maths load neither click, rich, matplotlib nor numba."""
    code = ("import sys, lcfact.io, lcfact.geometry.factorize, lcfact.kernels.triangulate;"
            "print(sorted(m for m in ('click', 'rich', 'matplotlib', 'numba', 'pycolmap')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"

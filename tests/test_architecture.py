"""The import graph: hydro and dem never import each other (or coupling); coupling's rooms import
only downwards; no import cycle; no import inside a function to dodge one.

Read from the sources (ast), so a violation anywhere fails, imported by a test or not."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: coupling's rooms, lowest first: a room imports only rooms before it (cli.py is above all)
ROOMS = ("io", "terrain", "scene", "slope", "run", "analysis", "sweep", "trigrs")
#: modules whose function-level imports are for start-up cost (the CLI, the lazy facade)
LAZY_OK = {"coupling.cli", "coupling"}


def _modules(package: str) -> dict[str, Path]:
    out = {}
    for p in sorted((ROOT / package).rglob("*.py")):
        name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = p
    return out


def _type_checking_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            lines.update(range(node.lineno, node.end_lineno + 1))
    return lines


def _imports(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) of every import in one module."""
    tree = ast.parse(path.read_text())
    skip = _type_checking_lines(tree)
    top = {id(n) for n in tree.body}
    out = []
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if not isinstance(node, (ast.Import, ast.ImportFrom)) or node.lineno in skip:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif node.level:
            base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1])
            mod = f"{base}.{node.module}" if node.module else base
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for t in targets:
            out.append((t, node.lineno, id(node) in top))
    return out


def _internal_graph() -> dict[str, set[str]]:
    mods = _modules("coupling")
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for t, _, top in _imports(m, p):
            if top and t in mods and t != m:
                graph[m].add(t)
    return graph


@pytest.mark.parametrize("package,forbidden", [("hydro", ("dem", "coupling")),
                                               ("dem", ("hydro", "coupling"))])
def test_hydro_and_dem_never_import_each_other(package, forbidden):
    bad = [f"{m}:{line} imports {t}" for m, p in _modules(package).items()
           for t, line, _ in _imports(m, p) if t.split(".")[0] in forbidden]
    assert bad == []


def test_coupling_rooms_import_only_downwards():
    bad = []
    for m, targets in _internal_graph().items():
        parts = m.split(".")
        if len(parts) < 3:  # coupling, coupling.cli, coupling.__main__: above every room
            continue
        rank = ROOMS.index(parts[1])
        for t in targets:
            tp = t.split(".")
            if len(tp) == 2 and tp[1] in ROOMS:  # a room's __init__: its docstring only
                continue
            if len(tp) < 3 or ROOMS.index(tp[1]) > rank:
                bad.append(f"{m} imports {t}")
    assert bad == []
    assert {p.name for p in (ROOT / "coupling").iterdir() if p.is_dir()
            and (p / "__init__.py").exists()} == set(ROOMS)
    for room in ROOMS:  # a room's __init__ holds its docstring, nothing to import around
        tree = ast.parse((ROOT / "coupling" / room / "__init__.py").read_text())
        assert len(tree.body) == 1 and isinstance(tree.body[0], ast.Expr), room


def test_no_import_cycle_between_modules():
    graph = _internal_graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(v: str, path: list[str]) -> None:
        state[v] = 1
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                cycles.append(path[path.index(w):] + [w] if w in path else [v, w])
            elif w not in state:
                visit(w, path + [w])
        state[v] = 2

    for v in sorted(graph):
        if v not in state:
            visit(v, [v])
    assert cycles == []


def test_no_coupling_import_inside_a_function():
    bad = []
    for m, p in _modules("coupling").items():
        if m in LAZY_OK:
            continue
        for t, line, top in _imports(m, p):
            if not top and t.split(".")[0] == "coupling":
                bad.append(f"{m}:{line} imports {t} inside a function")
    assert bad == []


def test_a_run_loads_no_plotting_and_import_coupling_no_taichi():
    code = ("import sys, coupling, coupling.cli; assert 'taichi' not in sys.modules; "
            "import coupling.run.driver, coupling.trigrs.run, coupling.sweep.spec; "
            "bad = [m for m in ('matplotlib', 'taichi') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)

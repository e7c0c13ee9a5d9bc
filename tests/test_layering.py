"""The package's shape, checked on the source: layers, no simulation in product code, no circles.

Every ``import`` and ``from … import`` of the project's own modules is read with :mod:`ast`
(including imports inside functions and under ``TYPE_CHECKING``), so a lazy import does not
hide an edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planning", "navigation", "robot", "dentnav")
LAYER = {"planning": 0, "navigation": 1, "robot": 2, "dentnav": 3}
SIM = ("navigation.sim", "robot.sim")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module that ``name`` (a dotted import target) is, or lives in."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str) -> set[str]:
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            # ``from pkg import sub`` imports the submodule, not pkg's __init__ re-exports
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names
            ]
        else:
            continue
        for t in targets:
            r = _resolve(t)
            if r is not None and r != module:
                out.add(r)
    return out


GRAPH = {m: _imports(m) for m in MODULES}


def _is_sim(module: str) -> bool:
    return any(module == s or module.startswith(s + ".") for s in SIM)


def test_the_tree_is_read():
    """The check sees the real tree (a wrong root would make every test below vacuous)."""
    assert "navigation.tracking.tracker" in MODULES and "robot.controller" in MODULES
    assert "navigation.vision.camera" in GRAPH["navigation.tracking.tracker"]


def test_navigation_is_in_wings():
    flat = sorted(p.name for p in (ROOT / "navigation").glob("*.py"))
    assert flat == ["__init__.py"], flat


@pytest.mark.parametrize("pkg", ["planning", "navigation", "robot"])
def test_no_upward_imports(pkg):
    bad = [
        (m, d)
        for m, deps in GRAPH.items()
        if m.split(".")[0] == pkg
        for d in deps
        if LAYER[d.split(".")[0]] > LAYER[pkg]
    ]
    assert not bad, bad


def test_product_code_imports_no_simulation():
    """The tracker, calibration, guidance, procedure, display, IGT and neural modules and the
    robot's model, controller, tasks, limits and supervisor never import a simulator; only
    the simulators themselves and the command line do."""
    bad = [
        (m, d)
        for m, deps in GRAPH.items()
        if not _is_sim(m) and not m.startswith("dentnav")
        for d in deps
        if _is_sim(d)
    ]
    assert not bad, bad


def test_no_import_circles():
    """No module reaches itself through its imports (Tarjan's strongly connected components)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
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
            # a package's __init__ re-exporting its own submodules is not a circle
            real = [c for c in comp if MODULES[c].name != "__init__.py"]
            if len(real) > 1:
                cycles.append(sorted(real))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles

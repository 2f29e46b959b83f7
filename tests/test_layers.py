"""The package by role (docs/api.md): no module imports from a layer above its own, and
no import circle, counting the imports inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The layers, top down; a module may import its own layer and those below.
LAYERS = {
    "cli": 6,
    "__main__": 6,
    "interop": 5,
    "studies": 5,
    "control": 5,
    "engines": 4,
    "fmu": 3,
    "compiled": 2,
    "paths": 2,
    "scenario": 2,
    "trajectory": 2,
    "core": 1,
    "plants": 1,
    "baselines": 1,
    "scenarios": 0,
    "metrics": 0,
    "errors": 0,
}


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[0] in ("plants", "scenarios"):  # installed as ftcf_fmu.plants, .scenarios
        parts = ("ftcf_fmu", *parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "ftcf_fmu":
        return None
    return 1 if len(parts) == 1 else LAYERS.get(parts[1])


def _imported(f: Path) -> set[str]:
    """Every module ``f`` imports, anywhere in it (functions included), by absolute name."""
    found = set()
    for node in ast.walk(ast.parse(f.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return found


_LIBRARY = sorted((ROOT / "ftcf_fmu").rglob("*.py")) + sorted((ROOT / "plants").glob("*.py"))


def _imports() -> dict[str, set[str]]:
    return {_module(f): {m for m in _imported(f) if _layer(m) is not None} for f in _LIBRARY}


def test_no_module_imports_from_a_layer_above_its_own():
    up = [
        (m, t)
        for m, ts in _imports().items()
        for t in ts
        if _layer(m) is not None and _layer(t) is not None and _layer(t) > _layer(m)
    ]
    assert up == []


def test_there_is_no_import_circle():
    graph = _imports()
    modules = set(graph)
    circles = []

    def walk(node, path):
        for nxt in sorted(graph.get(node, ())):
            if nxt not in modules or nxt == node:
                continue
            if nxt in path:
                circles.append(path[path.index(nxt) :] + [nxt])
            elif len(path) < 12:
                walk(nxt, path + [nxt])

    for m in sorted(graph):
        walk(m, [m])
    # A package importing its own submodules (ftcf_fmu -> ftcf_fmu.core -> ftcf_fmu) is how
    # Python packages work, not a circle between roles; two modules that import each other
    # are one (core/law.py and core/params.py were: law_size now lives in params.py).
    packages = {"ftcf_fmu", "ftcf_fmu.core"}
    real = [c for c in circles if not any(x in packages for x in c)]
    assert real == []


def test_the_library_imports_the_plants_as_ftcf_fmu_plants_only():
    """``plants/`` is installed as ``ftcf_fmu.plants``; importing it as ``plants`` too (a
    checkout on sys.path) would load the same files as a second module object, with
    classes of their own."""
    files = _LIBRARY + sorted((ROOT / "tests").glob("*.py"))
    top = [(f.name, n) for f in files for n in _imported(f) if n.split(".")[0] == "plants"]
    assert top == []

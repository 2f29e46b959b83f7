"""The math is FMI-free: the core and the plants never import fmpy or pythonfmu."""

import ast
import subprocess
import sys

from conftest import ROOT

CORE_DIRS = [ROOT / "ftcf_fmu" / "core", ROOT / "plants"]
CORE_FILES = [ROOT / "ftcf_fmu" / "__init__.py", ROOT / "ftcf_fmu" / "errors.py"]


def imported_modules(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_no_fmi_import_in_core_sources():
    files = CORE_FILES + [f for d in CORE_DIRS for f in d.rglob("*.py")]
    assert len(files) > 5
    allowed = {"numpy", "math", "warnings", "dataclasses", "typing", "__future__", "ftcf_fmu"}
    # the standard library's parser and helpers of plants/equations.py (never casadi)
    allowed |= {"ast", "hashlib", "keyword", "operator"}
    # plants/__init__.py by its own name in a checkout: the package's one module object
    allowed |= {"importlib", "pkgutil", "sys"}
    for f in files:
        mods = set(imported_modules(f))
        assert not mods & {"fmpy", "pythonfmu", "scipy"}, f
        assert mods <= allowed, (f, mods - allowed)


def test_importing_the_core_loads_no_fmi_package():
    code = (
        "import sys, ftcf_fmu, ftcf_fmu.core, ftcf_fmu.plants; "
        "bad = [m for m in ('fmpy', 'pythonfmu', 'scipy') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr

"""ruff is the project's linter and formatter: the tree must pass both."""

import shutil
import subprocess

import pytest
from conftest import ROOT

ruff = shutil.which("ruff")


@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]])
def test_ruff(args):
    assert ruff is not None, "ruff is not installed: it is in the test extra, and required"
    proc = subprocess.run([ruff, *args], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_code_is_kept_out_of_the_format_check():
    """``# fmt: skip`` (or ``fmt: off``) would exempt code from the format check above: none
    is left in the project's Python (279 lines once carried it)."""
    marks = ("fmt: skip", "fmt: off")
    found = [
        f"{p.relative_to(ROOT)}:{i}"
        for folder in ("ftcf_fmu", "plants", "scenarios", "tests", "examples", "benchmarks")
        for p in sorted((ROOT / folder).rglob("*.py"))
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if any(f"# {m}" in line for m in marks) and p.name != "test_lint.py"
    ]
    assert found == [], found


#: The hand-written functions still over 80 lines, and their length today (issue "one
#: closed loop": none over 80). A function may leave this list or get shorter, never
#: longer, and no other may pass 80: splitting one is a change to this table too.
LONG_FUNCTIONS = {}
#: The modules still over 600 lines, and their length today: the same rule.
LONG_MODULES = {}


def _library_files():
    return sorted([*(ROOT / "ftcf_fmu").rglob("*.py"), *(ROOT / "plants").glob("*.py")])


def test_no_function_grows_past_80_lines_and_the_long_ones_only_shrink():
    import ast

    too_long, longest = {}, {}
    for f in _library_files():
        rel = f.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                key = (rel, node.name)
                longest[key] = max(length, longest.get(key, 0))
                # by name: a function of the same name in the same file shares the entry
                if length > LONG_FUNCTIONS.get(key, 80):
                    too_long[key] = length
    assert too_long == {}
    # an entry that is 80 lines or fewer now leaves the table (it cannot grow back)
    assert [k for k in LONG_FUNCTIONS if longest.get(k, 0) <= 80] == []


def test_no_module_grows_past_600_lines_and_the_long_ones_only_shrink():
    too_long, lengths = {}, {}
    for f in _library_files():
        rel = f.relative_to(ROOT).as_posix()
        lengths[rel] = length = len(f.read_text().splitlines())
        if length > 600 and length > LONG_MODULES.get(rel, 600):
            too_long[rel] = length
    assert too_long == {}
    assert [m for m in LONG_MODULES if lengths.get(m, 0) <= 600] == []


def test_the_rk4_step_is_written_once():
    """Classical RK4's weights (``k1 + 2 k2 + 2 k3 + k4``, ``/ 6``) appear in one place of
    the library, ``ftcf_fmu/core/loop.py``: every other RK4 step (the plants', the law's
    hold step, the batch loop, the native FMUs' and the compiled loops' C) is that one,
    called or generated from it (docs/decisions.md, row 44). A hand copy in any .py, .c
    or .h file of the package fails here."""
    import re

    weights = re.compile(r"\+\s*2(\.0)?\s*\*\s*[\w\[\]]+\s*\+\s*2(\.0)?\s*\*\s*[\w\[\]]+\s*\+")
    files = [*(ROOT / "ftcf_fmu").rglob("*.py"), *(ROOT / "plants").glob("*.py")]
    files += [*(ROOT / "ftcf_fmu").rglob("*.c"), *(ROOT / "ftcf_fmu").rglob("*.h")]
    found = sorted(
        str(p.relative_to(ROOT))
        for p in files
        if "__pycache__" not in p.parts and weights.search(p.read_text(encoding="utf-8"))
    )
    assert found == ["ftcf_fmu/core/loop.py"]


def test_a_function_imports_only_to_defer_an_import_a_command_would_pay_and_says_so():
    """A module's imports are at its top, where they cost nothing a command does not pay
    already; inside a function (at any depth: an ``if``, a ``try``) only an import whose
    cost a command's start would otherwise pay, each saying why in a ``# deferred:``
    comment on its lines or the line above: the milliseconds it costs after its module
    is imported (measured in a fresh process: ``import M`` then ``import X``), the heavy
    library it loads (fmpy, CasADi, SciPy, matplotlib, ...), a circle of imports, or a
    module a platform may lack (``fcntl``). An import that costs nothing there (already
    loaded by its module's own imports) is at the top."""
    import ast

    found, count = [], 0
    for p in [*(ROOT / "ftcf_fmu").rglob("*.py"), *(ROOT / "plants").glob("*.py")]:
        lines = p.read_text(encoding="utf-8").splitlines()
        seen = set()
        for f in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for s in ast.walk(f):
                if not isinstance(s, ast.Import | ast.ImportFrom) or s.lineno in seen:
                    continue
                seen.add(s.lineno)
                count += 1
                if "# deferred: " not in "\n".join(lines[s.lineno - 2 : s.end_lineno]):
                    found.append(f"{p.relative_to(ROOT)}:{s.lineno}")
    assert count > 0  # the walk finds the package's function-local imports
    assert not found, found

"""ruff is the project's linter and formatter: the tree must pass both."""

import shutil
import subprocess

import pytest
from conftest import ROOT

ruff = shutil.which("ruff")


@pytest.mark.skipif(ruff is None, reason="ruff is not installed (it is in the test extra)")
@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]])
def test_ruff(args):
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

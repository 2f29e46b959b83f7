"""The repository's own documents: the law's account is here and every pointer to it resolves."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAW = ROOT / "docs" / "law.md"
SOURCES = sorted(
    p
    for pattern in (
        "*.md",
        "docs/*.md",
        "ftcf_fmu/**/*.py",
        "plants/*.py",
        "scenarios/*.toml",
        "tests/*.py",
        "docs/*.py",
    )
    for p in ROOT.glob(pattern)
    if p.name != "test_docs.py"
)


def _sections() -> set[str]:
    text = LAW.read_text()
    return (
        set(re.findall(r"^## §(\d+)", text, re.M))
        | set(re.findall(r"^### §(\d+\.\d+)", text, re.M))
        | {f"6.{n}" for n in re.findall(r"^(\d+)\. \*\*", text.split("## §6")[1], re.M)}
    )


def test_the_law_has_sections_one_to_nine_and_the_eight_decisions():
    assert _sections() == (
        {str(k) for k in range(1, 10)}
        | {f"6.{k}" for k in range(1, 9)}
        | {f"9.{k}" for k in range(1, 6)}
    )


def _violations(path: Path, root: Path = ROOT) -> list[str]:
    text = path.read_text(encoding="utf-8")
    found = []
    if "../shared" in text:
        found.append("points outside the repository (../shared)")
    if re.search(r"\bspec (section |§)?\d", text, re.IGNORECASE):
        found.append("cites 'spec N', not docs/law.md §N")
    found += [
        f"cites docs/law.md §{ref}, which does not exist"
        for ref in re.findall(r"docs/law\.md §(\d+(?:\.\d+)?)", text)
        if ref not in _sections()
    ]
    return [f"{path.relative_to(root)}: {v}" for v in found]


def test_the_checker_finds_a_bad_pointer(tmp_path):
    bad = tmp_path / "docs" / "bad_pointer.md"  # never inside the checkout
    bad.parent.mkdir()
    bad.write_text("see docs/law.md §10 and spec 6.7 and ../shared/spec/control-law.md")
    assert len(_violations(bad, tmp_path)) == 3


def test_no_pointer_outside_the_repository_and_every_law_section_exists():
    assert len(SOURCES) > 50
    assert [v for p in SOURCES for v in _violations(p)] == []


def test_the_cli_page_is_the_parsers():
    """docs/cli.md's reference part is what docs/cli_reference.py writes from the parser
    now: an option added, renamed or reworded in the parser and not in the page fails."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "cli_reference", ROOT / "docs" / "cli_reference.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (ROOT / "docs" / "cli.md").read_text()
    want = mod.render()
    assert "--start-value TABLE.KEY VALUE" in want and "### `ftcf fixed-time`" in want
    assert mod.page_with(want, text) == text, (
        "docs/cli.md is not the parser's: run python docs/cli_reference.py"
    )


def test_the_fmu_variables_page_is_what_its_command_writes(built_fmus):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "fmu_variables", ROOT / "docs" / "fmu_variables.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    folder = built_fmus["FtcfController2"].parent
    assert (ROOT / "docs" / "fmu-variables.md").read_text() == mod.render(folder), (
        "docs/fmu-variables.md is stale: run python docs/fmu_variables.py build/fmus"
    )


def test_no_issue_numbers_and_the_readme_is_a_landing_page():
    """Say what a thing is and why, not which issue asked for it; the README stays a
    landing page (at most 220 lines) whose every docs/ page exists; the licence and the
    citation (with the paper's DOI) are there."""
    pattern = re.compile(r"\bissues? #?\d", re.IGNORECASE)
    hits = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in SOURCES + sorted(ROOT.glob("benchmarks/*.py")) + sorted(ROOT.glob("examples/*.py"))
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line) and "pythonfmu issue" not in line
    ]
    assert hits == []
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 220
    missing = [d for d in re.findall(r"`(docs/[\w./-]+)`", readme) if not (ROOT / d).exists()]
    assert missing == []
    assert "Python 3.11" in readme.split("python -m pip install")[0]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert "10.3390/math12233816" in (ROOT / "CITATION.cff").read_text()


def test_the_output_feedback_page_s_table_is_the_study_s_output():
    """docs/output-feedback.md quotes docs/output-feedback/output_feedback.csv, which
    `ftcf output-feedback --out docs/output-feedback` writes: every figure of its summary
    table is the CSV's, to the 3 digits it shows."""
    import csv

    rows = list(csv.DictReader((ROOT / "docs/output-feedback/output_feedback.csv").open()))
    got = {(r["scenario"], r["controller"], float(r["noise"])): float(r["max_after"]) for r in rows}
    page = (ROOT / "docs/output-feedback.md").read_text()
    table = page.split("| case | band |")[1].split("\n\n")[0].splitlines()[2:]
    assert len(table) == 9
    for line in table:
        cells = [c.strip().strip("*") for c in line.strip("|").split("|")]
        case = cells[0]
        for noise, cell in zip((0.0, 1e-4, 1e-3), cells[2:5], strict=True):
            state, output = (float(v.strip().strip("*")) for v in cell.split("/"))
            assert state == pytest.approx(got[(case, "state", noise)], rel=6e-3), (case, noise)
            assert output == pytest.approx(got[(case, "output", noise)], rel=6e-3), (case, noise)


#: The fixed-time study's reports and the scenario each was made on (docs/comparison.md).
FIXED_TIME_REPORTS = {
    "docs/fixed-time": "ex2_case1",  # the batch path, every law, e0 to 10
    "docs/fixed-time/to-1e6": "ex2_case1",  # the oracle, e0 to 1e6
    "docs/fixed-time/double-integrator": "docs/fixed-time/double_integrator.toml",
}


def test_the_fixed_time_pages_are_the_study_s_output():
    """Each docs/fixed-time report is what `ftcf fixed-time --table` makes of the CSV next
    to it (the command that wrote both), and every table row of docs/comparison.md's
    fixed-time section is a row of one of these reports, as written."""
    import warnings

    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario
    from ftcf_fmu.studies.fixedtime import _bands_of, bounds_for, markdown, read_table

    reports = []
    for folder, scenario in FIXED_TIME_REPORTS.items():
        rows = read_table(ROOT / folder / "fixed_time.csv")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            sc = load_scenario(ROOT / scenario if scenario.endswith(".toml") else scenario)
        page = (ROOT / folder / "fixed_time.md").read_text()
        for band in _bands_of(rows):
            md = markdown(rows, bounds_for(sc), band=band, horizon=rows[0]["horizon"])
            assert md in page, (folder, band)
        if folder != "docs/fixed-time":  # the study to e0 = 1e6, on the oracle
            assert max(r["e0"] for r in rows) == 1e6, folder
            # the oracle's CVODE, and RK45 only where CVODE stopped, which the row says
            assert {r["method"].split(" ")[0] for r in rows} <= {"cvode", "RK45"}, folder
            rk45 = [r["method"] for r in rows if r["method"].startswith("RK45")]
            assert all("; CVODE stopped (" in m for m in rk45), folder
        reports.append(page)
    section = (ROOT / "docs/comparison.md").read_text().split("## The fixed-time study")[1]
    section = section.split("\n## ")[0]
    quoted = [
        line
        for line in section.splitlines()
        if line.startswith("| ") and not line.startswith("| law |") and "---" not in line
    ]
    assert len(quoted) >= 6
    missing = [line for line in quoted if not any(line in page for page in reports)]
    assert missing == []


def _quoted_output(page: str, command: str) -> list[str]:
    """The indented block that follows ``    command`` and a blank line on ``page``."""
    lines = page.splitlines()
    at = lines.index(f"    {command}")
    assert lines[at + 1] == "", command
    block = []
    for line in lines[at + 2 :]:
        if not line.startswith("    "):
            break
        block.append(line.strip())
    return block


#: Each quick check script's printed lines as a page quotes them: (page, command), with
#: its wall times left out of the comparison (they are the machine's).
QUICK_CHECKS = [
    ("docs/results.md", "python docs/convergence_check.py scenarios/ex2_case1.toml 2"),
    ("docs/accuracy.md", "python docs/accuracy_check.py scenarios/ex2_case1.toml 10"),
    (
        "docs/own-plant.md",
        "ftcf run scenarios/pendulum_equations.toml --engine monolithic --out out",
    ),
]


@pytest.mark.parametrize(("page", "command"), QUICK_CHECKS, ids=[c[0] for c in QUICK_CHECKS])
def test_a_quoted_check_is_what_its_command_prints(page, command, tmp_path):
    """The figures a page quotes from a check script or a quick ``ftcf run`` are what the
    command prints now: the same lines, but for the wall times and the files written."""
    import subprocess
    import sys

    argv = command.split()
    if argv[0] == "ftcf":  # into a folder of the test's: the page's `out` is the user's
        argv = ["-m", "ftcf_fmu", *argv[1 : argv.index("--out") + 1], str(tmp_path)]
    else:
        argv = argv[1:]
    out = subprocess.run(
        [sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    wall = re.compile(r"\d+(\.\d+)? s wall")
    lines = [line.strip().split("; wrote ")[0] for line in out.splitlines()]
    printed = [wall.sub("_ s wall", line) for line in lines if line]
    quoted = [
        wall.sub("_ s wall", line) for line in _quoted_output((ROOT / page).read_text(), command)
    ]
    assert quoted == printed


def test_the_filter_gain_pages_quote_the_study_s_own_pages():
    """docs/filter-gains.md quotes the tables its commands write to
    docs/filter-gains-<scenario>.md, row for row (the same rows in the same order)."""
    page = (ROOT / "docs/filter-gains.md").read_text()
    for name in ("ex2_case1", "third_order_diode"):
        written = [
            line
            for line in (ROOT / f"docs/filter-gains-{name}.md").read_text().splitlines()
            if line.startswith("|")
        ]
        assert len(written) >= 5, name
        assert "\n".join(written) in page, name

"""In CI a skip for want of a tool the product needs fails (tests/ci_skips.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ci_skips import needs, platform_lacks, tool_of, verdict

CI = {"CI": "true"}


@pytest.mark.parametrize(
    "reason, tool",
    [
        ("needs cc: no C compiler (cc or gcc) on PATH", "cc"),
        ("needs casadi: CasADi is not installed (pip install casadi)", "casadi"),
        ("needs mingw: no x86_64-w64-mingw32-gcc (apt-get install gcc-mingw-w64-x86-64)", "mingw"),
        ("needs qemu: no qemu-aarch64 to run aarch64 binaries", "qemu"),
        ("needs cmake: fmpy compile needs cmake", "cmake"),
        # free text is never read: words that name a tool declare nothing
        ("no C compiler (cc or gcc) on PATH", None),
        ("no wine to run win64 binaries (apt-get install wine64)", None),
        ("not a git checkout: the wheel is built from the tracked files", None),
        ("needs gcc: not a tool of TOOLS", None),
    ],
)
def test_a_skip_reason_declares_its_tool(reason, tool):
    assert tool_of(reason) == tool


def test_needs_skips_with_the_declaration_and_refuses_an_unknown_tool():
    with pytest.raises(pytest.skip.Exception, match="^needs wine: no wine here$"):
        needs("wine", "no wine here")
    with pytest.raises(ValueError, match="needs\\('gcc'\\): the tools are wine"):
        needs("gcc", "x")


@pytest.mark.parametrize("ci", ["true", "1", "yes", "TRUE"])
def test_in_ci_a_toolchain_skip_is_a_failure_naming_the_tool(ci):
    message = verdict(
        "needs cc: no C compiler (cc or gcc) on PATH", {"CI": ci}, system="linux", machine="x86_64"
    )
    assert message is not None and "want of cc" in message
    assert "FTCF_CI_PLATFORM_LACKS=cc" in message


@pytest.mark.parametrize("env", [{}, {"CI": "false"}, {"CI": ""}])
def test_outside_ci_every_skip_stands(env):
    assert verdict("needs cc: no C compiler on PATH", env, system="linux", machine="x86_64") is None


def test_other_skips_stand_in_ci():
    assert verdict("not a git checkout", CI, system="linux", machine="x86_64") is None


@pytest.mark.parametrize(
    "system, machine, lacks",
    [
        ("linux", "x86_64", set()),
        ("linux", "aarch64", {"wine"}),
        ("darwin", "arm64", {"mingw", "aarch64", "wine", "qemu"}),
        ("win32", "AMD64", {"mingw", "aarch64", "wine", "qemu"}),
    ],
)
def test_what_a_platform_truly_lacks(system, machine, lacks):
    assert set(platform_lacks({}, system=system, machine=machine)) == lacks
    wine = "needs wine: no wine to run win64 binaries (apt-get install wine64)"
    assert (verdict(wine, CI, system=system, machine=machine) is None) == ("wine" in lacks)


def test_ftcf_no_compiled_lets_the_compiled_paths_skip():
    env = {**CI, "FTCF_NO_COMPILED": "1"}
    assert verdict("needs cc: no compiled loop", env, system="linux", machine="x86_64") is None
    assert (
        verdict("needs wine: no wine to run x", env, system="linux", machine="x86_64") is not None
    )


def test_a_declared_lack_lets_the_skip_stand_and_an_unknown_name_is_refused():
    env = {**CI, "FTCF_CI_PLATFORM_LACKS": "qemu, cmake"}
    assert (
        verdict("needs cmake: fmpy compile needs cmake", env, system="linux", machine="x86_64")
        is None
    )
    assert verdict("needs cc: no C compiler", env, system="linux", machine="x86_64") is not None
    with pytest.raises(ValueError, match="names 'gcc'; the tools are wine, qemu"):
        platform_lacks({"FTCF_CI_PLATFORM_LACKS": "gcc"}, system="linux", machine="x86_64")


def test_the_suites_hook_fails_such_a_skip_in_ci_only(tmp_path):
    """A test of two skips run by pytest with the suite's conftest: with CI=true the
    compiler skip fails and the other stands; without CI both skip."""
    tests = Path(__file__).resolve().parent
    (tmp_path / "conftest.py").write_text(
        "import importlib.util, sys\n"
        f"sys.path.insert(0, {str(tests)!r})\n"
        f"spec = importlib.util.spec_from_file_location('suite', {str(tests / 'conftest.py')!r})\n"
        "suite = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(suite)\n"
        "pytest_runtest_makereport = suite.pytest_runtest_makereport\n"
        "pytest_make_collect_report = suite.pytest_make_collect_report\n"
    )
    (tmp_path / "test_two.py").write_text(
        "import pytest\n\n"
        "def test_needs_cc():\n    pytest.skip('needs cc: no C compiler (cc or gcc) on PATH')\n\n"
        "def test_needs_git():\n    pytest.skip('not a git checkout')\n"
    )

    def run(ci: str):
        env = {**os.environ, "CI": ci}
        env.pop("FTCF_CI_PLATFORM_LACKS", None)
        cmd = [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-rA",
            "-p",
            "no:xdist",
            "-p",
            "no:cacheprovider",
            "-o",
            "addopts=",
            "--rootdir",
            str(tmp_path),
            str(tmp_path),
        ]
        return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env)

    ci = run("true")
    assert ci.returncode == 1, ci.stdout
    assert "1 failed, 1 skipped" in ci.stdout and "want of cc" in ci.stdout
    local = run("false")
    assert local.returncode == 0, local.stdout
    assert "2 skipped" in local.stdout


def test_platform_tools_fails_when_apt_get_fails(tmp_path):
    """.ci/platform-tools with none of the tools on PATH and an apt-get that fails."""
    import shutil

    script = Path(__file__).resolve().parents[1] / ".ci" / "platform-tools"
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    for tool in ("mktemp", "tail", "rm", "cat"):
        (bin_ / tool).symlink_to(shutil.which(tool))
    (bin_ / "id").write_text("#!/bin/sh\necho 0\n")
    (bin_ / "apt-get").write_text("#!/bin/sh\necho 'E: Unable to locate package' >&2\nexit 100\n")
    for f in ("id", "apt-get"):
        (bin_ / f).chmod(0o755)
    env = {"PATH": str(bin_), "HOME": str(tmp_path)}
    r = subprocess.run([shutil.which("bash"), str(script)], capture_output=True, text=True, env=env)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "apt-get could not install gcc-mingw-w64-x86-64" in r.stderr
    assert "E: Unable to locate package" in r.stderr

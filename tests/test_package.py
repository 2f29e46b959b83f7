"""The installable package (docs/install.md): the packaged scenarios, the FMU folder of an
installed wheel, the tools looked up in the running Python's environment, and the wheel
itself installed in a fresh venv and run from an empty folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from ci_skips import needs

from ftcf_fmu import paths
from ftcf_fmu.cli import main
from ftcf_fmu.compiled.toolchain import find_tool
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import (
    SCENARIO_DIR,
    load_scenario,
    packaged_scenarios,
    replace_scenario_text,
)

ROOT = Path(__file__).resolve().parents[1]


def test_a_bare_name_loads_the_packaged_scenario():
    sc = load_scenario("ex2_case1")
    assert sc.name == "ex2_case1" and sc.path == SCENARIO_DIR / "ex2_case1.toml"
    assert load_scenario("ex2_case1.toml").name == "ex2_case1"


def test_an_unknown_name_lists_the_packaged_scenarios():
    with pytest.raises(ScenarioError) as err:
        load_scenario("ex2_case9")
    msg = str(err.value)
    assert "ex2_case9: no such scenario file" in msg
    assert all(name in msg for name in packaged_scenarios())


def test_a_path_with_a_folder_is_never_taken_for_a_name(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file$"):
        load_scenario(tmp_path / "ex2_case1.toml")


def test_ftcf_scenarios_lists_every_packaged_scenario_and_sweep(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = {line.split()[1] for line in lines if not line.startswith("#")}
    assert names == set(packaged_scenarios()) | set(packaged_scenarios(sweeps=True))
    assert any("Paper Example 2, case 1" in line for line in lines)


def test_ftcf_run_of_an_unknown_name_is_one_line_and_exit_2(capsys):
    assert main(["run", "ex2_case9", "--engine", "monolithic"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ex2_case1" in err[0] and "ftcf scenarios" in err[0]


def test_a_reader_that_left_the_pipe_is_exit_141_with_nothing_on_stderr():
    """`ftcf scenarios | head`: the pipe's read end closed before ftcf writes (printed
    'ftcf: error: [Errno 32] Broken pipe' and exit 2 before)."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "ftcf_fmu", "scenarios"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == ""


def test_the_sweep_command_takes_a_packaged_sweep_by_name(capsys):
    assert main(["check", "ex2_x0_grid"]) in (0, 1)  # a name, not a file: no "no such file"
    out = capsys.readouterr()
    assert "no such" not in out.err


def test_a_scenario_inside_the_installed_package_is_never_written(monkeypatch, tmp_path):
    pkg = Path(paths.__file__).resolve().parent  # ftcf_fmu/
    target = pkg / "scenarios" / "ex2_case1.toml"  # where a wheel puts it
    with pytest.raises(ScenarioError, match="inside the installed package"):
        replace_scenario_text(target, "name = 'x'\n", "the tuned gains")
    assert not target.exists()


def test_an_installed_wheel_builds_its_fmus_into_the_users_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("FTCF_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert paths.fmu_dir() == ROOT / "build" / "fmus"  # this checkout
    monkeypatch.setattr(paths, "source_checkout", lambda: None)  # as a wheel
    assert paths.fmu_dir() == tmp_path / "cache" / "ftcf-fmu" / "fmus"
    monkeypatch.setenv("FTCF_FMU_DIR", str(tmp_path / "mine"))
    assert paths.fmu_dir() == tmp_path / "mine"


def test_the_oracle_leaves_nothing_in_the_working_folder_and_its_next_process_loads_it(
    tmp_path,
):
    """The monolithic oracle's compiled closed loop is kept in the compiled cache (the
    batch's ``ftcf_loop_<structure>`` library, which CVODE integrates), and the next
    process loads it and gives the same bits; nothing is written into the working
    folder (CasADi's JIT of the oracle up to 0.2.0 once left jit_tmp*.c and
    tmp_casadi_compiler_shell*.so there)."""
    from ftcf_fmu.compiled.toolchain import _compiler

    if _compiler() is None:
        needs("cc", "the oracle's compiled loop needs a C compiler")
    work, tmp, compiled = tmp_path / "work", tmp_path / "tmp", tmp_path / "compiled"
    work.mkdir()
    tmp.mkdir()
    code = (
        "from ftcf_fmu import load_scenario, simulate_monolithic\n"
        "import hashlib\n"
        "r = simulate_monolithic(load_scenario('ex2_case1'), stop_time=0.2)\n"
        "print(hashlib.sha256(r.x.tobytes()).hexdigest(), r.method.split(' ')[0])\n"
    )

    def run(compiled_dir):
        env = {**os.environ, "TMPDIR": str(tmp), "FTCF_COMPILED_DIR": str(compiled_dir)}
        env.pop("FTCF_NO_COMPILED", None)
        r = subprocess.run(
            [sys.executable, "-c", code],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        assert list(work.iterdir()) == []
        return r.stdout.split()

    first = run(compiled)
    (lib,) = compiled.glob("ftcf_loop_*/*.so")  # the first process built it
    built = lib.stat().st_mtime_ns
    second = run(compiled)
    assert first == second and first[1] == "cvode", (first, second)
    assert list(compiled.glob("ftcf_loop_*/*.so")) == [lib]
    assert lib.stat().st_mtime_ns == built  # the second process loaded it, not built again
    assert list(tmp.iterdir()) == []


def test_an_fmu_folder_that_cannot_be_written_is_one_line_naming_it(monkeypatch, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("FTCF_FMU_DIR", str(blocker / "fmus"))
    assert main(["run", "ex2_case1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"cannot write the FMU folder {blocker / 'fmus'}" in err and "FTCF_FMU_DIR" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_tool_in_the_pythons_scripts_folder_is_found_without_path(monkeypatch, tmp_path):
    scripts = tmp_path / "bin"
    scripts.mkdir()
    tool = scripts / "ftcf-test-tool"
    tool.write_text("#!/bin/sh\n")
    tool.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    real = sysconfig.get_path
    monkeypatch.setattr(
        sysconfig,
        "get_path",
        lambda n, *a, **k: str(scripts) if n == "scripts" else real(n, *a, **k),
    )
    assert find_tool("ftcf-test-tool") == str(tool)
    assert find_tool("ftcf-no-such-tool") is None


# ------------------------------------------------------------------------- the wheel
def _source_copy(dest: Path) -> Path:
    """The checkout's files (tracked or not ignored, as they are now) in ``dest``: the build writes its
    own ``build/`` and ``*.egg-info`` there, not in the checkout."""
    files = (
        subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        )
        .stdout.decode()
        .split("\0")
    )
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the wheel is built from the tracked files")
    src = _source_copy(tmp_path_factory.mktemp("src"))
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("ftcf_fmu-*.whl")
    return whl


def test_the_wheel_holds_one_top_level_package_and_the_scenarios(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"ftcf_fmu"}
    assert "ftcf_fmu/scenarios/ex2_case1.toml" in names
    assert "ftcf_fmu/plants/models.py" in names
    assert "ftcf_fmu/fmu/native/c/fmi2.c" in names
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(wheel).read(meta).decode()
    assert "License-Expression: MIT" in text


def _see_this_environments_packages(py: Path) -> None:
    """Let the venv of ``py`` import the packages of the environment running the suite,
    after its own: a ``.pth`` file with this environment's site folders. (``venv
    --system-site-packages`` from inside a venv gives the *base* interpreter's packages,
    not this venv's.) Only the folders are added, not their ``.pth`` files, so an
    editable install of this project here does not shadow the wheel."""
    import sysconfig

    folders = dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib")])
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    (Path(site) / "_suite_environment.pth").write_text("\n".join(folders) + "\n")


@pytest.mark.slow
def test_the_wheel_runs_ex2_case1_native_from_an_empty_folder(wheel, tmp_path):
    """A venv with the wheel (its dependencies from this environment, which CI installed
    from the same pyproject.toml), an empty folder, no FTCF_FMU_DIR: the FMUs are built
    into the user's cache folder, the scenario is the packaged one, the claim holds, and
    nothing new appears inside site-packages."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    _see_this_environments_packages(py)
    r = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    site = Path(
        subprocess.run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    before = sorted(str(p) for p in site.rglob("*"))
    work = tmp_path / "empty"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FTCF_")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    where = subprocess.run(
        [str(py), "-c", "import ftcf_fmu; print(ftcf_fmu.__file__)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr
    r = subprocess.run(
        [str(venv / "bin" / "ftcf"), "run", "ex2_case1", "--native"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "(band 0.01: pass)" in r.stdout, r.stdout
    fmus = tmp_path / "cache" / "ftcf-fmu" / "fmus"
    assert (fmus / "FtcfController2Native.fmu").is_file(), r.stderr
    assert sorted(p.name for p in work.iterdir()) == ["out"]
    assert sorted(str(p) for p in site.rglob("*")) == before


def test_every_package_folder_is_in_the_wheel_s_list():
    """pyproject.toml lists the packages by hand (plants/ and scenarios/ are mapped into
    ftcf_fmu): a folder with an __init__.py left out of the list is missing from the
    wheel, and only the slow wheel test would notice."""
    import tomllib

    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "ftcf_fmu").rglob("__init__.py")
    }
    found |= {"ftcf_fmu.plants", "ftcf_fmu.scenarios"}
    assert found == listed


def test_the_plants_folder_by_its_own_name_is_the_packages_one_module():
    """In a checkout, ``import plants`` (the folder at the top, by its own name) and the
    installed ``ftcf_fmu.plants`` are one module object, not two copies of the same
    classes (a plant made through one failed ``isinstance`` through the other)."""
    import subprocess
    import sys

    code = (
        "import sys, plants, plants.base, ftcf_fmu.plants as p;"
        "assert plants is p, 'two module objects';"
        "assert sys.modules['plants.base'] is sys.modules['ftcf_fmu.plants.base'];"
        "assert plants.PLANTS['pulled_car'] is p.PLANTS['pulled_car']"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr

"""Shared fixtures: the closed-loop runs are made once per session and reused."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from ftcf_fmu.errors import ConditionWarning

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER_CASES = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")


#: The test files that take longest, longest first (seconds of one worker, summed from
#: ``python -m pytest --durations=0`` on 2026-12-22): pytest-xdist hands out whole files
#: (``--dist loadfile``) in collection order (``--no-loadscope-reorder``), and a long
#: file started last would leave the other core idle at the end.
SLOW_FIRST = (
    "test_c_host.py",  # 84.7
    "test_host_safety.py",  # 62.7
    "test_reproduce.py",  # 49.9
    "test_native.py",  # 45.4
    "test_worked_examples.py",  # 37.3
    "test_native_robustness.py",  # 37.0
    "test_package.py",  # 33.1
    "test_platforms.py",  # 25.5
    "test_me_slave.py",  # 17.6
    "test_cli.py",  # 17.0
    "test_crosscheck.py",  # 16.0
    "test_fmus.py",  # 15.1
    "test_output_feedback.py",  # 15.1
    "test_modelexchange.py",  # 14.9
)


def pytest_collection_modifyitems(session, config, items):
    """The files of :data:`SLOW_FIRST` first, in its order; the rest as collected (a
    stable sort: every worker collects the same order, as xdist requires)."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def pytest_runtest_setup(item):
    """``@pytest.mark.needs(tool, probe, why)``: the test skips through
    ``ci_skips.needs(tool, why)`` where ``probe()`` is false. The probe runs when the test
    does, never at collection (a probe that builds or loads a compiled library would do
    so in every xdist worker for every file collected)."""
    for mark in item.iter_markers("needs"):
        tool, probe, why = mark.args
        if not probe():
            from ci_skips import needs

            needs(tool, why)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """In CI, a skip for want of a compiler, a cross toolchain, wine or qemu fails
    (tests/ci_skips.py says when the platform truly lacks one)."""
    outcome = yield
    _fail_ci_skip(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """The same for a whole module skipped at import."""
    outcome = yield
    _fail_ci_skip(outcome.get_result())


def _fail_ci_skip(report) -> None:
    from ci_skips import skip_reason, verdict

    reason = skip_reason(report)
    message = None if reason is None else verdict(reason)
    if message is not None:
        report.outcome, report.longrepr = "failed", message


def _untracked(root: Path) -> set[str] | None:
    """The untracked files of the checkout that git does not ignore, or None (no git)."""
    import subprocess

    try:
        r = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "-uall"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if r.returncode != 0:
        return None
    return {line[3:] for line in r.stdout.splitlines() if line.startswith("?? ")}


def pytest_sessionstart(session):
    if not hasattr(session.config, "workerinput"):  # the controller, not an xdist worker
        session.config._ftcf_untracked = _untracked(ROOT)


def pytest_sessionfinish(session, exitstatus):
    """The suite leaves nothing in the checkout: a file it wrote that git neither tracks
    nor ignores fails the run (CasADi's JIT once left 27 in the root)."""
    before = getattr(session.config, "_ftcf_untracked", None)
    after = None if before is None else _untracked(ROOT)
    if after is None:
        return
    new = sorted(after - before)
    if new:
        shown = ", ".join(new[:10]) + (f" and {len(new) - 10} more" if len(new) > 10 else "")
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(
                f"FAILED: the suite left {len(new)} file(s) in the checkout: {shown}", red=True
            )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_report_header(config):
    from ci_skips import in_ci, platform_lacks

    if in_ci():
        lacks = platform_lacks()
        said = "; ".join(f"{t}: {why}" for t, why in lacks.items()) or "nothing"
        return f"CI: a test skipped for want of a tool fails; this platform lacks {said}"
    return None


def casadi_me_fmu(folder: Path, name: str, equations) -> Path:
    """An FMI 3.0 Model Exchange FMU ``name`` from CasADi's DaeBuilder, built in
    ``folder`` (CasADi compiles in the current folder): ``equations(dae, ca)`` declares
    its variables and equations. Skips where CasADi or a C compiler is missing."""
    import os

    import casadi as ca
    import fmpy

    from ftcf_fmu.compiled.toolchain import native_unavailable

    if native_unavailable() is not None:
        from ci_skips import needs_native

        needs_native(native_unavailable())
    here = os.getcwd()
    os.chdir(folder)
    try:
        dae = ca.DaeBuilder(name)
        equations(dae, ca)
        headers = {"include_dirs": [str(Path(fmpy.__file__).parent / "c-code")]}
        files = dae.compile_fmu(dae.export_fmu(), headers)
        return Path(dae.pack_fmu(files, {})).resolve()
    finally:
        os.chdir(here)


def load(name: str):
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(SCENARIOS / f"{name}.toml")


@pytest.fixture(scope="session")
def monolithic_run():
    """``monolithic_run(name)``: the scenario's full monolithic run, cached."""
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    cache: dict[str, object] = {}

    def get(name: str):
        if name not in cache:
            cache[name] = simulate_monolithic(load(name))
        return cache[name]

    return get


@pytest.fixture(scope="session")
def example_fmus():
    """``build/examples/DcMotor.fmu``, the user's plant FMU that
    ``scenarios/dc_motor_fmu.toml`` names, built from ``examples/dc_motor_fmu.py`` by
    the command its docs give (into a private folder, then moved into place: parallel
    workers may both build it), and ``CasadiDcMotor.fmu`` (FMI 3.0 Model Exchange) of
    ``scenarios/dc_motor_casadi.toml`` from ``examples/casadi_dc_motor.py`` likewise.
    Returns the folder."""
    import os
    import subprocess
    import sys
    import tempfile

    dest = ROOT / "build" / "examples"
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pythonfmu",
                "build",
                "-f",
                str(ROOT / "examples" / "dc_motor_fmu.py"),
                "--dest",
                tmp,
            ],
            check=True,
            capture_output=True,
        )
        os.replace(Path(tmp) / "DcMotor.fmu", dest / "DcMotor.fmu")
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        subprocess.run(
            [sys.executable, str(ROOT / "examples" / "casadi_dc_motor.py"), "--dest", tmp],
            check=True,
            capture_output=True,
        )
        os.replace(Path(tmp) / "CasadiDcMotor.fmu", dest / "CasadiDcMotor.fmu")
    return dest


@pytest.fixture(scope="session", autouse=True)
def private_tmp(tmp_path_factory):
    """The suite's temporary files (fmpy's extraction of every FMU it loads, the
    pythonfmu FMUs' folders) in pytest's own temporary folder, which pytest prunes to
    its last three runs, and not in /tmp: one run of the suite left some 4,000 extracted
    FMUs there. Subprocesses get it through TMPDIR."""
    import os
    import tempfile

    d = str(tmp_path_factory.mktemp("tmp"))
    before = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = d, d
    yield d
    if before[0] is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = before[0]
    tempfile.tempdir = before[1]


@pytest.fixture(scope="session", autouse=True)
def default_fmus(private_tmp):
    """The engines run FMUs that are built already; the tests that call them without a
    folder use the default one (build/fmus or FTCF_FMU_DIR), built here once as `ftcf
    run` builds it (nothing when it is up to date; each FMU under a lock of its own, so the
    workers share the build)."""
    from ftcf_fmu.fmu.build import ensure_fmus

    return ensure_fmus()


@pytest.fixture(scope="session")
def built_fmus(default_fmus):
    """Every FMU of the project (controllers for n = 2 and 3, the baselines, the plants,
    the reference, and the native twins for every platform a compiler here can build,
    with their FMI 3.0 versions), as the default FMU folder holds them after one build
    shared by every test process: ``{model identifier: path}``. Tests copy them before
    they change one."""
    from ftcf_fmu.fmu.build import fmu_specs

    names = {spec.model_identifier for spec in fmu_specs((2, 3))}
    built = {}  # the build's FMUs only (the folder also caches plants from equations)
    for p in sorted(default_fmus.rglob("*.fmu")):
        if p.stem.removesuffix("Fmi3").removesuffix("Native") in names:
            built[p.stem] = p
    return built

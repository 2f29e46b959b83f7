"""Shared fixtures: the closed-loop runs are made once per session and reused."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from ftcf_fmu.errors import ConditionWarning

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER_CASES = ("ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3")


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
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(ROOT / "examples" / "dc_motor_fmu.py"), "--dest", tmp],
                       check=True, capture_output=True)  # fmt: skip
        os.replace(Path(tmp) / "DcMotor.fmu", dest / "DcMotor.fmu")
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        subprocess.run([sys.executable, str(ROOT / "examples" / "casadi_dc_motor.py"),
                        "--dest", tmp], check=True, capture_output=True)  # fmt: skip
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
    run` builds it (nothing when it is up to date; a lock keeps parallel workers apart)."""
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

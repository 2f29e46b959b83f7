"""Injected faults in a co-simulation: ``ftcf run`` against a plant FMU that
returns fmi2Discard, raises inside doStep (fmi2Fatal from pythonfmu), outputs NaN, or
hangs (tests/faulty_plant.py). Each run must name the scenario, the instance, the FMI
call and the time, keep the trajectory up to the fault (marked partial, the reason in
the JSON), free every FMU it may free, and exit with code 1. (The faulty plant, a bare
pythonfmu FMU, declares no output dependencies, so its loop runs with Jacobi.)

fmi2Error from doStep is not injected: a pythonfmu FMU cannot return it, and the
master's handling is the same code path as fmi2Discard (any status above fmi2Warning).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import ROOT, SCENARIOS

FAULTS = {1: "discard", 2: "raise", 3: "nan", 4: "hang"}


@pytest.fixture(scope="module")
def fault_dirs(built_fmus, tmp_path_factory):
    """One FMU folder per fault: the project's reference and controller, and the faulty
    plant in FtcfPlantPulledCar.fmu's place (the stamp says the folder is current)."""
    from ftcf_fmu.fmu.build import installed_pythonfmu, stamp_as_current

    src = (ROOT / "tests" / "faulty_plant.py").read_text()
    dirs = {}
    for k, name in FAULTS.items():
        d = tmp_path_factory.mktemp(f"fault_{name}")
        script = d / f"faulty_plant_{name}.py"
        script.write_text(src.replace("FAULT = 0", f"FAULT = {k}"))
        with installed_pythonfmu() as builder:  # (not the copy of an FMU run in this worker)
            built = builder.build_FMU(script, dest=d)
        for fmu in ("FtcfReference", "FtcfController2", "FtcfController3"):
            shutil.copy2(built_fmus[fmu], d / f"{fmu}.fmu")
        shutil.move(built, d / "FtcfPlantPulledCar.fmu")
        stamp_as_current(d)
        dirs[name] = d
    return dirs


def _scenario(tmp_path):
    text = (SCENARIOS / "ex2_case1.toml").read_text().replace("stop_time = 50.0", "stop_time = 1.0")
    f = tmp_path / "faulty.toml"
    f.write_text(
        text.replace('name = "ex2_case1"', 'name = "faulty"').replace(
            "after = 25.0", "after = 0.25"
        )
    )
    return f


@pytest.mark.parametrize(
    "fault, call, said, loop",
    [
        ("discard", "fmi2DoStep", "status 2, discard", "default"),
        ("raise", "fmi2DoStep", "status 4, fatal", "default"),
        ("nan", "fmi2GetReal", "not finite", "default"),
        ("hang", "fmi2DoStep", "did not return within 3 s", "default"),
        # the master's Python loop (FTCF_NO_COMPILED=1), where the default is its C loop
        ("discard", "fmi2DoStep", "status 2, discard", "python"),
        ("hang", "fmi2DoStep", "did not return within 3 s", "python"),
    ],
)
def test_an_injected_fault_is_named_kept_and_exit_1(fault_dirs, tmp_path, fault, call, said, loop):
    out = tmp_path / "out"
    env = {**os.environ, "FTCF_FMU_DIR": str(fault_dirs[fault])}
    if loop == "python":
        env["FTCF_NO_COMPILED"] = "1"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "ftcf_fmu",
            "run",
            str(_scenario(tmp_path)),
            "--out",
            str(out),
            "--call-timeout",
            "3",
            "--algorithm",
            "jacobi",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 1, (r.returncode, r.stderr)
    err = r.stderr
    assert "Traceback" not in err
    assert "scenario 'faulty'" in err and "plant" in err and call in err and said in err, err
    summary = json.loads((out / "faulty.json").read_text())
    assert summary["partial"] is True and summary["failed_instance"] == "plant"
    assert summary["failed_call"] == call
    # the fault starts at t = 0.5: every row before it is there, none after it
    assert 0.45 <= summary["failed_time"] <= 0.501, summary
    rows = (out / "faulty.csv").read_text().splitlines()[1:]
    last_t = float(rows[-1].split(",")[0])
    assert last_t <= summary["failed_time"] + 1e-9 and len(rows) >= 450
    assert "nan" not in "\n".join(rows).lower()
    if fault == "hang":
        assert "cannot be freed" in err


@pytest.mark.parametrize(("fault", "freed"), [("discard", 3), ("nan", 3), ("raise", 2)])
def test_every_fmu_that_may_be_freed_is_freed(fault_dirs, tmp_path, fault, freed):
    """After fmi2Fatal the standard allows no call on that instance, not even a free."""
    code = (
        "import sys, json\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        "calls = []\n"
        "orig = FMU2Slave.freeInstance\n"
        "FMU2Slave.freeInstance = lambda self: (calls.append(self.instanceName), orig(self))[1]\n"
        "from ftcf_fmu.engines.cosim import simulate_cosim\n"
        "from ftcf_fmu.errors import SimulationError\n"
        "from ftcf_fmu.scenario import load_scenario\n"
        f"sc = load_scenario({str(_scenario(tmp_path))!r})\n"
        "try:\n"
        f"    simulate_cosim(sc, fmus={str(fault_dirs[fault])!r}, progress=False, log=lambda m: None, algorithm='jacobi')\n"
        "except SimulationError as exc:\n"
        "    print(json.dumps({'freed': calls, 'rows': len(exc.partial.time)}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(got["freed"]) == freed, got
    assert got["rows"] >= 450

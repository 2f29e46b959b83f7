"""A host that is not a Python process: a C program loads the controller FMU's binary
through the FMI 2.0 C API and runs the closed loop against a plant written in C."""

from __future__ import annotations

import os
import shutil
import subprocess
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIOS
from fmpy import read_model_description

from ftcf_fmu.cli import main
from ftcf_fmu.fmi.build import build_all

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
HOST_C = Path(__file__).parent / "c_host" / "host.c"
STEPS, H = 2000, 1e-3


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run([CC, "-O2", "-Wall", "-o", str(exe), str(HOST_C), "-ldl", "-lm"], check=True)
    return exe


@pytest.fixture(scope="module")
def ftcf_run_x1(tmp_path_factory):
    """x1 of `ftcf run` (cosim engine) on ex2_case1 over the same 2 s."""
    d = tmp_path_factory.mktemp("ftcf_run")
    text = (SCENARIOS / "ex2_case1.toml").read_text().replace("stop_time = 50.0", "stop_time = 2.0")
    (d / "ex2_case1.toml").write_text(text)
    assert main(["run", str(d / "ex2_case1.toml"), "--out", str(d)]) == 0
    data = np.genfromtxt(d / "ex2_case1.csv", delimiter=",", names=True)
    return data["time"], data["x1"]


def run_host(host, fmu: Path, workdir: Path, env=None):
    unzip = workdir / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    md = read_model_description(str(unzip))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [
        str(host), str(unzip), md.coSimulation.modelIdentifier, md.guid,
        *(str(vr[n]) for n in ("x[1]", "x[2]", "xd", "xd_dot", "u")), str(STEPS), str(H),
    ]  # fmt: skip
    env = {k: v for k, v in (env or os.environ).items() if k != "LD_PRELOAD"} | (
        {"LD_PRELOAD": env["LD_PRELOAD"]} if env and "LD_PRELOAD" in env else {}
    )
    return subprocess.run(args, capture_output=True, text=True, env=env, cwd=workdir)


def test_c_host_without_ld_preload_matches_ftcf_run(host, ftcf_run_x1, tmp_path):
    # build_fmus.py --link-libpython: the binary loads libpython itself.
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--link-libpython", "--no-native"]) == 0
    fmu = out / "FtcfController2.fmu"
    proc = run_host(host, fmu, tmp_path, env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    rows = np.array([[float(v) for v in line.split(",")] for line in proc.stdout.split()])
    t, x1 = ftcf_run_x1
    assert rows.shape == (STEPS + 1, 4)
    np.testing.assert_allclose(rows[:, 0], t, atol=1e-12)
    # The same law, the same RK4 plant, in another host: equal to rounding.
    assert np.max(np.abs(rows[:, 1] - x1)) < 1e-9
    assert abs(rows[0, 3]) > 1.0  # u did act


def test_default_fmu_needs_libpython_preloaded(host, ftcf_run_x1, tmp_path):
    out = tmp_path / "fmus"
    build_all(out, (2,), native=False, log=lambda s: None)
    fmu = out / "FtcfController2.fmu"
    bare = run_host(host, fmu, tmp_path / "a", env={k: v for k, v in os.environ.items()})
    assert bare.returncode == 4 and "undefined symbol" in bare.stderr
    libpython = os.path.join(
        sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    )
    # The README's command: LD_PRELOAD the interpreter's libpython.
    pre = run_host(host, fmu, tmp_path / "b", env={**os.environ, "LD_PRELOAD": libpython})
    assert pre.returncode == 0, pre.stderr
    x1 = np.array([float(line.split(",")[1]) for line in pre.stdout.split()])
    assert np.max(np.abs(x1 - ftcf_run_x1[1])) < 1e-9


def test_linked_fmu_still_works_in_python_hosts(tmp_path):
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    out = tmp_path / "fmus"
    build_all(out, (2,), link_libpython=True, native=False, log=lambda s: None)
    fmu = out / "FtcfController2.fmu"
    assert validate_fmu(str(fmu)) == []
    res = simulate_fmu(str(fmu), stop_time=0.01, output_interval=1e-3)
    assert np.all(np.isfinite(res["u"]))

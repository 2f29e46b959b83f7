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
from ftcf_fmu.fmu.build import build_all

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.needs("cc", lambda: CC is not None, "no C compiler (cc or gcc) on PATH")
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
        str(host),
        str(unzip),
        md.coSimulation.modelIdentifier,
        md.guid,
        *(str(vr[n]) for n in ("x[1]", "x[2]", "xd", "xd_dot", "u")),
        str(STEPS),
        str(H),
    ]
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


# ---------------------------------------------------------------- exit in a C host
EXIT_HOST_C = Path(__file__).parent / "c_host" / "exit_host.c"
#: Fresh processes per FMU and variant (FTCF_EXIT_RUNS raises it for the long proof).
EXIT_RUNS = int(os.environ.get("FTCF_EXIT_RUNS", "5"))
LIBPYTHON = os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY"))


@pytest.fixture(scope="module")
def exit_host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("exit_host") / "exit_host"
    subprocess.run([CC, "-O2", "-Wall", "-o", str(exe), str(EXIT_HOST_C), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="module", params=["preload", "link-libpython"])
def pythonfmu_binaries(request, tmp_path_factory, built_fmus):
    """Every pythonfmu FMU of the project (controllers n = 2, 3, baselines, plants,
    reference), unzipped: ``[(model identifier, binary, guid, resources URI)]``, as the
    session built them (the host preloads libpython) or built with ``--link-libpython``."""
    link = request.param == "link-libpython"
    out = tmp_path_factory.mktemp(f"exit_{request.param}")
    if link:
        fmus = build_all(
            out / "fmus", (2, 3), link_libpython=True, native=False, log=lambda s: None
        )
    else:  # the default build's FMUs: the session's, not built again
        fmus = [p for p in built_fmus.values() if "Native" not in p.stem]
    rows = []
    for fmu in fmus:
        unzip = out / fmu.stem
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unzip)
        md = read_model_description(str(unzip))
        mid = md.coSimulation.modelIdentifier
        binary = unzip / "binaries" / "linux64" / f"{mid}.so"
        rows.append((mid, binary, md.guid, (unzip / "resources").as_uri()))
    return request.param, rows


def test_no_pythonfmu_fmu_aborts_a_c_host_at_exit(exit_host, pythonfmu_binaries):
    """Each pythonfmu FMU alone in a fresh C process, the FMI Library call order, 1000
    steps of 1 ms, with and without dlclose before main returns, EXIT_RUNS times each:
    no abort (pythonfmu's double release of its interpreter state at exit, corrupted
    unsorted chunks, exit 134 in 3 of 3 runs for FtcfController3 before the fix)."""
    from concurrent.futures import ThreadPoolExecutor

    variant, rows = pythonfmu_binaries
    names = {mid for mid, *_ in rows}
    assert {"FtcfController2", "FtcfController3", "FtcfPid2", "FtcfAdrc2", "FtcfReference"} <= names
    assert sum(mid.startswith("FtcfPlant") for mid in names) == 3
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    if variant == "preload":
        env["LD_PRELOAD"] = LIBPYTHON

    def one(job):
        (mid, binary, guid, uri), dlclose = job
        args = [str(exit_host), str(binary), guid, uri, "1000", "0.001", str(dlclose)]
        p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
        return mid, dlclose, p.returncode, p.stdout.strip(), p.stderr.strip()[-300:]

    jobs = [(row, d) for row in rows for d in (1, 0) for _ in range(EXIT_RUNS)]
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1)) as pool:
        results = list(pool.map(one, jobs))
    bad = [r for r in results if r[2] != 0 or r[3] != "ok"]
    assert not bad, f"{len(bad)} of {len(results)} C-host processes failed: {bad[:4]}"
    assert len(results) == len(rows) * 2 * EXIT_RUNS

"""SSP export, validated against fmpy's SSP schema and run with fmpy's simulate_ssp."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from ci_skips import needs_native
from conftest import load
from fmpy.ssp.ssd import find_components, read_ssd

from ftcf_fmu.cli import main
from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.interop.ssp import export_ssp, ssp_parameter_set


@pytest.fixture(scope="module")
def ssp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "ex2_case1.ssp"
    assert main(["export-ssp", "scenarios/ex2_case1.toml", "--out", str(path.parent)]) == 0
    return path


def test_ssd_is_valid_and_complete(ssp):
    ssd = read_ssd(str(ssp), validate=True)  # raises on a schema violation
    comps = {c.name: c for c in find_components(ssd.system)}
    assert sorted(comps) == ["controller", "plant", "reference"]
    with zipfile.ZipFile(ssp) as zf:
        names = zf.namelist()
    for c in comps.values():
        assert c.source in names
    pairs = {
        (c.startElement, c.startConnector, c.endElement, c.endConnector)
        for c in ssd.system.connections
    }
    assert ("controller", "u", "plant", "u") in pairs
    assert ("plant", "x[1]", "controller", "x[1]") in pairs
    values = {p.name: p.value for p in ssp_parameter_set(ssp).parameters}
    assert values["plant.x0[1]"] == 0.2 and values["plant.x0[2]"] == 0.5
    assert values["controller.l1[1]"] == 0.15 and values["controller.c1[1]"] == 20.0
    assert values["controller.observer_init_state"] == 1.0


def test_scenario_values_reach_the_ssd(tmp_path):
    import dataclasses

    sc = load("ex2_case1")
    sc = dataclasses.replace(sc, x0=(0.3, -0.1), controller=sc.controller.replace(l2=3.0))
    values = {
        p.name: p.value for p in ssp_parameter_set(export_ssp(sc, tmp_path / "a.ssp")).parameters
    }
    assert values["plant.x0[1]"] == 0.3 and values["controller.l2[2]"] == 3.0
    with pytest.raises(ScenarioError, match="must end in .ssp"):
        export_ssp(sc, tmp_path / "a.zip")


@pytest.mark.slow
def test_simulate_ssp_agrees_with_ftcf_run(ssp):
    """fmpy's simulate_ssp (a) starts every connector at 0, so the controller's first step
    sees x = 0 and initialises its filter and observer states from it, (b) exchanges
    values after every FMU has stepped (one step of delay), and (c) records after the
    step, so its row at t holds x1(t + h). The two runs therefore differ by a different
    initial controller state, which decays with the slowest mode of the loop (psi_1, at
    l_{1,1} = 0.15 1/s): 6.5e-2 in the first second, 1.4e-4 for t >= 25 s (measured over
    50 s). Stated bound: 5e-4 for t >= 25 s, and the paper's claim holds in both."""
    from fmpy.ssp.simulation import simulate_ssp

    stop, h = 30.0, 1e-3
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=h, parameter_set=ssp_parameter_set(ssp))
    n = int(round(stop / h))
    res = res[:n]  # simulate_ssp's float time loop can add a step past stop_time
    tr = simulate_cosim(load("ex2_case1"), stop_time=stop, progress=False)
    t, x1 = res["time"], res["plant.x[1]"]
    np.testing.assert_allclose(t, h * np.arange(n), atol=1e-9)
    diff = np.abs(x1 - tr.x[1:, 0])
    assert diff[t >= 25.0].max() < 5e-4
    assert diff.max() > 1e-2  # the start-up difference is real, not a copy
    e = np.abs(x1 - 0.5 * np.sin(0.1 * (t + h)))
    assert e[t >= 25.0].max() < 1e-2


def test_native_ssp_runs_the_same_loop(ssp, tmp_path):
    """``export-ssp --native``: the same system of the native FMUs; fmpy's simulate_ssp
    gives the pythonfmu SSP's numbers (measured difference 0 over 1 s; bound 1e-9)."""
    from fmpy.ssp.simulation import simulate_ssp

    from ftcf_fmu.fmu.native.build import native_unavailable

    why = native_unavailable()
    if why:
        needs_native(f"native FMUs not built: {why}")
    path = tmp_path / "ex2_case1.ssp"
    assert main(["export-ssp", "scenarios/ex2_case1.toml", "--native", "--out", str(tmp_path)]) == 0
    ssd = read_ssd(str(path), validate=True)
    sources = sorted(c.source for c in find_components(ssd.system))
    assert all(s.endswith("Native.fmu") for s in sources), sources
    runs = [
        simulate_ssp(str(p), stop_time=1.0, step_size=1e-3, parameter_set=ssp_parameter_set(p))
        for p in (ssp, path)
    ]
    assert np.max(np.abs(runs[0]["plant.x[1]"] - runs[1]["plant.x[1]"])) < 1e-9

"""The fmpy co-simulation master and the cosim engine."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.cosim import scenario_system, simulate_cosim
from ftcf_fmu.engines.master import Component, Connection, CosimError, Master
from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.fmu.build import ensure_fmus


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, built_fmus, default_fmus):
    """A folder of its own (the stamp test edits stamps): a copy of the session's FMUs,
    which build_all built and stamped (checked here), stamped as current (a second full
    build cost 26 s)."""
    import shutil

    from ftcf_fmu.fmu.build import stale_specs, stamp_as_current

    assert stale_specs(default_fmus) == []  # build_all left a current stamp for each FMU
    d = tmp_path_factory.mktemp("engine_fmus")
    for p in built_fmus.values():
        dest = d / ("fmi3" if p.parent.name == "fmi3" else "") / p.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, dest)
    stamp_as_current(d)
    return d


@pytest.fixture(scope="module")
def oracle_5s():
    return simulate_monolithic(load("ex2_case1"), stop_time=2.0)


def test_ensure_fmus_rebuilds_only_what_is_stale(fmus, monkeypatch):
    """Each FMU has its own stamp: a stale one rebuilds that FMU (and its native twins)
    only; another order is built beside the others (it rebuilt everything), and stays.
    The fixture built the folder for real; here the builds are counted, not made."""
    import ftcf_fmu.fmu.build as build

    stamp = fmus / ".stamps" / "FtcfController2.sha256"
    mtimes = {p.name: p.stat().st_mtime_ns for p in fmus.rglob("*.fmu")}
    assert ensure_fmus((2, 3), directory=fmus) == fmus
    assert {p.name: p.stat().st_mtime_ns for p in fmus.rglob("*.fmu")} == mtimes  # none rebuilt
    stamp.write_text("stale\n")
    built = []

    def spy(out_dir, orders, *, specs=None, log=None, **kw):
        # what build_all leaves besides the FMUs (built for real by the fixture): stamps
        common = build._common_hash()
        for spec in specs:
            built.append(spec.model_identifier)
            build._stamp(out_dir, spec).write_text(build._spec_digest(spec, common) + "\n")
        return []

    monkeypatch.setattr(build, "build_all", spy)
    ensure_fmus((2, 3), directory=fmus)
    assert built == ["FtcfController2"] and stamp.read_text().strip() != "stale"
    ensure_fmus((2, 3, 4), directory=fmus)
    assert built == ["FtcfController2", "FtcfController4"]
    ensure_fmus((2, 3), directory=fmus)  # the fourth order stays; nothing is rebuilt
    ensure_fmus((2, 3, 4), directory=fmus)
    assert built == ["FtcfController2", "FtcfController4"]


def test_two_processes_share_a_build_and_build_each_fmu_once(tmp_path):
    """ensure_fmus from two processes at once on an empty folder: each FMU (with its
    native twins) is built by one of them, under its own lock, and both end with every
    FMU current."""
    import subprocess
    import sys

    from ftcf_fmu.fmu.build import stale_specs

    only = {"FtcfReference", "FtcfPlantVanDerPol", "FtcfPlantTunnelDiode", "FtcfPid2"}
    code = (
        "from ftcf_fmu.fmu.build import ensure_fmus; from pathlib import Path; "
        f"ensure_fmus(directory=Path({str(tmp_path)!r}), only={only!r}, log=print)"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    built = [
        line.split()[1]
        for out in outs
        for line in out.splitlines()
        if line.startswith("built ") and " FMU file(s) in " not in line  # not the count
    ]
    ids = sorted(Path(b).stem for b in built if "Native" not in b)
    assert ids == sorted(only)  # each once
    assert sum("building" in out for out in outs) == sum(
        any(b in out for b in built) for out in outs
    )
    assert [s for s in stale_specs(tmp_path) if s.model_identifier in only] == []


def test_convergence_first_order_in_h(fmus, oracle_5s):
    # x1 of the co-simulation against the oracle at h, h/2, h/4 over 2 s of ex2_case1.
    sc = load("ex2_case1")
    errs = []
    for k in (4, 2, 1):  # h = 4, 2, 1 ms; the oracle is sampled every 1 ms
        tr = simulate_cosim(sc, step=k * 1e-3, stop_time=2.0, fmus=fmus, progress=False)
        np.testing.assert_allclose(tr.time, oracle_5s.time[::k], rtol=0, atol=1e-12)
        errs.append(np.max(np.abs(tr.x[:, 0] - oracle_5s.x[::k, 0])))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios >= 1.6) & (ratios <= 2.5)), (errs, ratios)
    # At the default h = 1 ms: stated tolerance 2.5e-3 (measured 1.8e-3, in the transient).
    assert errs[-1] < 2.5e-3


def test_cosim_trajectory_has_every_column_of_the_monolithic_one(fmus, oracle_5s):
    sc = load("ex2_case1")
    tr = simulate_cosim(sc, stop_time=0.1, fmus=fmus, progress=False)
    mono_cols = list(simulate_monolithic(sc, stop_time=0.1).columns())
    assert list(tr.columns()) == mono_cols
    assert tr.engine == "cosim"
    # u at t0 is the law at x(0): the same number in both engines.
    assert tr.u[0] == pytest.approx(oracle_5s.u[0], rel=1e-12)
    assert np.all(tr.signals.psi[:, -1] == 0.0)


def test_jacobi_reads_u_one_step_late(fmus):
    sc = load("ex2_case1")
    gs = simulate_cosim(sc, stop_time=0.05, fmus=fmus, progress=False)
    ja = simulate_cosim(sc, stop_time=0.05, fmus=fmus, algorithm="jacobi", progress=False)
    # Same start, then the plant sees u_{k-1} under Jacobi: different but close.
    assert ja.x[0, 0] == gs.x[0, 0]
    assert 0 < np.max(np.abs(ja.x[:, 0] - gs.x[:, 0])) < 1e-3


def test_third_order_cosim_runs(fmus):
    sc = load("third_order_diode")
    tr = simulate_cosim(sc, stop_time=0.2, fmus=fmus, progress=False)
    mono = simulate_monolithic(sc, stop_time=0.2)
    assert np.max(np.abs(tr.x[:, 0] - mono.x[:, 0])) < 1e-3


def test_recorded_array_works_with_fmpy_write_csv(fmus, tmp_path):
    from fmpy.util import read_csv, write_csv

    comps, conns, record = scenario_system(load("ex2_case1"), fmus)
    data = Master(comps, conns, step=1e-3, record=record[:3]).run(0.01)
    assert data.dtype.names == ("time", *record[:3])
    np.testing.assert_array_equal(data["time"], 1e-3 * np.arange(11))
    write_csv(str(tmp_path / "r.csv"), data)
    back = read_csv(str(tmp_path / "r.csv"))
    np.testing.assert_allclose(back["plant.x[1]"], data["plant.x[1]"])


def _system(fmus):
    return scenario_system(load("ex2_case1"), fmus)


def test_unconnected_input_without_start_value_is_an_error_before_the_run(fmus):
    comps, conns, record = _system(fmus)
    conns = [c for c in conns if c.target != "controller.xd_dot"]
    with pytest.raises(ScenarioError, match="input controller.xd_dot is neither connected"):
        Master(comps, conns, step=1e-3).run(0.01)
    comps = [
        Component(c.name, c.fmu, {k: v for k, v in c.start_values.items() if k != "d_ext[2]"})
        for c in _system(fmus)[0]
    ]
    with pytest.raises(ScenarioError, match=r"input plant.d_ext\[2\] is neither connected"):
        Master(comps, _system(fmus)[1], step=1e-3).run(0.01)


@pytest.mark.parametrize(
    "conn, message",
    [
        (Connection("plant.x[9]", "controller.x[1]"), r"plant has no 'x\[9\]'"),
        (Connection("ghost.u", "plant.u"), "no instance 'ghost'"),
        (Connection("controller.xd", "plant.u"), "controller.xd is an input, not an output"),
        (Connection("plant", "controller.xd"), "is not of the form instance.variable"),
    ],
)
def test_bad_connections(fmus, conn, message):
    comps, conns, _ = _system(fmus)
    with pytest.raises(ScenarioError, match=message):
        Master(comps, [*conns[:-1], conn], step=1e-3).run(0.01)


def test_input_connected_twice(fmus):
    comps, conns, _ = _system(fmus)
    with pytest.raises(ScenarioError, match=r"input plant.u is connected twice"):
        Master(comps, [*conns, Connection("reference.xd", "plant.u")], step=1e-3).run(0.01)


def test_algebraic_loop_needs_jacobi(fmus):
    # Two controllers feeding each other through their feedthrough outputs.
    comps, _, _ = _system(fmus)
    ctrl = next(c for c in comps if c.name == "controller")
    start = {"x[2]": 0.0, "xd": 0.0, "xd_dot": 0.0}
    comps = [Component("a", ctrl.fmu, start), Component("b", ctrl.fmu, start)]
    loop = [Connection("a.u", "b.x[1]"), Connection("b.u", "a.x[1]")]
    with pytest.raises(ScenarioError, match="algebraic loop"):
        Master(comps, loop, step=1e-3).run(0.01)
    data = Master(comps, loop, step=1e-3, algorithm="jacobi", record=["a.u"]).run(0.01)
    assert np.all(np.isfinite(data["a.u"]))


def test_fmu_error_names_instance_call_and_time(fmus):
    comps, conns, _ = _system(fmus)
    comps = [
        Component(c.name, c.fmu, {**c.start_values, "x0[1]": -800.0}) if c.name == "plant" else c
        for c in comps
    ]
    messages = []
    with pytest.raises(CosimError, match=r"plant: fmi2DoStep failed at t = 0 .*non-finite"):
        Master(comps, conns, step=1e-3, log=messages.append).run(0.01)
    assert any("[plant]" in m and "non-finite" in m for m in messages)
    # Every FMU was terminated and freed: the same system runs again in this process.
    data = Master(*_system(fmus)[:2], step=1e-3, record=["plant.x[1]"]).run(0.01)
    assert len(data) == 11


def test_parameter_error_reaches_the_caller(fmus):
    comps, conns, _ = _system(fmus)
    comps = [
        Component(c.name, c.fmu, {**c.start_values, "alpha1[1]": 1.2})
        if c.name == "controller"
        else c
        for c in comps
    ]
    with pytest.raises(
        CosimError,
        match=r"controller: fmi2ExitInitializationMode failed.*"
        r"alpha1\[1\] = 1.2 is outside \(0.5, 1\)",
    ):
        Master(comps, conns, step=1e-3).run(0.01)


def test_input_noise_shorter_than_the_run_and_an_unknown_loop_are_refused(fmus):
    """The C loop reads the noise of every point: too few values would be read past the
    array's end, so the master refuses them by name before the loop."""
    comps, conns, _ = _system(fmus)
    short = {"controller.x[1]": np.zeros(5)}
    with pytest.raises(ScenarioError, match=r"input noise of 'controller.x\[1\]': 5 values for 11"):
        Master(comps, conns, step=1e-3, input_noise=short).run(0.01)
    with pytest.raises(ScenarioError, match="loop = 'fortran' is not one of"):
        Master(comps, conns, step=1e-3, loop="fortran")


@pytest.mark.parametrize("step, stop", [(0.0, 1.0), (-1e-3, 1.0), (3e-3, 0.01), (1e-3, 0.0)])
def test_bad_time_grid(fmus, step, stop):
    comps, conns, _ = _system(fmus)
    with pytest.raises(ScenarioError):
        Master(comps, conns, step=step).run(stop)


def test_missing_fmu_file(tmp_path):
    from ftcf_fmu.errors import FmuFileError

    with pytest.raises(FmuFileError, match=r"nope.fmu does not exist; rebuild the FMUs with"):
        Master([Component("x", tmp_path / "nope.fmu")], [], step=1e-3).run(0.01)


def test_the_master_removes_what_it_extracted_of_an_fmu_that_runs_no_python(
    tmp_path, monkeypatch, built_fmus
):
    """fmpy extracts each FMU into a temporary folder per run: the native FMUs' folders
    go once their instances are freed (thousands of runs of a sweep left thousands);
    a pythonfmu FMU's stays, its package is imported from there (the master's docstring)."""
    import tempfile

    import ftcf_fmu.engines.fmu_files as fmu_files
    from ftcf_fmu.engines.cosim import simulate_cosim

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(fmu_files, "_EXTRACTED", {})  # as if this process ran none before
    sc = load("ex2_case1")
    fmus = built_fmus["FtcfController2"].parent
    simulate_cosim(sc, stop_time=0.01, fmus=fmus, native=True, progress=False, log=lambda m: None)
    assert list(tmp_path.iterdir()) == []
    simulate_cosim(sc, stop_time=0.01, fmus=fmus, progress=False, log=lambda m: None)
    assert len(list(tmp_path.iterdir())) == 3  # the three pythonfmu FMUs'
    simulate_cosim(sc, stop_time=0.01, fmus=fmus, progress=False, log=lambda m: None)
    assert len(list(tmp_path.iterdir())) == 3  # reused by the next run, not extracted again


def test_the_pythonfmu_fmus_folders_go_when_the_process_exits(tmp_path, built_fmus):
    import subprocess
    import sys

    fmus = built_fmus["FtcfController2"].parent
    script = (
        "import sys, tempfile, pathlib\n"
        "from conftest import load\n"
        "from ftcf_fmu.engines.cosim import simulate_cosim\n"
        "sc = load('ex2_case1')\n"
        "for _ in range(2):\n"
        f"    simulate_cosim(sc, stop_time=0.01, fmus=pathlib.Path({str(fmus)!r}),\n"
        "                   progress=False, log=lambda m: None)\n"
        "print(len(list(pathlib.Path(tempfile.gettempdir()).iterdir())))\n"
    )
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).parent,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    # the three pythonfmu FMUs' folders while it lives: one per content, which the second
    # run's instances reuse (fmu_files.extract_pythonfmu), not one per run
    assert proc.stdout.split()[-1] == "3"
    assert list(tmp.iterdir()) == []  # and none after it exited


def test_editing_a_scenario_makes_stale_only_the_fmus_whose_values_it_gives(tmp_path, monkeypatch):
    """The stamps hold the project's code and each FMU's own values: an edit of a
    scenario that no FMU takes its values from rebuilds nothing; an edit of the
    controller gains of ex2_case1 (the FMI 2.0 controller's start values) makes that
    controller, and only it, stale (no FMU is built here: the stamps are compared)."""
    import shutil

    from conftest import SCENARIOS

    import ftcf_fmu.fmu.build as build
    import ftcf_fmu.fmu.specs as specs

    copy = tmp_path / "scenarios"
    shutil.copytree(SCENARIOS, copy)
    monkeypatch.setattr(specs, "SCENARIO_DIR", copy)  # where the specs read their values
    d = tmp_path / "fmus"
    build.stamp_as_current(d)
    assert build.stale_specs(d) == []
    f = copy / "dc_motor_fmu.toml"
    f.write_text(f.read_text().replace("l1 = 2.0", "l1 = 3.0"))
    assert build.stale_specs(d) == []
    f = copy / "ex2_case1.toml"
    text = f.read_text()
    assert "l2 = 8.0" in text
    f.write_text(text.replace("l2 = 8.0", "l2 = 7.0"))
    assert [s.model_identifier for s in build.stale_specs(d)] == ["FtcfController2"]

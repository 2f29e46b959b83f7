"""A plant FMU of the user's in a scenario (``[plant] fmu = ...``): its variables checked
when the file is read, run on the co-simulation master with the controller and the
reference (pythonfmu and native), refused with one line where its equations would be
needed. The oracle: the project's own pulled-car FMU brought as a user's FMU gives the
built-in scenario's run bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from ci_skips import needs
from conftest import SCENARIOS

from ftcf_fmu.cli import main
from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import load_scenario

PLANT = """[plant]
fmu = "{fmu}"
x0 = [0.2, 0.5]
[plant.start_values]
k0 = 0.33
Fd = 1.1
M = 1.0
"d_amplitude[1]" = 0.1
"d_amplitude[2]" = 0.1
"d_frequency[1]" = 0.1
"d_frequency[2]" = 0.1
"""


def _user_scenario(tmp_path, fmu, extra: str = "", plant: str = PLANT, stop: float = 2.0):
    """ex2_case1 with the plant brought as a user's FMU (its disturbance set through the
    FMU's own start values)."""
    text = (SCENARIOS / "ex2_case1.toml").read_text()
    head, rest = text.split("[plant]", 1)
    rest = rest.split("[reference]", 1)[1]
    body = head.replace('name = "ex2_case1"', 'name = "own"') + plant.format(fmu=fmu)
    body += extra + "\n[reference]" + rest.replace("stop_time = 50.0", f"stop_time = {stop}")
    f = tmp_path / "own.toml"
    f.write_text(body)
    return f


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_the_projects_plant_fmu_as_a_users_gives_the_built_in_run_bit_for_bit(
    tmp_path, built_fmus, native
):
    fmus = built_fmus["FtcfPlantPulledCar"].parent
    mine = load_scenario(
        _user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar" + ("Native" if native else "")])
    )
    assert mine.plant_fmu is not None and mine.n == 2
    builtin = load_scenario(SCENARIOS / "ex2_case1.toml")
    a = simulate_cosim(
        mine, stop_time=2.0, fmus=fmus, native=native, progress=False, log=lambda m: None
    )
    b = simulate_cosim(
        builtin, stop_time=2.0, fmus=fmus, native=native, progress=False, log=lambda m: None
    )
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_ftcf_run_takes_a_plant_fmu_and_refuses_the_engines_that_need_equations(
    tmp_path, built_fmus, capsys, monkeypatch
):
    monkeypatch.setenv("FTCF_FMU_DIR", str(built_fmus["FtcfPlantPulledCar"].parent))
    f = _user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar"])
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "own.csv").is_file()
    for argv, why in (
        (
            ["run", str(f), "--engine", "monolithic", "--out", str(tmp_path / "m")],
            "needs the plant's equations: a plant FMU runs on the co-simulation master",
        ),
        (
            ["check", str(f), "--engine", "me"],  # the pythonfmu plant: co-simulation only
            "with no Model Exchange interface; the me engine integrates Model Exchange FMUs",
        ),
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "the plant is an FMU (FtcfPlantPulledCar.fmu)" in err
        assert why in err, err


def test_the_me_engine_integrates_a_plant_fmu_with_model_exchange(tmp_path, built_fmus):
    """The project's native pulled-car FMU (it has Model Exchange) brought as a user's:
    ``--engine me`` gives the built-in scenario's ME run bit for bit, with the calls a
    user's FMU gets (fmi2CompletedIntegratorStep after each step)."""
    from ftcf_fmu.engines.modelexchange import simulate_me

    fmus = built_fmus["FtcfPlantPulledCarNative"].parent
    mine = load_scenario(_user_scenario(tmp_path, built_fmus["FtcfPlantPulledCarNative"]))
    builtin = load_scenario(SCENARIOS / "ex2_case1.toml")
    a = simulate_me(mine, fmus=fmus, stop_time=2.0)
    b = simulate_me(builtin, fmus=fmus, stop_time=2.0)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.engine == "me"


class _FakeMe:
    """An ME plant for the accepted-step hook: its event indicator's values in turn."""

    def __init__(self, z_values, enter=0):
        from types import SimpleNamespace

        self.md = SimpleNamespace(
            modelName="Fake",
            modelExchange=SimpleNamespace(needsCompletedIntegratorStep=True),
            numberOfEventIndicators=1,
        )
        self.z, self.enter, self.calls = list(z_values), enter, []

    def call(self, what, *args):
        self.calls.append(what)
        if what == "fmi2GetEventIndicators":
            args[0][0] = self.z.pop(0)

    def completed_step(self):
        self.calls.append("fmi2CompletedIntegratorStep")
        return bool(self.enter), False


def test_the_solve_ivp_paths_step_hook_completes_each_step_and_stops_where_asked():
    # The cross-check's hook: fmi2CompletedIntegratorStep after each accepted step (the
    # indicators are solve_ivp's terminal events, not watched here); an FMU that asks
    # there for event mode stops the run, naming the method that handles it.
    from types import SimpleNamespace

    from ftcf_fmu.engines.modelexchange import MEError, _integrator_steps

    plant = _FakeMe([])
    loop = SimpleNamespace(
        needs_completed=True, plant=plant, set_states=lambda t, y: None, connect=lambda t: None
    )
    hook = _integrator_steps(loop)
    assert hook(0.0, None) == 1.0 and hook(0.1, None) == 1.0
    assert plant.calls == ["fmi2CompletedIntegratorStep"] * 2
    plant.enter = 1
    with pytest.raises(MEError, match="Fake asked for event mode at t = 0.3 after a step.*cvode"):
        hook(0.3, None)


@pytest.mark.parametrize(
    "plant, message",
    [
        (PLANT.replace('fmu = "{fmu}"', 'fmu = "missing.fmu"'), "plant.fmu: no such FMU file"),
        (
            PLANT + '[plant.variables]\nx = ["x[1]", "speed"]\n',
            "plant.variables.x[2]: 'speed' is not a Real output of FtcfPlantPulledCar.fmu (its outputs: x[1], x[2], y)",
        ),
        (
            PLANT + '[plant.variables]\nu = "torque"\n',
            "plant.variables.u: 'torque' is not a Real input of FtcfPlantPulledCar.fmu (its inputs: d_ext[1], d_ext[2], u)",
        ),
        (
            PLANT.replace("k0 = 0.33", "stiffness = 0.33"),
            "plant.start_values.stiffness: FtcfPlantPulledCar.fmu has no variable 'stiffness'",
        ),
        (
            PLANT.replace("k0 = 0.33", '"x[1]" = 0.33'),
            "plant.start_values.x[1]: 'x[1]' is an output of",
        ),
        (
            PLANT.replace("x0 = [0.2, 0.5]", "x0 = [0.2]"),
            "plant.x0: has 1 values, the plant FMU has n = 2",
        ),
        (
            PLANT.replace('fmu = "{fmu}"', 'fmu = "{fmu}"\nmodel = "pulled_car"'),
            "plant.fmu: a plant is a model, equations or an FMU",
        ),
        (
            PLANT + "[disturbance]\namplitude = 0.1\n",
            "disturbance: is for built-in plants and plants from equations",
        ),
    ],
)
def test_a_bad_plant_fmu_scenario_names_the_file_and_key(tmp_path, built_fmus, plant, message):
    f = _user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar"], plant=plant)
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    assert str(f) in str(e.value) and message in str(e.value), str(e.value)


def test_without_x0_the_fmus_own_x0_is_read_after_its_initialization(tmp_path, built_fmus):
    """No x0 in the scenario: nothing is set, and every engine starts from the x the FMU
    reports after its initialization (FMI 2.0 section 4.2.2); the run's JSON says which."""
    import json

    f = _user_scenario(
        tmp_path, built_fmus["FtcfPlantPulledCar"], plant=PLANT.replace("x0 = [0.2, 0.5]\n", "")
    )
    from fmpy import read_model_description

    sc = load_scenario(f)
    assert sc.x0 is None and sc.n == 2
    assert "x0[1]" not in sc.plant_fmu.start_values  # nothing set: the FMU's own
    var = {
        v.name: v
        for v in read_model_description(str(built_fmus["FtcfPlantPulledCar"])).modelVariables
    }
    own = [float(var["x0[1]"].start), float(var["x0[2]"].start)]
    fmus = built_fmus["FtcfPlantPulledCar"].parent
    a = simulate_cosim(sc, stop_time=0.1, fmus=fmus, progress=False, log=lambda m: None)
    from ftcf_fmu.engines.sampled import simulate_sampled

    b = simulate_sampled(sc, stop_time=0.1)
    assert a.x[0].tolist() == own == b.x[0].tolist()
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    assert main(["run", str(f), "--out", str(tmp_path / "o")]) == 0
    js = json.loads((tmp_path / "o" / "own.json").read_text())
    assert js["x0"] == own and js["x0_from"] == "the plant FMU"
    assert js["plant_fmu"]["interface"] == "co-simulation"


@pytest.mark.parametrize(
    "kind", ["", "Native", "NativeFmi3"], ids=["pythonfmu", "native", "native-fmi3"]
)
def test_the_compiled_loop_steps_a_plant_fmu_through_its_functions(tmp_path, built_fmus, kind):
    """What differs: the kernel in C calling the FMU's fmi2/fmi3 SetReal, DoStep and
    GetReal through their pointers, against the kernel's Python loop calling them through
    ctypes prototypes; the same calls in the same order, so the run is the same to the
    bit."""
    from ftcf_fmu.engines.loops import sampled_loop
    from ftcf_fmu.engines.sampled import simulate_sampled

    if sampled_loop() is None:
        needs("cc", "no compiled loop here (no C compiler)")
    sc = load_scenario(_user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar" + kind]))
    a = simulate_sampled(sc, compiled=True)
    b = simulate_sampled(sc, compiled=False)
    assert a.method.startswith("the kernel in C") and b.method.startswith("the kernel in Python")
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


@pytest.mark.parametrize("kind", ["", "Native"], ids=["pythonfmu", "native"])
def test_the_sampled_engine_steps_a_plant_fmu_itself(tmp_path, built_fmus, kind):
    """compare --engine sampled, tune and fair-tune run the sampled engine: with a plant
    FMU it steps the FMU itself (set u, doStep, read x), and the project's own plant FMU
    brought as a user's gives the built-in plant's sampled run to 1e-12."""
    from ftcf_fmu.engines.sampled import simulate_sampled

    mine = load_scenario(_user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar" + kind]))
    builtin = load_scenario(SCENARIOS / "ex2_case1.toml")
    a = simulate_sampled(mine, stop_time=2.0)
    b = simulate_sampled(builtin, stop_time=2.0)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)


def test_compare_and_tune_take_a_plant_fmu(tmp_path, built_fmus, capsys, monkeypatch):
    monkeypatch.setenv("FTCF_FMU_DIR", str(built_fmus["FtcfPlantPulledCar"].parent))
    f = _user_scenario(tmp_path, built_fmus["FtcfPlantPulledCar"])
    assert (
        main(
            [
                "compare",
                str(f),
                "--engine",
                "sampled",
                "--controllers",
                "paper",
                "pid",
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 0
    )
    assert (tmp_path / "c" / "own_compare.md").is_file()
    assert main(["fixed-time", str(f), "--out", str(tmp_path / "ft")]) == 2
    assert "the plant is an FMU" in capsys.readouterr().err


def test_a_plant_fmu_that_declares_x_depends_on_u_is_refused(tmp_path, built_fmus):
    """x are the plant's states; an FMU that declares x[1] depends on u directly is not
    strict-feedback (an FMU that declares nothing gets x taken as states: the plain
    pythonfmu example of tests/test_worked_examples.py)."""
    import zipfile

    src = built_fmus["FtcfPlantPulledCar"]
    md = zipfile.ZipFile(src).read("modelDescription.xml").decode()
    assert '<Unknown index="4" dependencies="" />' in md  # x[1]; u is variable 1
    bad = tmp_path / "Feedthrough.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = md.replace(
                    '<Unknown index="4" dependencies="" />',
                    '<Unknown index="4" dependencies="1" />',
                    1,
                ).encode()
            zout.writestr(item, data)
    f = _user_scenario(tmp_path, bad)
    with pytest.raises(
        ScenarioError,
        match=r"plant.variables.x\[1\]: Feedthrough.fmu declares "
        r"that its output 'x\[1\]' depends directly on the input 'u'",
    ):
        load_scenario(f)


def test_an_fmi3_plant_fmu_runs_as_the_built_in_plant_bit_for_bit(tmp_path, built_fmus, capsys):
    """The project's native FMI 3.0 pulled-car FMU brought as a user's: on the master
    (pythonfmu and native controller and reference around it), in the sampled engine
    and in the me engine (its FMI 3.0 Model Exchange functions, from C and from
    solve_ivp) it gives the built-in scenario's run bit for bit; the probe reads it."""
    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.engines.probe import probe_plant_fmu
    from ftcf_fmu.engines.sampled import simulate_sampled

    fmus = built_fmus["FtcfPlantPulledCar"].parent
    f = _user_scenario(tmp_path, built_fmus["FtcfPlantPulledCarNativeFmi3"])
    mine, builtin = load_scenario(f), load_scenario(SCENARIOS / "ex2_case1.toml")
    for native in (False, True):
        run = dict(stop_time=2.0, fmus=fmus, native=native, progress=False, log=lambda m: None)
        a, b = simulate_cosim(mine, **run), simulate_cosim(builtin, **run)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(
        simulate_sampled(mine, stop_time=1.0).x, simulate_sampled(builtin, stop_time=1.0).x
    )
    r = probe_plant_fmu(mine)
    assert r.warnings == () and r.gain == pytest.approx(1.0, rel=1e-6)
    for method in ("cvode", "RK45"):
        a = simulate_me(mine, fmus=fmus, stop_time=1.0, method=method)
        b = simulate_me(builtin, fmus=fmus, stop_time=1.0, method=method)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)
    assert main(["check", str(f), "--engine", "me"]) == 0


def test_a_plant_fmu_call_that_fails_in_the_compiled_loop_is_named(tmp_path):
    """tests/faulty_plant.py with fault = 1: its doStep returns fmi2Discard from 0.5 s.
    The compiled loop stops there with the FMU, the call, its status and the time."""
    from conftest import ROOT

    from ftcf_fmu.engines.loops import sampled_loop
    from ftcf_fmu.engines.sampled import simulate_sampled
    from ftcf_fmu.errors import SimulationError
    from ftcf_fmu.fmu.build import installed_pythonfmu

    if sampled_loop() is None:
        needs("cc", "no compiled loop here (no C compiler)")
    script = tmp_path / "faulty_plant.py"
    script.write_text((ROOT / "tests" / "faulty_plant.py").read_text())
    with installed_pythonfmu() as builder:  # (not the copy of an FMU run in this worker)
        fmu = builder.build_FMU(script, dest=tmp_path)
    plant = PLANT.replace("[plant.start_values]", "[plant.start_values]\nfault = 1")
    sc = load_scenario(_user_scenario(tmp_path, fmu, plant=plant))
    with pytest.raises(SimulationError) as e:
        simulate_sampled(sc, compiled=True)
    assert "plant FMU FaultyPulledCar.fmu: doStep returned status 2 at t = 0.5" in str(e.value)

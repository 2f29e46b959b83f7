"""A plant FMU with a Model Exchange interface only (as CasADi and Modelica tools export
them), integrated between communication points by ftcf_fmu.engines.me_slave: on the
master, in the sampled engine and the probe; its events located; x(0) from the FMU.

The oracles: the project's own native plant FMU has both interfaces, and its
co-simulation doStep is one RK4 step in C, so the same FMU through its Model Exchange
functions with this module's RK4 (Python, over fmi2SetContinuousStates /
fmi2GetDerivatives) must give the same run to rounding; CVODE must converge to the
held-input solution as its tolerances shrink; a bouncing ball's bounces have exact
times."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from ci_skips import needs_native
from conftest import ROOT, SCENARIOS, casadi_me_fmu
from test_fmu_plant import PLANT

from ftcf_fmu.cli import main
from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.engines.me_slave import MESlave
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import load_scenario
from ftcf_fmu.scenario.integrators import Integrator


def _scenario(tmp_path, fmu, extra="", stop=2.0, name="own"):
    """ex2_case1 with the plant brought as a user's FMU."""
    text = (SCENARIOS / "ex2_case1.toml").read_text()
    head, rest = text.split("[plant]", 1)
    rest = rest.split("[reference]", 1)[1]
    body = head.replace('name = "ex2_case1"', f'name = "{name}"')
    body += PLANT.format(fmu=fmu).replace("x0 = [0.2, 0.5]\n", f"x0 = [0.2, 0.5]\n{extra}\n")
    body += "\n[reference]" + rest.replace("stop_time = 50.0", f"stop_time = {stop}")
    f = tmp_path / f"{name}.toml"
    f.write_text(body)
    return f


def _me_only(src: Path, dest: Path, element: str = "CoSimulation") -> Path:
    """A copy of an FMI 2.0 FMU with its ``element`` (CoSimulation) removed from the
    model description: Model Exchange only, as a modelling tool exports it."""
    import re

    pattern = rf"<{element}[^>]*?(/>|>.*?</{element}>)".encode()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.namelist():
            data = zin.read(item)
            if item == "modelDescription.xml":
                data = re.sub(pattern, b"", data, flags=re.S)
            zout.writestr(item, data)
    return dest


def _quiet(sc, **kw):
    return simulate_cosim(sc, progress=False, log=lambda m: None, **kw)


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_the_model_exchange_interface_with_rk4_gives_the_cosimulation_run(
    tmp_path, built_fmus, version
):
    """What differs: the plant's step is the FMU's own doStep (RK4 in its C) against this
    module's RK4 over the FMU's Model Exchange functions; the rest of the loop is the
    same. Measured: 3e-14 in x, 2e-12 in u over 2 s."""
    key = "FtcfPlantPulledCarNative" + ("Fmi3" if version == "fmi3" else "")
    fmu = built_fmus[key]
    fmus = built_fmus["FtcfPlantPulledCar"].parent
    cs = load_scenario(_scenario(tmp_path, fmu, 'interface = "cs"', name="cs"))
    me = load_scenario(
        _scenario(tmp_path, fmu, 'interface = "me"\n[plant.integrator]\nmethod = "rk4"', name="me")
    )
    assert (cs.plant_fmu.interface, me.plant_fmu.interface) == ("cs", "me")
    a, b = _quiet(cs, fmus=fmus, native=True), _quiet(me, fmus=fmus, native=True)
    assert not np.array_equal(a.u, b.u) or version == "fmi3"  # two computations
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9)
    c = simulate_sampled(me)  # the sampled engine steps the same adapter
    np.testing.assert_allclose(c.x, b.x, rtol=0, atol=1e-11)
    # where it compiles, both loops in C over the integration in C (me_stepper.c)
    from ftcf_fmu.compiled.toolchain import native_unavailable

    if native_unavailable() is None:
        assert "rk4 in C" in c.method and b.method == "the master's loop in C", (c.method, b.method)
    # with the integration in Python the run is the kernel's Python loop, and says so
    from ftcf_fmu.engines import me_stepper

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(me_stepper, "c_stepper", lambda *a, **k: None)
        d = simulate_sampled(me)
    assert "the kernel in Python" in d.method and "(rk4 in Python)" in d.method, d.method
    np.testing.assert_allclose(d.x, c.x, rtol=0, atol=1e-11)


def test_a_model_exchange_only_fmu_runs_without_being_told(tmp_path, built_fmus):
    """No CoSimulation element: the interface is Model Exchange by default and CVODE
    integrates it (rtol 1e-8). Against the co-simulation run (RK4 steps of 1 ms, whose
    own error is ~1e-13 here): 2.3e-6 over the first 0.5 s (500 re-initialised CVODE
    runs), before the loop's sig^gamma terms amplify differences (docs/own-plant.md);
    the tracking error after 2 s the same to 1e-5."""
    fmu = _me_only(built_fmus["FtcfPlantPulledCarNative"], tmp_path / "MeOnly.fmu")
    fmus = built_fmus["FtcfPlantPulledCar"].parent
    sc = load_scenario(_scenario(tmp_path, fmu, name="meonly", stop=3.0))
    assert sc.plant_fmu.interface == "me" and sc.plant_fmu.integrator == Integrator()
    cs = load_scenario(
        _scenario(tmp_path, built_fmus["FtcfPlantPulledCarNative"], name="cs", stop=3.0)
    )
    a, b = _quiet(sc, fmus=fmus), _quiet(cs, fmus=fmus)
    early = a.time <= 0.5
    err = np.max(np.abs(a.x[early] - b.x[early]))
    assert 0 < err < 1e-5, err
    late = a.time >= 2.0
    ea, eb = (np.max(np.abs(r.x[late, 0] - r.xd[late])) for r in (a, b))
    assert abs(ea - eb) < 1e-5, (ea, eb)


def test_cvode_converges_to_the_held_input_solution(tmp_path, example_fmus):
    """Open loop on the CasADi FMU (FMI 3.0 ME), u a held staircase: CVODE's error
    against RK4 with 64 sub-steps falls with its tolerance (rtol 1e-6 -> 1e-10) by more
    than a hundred."""
    sc = load_scenario(SCENARIOS / "dc_motor_casadi.toml")
    md_path = sc.plant_fmu.path
    from fmpy import read_model_description

    md = read_model_description(str(md_path))
    var = {v.name: v.valueReference for v in md.modelVariables}
    xs, u = [var[x] for x in sc.plant_fmu.x], [var["V"]]

    def run(integrator):
        s = MESlave(md_path, md, "p", integrator=integrator)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        out = [s.getReal(xs)]
        for k in range(200):
            s.setReal(u, [3.0 * math.sin(0.05 * k)])
            s.doStep(k * 1e-2, 1e-2)
            out.append(s.getReal(xs))
        s.freeInstance()
        return np.array(out)

    ref = run(Integrator(method="rk4", substeps=64))
    errs = [np.max(np.abs(run(Integrator(rtol=r, atol=r * 1e-2)) - ref)) for r in (1e-6, 1e-10)]
    # measured: 5.2e-5 and 1.9e-8 (200 re-initialised CVODE runs; the states reach ~5)
    assert errs[1] < 1e-7 and errs[1] < errs[0] / 100, errs
    assert ref[0].tolist() == [0.3, 0.0, 0.0]  # the FMU's own x(0)


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    """A bouncing ball from CasADi (FMI 3.0 ME, one event indicator: h), dropped from
    h = 1 with v = 0, v := -0.8 v at h = 0. Exact bounces at t1 = sqrt(2/g), then every
    flight is 0.8 times the last one's 2 t1."""

    def equations(dae, ca):
        h = dae.add("h", "output", {"start": 1.0})
        v = dae.add("v", "output", {"start": 0.0})
        dae.eq(dae.der(h), v)
        dae.eq(dae.der(v), -9.81)
        dae.when(h < 0, [dae.reinit("v", -0.8 * v)])

    return casadi_me_fmu(tmp_path_factory.mktemp("ball"), "Ball", equations)


def _exact_ball(t: float) -> float:
    g, t1 = 9.81, math.sqrt(2 / 9.81)
    if t < t1:
        return 1 - g * t * t / 2
    start, flight, v = t1, 1.6 * t1, 0.8 * g * t1
    while t > start + flight:
        start, flight, v = start + flight, 0.8 * flight, 0.8 * v
    s = t - start
    return v * s - g * s * s / 2


#: The integration in C (me_stepper.c) and its Python rendering, each against the
#: exact solution.
KINDS = pytest.mark.parametrize("compiled", [True, False], ids=["C", "Python"])


def _ball_slave(ball, md, method, compiled, **kw):
    s = MESlave(
        ball,
        md,
        "ball",
        integrator=Integrator(method=method, rtol=1e-8, atol=1e-10, **kw),
        compiled=compiled,
    )
    s.instantiate()
    return s


def _check_kind(s, compiled):
    """The integration runs where the test says (C needs the compiled stepper)."""
    if compiled:
        from ftcf_fmu.compiled.toolchain import native_unavailable

        why = native_unavailable()
        if why is not None:
            needs_native(why)
        assert s.stepper is not None, "the C stepper was not built"
    else:
        assert s.stepper is None


@KINDS
@pytest.mark.parametrize("method, tol", [("rk4", 1e-9), ("cvode", 1e-4)])
def test_state_events_are_located_not_only_detected(ball, method, tol, compiled):
    """Communication steps of 0.01 s; the bounces fall inside steps. RK4 is exact for
    the ball's quadratic flight, so with the event located (bisection) the heights match
    the exact ones to 1e-9; detected only at the step's end, they would be off by up to
    v * 0.01 ~ 4e-2. CVODE locates them with its root finding."""
    from fmpy import read_model_description

    md = read_model_description(str(ball))
    s = _ball_slave(ball, md, method, compiled)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    _check_kind(s, compiled)
    vr = [v.valueReference for v in md.modelVariables if v.name in ("h", "v")]
    worst, rising = 0.0, []
    for k in range(150):
        s.doStep(k * 0.01, 0.01)
        h, v = s.getReal(vr)
        worst = max(worst, abs(h - _exact_ball((k + 1) * 0.01)))
        rising.append(v > 0)
    bounces = sum(1 for a, b in zip(rising[:-1], rising[1:], strict=True) if b and not a)
    assert bounces == 2  # t1 = 0.4515, 2.6 t1 = 1.174: two bounces in 1.5 s
    # each bounce is two events: h crosses 0 downwards (v := -0.8 v), then upwards
    assert s.events == 4
    assert worst < tol, worst
    s.freeInstance()


@KINDS
@pytest.mark.parametrize("method", ["rk4", "cvode"])
def test_a_time_event_ends_a_piece_at_its_time(ball, method, compiled):
    """The ball's FMU made to announce nextEventTime = 0.255 (inside a communication step)
    at its initialization: the integration stops there, the FMU goes through event mode
    at exactly that time, and the flight stays exact (RK4) or within CVODE's tolerance."""
    from fmpy import read_model_description

    md = read_model_description(str(ball))
    s = _ball_slave(ball, md, method, compiled)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    fmu = s.model.fmu
    real, calls = fmu.updateDiscreteStates, []

    def announcing():
        info = real()
        calls.append(info)
        return (*info[:4], True, 0.255) if len(calls) == 1 else info

    fmu.updateDiscreteStates = announcing
    times = []
    handle = s._event
    s._event = lambda t: (times.append(t), handle(t))[1]
    s.exitInitializationMode()
    _check_kind(s, compiled)
    vr = [v.valueReference for v in md.modelVariables if v.name == "h"]
    worst = 0.0
    for k in range(40):
        s.doStep(k * 0.01, 0.01)
        worst = max(worst, abs(s.getReal(vr)[0] - _exact_ball((k + 1) * 0.01)))
    if compiled:  # the C handles events itself: the time of its last one
        times = [s.last_event]
    assert times == [0.255] and s.events == 1  # the time event; no bounce by 0.4 s
    assert worst < (1e-12 if method == "rk4" else 1e-5), worst
    s.freeInstance()


@KINDS
def test_an_event_iteration_that_does_not_converge_is_an_error_naming_it(ball, compiled):
    """The ball's discrete-state update made to ask for another update every time: the
    bounce at t1 = 0.4515 is an event whose iteration never ends. The step fails with
    status 3 and the message names the FMU, the iteration and the time."""
    import ctypes

    from fmpy import read_model_description

    md = read_model_description(str(ball))
    s = _ball_slave(ball, md, "rk4", compiled)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    _check_kind(s, compiled)
    if compiled:  # fmi3UpdateDiscreteStates, as the C calls it, replaced
        b, d = ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_double)

        @ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, b, b, b, b, b, d)
        def again(c, needed, terminate, nominals, values, defined, next_time):
            needed[0], terminate[0], defined[0] = True, False, False
            return 0

        s.stepper.s.update = ctypes.cast(again, ctypes.c_void_p).value
    else:
        s.model.fmu.updateDiscreteStates = lambda: (True, False, False, False, False, 0.0)
    assert s._step(0.0, 0.6) == 3  # through doStep: the status, the reason in messages
    message = s.messages[-1]
    assert "ball: the event iteration of Ball did not converge at t = 0.4515" in message
    assert "after 100 updates" in message
    s.freeInstance()


@pytest.mark.parametrize(
    "extra, message",
    [
        ('interface = "cs"', "interface = 'cs', but MeOnly.fmu has no co-simulation interface"),
        ('interface = "xx"', "interface: 'xx' is not one of ['cs', 'me']"),
        (
            "[plant.integrator]\nmethod = 'rk4'",
            "integrator: is for a plant FMU run through its Model Exchange interface",
        ),
        (
            'interface = "me"\n[plant.integrator]\nmethod = "euler"',
            "integrator.method: 'euler' is not one of ['cvode', 'rk4']",
        ),
        ('interface = "me"\n[plant.integrator]\nrtol = 2.0', "rtol = 2.0 is outside (0, 1)"),
        ('interface = "me"\n[plant.integrator]\natol = -1.0', "atol = -1.0 is outside (0, inf)"),
        (
            'interface = "me"\n[plant.integrator]\nsubsteps = 0',
            "integrator.substeps = 0 is not a whole number >= 1",
        ),
        ('interface = "me"\n[plant.integrator]\nstep = 1', "integrator.step: unknown key"),
    ],
)
def test_bad_interface_and_integrator_keys_are_one_error_naming_them(
    tmp_path, built_fmus, extra, message
):
    src = built_fmus["FtcfPlantPulledCarNative"]
    fmu = src if "[plant.integrator]\nmethod = 'rk4'" in extra else None
    if fmu is None:
        fmu = _me_only(src, tmp_path / "MeOnly.fmu") if '"cs"' in extra else src
    with pytest.raises(ScenarioError) as e:
        load_scenario(_scenario(tmp_path, fmu, extra))
    assert "plant." in str(e.value) and message in str(e.value), str(e.value)


def test_an_fmu_with_neither_interface_is_refused(tmp_path, built_fmus):
    src = _me_only(built_fmus["FtcfPlantPulledCarNative"], tmp_path / "a.fmu")
    dest = _me_only(src, tmp_path / "Neither.fmu", "ModelExchange")
    with pytest.raises(ScenarioError) as e:
        load_scenario(_scenario(tmp_path, dest))
    assert "Neither.fmu has neither a co-simulation nor a Model Exchange interface" in str(e.value)


def test_the_casadi_fmu_meets_its_claim_on_the_master_and_in_the_me_engine(
    tmp_path, example_fmus, capsys
):
    """docs/own-plant.md's route 2, as the issue's 'done when' states it: an FMI 3.0
    Model Exchange FMU exported by CasADi, no x0 in the scenario, state_gain and
    input_gain told; ftcf run on the master (pythonfmu and native controller) and with
    --engine me; the JSON records x(0) and how the plant was integrated."""
    f = tmp_path / "casadi.toml"
    text = (SCENARIOS / "dc_motor_casadi.toml").read_text()
    f.write_text(
        text.replace(
            '"../build/examples/CasadiDcMotor.fmu"', f'"{example_fmus / "CasadiDcMotor.fmu"}"'
        ).replace("stop_time = 20.0", "stop_time = 12.0")
    )
    assert main(["check", str(f)]) == 0
    out = capsys.readouterr().out
    assert (
        "use its Model Exchange interface, integrated between communication points "
        "(CVODE, rtol 1e-08, atol 1e-10)" in out
    )
    for extra in ([], ["--native"], ["--engine", "me"]):
        assert main(["run", str(f), "--out", str(tmp_path / "o"), *extra]) == 0, extra
        line = capsys.readouterr().out
        assert "(band 0.01: pass)" in line, line
        js = json.loads((tmp_path / "o" / "dc_motor_casadi.json").read_text())
        assert js["claim_holds"] is True and js["x0"] == [0.3, 0.0, 0.0]
        assert js["x0_from"] == "the plant FMU"
        assert js["plant_fmu"]["interface"] == "model exchange"
        assert js["plant_fmu"]["integrator"] == {"method": "cvode", "rtol": 1e-8, "atol": 1e-10}


def test_the_probe_sets_a_model_exchange_fmus_states_and_reads_its_gains(example_fmus):
    """CasadiDcMotor has no start values for x (CasADi computes them): the probe sets its
    continuous states, starts from its own x(0), and finds g = (1, Kt/J = 2), b = 1/L."""
    from ftcf_fmu.engines.probe import probe_plant_fmu

    sc = load_scenario(SCENARIOS / "dc_motor_casadi.toml")
    r = probe_plant_fmu(sc)
    assert r.warnings == ()
    np.testing.assert_allclose(r.jacobian[:, 0, 1], 1.0, atol=1e-6)
    np.testing.assert_allclose(r.jacobian[:, 1, 2], 2.0, atol=1e-6)
    assert r.gain == pytest.approx(10.0, rel=1e-6)
    assert np.array_equal(r.states[0], [0.3, 0.0, 0.0])
    told = dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, state_gain=np.ones(2))
    )
    text = "\n".join(probe_plant_fmu(told).warnings)
    assert "the coefficient of x3 in x2' is 2" in text
    assert "told state_gain[2] = 1: set [controller] state_gain = [1, 2]" in text


def test_the_example_script_leaves_nothing_in_the_folder_it_runs_in(tmp_path):
    import subprocess
    import sys

    from ftcf_fmu.compiled.toolchain import native_unavailable

    if native_unavailable() is not None:
        needs_native(native_unavailable())
    work = tmp_path / "cwd"
    work.mkdir()
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "casadi_dc_motor.py"),
            "--dest",
            str(tmp_path / "out"),
        ],
        cwd=work,
        check=True,
        capture_output=True,
    )
    assert list(work.iterdir()) == [] and (tmp_path / "out" / "CasadiDcMotor.fmu").is_file()
    shutil.rmtree(tmp_path / "out")


@pytest.mark.parametrize("command", ["container", "export-ssp"])
def test_another_host_is_not_handed_a_model_exchange_plant(tmp_path, example_fmus, capsys, command):
    """A container or SSP package holds co-simulation FMUs for another host, which would
    not integrate a Model Exchange plant: one line, exit 2, before anything is built."""
    assert (
        main(
            [
                command,
                str(SCENARIOS / "dc_motor_casadi.toml"),
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is run through its Model Exchange interface here" in err


def test_ftcf_check_of_an_fmu_says_what_it_offers_as_a_plant(tmp_path, example_fmus, capsys):
    """`ftcf check X.fmu` (it said "not a UTF-8 text file"): the interfaces and what each
    engine does with them, the states, outputs, inputs and parameters; a file that is not
    an FMU is one line, exit 2."""
    assert main(["check", str(example_fmus / "CasadiDcMotor.fmu")]) == 0
    out = capsys.readouterr().out
    assert "FMI 3.0 (CasADi), Model Exchange: the cosim and sampled engines integrate it" in out
    assert "3 continuous states" in out and "Real outputs: angle, speed, current" in out
    assert "Real inputs: V (start 0)" in out and "--engine me takes it" in out
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.fmu: not an FMU" in err


def test_a_run_converts_to_fmpys_result(tmp_path):
    """Trajectory.to_fmpy(): fmpy's structured array, every CSV column a field, which
    fmpy's own result functions take (write_csv, read back by read_csv; plot_result too,
    with plotly, which is not installed here); and the API names docs/cli.md lists
    resolve (simulate_batch raised AttributeError)."""
    from fmpy.util import read_csv, write_csv

    import ftcf_fmu

    sc = load_scenario(SCENARIOS / "ex2_case1.toml")
    tr = simulate_sampled(sc, stop_time=0.5)
    res = tr.to_fmpy()
    assert res.dtype.names[0] == "time" and set(res.dtype.names) == set(tr.columns())
    np.testing.assert_array_equal(res["x[1]"], tr.x[:, 0])
    write_csv(str(tmp_path / "r.csv"), res)
    back = read_csv(str(tmp_path / "r.csv"))
    assert back.dtype.names == res.dtype.names
    np.testing.assert_allclose(back["u"], res["u"], rtol=1e-12)
    assert callable(ftcf_fmu.simulate_batch) and callable(ftcf_fmu.scenario_from_dict)


def _failing_derivatives(monkeypatch, *, after: int) -> list:
    """Every C stepper made from here on has its FMU's derivatives call fail (status 3)
    from its ``after + 1``-th call on; the list holds the callbacks made (empty: the
    integration did not run in C)."""
    import ctypes

    from ftcf_fmu.engines import me_stepper

    proto = ctypes.CFUNCTYPE(
        ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t
    )
    made = []
    real_init = me_stepper.CStepper.__init__

    def failing(self, *args, **kw):
        real_init(self, *args, **kw)
        real, calls = proto(self.s.m.get_derivatives), [0]

        @proto
        def derivatives(c, dx, nx):
            calls[0] += 1
            return 3 if calls[0] > after else real(c, dx, nx)

        made.append(derivatives)  # alive while the run calls it
        self.s.m.get_derivatives = ctypes.cast(derivatives, ctypes.c_void_p).value

    monkeypatch.setattr(me_stepper.CStepper, "__init__", failing)
    return made


def test_ftcf_run_of_an_me_plant_whose_call_fails_is_one_line_exit_1_and_keeps_the_rows(
    tmp_path, example_fmus, monkeypatch, capsys
):
    """The same failing derivatives under `ftcf run` (the master): exit 1, one error line
    naming the instance, the call and the time, and the rows computed before it kept
    (the CSV up to the last whole communication point before t = 0.5, the JSON marked
    partial)."""
    text = (SCENARIOS / "dc_motor_casadi.toml").read_text()
    text = text.replace(
        '"../build/examples/CasadiDcMotor.fmu"', f'"{example_fmus / "CasadiDcMotor.fmu"}"'
    )
    text = text.replace("[reference]", '[plant.integrator]\nmethod = "rk4"\n\n[reference]', 1)
    f = tmp_path / "motor.toml"
    f.write_text(text.replace("stop_time = 20.0", "stop_time = 1.0"))
    made = _failing_derivatives(monkeypatch, after=2000)
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out)]) == 1
    assert made, "the integration did not run in C"
    errors = [x for x in capsys.readouterr().err.splitlines() if x.startswith("ftcf: error:")]
    assert len(errors) == 1, errors
    assert "fmi3GetContinuousStateDerivatives returned status 3 at t = 0.5" in errors[0]
    info = json.loads((out / "dc_motor_casadi.json").read_text())
    assert info["partial"] is True and 0.49 < info["last_time_computed"] <= 0.5
    rows = np.loadtxt(out / "dc_motor_casadi.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] >= 490 and np.all(np.isfinite(rows))


@pytest.mark.parametrize("engine", ["sampled", "cosim"])
def test_a_failing_call_inside_the_integration_stops_the_run_naming_fmu_call_and_time(
    example_fmus, monkeypatch, engine
):
    """The CasADi motor's fmi3GetContinuousStateDerivatives made to fail from its
    2,001st call on (RK4: 4 calls a 1 ms step, so in the step from t = 0.5): the run stops
    with one error naming the FMU's file, the function and the time, wherever the
    integration runs (the loops in C over the C integration, or Python)."""
    from ftcf_fmu.errors import SimulationError

    sc = load_scenario(SCENARIOS / "dc_motor_casadi.toml")
    sc = dataclasses.replace(
        sc,
        plant_fmu=dataclasses.replace(sc.plant_fmu, integrator=Integrator(method="rk4")),
        experiment=dataclasses.replace(sc.experiment, stop_time=1.0),
    )
    made = _failing_derivatives(monkeypatch, after=2000)
    run = simulate_sampled if engine == "sampled" else _quiet
    with pytest.raises(SimulationError) as e:
        run(sc)
    assert made, "the integration did not run in C"
    message = str(e.value)
    # the sampled engine names the file, the master the instance (as all its errors do)
    assert ("CasadiDcMotor.fmu" if engine == "sampled" else "plant: ") in message, message
    assert "fmi3GetContinuousStateDerivatives returned status 3 at t = 0.5" in message, message


@pytest.mark.parametrize("engine", ["sampled", "cosim"])
def test_x0_of_a_model_exchange_plant_sets_its_continuous_states(tmp_path, example_fmus, engine):
    """The CasADi motor's x (angle, speed, current) are its continuous states, with no
    start values: ``[plant] x0`` sets them after its initialization (as the probe sets
    them), on the master and in the sampled engine. What differs: the FMU's own x(0)
    (0.3, 0, 0) and the scenario's (0.1, 0.2, 0); the run from the scenario's starts
    there and tracks from it."""
    text = (SCENARIOS / "dc_motor_casadi.toml").read_text()
    fmu = example_fmus / "CasadiDcMotor.fmu"
    text = text.replace('"../build/examples/CasadiDcMotor.fmu"', f'"{fmu}"')
    text = text.replace("[plant.variables]", "x0 = [0.1, 0.2, 0.0]\n\n[plant.variables]", 1)
    f = tmp_path / "x0.toml"
    f.write_text(text.replace("stop_time = 20.0", "stop_time = 0.5"))
    sc = load_scenario(f)
    assert sc.x0 == (0.1, 0.2, 0.0) and sc.plant_fmu.x0_states == (
        ("angle", 0.1),
        ("speed", 0.2),
        ("current", 0.0),
    )
    run = simulate_sampled if engine == "sampled" else _quiet
    tr = run(sc)
    assert tr.x[0].tolist() == [0.1, 0.2, 0.0]
    assert abs(tr.x[1, 0] - (0.1 + 0.2 * 1e-3)) < 1e-6  # angle' = speed from there


def test_x0_of_a_cosimulation_plant_without_start_values_is_refused(tmp_path, example_fmus):
    """The same x0 for a co-simulation FMU whose x have no start values: one error naming
    the state and what to do (a co-simulation FMU's states cannot be set from outside)."""
    text = (SCENARIOS / "dc_motor_fmu.toml").read_text()
    text = text.replace('"../build/examples/DcMotor.fmu"', f'"{example_fmus / "DcMotor.fmu"}"')
    text = text.replace('x0 = ["angle0", "speed0", "current0"]\n', "")  # its x0 stays
    f = tmp_path / "cs.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    assert "DcMotor.fmu exposes no start value for x_1 ('angle'" in str(e.value), str(e.value)


def test_fair_tune_starts_from_the_probes_plant_gains_where_the_scenario_states_none(
    tmp_path, example_fmus, capsys
):
    """The CasADi motor's scenario without its state_gain and input_gain (an FMU's cannot
    be read from it): fair-tune says the probe's estimates and, with --write, writes them
    into [controller] before the search, which then starts from them. What differs: the
    probe's finite differences of the FMU against the gains its equations have (the
    example's x2' = 2 x3 + f2, x3' = f3 + 10 u)."""
    import tomllib

    text = (SCENARIOS / "dc_motor_casadi.toml").read_text()
    text = text.replace(
        '"../build/examples/CasadiDcMotor.fmu"', f'"{example_fmus / "CasadiDcMotor.fmu"}"'
    )
    text = text.replace("state_gain = [1.0, 2.0]\ninput_gain = 10.0\n", "")
    text = text.replace("[reference]", '[plant.integrator]\nmethod = "rk4"\n\n[reference]', 1)
    text = text.replace("stop_time = 20.0", "stop_time = 12.0")
    f = tmp_path / "motor.toml"
    f.write_text(text)
    quick = ["--controllers", "paper", "--maxiter", "1", "--popsize", "1"]
    assert main(["fair-tune", str(f), *quick, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "the probe estimates state_gain = [1.0, 2.0], input_gain = 10.0" in err, err
    assert "add them to [controller] (or run with --write)" in err
    assert f.read_text() == text  # not written without --write
    main(["fair-tune", str(f), *quick, "--write", "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert "written into" in err and "as the starting point" in err, err
    told = tomllib.loads(f.read_text())["controller"]
    assert told["state_gain"] == [1.0, 2.0] and told["input_gain"] == 10.0
    assert "l1" in told  # and the tuned gains after them

"""The native FMUs' FMI 2.0 Model Exchange interface: the
same binary as their co-simulation, the ME engine against the monolithic oracle,
fmpy's own ME simulation of the controller alone, and misuse."""

from __future__ import annotations

import ctypes
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_CASES, ROOT, casadi_me_fmu, load
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from ftcf_fmu.cli import main
from ftcf_fmu.core.law import Law
from ftcf_fmu.engines.master import fmi2_callbacks
from ftcf_fmu.engines.me_driver import me_driver
from ftcf_fmu.engines.modelexchange import simulate_me
from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ScenarioError, SimulationError
from ftcf_fmu.fmu.native.build import native_unavailable
from ftcf_fmu.scenario import Loop, load_scenario

WHY = native_unavailable()
pytestmark = pytest.mark.needs(
    "casadi" if WHY and "CasADi" in WHY else "cc",
    lambda: WHY is None,
    f"native FMUs not built: {WHY}",
)

#: continuous states: the controller's flat state 2(n-1) + 2n + n g (g = 5 rules)
NX = {
    "FtcfController2": 16,
    "FtcfController3": 25,
    "FtcfPlantPulledCar": 2,
    "FtcfPlantTunnelDiode": 3,
    "FtcfPlantVanDerPol": 2,
    "FtcfReference": 0,
}
T_END = 2.0


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return Path(built_fmus["FtcfController2Native"]).parent


class MEHost:
    """One native FMU instantiated for Model Exchange, its messages collected."""

    def __init__(self, path, name="me") -> None:
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[str] = []

        def logger(env, instance, status, category, message):
            self.messages.append(message.decode())

        self.fmu = FMU2Model(
            guid=self.md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=self.md.modelExchange.modelIdentifier,
            instanceName=name,
        )
        self._cb = fmi2_callbacks(logger)
        self.fmu.instantiate(loggingOn=True, callbacks=self._cb)

    def init(self, inputs: dict) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal([self.vr[k] for k in inputs], list(inputs.values()))
        self.fmu.exitInitializationMode()
        self.fmu.newDiscreteStates()
        self.fmu.enterContinuousTimeMode()

    def raw(self, name, *args) -> int:
        f = self.fmu._functions.get(name)
        if f is None:  # a co-simulation function: fmpy's FMU2Model does not load it
            f = getattr(self.fmu.dll, name)
            f.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        return f(self.fmu.component, *args)

    def vector(self, call: str, nx: int) -> list[float]:
        buf = (ctypes.c_double * nx)()
        assert self.raw(call, buf, nx) == 0, self.messages[-1:]
        return list(buf)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


INPUTS = {"x[1]": 0.2, "x[2]": 0.5, "xd": 0.1, "xd_dot": 0.05}


@pytest.mark.parametrize("name", list(NX))
def test_one_fmu_holds_both_interfaces_and_validates(built_fmus, name):
    path = built_fmus[f"{name}Native"]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == f"{name}Native"
    assert md.numberOfContinuousStates == NX[name] and md.numberOfEventIndicators == 0
    states = [v for v in md.modelVariables if v.name.startswith("state.")]
    ders = [v for v in md.modelVariables if v.name.startswith("der(state.")]
    assert len(states) == len(ders) == NX[name]
    assert [d.derivative.name for d in ders] == [s.name for s in states]


@pytest.mark.parametrize("case", PAPER_CASES)
def test_the_me_engine_equals_the_monolithic_oracle(fmu_dir, case):
    """What differs: the ME engine's right-hand side is three native FMUs called through
    their fmi2 functions (SetTime, SetContinuousStates, the connections by value
    reference, GetDerivatives), each FMU's C generated block by block; the oracle's is one
    generated function of the whole loop (core/loop.py's closed_loop traced). What is
    the same: CVODE's set-up in c/me_driver.c and the description both are generated
    from, operation for operation. So the states are equal bit for bit; a change to
    either path's arithmetic or wiring (a connection, the clip, the order of the calls)
    fails here. The oracle's ``u`` is numpy's law evaluated on its samples, the ME
    engine's the controller FMU's output: equal to the last bit or so (5.6e-17 of 49
    measured on ex2_case1)."""
    sc = load(case)
    a = simulate_me(sc, fmus=fmu_dir, stop_time=T_END)
    b = simulate_monolithic(sc, stop_time=T_END)
    assert a.engine == "me" and b.engine == "monolithic"
    assert "over the FMUs' functions" in a.method and "over the generated closed loop" in b.method
    assert np.array_equal(a.time, b.time) and np.array_equal(a.xd, b.xd)
    assert np.array_equal(a.x, b.x)
    assert np.max(np.abs(a.u - b.u)) <= 1e-14 * np.max(np.abs(b.u))


@pytest.mark.parametrize("case", ["ex1_case1", "ex2_case1"])
def test_the_me_engine_is_within_the_oracles_accuracy_of_a_converged_run(fmu_dir, case):
    """What the oracle's accuracy means for this engine, which equals the oracle: alone,
    at its default tolerances, within the oracle's stated accuracy |dx1| < 1e-4 of the solution (the
    monolithic engine at rtol 1e-9, atol 1e-11, filter_atol 1e-8; measured 1.8e-5 and
    4.5e-5 on 2026-12-21, ex2_case1 the worst of the five cases; 7.7e-5 and 6.0e-5 at
    the former tolerances, rtol 1e-7)."""
    sc = load(case)
    a = simulate_me(sc, fmus=fmu_dir, stop_time=T_END)
    ref = simulate_monolithic(sc, stop_time=T_END, rtol=1e-9, atol=1e-11, filter_atol=1e-8)
    assert a.method.startswith("cvode") and np.array_equal(a.time, ref.time)
    assert np.max(np.abs(a.x[:, 0] - ref.x[:, 0])) < 1e-4


@pytest.mark.needs("cc", lambda: me_driver() is not None, "no compiled ME driver")
@pytest.mark.parametrize("case", ["ex2_case1", "ex1_case2", "third_order_diode"])
def test_cvode_in_c_and_solve_ivps_rk45_in_python_agree(fmu_dir, case):
    """Two integrators over the same FMUs: SUNDIALS CVODE (Adams, in c/me_driver.c) and
    scipy's RK45 calling the FMUs from Python, the filter states' tolerance 1e-6 (at the
    engine's 1e-4 the two differ by up to 2.2e-4 on third_order_diode, each's own error
    at that tolerance): within the oracle's stated accuracy |dx1| < 1e-4 of each other
    (measured 1.7e-5, 3.6e-6 and 4.1e-5 on 2026-12-21); they are not the same numbers
    (two methods: CVODE's steps are not RK45's)."""
    sc = load(case)
    tight = {"stop_time": 2.0, "filter_atol": 1e-6}
    a = simulate_me(sc, fmus=fmu_dir, **tight)
    b = simulate_me(sc, fmus=fmu_dir, method="RK45", **tight)
    assert a.method.startswith("cvode") and b.method.startswith("RK45")
    assert a.fallback is None and b.fallback is None
    assert np.max(np.abs(a.x[:, 0] - b.x[:, 0])) < 1e-4
    assert np.max(np.abs(a.x - b.x)) > 0  # two computations
    for name in ("kappa", "phi", "A_hat"):
        assert np.all(np.isfinite(getattr(a.signals, name)))


@pytest.mark.needs("cc", lambda: me_driver() is not None, "no compiled ME driver")
def test_without_the_compiled_driver_the_me_engine_runs_solve_ivp_and_says_so(fmu_dir, monkeypatch):
    # FTCF_NO_COMPILED=1 (or no C compiler): cvode falls back to solve_ivp's RK45, with
    # a FallbackWarning and the record's fallback; --method RK45 gives the same numbers.
    from ftcf_fmu.engines.me_driver import MEDriver
    from ftcf_fmu.errors import FallbackWarning

    sc = load("ex2_case1")
    monkeypatch.setenv("FTCF_NO_COMPILED", "1")
    with pytest.warns(FallbackWarning, match="solve_ivp's RK45 ran"):
        a = simulate_me(sc, fmus=fmu_dir, stop_time=0.3)
    b = simulate_me(sc, fmus=fmu_dir, stop_time=0.3, method="RK45")
    np.testing.assert_array_equal(a.x, b.x)
    assert a.fallback and "RK45" in a.method and b.fallback is None
    monkeypatch.delenv("FTCF_NO_COMPILED")
    calls = []
    run = MEDriver.run
    monkeypatch.setattr(
        MEDriver, "run", lambda self, *a, **k: calls.append(1) or run(self, *a, **k)
    )
    c = simulate_me(sc, fmus=fmu_dir, stop_time=0.3)
    assert calls == [1] and c.fallback is None  # the C driver ran
    assert np.max(np.abs(a.x[:, 0] - c.x[:, 0])) < 2e-4


@pytest.mark.needs("cc", lambda: me_driver() is not None, "no compiled ME driver")
@pytest.mark.parametrize(
    "info, error, message",
    [
        (
            {"code": 1, "model": 1, "call": 2, "index": 3},
            "MEError",
            "scenario 'ex2_case1': controller: fmi2GetDerivatives returned fmi2Error: ",
        ),
        ({"code": 2}, "SimulationError", "became non-finite at t = 0.25 (the loop diverged)"),
        (
            {"code": 3, "index": -3},
            "SimulationError",
            "the integrator stopped: CVODE failed with flag -3 at t = 0.25",
        ),
        ({"code": 4}, "MEEventError", "asked to terminate at t = 0.25"),
    ],
)
def test_the_drivers_failures_are_the_engines_errors(fmu_dir, monkeypatch, info, error, message):
    # What stops the C driver (tests/test_me_driver.py: each way it stops) is raised as
    # the solve_ivp path raises it, naming the FMU, the call and its status.
    from ftcf_fmu.engines import modelexchange
    from ftcf_fmu.engines.me_driver import MEDriver

    full = {"code": 0, "model": 0, "call": 0, "index": 0, "t": 0.25, "rhs": 0, "steps": 0}
    monkeypatch.setattr(MEDriver, "run", lambda self, *a, **k: (None, {**full, **info}))
    with pytest.raises(getattr(modelexchange, error, None) or SimulationError) as exc:
        simulate_me(load("ex2_case1"), fmus=fmu_dir, stop_time=0.5)
    assert message in str(exc.value) and type(exc.value).__name__ == error


def test_an_unknown_method_is_named_with_the_allowed_ones(fmu_dir):
    from ftcf_fmu.errors import InputError

    with pytest.raises(InputError, match=r"method = 'cvodes' is not one of cvode, RK45, "):
        simulate_me(load("ex2_case1"), fmus=fmu_dir, stop_time=0.01, method="cvodes")


def test_the_me_engine_takes_saturation_and_mismatch_and_refuses_noise(fmu_dir):
    import dataclasses

    sc = load("ex2_case1")
    sc = dataclasses.replace(sc, loop=Loop(u_max=5.0, mismatch={"M": 1.2}))
    # the clip makes the right-hand side non-smooth, where the default tolerances do
    # not give the oracle's stated accuracy (docs/accuracy.md; at them this engine is
    # 3.9e-4 and the oracle 1.8e-4 from a converged run): both tighter (measured 9.5e-6)
    a = simulate_me(sc, fmus=fmu_dir, stop_time=1.0, filter_atol=1e-6)
    b = simulate_monolithic(sc, stop_time=1.0, rtol=1e-9, atol=1e-11, filter_atol=1e-8)
    assert np.max(np.abs(a.u)) <= 5.0 and np.max(np.abs(a.x[:, 0] - b.x[:, 0])) < 1e-4
    noisy = dataclasses.replace(sc, loop=Loop(noise_std=(0.01, 0.01)))
    with pytest.raises(ScenarioError, match="noise"):
        simulate_me(noisy, fmus=fmu_dir, stop_time=1.0)


def test_fmpy_simulates_the_controller_alone_from_an_input_table(built_fmus):
    """fmpy's own ME loop with the inputs of a closed-loop run as a table: with its
    explicit Euler (h = 1e-4) it equals the numpy law stepped by Euler on the same
    interpolated inputs (measured 6e-13 of peak |u| 49); with its default CVode it runs
    to the end (the nominals tell CVode the filter states' scale, docs/fmus.md)."""
    from ftcf_fmu.fmu.names import controller_start_values

    sc = load("ex2_case1")
    t_end, h = 0.5, 1e-4
    m = simulate_monolithic(sc, stop_time=t_end)
    names = ["x[1]", "x[2]", "xd", "xd_dot"]
    cols = [m.x[:, 0], m.x[:, 1], m.xd, m.xd_dot]
    table = np.array(
        list(zip(m.time, *cols, strict=True)), dtype=[("time", float)] + [(k, float) for k in names]
    )
    path, start = str(built_fmus["FtcfController2Native"]), controller_start_values(sc.controller)
    res = simulate_fmu(
        path,
        fmi_type="ModelExchange",
        input=table,
        stop_time=t_end,
        start_values=start,
        output=["u"],
        solver="Euler",
        step_size=h,
        output_interval=h,
    )
    law = Law(sc.controller)
    s, u_ref = None, []
    for t in res["time"]:
        x1, x2, xd, xdd = (np.interp(t, m.time, c) for c in cols)
        x = np.array([x1, x2])
        s = law.initial_state(x, xd, xdd) if s is None else s
        u, ds, _ = law.rhs(s, x, xd, xdd)
        u_ref.append(u)
        s = s + h * ds
    assert res["time"].size == 5001
    assert np.max(np.abs(res["u"] - np.array(u_ref))) < 1e-9 * np.max(np.abs(u_ref))
    cv = simulate_fmu(
        path,
        fmi_type="ModelExchange",
        input=table,
        stop_time=t_end,
        start_values=start,
        output=["u"],
        output_interval=1e-3,
    )
    assert cv["time"][-1] == pytest.approx(t_end) and np.all(np.isfinite(cv["u"]))


def test_state_variables_are_the_continuous_states_and_derivatives(built_fmus):
    h = MEHost(built_fmus["FtcfController2Native"])
    try:
        h.init(INPUTS)
        x = h.vector("fmi2GetContinuousStates", 16)
        dx = h.vector("fmi2GetDerivatives", 16)
        names = ["state.z1[1]", "state.psi[2]", "state.theta_hat[2,5]"]
        idx = [0, 3, 15]
        got = h.fmu.getReal([h.vr[n] for n in names])
        assert got == pytest.approx([x[i] for i in idx], abs=0, rel=0)
        der = h.fmu.getReal([h.vr[f"der({n})"] for n in names])
        assert der == pytest.approx([dx[i] for i in idx], abs=0, rel=0)
        x2 = [v + 0.01 for v in x]
        assert h.raw("fmi2SetContinuousStates", (ctypes.c_double * 16)(*x2), 16) == 0
        assert h.fmu.getReal([h.vr["state.z1[1]"]])[0] == x2[0]
        assert h.vector("fmi2GetDerivatives", 16) != dx  # the derivative moved with x
        nominals = h.vector("fmi2GetNominalsOfContinuousStates", 16)
        assert nominals == [100.0] * 2 + [1.0] * 14  # the filter states, then the others
    finally:
        h.close()


def test_me_misuse_is_an_error_with_a_message(built_fmus):
    h = MEHost(built_fmus["FtcfController2Native"])
    try:
        buf = (ctypes.c_double * 3)()
        assert h.raw("fmi2GetDerivatives", buf, 16) == 3  # before initialization
        assert "not allowed in instantiated" in h.messages[-1]
        h.init(INPUTS)
        assert h.raw("fmi2SetContinuousStates", buf, 3) == 3
        assert "nx = 3, but this FMU has 16 continuous states" in h.messages[-1]
        assert h.raw("fmi2DoStep", ctypes.c_double(0.0), ctypes.c_double(1e-3), 1) == 3
        assert "fmi2DoStep is a co-simulation function" in h.messages[-1]
        s = (ctypes.c_double * 16)()
        assert h.raw("fmi2EnterEventMode") == 0
        assert h.raw("fmi2SetContinuousStates", s, 16) == 3  # only in continuous-time mode
        assert "not allowed in event mode" in h.messages[-1]
        assert h.raw("fmi2EnterContinuousTimeMode") == 0
        with pytest.raises(FMICallException):
            h.fmu.setReal([h.vr["state.z1[1]"]], [1.0])
        assert "set with fmi2SetContinuousStates" in h.messages[-1]
        h.fmu.setReal([h.vr["x[1]"]], [float("nan")])
        assert h.raw("fmi2GetDerivatives", s, 16) == 3  # never a silent NaN
        assert "input x[1] = nan" in h.messages[-1]
    finally:
        h.close()


def test_an_me_function_on_a_co_simulation_instance_is_refused(built_fmus):
    from fmu_host import Host

    h = Host(built_fmus["FtcfPlantPulledCarNative"], "cs")
    try:
        h.init()
        buf = (ctypes.c_double * 2)()
        f = h.fmu._functions.get("fmi2GetDerivatives")
        if f is None:  # fmpy's FMU2Slave loads the co-simulation functions only
            f = h.fmu.dll.fmi2GetDerivatives
            f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
        assert f(h.fmu.component, buf, 2) == 3
        assert "is a Model Exchange function" in h.messages[-1][1]
    finally:
        h.close()


def test_ftcf_run_engine_me_writes_the_run_and_names_what_it_cannot_do(
    fmu_dir, tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv("FTCF_FMU_DIR", str(fmu_dir))
    sc = tmp_path / "short.toml"
    text = (
        Path("scenarios/ex2_case1.toml").read_text().replace("stop_time = 50.0", "stop_time = 0.5")
    )
    sc.write_text(text)
    assert main(["run", str(sc), "--engine", "me", "--out", str(tmp_path / "o")]) == 0
    js = json.loads((tmp_path / "o" / "ex2_case1.json").read_text())
    assert js["engine"] == "me" and js["partial"] is False
    # --method RK45: solve_ivp calling the FMUs from Python (the cross-check)
    assert (
        main(["run", str(sc), "--engine", "me", "--method", "RK45", "--out", str(tmp_path / "p")])
        == 0
    )
    cross = json.loads((tmp_path / "p" / "ex2_case1.json").read_text())
    assert cross["engine"] == "me"
    for argv, why in [
        (["--method", "RK45"], "--method RK45 is for --engine monolithic or me"),
    ]:
        capsys.readouterr()
        assert main(["run", str(sc), *argv, "--out", str(tmp_path / "m")]) == 2
        err = capsys.readouterr().err
        assert why in err and err.count("\n") == 1
    assert not (tmp_path / "m").exists()
    noisy = tmp_path / "noisy.toml"
    noisy.write_text(text + "\n[loop]\nnoise_std = 0.01\n")
    # what the engine cannot run is bad input, refused before anything runs (exit 2)
    assert main(["run", str(noisy), "--engine", "me", "--out", str(tmp_path / "n")]) == 2
    assert "need the cosim or sampled engine" in capsys.readouterr().err
    assert not (tmp_path / "n").exists()


def test_a_c_host_drives_the_model_exchange_interface(built_fmus, tmp_path):
    """benchmarks/c/derivative_bench.c, a plain C host (no libpython), instantiates the
    controller as fmi2ModelExchange and makes 10,000 integrator-stage calls (setTime,
    setContinuousStates, inputs, u, getDerivatives): it exits 0 only if every call
    returned fmi2OK."""
    import os
    import shutil
    import subprocess
    import zipfile

    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path / "derivative_bench"
    src = Path(__file__).resolve().parents[1] / "benchmarks" / "c" / "derivative_bench.c"
    inc = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O2", "-I", str(inc), "-o", str(exe), str(src), "-ldl"], check=True)
    path = built_fmus["FtcfController2Native"]
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(unzip)
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [
        str(exe),
        str(unzip),
        md.modelExchange.modelIdentifier,
        md.guid,
        *(str(vr[n]) for n in ("x[1]", "x[2]", "xd", "xd_dot", "u")),
        str(md.numberOfContinuousStates),
        "10000",
    ]
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    proc = subprocess.run(args, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.strip()) > 0.0  # microseconds per evaluation
    bad = [*args[:3], "{00000000-0000-0000-0000-000000000000}", *args[4:]]
    assert subprocess.run(bad, capture_output=True, text=True, env=env).returncode == 5


@pytest.fixture(scope="module")
def knocked_car(tmp_path_factory):
    """Example 2's pulled car (no disturbance) from CasADi as an FMI 3.0 Model Exchange
    FMU with a state event: where x1 crosses 0.1, x2 := 0.5 x2 (a knock; CasADi's
    ``when`` fires at both crossings, its indicator is 0.1 - x1)."""

    def equations(dae, ca):
        u = dae.add("u", "input", {"start": 0.0})
        x1 = dae.add("x1", "output", {"start": 0.2})
        x2 = dae.add("x2", "output", {"start": 0.5})
        dae.eq(dae.der(x1), x2)
        dae.eq(dae.der(x2), -0.33 * ca.exp(-x1) * x1 - 1.1 * x2 + u)
        dae.when(x1 > 0.1, [dae.reinit("x2", 0.5 * x2)])

    work = tmp_path_factory.mktemp("knock")
    path = casadi_me_fmu(work, "KnockedCar", equations)
    text = (ROOT / "scenarios" / "ex2_case1.toml").read_text()
    head, rest = text.split("[plant]", 1)
    rest = rest.split("[reference]", 1)[1].replace("stop_time = 50.0", "stop_time = 2.2")
    plant = f'[plant]\nfmu = "{path}"\n[plant.variables]\nx = ["x1", "x2"]\nu = "u"\n'
    scenario = work / "knocked.toml"
    scenario.write_text(head.replace('"ex2_case1"', '"knocked"') + plant + "[reference]" + rest)
    return scenario


def test_a_plant_fmus_state_events_are_located_by_cvode_and_by_solve_ivp_alike(
    fmu_dir, knocked_car
):
    """Two event locations of the same plant FMU in the closed loop: CVODE's root
    finding (c/me_driver.c) and solve_ivp's terminal events (the Python path). Both
    handle the FMU's two events (x1 falls through 0.1 at 0.10 s, rises through it at
    1.87 s; the FMU halves x2 at each) and agree within the oracle's accuracy (measured
    3e-6 in x1; the event times 2e-6 and 2.3e-5 s apart)."""
    sc = load_scenario(knocked_car)
    a = simulate_me(sc, fmus=fmu_dir)
    b = simulate_me(sc, fmus=fmu_dir, method="RK45")
    assert a.method.startswith("cvode") and b.method.startswith("RK45")
    assert a.events == b.events == 2
    assert np.max(np.abs(a.x[:, 0] - b.x[:, 0])) < 1e-4
    assert np.max(np.abs(a.x[:, 1] - b.x[:, 1])) < 1e-3
    jump = np.abs(np.diff(a.x[:, 1]))
    late = a.time[:-1] > 0.5
    first, second = int(np.argmax(jump)), int(np.argmax(np.where(late, jump, 0.0)))
    for k, t_event in ((first, 0.1015), (second, 1.8723)):  # x2 halves between samples
        assert a.time[k] < t_event < a.time[k + 1]
        assert a.x[k + 1, 1] == pytest.approx(0.5 * a.x[k, 1], rel=0.05)

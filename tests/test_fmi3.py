"""The native FMUs as FMI 3.0 FMUs: the FMI 2.0 wrapper's code under
an FMI 3.0 adapter, co-simulation and Model Exchange, against the FMI 2.0 FMUs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.fmu.names import controller_start_values
from ftcf_fmu.fmu.native.build import native_unavailable

WHY = native_unavailable()
pytestmark = pytest.mark.needs(
    "casadi" if WHY and "CasADi" in WHY else "cc",
    lambda: WHY is None,
    f"native FMUs not built: {WHY}",
)

NAMES = [
    "FtcfController2",
    "FtcfController3",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]


@pytest.mark.parametrize("name", NAMES)
def test_each_fmi3_fmu_validates_and_mirrors_its_fmi2_twin(built_fmus, name):
    p3 = built_fmus[f"{name}NativeFmi3"]
    assert validate_fmu(str(p3)) == []
    md3 = read_model_description(str(p3))
    md2 = read_model_description(str(built_fmus[f"{name}Native"]))
    assert md3.fmiVersion == "3.0" and md3.instantiationToken == md2.guid
    assert md3.coSimulation is not None and md3.modelExchange is not None
    v2 = {(v.name, v.valueReference, v.causality, v.variability) for v in md2.modelVariables}
    v3 = {(v.name, v.valueReference, v.causality, v.variability) for v in md3.modelVariables}
    assert v3 - v2 == {("time", len(md2.modelVariables), "independent", "continuous")}
    assert v2 <= v3
    assert md3.numberOfContinuousStates == md2.numberOfContinuousStates
    assert {v.type for v in md3.modelVariables} <= {"Float64", "Int32", "Boolean"}


@pytest.fixture(scope="module")
def table():
    sc = load("ex2_case1")
    m = simulate_monolithic(sc, stop_time=0.5)
    names = ["x[1]", "x[2]", "xd", "xd_dot"]
    cols = [m.x[:, 0], m.x[:, 1], m.xd, m.xd_dot]
    rows = list(zip(m.time, *cols, strict=True))
    return sc, np.array(rows, dtype=[("time", float)] + [(k, float) for k in names])


@pytest.mark.parametrize("kind", ["CoSimulation", "ModelExchange"])
def test_an_fmi3_run_equals_the_fmi2_run(built_fmus, table, kind):
    """The controller fed a closed loop's inputs: FMI 3.0 CS steps (h = 1 ms) and ME
    (fmpy's Euler, h = 1e-4) equal FMI 2.0's to 1e-12 (measured: bit for bit)."""
    sc, sig = table
    start = controller_start_values(sc.controller)
    out = ["u", "kappa[1]", "A_hat[2]", "state.z1[1]"]
    kw = (
        {"output_interval": 1e-3}
        if kind == "CoSimulation"
        else {"solver": "Euler", "step_size": 1e-4, "output_interval": 1e-4}
    )
    runs = [
        simulate_fmu(
            str(built_fmus[f"FtcfController2Native{s}"]),
            fmi_type=kind,
            input=sig,
            stop_time=0.5,
            start_values=start,
            output=out,
            **kw,
        )
        for s in ("", "Fmi3")
    ]
    a, b = runs
    assert a.shape == b.shape and a.shape[0] in (501, 5001)
    for c in out:
        assert np.max(np.abs(a[c] - b[c])) <= 1e-12 * max(1.0, np.max(np.abs(a[c])))


@pytest.mark.parametrize("name", ["FtcfPlantPulledCar", "FtcfPlantTunnelDiode", "FtcfReference"])
def test_plants_and_reference_run_the_same_in_fmi3(built_fmus, name):
    a = simulate_fmu(str(built_fmus[f"{name}Native"]), stop_time=1.0, output_interval=1e-3)
    b = simulate_fmu(str(built_fmus[f"{name}NativeFmi3"]), stop_time=1.0, output_interval=1e-3)
    for c in a.dtype.names:
        assert np.array_equal(a[c], b[c]), c


def _instantiated(path, name: str):
    """An FMI 3.0 co-simulation instance of ``path`` with its value references by name and
    the list its log messages go to."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages: list[str] = []
    fmu = FMU3Slave(
        guid=md.instantiationToken,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    return fmu, vr, messages


def test_fmi3_time_state_and_misuse(built_fmus):
    fmu, vr, messages = _instantiated(built_fmus["FtcfPlantPulledCarNativeFmi3"], "p")
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.setFloat64([vr["u"]], [2.0])
        for k in range(10):
            fmu.doStep(k * 1e-3, 1e-3)
        assert fmu.getFloat64([vr["time"]])[0] == pytest.approx(0.01, abs=1e-15)
        state = fmu.getFMUState()
        x_then = fmu.getFloat64([vr["x[1]"]])[0]
        fmu.doStep(0.01, 1e-3)
        fmu.setFMUState(state)  # the state and the time roll back
        assert fmu.getFloat64([vr["x[1]"], vr["time"]]) == [x_then, pytest.approx(0.01)]
        data = fmu.serializeFMUState(state)
        fmu.setFMUState(fmu.deserializeFMUState(data))
        assert fmu.getFloat64([vr["x[1]"]])[0] == x_then
        fmu.freeFMUState(state)
        with pytest.raises(Exception):  # noqa: B017 - fmpy raises its FMICallException
            fmu.setFloat64([vr["time"]], [1.0])
        assert "time is the independent variable" in messages[-1]
        with pytest.raises(Exception):  # noqa: B017
            fmu.setFloat64([vr["x[1]"]], [1.0])  # an output, as in FMI 2.0
        assert "x[1] is an output" in messages[-1]
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_fmi3_messages_name_the_fmi3_functions(built_fmus):
    """What the FMI 2.0 code inside says reaches an FMI 3.0 host with FMI 3.0 names
    (``fmi3DoStep``, ``fmi3Discard``, ...), never an ``fmi2`` one."""
    fmu, vr, messages = _instantiated(built_fmus["FtcfController2NativeFmi3"], "c")
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([vr["l1[1]"]], [-1.0])  # refused at the exit of initialization
        with pytest.raises(Exception):  # noqa: B017 - fmpy raises its FMICallException
            fmu.exitInitializationMode()
        assert "l1[1] = -1" in messages[-1]
        fmu.reset()
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.setFloat64([vr["x[1]"]], [float("nan")])
        with pytest.raises(Exception):  # noqa: B017
            fmu.doStep(0.0, 1e-3)
        assert "x[1] = nan" in messages[-1], messages[-1]
        with pytest.raises(Exception):  # noqa: B017 - a step after the failed one
            fmu.doStep(0.0, 1e-3)
        assert "restore a state with fmi3SetFMUState, or fmi3Reset" in messages[-1], messages
        assert messages and not [m for m in messages if "fmi2" in m], messages
    finally:
        fmu.terminate()
        fmu.freeInstance()

"""The native FMUs: generated C from the one law, its equality with the
numpy law and with the pythonfmu FMUs, misuse, state, leaks, source rebuild, hosts."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import uuid
import warnings
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from ci_skips import needs_native
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_host import Host

from ftcf_fmu.core.law import Law
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.fmu.native.build import native_unavailable

WHY = native_unavailable()
native_built = pytest.mark.needs(
    "casadi" if WHY and "CasADi" in WHY else "cc",
    lambda: WHY is None,
    f"native FMUs not built: {WHY}",
)

NATIVE = [
    "FtcfController2",
    "FtcfController3",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]
INPUTS = {
    "FtcfController2": {"x[1]": 0.2, "x[2]": 0.5, "xd": 0.0, "xd_dot": 0.05},
    "FtcfController3": {"x[1]": 0.2, "x[2]": 0.5, "x[3]": -0.1, "xd": 0.0, "xd_dot": 0.05},
    "FtcfPlantPulledCar": {"u": 1.5},
    "FtcfPlantTunnelDiode": {"u": 0.3, "d_ext[2]": 0.01},
    "FtcfPlantVanDerPol": {"u": -0.3},
    "FtcfReference": {},
}


@pytest.fixture(scope="module")
def fmus(built_fmus):
    if WHY is not None:
        needs_native(f"native FMUs not built: {WHY}")
    return built_fmus


def md_root(path):
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


# ---------------------------------------------------------------- the one law
def _random_params(rng, n, g):
    k = max(n - 1, 0)
    return ControllerParams(
        n=n,
        l1=rng.uniform(0.1, 3.0, n),
        l2=rng.uniform(0.0, 10.0, n),
        l3=rng.uniform(0.0, 5.0, n),
        r1=rng.uniform(0.01, 1.0, n),
        varsigma=rng.uniform(0.01, 1.0, n),
        gamma1=rng.uniform(0.1, 0.9),
        gamma2=rng.uniform(1.1, 2.5),
        epsilon=rng.uniform(0.01, 1),
        c1=rng.uniform(1.0, 50.0, k) if k else 20.0,
        c2=rng.uniform(1.0, 200.0, k) if k else 100.0,
        eta=rng.uniform(0.1, 0.9, k) if k else 0.4,
        alpha1=rng.uniform(0.55, 0.95, k) if k else 0.6,
        alpha2=rng.uniform(1.01, 1.2, k) if k else 1.1,
        p=0.25,
        centres=np.sort(rng.uniform(-3, 3, g)) + np.arange(g) * 1e-3,
        width=rng.uniform(0.3, 3.0),
        theta_hat0=rng.normal(),
        observers=bool(rng.integers(2)),
        compensation=bool(rng.integers(2)),
        observer_init=("state", "zero")[rng.integers(2)],
        filter_init=("vartheta", "zero")[rng.integers(2)],
    )


@native_built
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_generated_c_equals_law_rhs(n, tmp_path):
    """The compiled C of the traced law against Law.rhs and Law.initial_state, on random
    parameters (every one a run-time input), states over 15 decades and inputs, a third
    of them moved next to the zero crossings of sig^gamma (phi about 1e-13). Tolerance:
    1e-12 relative to each vector's largest entry (measured: 2.1e-15); an entry that is
    the difference of nearly equal terms carries their rounding, so entry-wise relative
    errors reach 2.6e-12 there."""
    from ftcf_fmu.compiled.cache import (
        CompiledLaw,
        build_law_library,
        law_values,
        reference_outputs,
    )

    g = 5
    cl = CompiledLaw(build_law_library(n, g, tmp_path), n, g)
    rng = np.random.default_rng(n)
    checked = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        cases = [_random_params(rng, n, g) for _ in range(10)]
    for p in cases:
        law, pv = Law(p), law_values(p)
        for k in range(60):
            s = rng.choice([-1.0, 1.0], law.size) * 10.0 ** rng.uniform(-14, 1, law.size)
            x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 1, n)
            xd, xd_dot = rng.normal(size=2)
            if k % 3 == 0:  # next to the zero crossings of phi
                x = x - law.rhs(s, x, xd, xd_dot)[2].phi + rng.normal(size=n) * 1e-13
            ds_c, out_c = cl.rhs(s, x, xd, xd_dot, pv)
            _, ds, _ = law.rhs(s, x, xd, xd_dot)
            out = reference_outputs(law, s, x, xd, xd_dot)
            s0_c, s0 = cl.init(x, xd, xd_dot, pv), law.initial_state(x, xd, xd_dot)
            for a, b in ((ds_c, ds), (out_c, out), (s0_c, s0)):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
            checked += 1
    assert checked == 600


def _generated_graphs():
    from ftcf_fmu.plants import PLANTS

    from ftcf_fmu.compiled import codegen

    fs = []
    for key, cls in PLANTS.items():
        fs += codegen.loop_functions(key, cls.n, 5, "sine", f"l_{key}", clip=True)
        fs += codegen.plant_functions(key, f"p_{key}", with_step=True)
    for n in (1, 2, 3, 4):
        fs += codegen.controller_functions(n, 5, f"c{n}")
        fs += codegen.hold_functions(n, 5, f"h{n}")
    return fs + codegen.reference_functions("r")


def test_common_subexpression_elimination_keeps_every_bit_and_drops_instructions():
    """generate_c writes each graph after eliminate_common (CasADi's cse): the graph
    before and after it, both evaluated by CasADi's virtual machine on random inputs,
    give the same bits in every output, and the RK4 steps lose instructions (their
    stages repeat the reference and the plant's disturbance at t + h/2)."""
    import casadi as ca

    from ftcf_fmu.compiled.codegen import eliminate_common

    rng = np.random.default_rng(7)
    fewer = {}
    for f in _generated_graphs():
        g = eliminate_common(f)
        assert g.n_instructions() <= f.n_instructions(), f.name()
        fewer[f.name()] = f.n_instructions() - g.n_instructions()
        for _ in range(5):
            args = [rng.uniform(-2.0, 2.0, f.size1_in(i)) for i in range(f.n_in())]
            a, b = f.call([ca.DM(v) for v in args]), g.call([ca.DM(v) for v in args])
            for i, (ra, rb) in enumerate(zip(a, b, strict=True)):
                ra, rb = np.asarray(ra).ravel(), np.asarray(rb).ravel()
                assert np.array_equal(ra, rb, equal_nan=True), (f.name(), f.name_out(i))
    for name in ("l_pulled_car_step", "h2_hold_rk4", "p_van_der_pol_step"):
        assert fewer[name] > 0, name


def _call_c(lib, f, args):
    """``f``'s compiled C in ``lib`` (CasADi's calling convention) on ``args``."""
    import ctypes

    pd = ctypes.POINTER(ctypes.c_double)
    fn = lib[f.name()]
    fn.argtypes = [ctypes.POINTER(pd), ctypes.POINTER(pd), ctypes.c_void_p, pd, ctypes.c_int]
    ins = [np.ascontiguousarray(a, dtype=float) for a in args]
    outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
    w = np.zeros(f.sz_w() + 1)
    arg = (pd * len(ins))(*[a.ctypes.data_as(pd) for a in ins])
    res = (pd * len(outs))(*[o.ctypes.data_as(pd) for o in outs])
    iw = (ctypes.c_longlong * (f.sz_iw() + 1))()
    assert fn(arg, res, iw, w.ctypes.data_as(pd), 0) == 0
    return outs


@native_built
def test_the_compiled_c_after_elimination_gives_the_bits_of_the_c_before(tmp_path):
    """Two RK4 steps that eliminate_common shortens (ex2's closed loop, the law's hold
    step for n = 2; the test above has every graph on CasADi's virtual machine),
    compiled as the project compiles them (compiled._compile_shared) once as generate_c
    writes them and once as CasADi writes them without the elimination: the same bits
    in every output on 200 random inputs."""
    import ctypes

    import casadi as ca
    from ftcf_fmu.plants import PLANTS

    from ftcf_fmu.compiled import codegen
    from ftcf_fmu.compiled.cache import _compile_shared

    fs = [
        codegen.loop_functions("pulled_car", PLANTS["pulled_car"].n, 5, "sine", "l", clip=True)[2]
    ]
    fs.append(codegen.hold_functions(2, 5, "h2")[0])
    libs = {}
    for tag in ("before", "after"):
        d = tmp_path / tag
        d.mkdir()
        if tag == "after":
            src = codegen.generate_c(fs, d / "g.c")
        else:
            cg = ca.CodeGenerator("g.c", {"with_header": True, "with_export": False})
            for f in fs:
                cg.add(f)
            cg.generate(str(d) + "/")
            src = d / "g.c"
        libs[tag] = ctypes.CDLL(str(_compile_shared(src, d / "libg.so", "-w")))
    assert (tmp_path / "before" / "g.c").read_text() != (tmp_path / "after" / "g.c").read_text()
    rng = np.random.default_rng(3)
    for f in fs:
        finite = 0
        for _ in range(200):
            args = [rng.uniform(-2.0, 2.0, f.size1_in(i)) for i in range(f.n_in())]
            a, b = _call_c(libs["before"], f, args), _call_c(libs["after"], f, args)
            for ra, rb in zip(a, b, strict=True):
                assert np.array_equal(ra.view(np.int64), rb.view(np.int64)), f.name()
            finite += all(np.all(np.isfinite(r)) for r in a)
        assert finite > 100, (f.name(), finite)  # the comparison is of numbers, not NaNs


# ------------------------------------------------------------------ the FMUs
@pytest.mark.parametrize("name", NATIVE)
def test_native_fmu_is_valid_and_python_free(fmus, name, tmp_path):
    path = fmus[f"{name}Native"]
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        zf.extractall(tmp_path)
    assert not [n for n in names if n.startswith("resources/")]  # nothing but the binary
    so = tmp_path / "binaries" / "linux64" / f"{name}Native.so"
    needed = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True).stdout
    libs = sorted(
        line.split("[")[1].split("]")[0] for line in needed.splitlines() if "(NEEDED)" in line
    )
    assert libs == ["libc.so.6", "libm.so.6"]
    src = {n for n in names if n.startswith("sources/")}
    assert {"sources/fmi2.c", f"sources/{name}Native_gen.c", "sources/model.h"} <= src


@pytest.mark.parametrize("name", NATIVE)
def test_native_description_is_the_pythonfmu_one(fmus, name):
    """The same variables (names, value references, causality, variability, type,
    start, unit, min, max, description), outputs and DefaultExperiment; after them the
    continuous states and their derivatives of Model Exchange (local variables), which
    the outputs' dependencies gain."""
    a, b = md_root(fmus[name]), md_root(fmus[f"{name}Native"])

    def variables(root):
        return [(sv.attrib, sv[0].tag, sv[0].attrib) for sv in root.find("ModelVariables")]

    va, vb = variables(a), variables(b)
    assert vb[: len(va)] == va
    extra = vb[len(va) :]
    assert len(extra) % 2 == 0 and all(v[0]["causality"] == "local" for v in extra)
    assert all(v[0]["name"].startswith("state.") for v in extra[: len(extra) // 2])
    assert a.find("DefaultExperiment").attrib == b.find("DefaultExperiment").attrib
    states = {str(len(va) + 1 + i) for i in range(len(extra) // 2)}
    for ua, ub in zip(
        a.find("ModelStructure/Outputs"), b.find("ModelStructure/Outputs"), strict=True
    ):
        assert ua.get("index") == ub.get("index")
        da, db = ua.get("dependencies"), ub.get("dependencies")
        assert (da is None and db is None) or set(db.split()) == set(da.split()) | states
    assert b.find("CoSimulation").get("modelIdentifier") == f"{name}Native"
    assert b.find("ModelExchange").get("modelIdentifier") == f"{name}Native"
    files = [f.get("name") for f in b.find("CoSimulation/SourceFiles")]
    assert files == ["fmi2.c", f"{name}Native_gen.c"]


@pytest.fixture
def numpy_pythonfmu(monkeypatch):
    """The pythonfmu FMUs instantiated here evaluate numpy's law and plant, not the
    generated C they carry (which is the native FMU's own: comparing the two would compare
    that C with itself)."""
    monkeypatch.setenv("FTCF_NO_COMPILED", "1")


def _assert_numpy(instance_name: str) -> None:
    from fmu_host import evaluates, pythonfmu_slave

    assert evaluates(pythonfmu_slave(instance_name)) in ("numpy", "python")


@pytest.mark.parametrize("name", NATIVE)
def test_native_steps_equal_pythonfmu_steps(fmus, name, numpy_pythonfmu):
    """One doStep, and 50, of the native FMU (the generated C) against the pythonfmu FMU
    evaluating numpy's law and plant (checked on its live slave): 1e-12 relative to each
    output's scale (measured: 0 for the plants and the reference, whose arithmetic is the
    same in both; 8e-13 for the controller after 50 steps)."""
    py = f"py-numpy-{uuid.uuid4().hex}"  # pythonfmu keeps freed instances: a new name
    a, b = Host(fmus[name], py), Host(fmus[f"{name}Native"], "c")
    try:
        outs = a.outputs()
        h = float(a.md.defaultExperiment.stepSize)
        for H in (a, b):
            H.init()
            H.set(INPUTS[name])
        _assert_numpy(py)
        np.testing.assert_allclose(b.get(*outs), a.get(*outs), rtol=1e-12, atol=0)
        for k in range(50):
            for H in (a, b):
                H.set(INPUTS[name])
                H.fmu.doStep(k * h, h)
            ya, yb = np.array(a.get(*outs)), np.array(b.get(*outs))
            np.testing.assert_allclose(yb, ya, rtol=1e-12, atol=1e-12 * np.max(np.abs(ya)))
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("integrator, substeps", [(1, 3), (4, 1), (4, 2)])
def test_native_controller_integrators_equal_pythonfmu(fmus, integrator, substeps, numpy_pythonfmu):
    """The native controller's internal integrators (C) against the pythonfmu one's
    (numpy's law, checked on its live slave)."""
    py = f"py-numpy-{uuid.uuid4().hex}"
    a, b = Host(fmus["FtcfController2"], py), Host(fmus["FtcfController2Native"], "c")
    try:
        opts = {"integrator_order": integrator, "substeps": substeps, "l1[1]": 1.5}
        for H in (a, b):
            H.init(opts)
        _assert_numpy(py)
        for k in range(30):
            for H in (a, b):
                H.set({"x[1]": 0.2 + 0.01 * k, "x[2]": 0.5, "xd": 0.0, "xd_dot": 0.05})
                H.fmu.doStep(k * 1e-3, 1e-3)
        ya, yb = np.array(a.get(*a.outputs())), np.array(b.get(*a.outputs()))
        np.testing.assert_allclose(yb, ya, rtol=1e-12, atol=1e-12 * np.max(np.abs(ya)))
    finally:
        a.close()
        b.close()


# --------------------------------------------------------------------- misuse
@pytest.mark.parametrize(
    "name, params, messages",
    [
        (
            "FtcfController2",
            {"alpha1[1]": 1.2, "gamma1": 2.0, "varsigma[2]": -1.0},
            [
                "alpha1[1] = 1.2 is outside (0.5, 1)",
                "gamma1 = 2 is outside (0, 1)",
                "varsigma[2] = -1 is outside (0, inf)",
            ],
        ),
        (
            "FtcfController2",
            {"fuzzy_rules": 7},
            ["fuzzy_rules = 7: this native FMU is generated for 5 fuzzy rules"],
        ),
        ("FtcfController2", {"alpha2[1]": 1.3}, ["alpha2[1] = 1.3 is outside (1, 1.25)"]),
        (
            "FtcfController3",
            {"integrator_order": 2, "substeps": 0},
            ["integrator_order = 2 is not one of (1, 4)", "substeps = 0 is outside [1, 10000]"],
        ),
        (
            "FtcfPlantPulledCar",
            {"M": 0.0, "d_frequency[2]": -1.0, "x0[1]": math.inf},
            [
                "M = 0 is outside (0, inf)",
                "frequency[2] = -1 is outside [0, inf)",
                "x0[1] = inf is not finite",
            ],
        ),
        (
            "FtcfReference",
            {"kind": 4, "frequency": -0.1},
            [
                "kind = 4 is not one of 1 = sine, 2 = cosine, 3 = constant",
                "frequency = -0.1 is outside [0, inf)",
            ],
        ),
    ],
)
def test_native_bad_parameters_fail_initialization_naming_each(fmus, name, params, messages):
    h = Host(fmus[f"{name}Native"], "bad")
    try:
        with pytest.raises(
            FMICallException, match="fmi2ExitInitializationMode failed with status 3"
        ):
            h.init(params)
        text = h.log_text()
        assert "bad: invalid parameter: " in text
        for m in messages:
            assert m in text, (m, text)
    finally:
        h.fmu.freeInstance()


@pytest.mark.parametrize(
    "name, inputs, message",
    [
        ("FtcfController2", {"x[1]": math.nan}, "input x[1] = nan at t = 0 is not finite"),
        ("FtcfController3", {"xd_dot": -math.inf}, "input xd_dot = -inf at t = 0 is not finite"),
        ("FtcfPlantPulledCar", {"u": math.nan}, "input u = nan at t = 0 is not finite"),
        ("FtcfPlantTunnelDiode", {"d_ext[3]": math.inf}, "input d_ext[3] = inf"),
    ],
)
def test_native_nonfinite_input_is_discard(fmus, name, inputs, message):
    h = Host(fmus[f"{name}Native"], "n")
    try:
        h.init()
        state = h.fmu.getFMUstate()
        h.set(inputs)
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 2"):
            h.fmu.doStep(0.0, 1e-3)
        assert message in h.log_text()
        with pytest.raises(FMICallException, match="fmi2SetReal failed with status 3"):
            h.set({k: 0.1 for k in inputs})  # step failed: restore a state first
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
            h.fmu.doStep(0.0, 1e-3)
        h.fmu.setFMUstate(state)  # the step can be retried from the restored state
        h.fmu.freeFMUstate(state)
        h.set({k: 0.1 for k in inputs})
        h.fmu.doStep(0.0, 1e-3)
    finally:
        h.close()


@pytest.mark.parametrize("step", [0.0, -1e-3, math.nan])
def test_native_nonpositive_step_is_discard(fmus, step):
    h = Host(fmus["FtcfController2Native"], "s")
    try:
        h.init()
        with pytest.raises(FMICallException, match="status 2"):
            h.fmu.doStep(0.0, step)
        assert "is outside (0, inf)" in h.log_text()
    finally:
        h.close()


def test_native_state_becoming_nonfinite_is_discard_and_keeps_the_state(fmus):
    h = Host(fmus["FtcfPlantPulledCarNative"], "o")
    try:
        h.init({"x0[1]": -800.0})
        with pytest.raises(FMICallException, match="status 2"):
            h.fmu.doStep(0.0, 1e-3)
        assert "the plant state became non-finite in the step from t = 0" in h.log_text()
        assert h.get("x[1]") == [-800.0]
    finally:
        h.close()


def test_native_misuse_is_fmi2error_with_a_message(fmus):
    h = Host(fmus["FtcfController2Native"], "m")
    try:
        h.init()
        cases = [
            (
                lambda: h.set({"l1[1]": 2.0}),
                "l1[1] is a fixed parameter; it can be set before "
                "exitInitializationMode only, not in step mode",
            ),
            (lambda: h.set_real(["u"], [1.0]), "u is an output; only inputs and parameters"),
            (
                lambda: h.fmu.getReal([9999]),
                "unknown value reference 9999; this FMU has the value references 0..",
            ),
            (lambda: h.fmu.setReal([9999], [1.0]), "unknown value reference 9999"),
            (lambda: h.fmu.getInteger([h.vr["u"]]), "u (value reference"),
            (
                lambda: h.fmu.doStep(0.5, 1e-3),
                "doStep at t = 0.5, but the last communication point plus the last step is t = 0",
            ),
        ]
        for call, message in cases:
            with pytest.raises(FMICallException, match="status 3"):
                call()
            assert message in h.log_text(), (message, h.log_text())
        assert h.get("l1[1]") == [0.15]  # refused values are not taken
        h.set_real(["x[1]", "x[2]", "xd", "xd_dot"], [0.2, 0.5, 0.0, 0.05])
        h.fmu.doStep(0.0, 1e-3)  # still usable at the expected point
    finally:
        h.close()


def test_native_reset_returns_to_start_values(fmus):
    h = Host(fmus["FtcfController2Native"], "r")
    try:
        h.init({"l2[1]": 2.0})
        for k in range(3):
            h.set_real(["x[1]", "x[2]"], [0.2, 0.5])
            h.fmu.doStep(k * 1e-3, 1e-3)
        h.fmu.reset()
        with pytest.raises(FMICallException, match="fmi2GetReal failed with status 3"):
            h.get("u")  # instantiated: no getter before fmi2EnterInitializationMode
        h.fmu.setupExperiment(startTime=0.0)
        h.fmu.enterInitializationMode()
        assert h.get("l2[1]") == [8.0]
        assert h.get("u") == [0.0]  # before initialization the outputs are 0
        h.fmu.exitInitializationMode()
        h.fmu.doStep(0.0, 1e-3)
    finally:
        h.close()


@pytest.mark.parametrize("name", NATIVE)
def test_native_get_set_and_serialized_state_repeat_a_step_bit_exactly(fmus, name):
    h = Host(fmus[f"{name}Native"], "st")
    try:
        outs = h.outputs()
        h.init()
        h.set(INPUTS[name])
        for k in range(5):
            h.fmu.doStep(k * 1e-3, 1e-3)
        state = h.fmu.getFMUstate()
        blob = h.fmu.serializeFMUstate(state)
        h.fmu.doStep(5e-3, 1e-3)
        first = h.get(*outs)
        h.fmu.setFMUstate(state)
        h.fmu.doStep(5e-3, 1e-3)
        assert h.get(*outs) == first
        h.fmu.freeFMUstate(state)
        state = h.fmu.deSerializeFMUstate(blob)
        h.fmu.setFMUstate(state)
        h.fmu.freeFMUstate(state)
        h.fmu.doStep(5e-3, 1e-3)
        assert h.get(*outs) == first
    finally:
        h.close()


def test_many_native_instances_are_independent(fmus):
    hosts = [Host(fmus["FtcfController2Native"], f"c{i}") for i in range(5)]
    try:
        for i, h in enumerate(hosts):
            h.init({"l2[1]": 1.0 + i})
            h.set_real(["x[1]", "x[2]", "xd", "xd_dot"], [0.2, 0.5, 0.0, 0.05])
            h.fmu.doStep(0.0, 1e-3)
        us = [h.get("u")[0] for h in hosts]
        assert len(set(us)) == 5
        again = Host(fmus["FtcfController2Native"], "again")
        again.init({"l2[1]": 3.0})
        again.set_real(["x[1]", "x[2]", "xd", "xd_dot"], [0.2, 0.5, 0.0, 0.05])
        again.fmu.doStep(0.0, 1e-3)
        assert again.get("u")[0] == us[2]
        again.close()
    finally:
        for h in hosts:
            h.close()


_CYCLES = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
d = extract(path)
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096
def cycle():  # fmpy unloads the library in freeInstance: a new FMU2Slave each time
    s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 1e-3)
    st = s.getFMUstate()
    s.freeFMUstate(st)
    s.terminate()
    s.freeInstance()
for _ in range(500):
    cycle()
r0 = rss()
for _ in range(n):
    cycle()
print(json.dumps(dict(rss=rss() - r0)))
"""


def test_10000_native_instantiate_free_cycles_do_not_grow_rss(fmus, tmp_path):
    """RSS after 10,000 cycles (instantiate, initialize, step, get/free state, free)
    beyond a warm-up of 500: bound 512 KiB. Measured 188 KiB after 10,000, 20,000 and
    40,000 cycles alike: a one-time growth, no leak (one instance's state is over 1 KiB,
    so a leaked instance per cycle would be over 10 MB)."""
    script = tmp_path / "cycles.py"
    script.write_text(_CYCLES)
    proc = subprocess.run(
        [sys.executable, str(script), str(fmus["FtcfController2Native"]), "10000"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    assert json.loads(proc.stdout.strip().splitlines()[-1])["rss"] <= 512 * 1024


# ------------------------------------------------------------------ source FMU
@pytest.mark.needs("cmake", lambda: shutil.which("cmake") is not None, "fmpy compile needs cmake")
def test_fmpy_compile_rebuilds_the_binary_from_the_sources(fmus, tmp_path):
    """``fmpy compile`` (CMake, fmpy's headers) rebuilds the binary from the FMU's
    <SourceFiles>; the rebuilt FMU gives the same outputs as the shipped binary."""
    src = fmus["FtcfController2Native"]
    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.copyfile(src, rebuilt)
    with zipfile.ZipFile(src) as zf:
        shipped = zf.read("binaries/linux64/FtcfController2Native.so")
    proc = subprocess.run(
        [sys.executable, "-m", "fmpy", "compile", str(rebuilt)], capture_output=True, text=True
    )
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    with zipfile.ZipFile(rebuilt) as zf:
        assert zf.read("binaries/linux64/FtcfController2Native.so") != shipped  # rebuilt
    rows = []
    for path in (src, rebuilt):
        h = Host(path, "x")
        h.init()
        for k in range(20):
            h.set(INPUTS["FtcfController2"])
            h.fmu.doStep(k * 1e-3, 1e-3)
        rows.append(h.get(*h.outputs()))
        h.close()
    assert rows[0] == rows[1]


# ---------------------------------------------------------------- other hosts
def test_native_closed_loop_in_a_c_host_with_no_libpython(fmus, tmp_path):
    """tests/c_host/host.c runs the native controller with its plant in C; no libpython
    anywhere (the host is plain C, the FMU needs only libc and libm)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path / "host"
    host_c = os.path.join(os.path.dirname(__file__), "c_host", "host.c")
    subprocess.run([cc, "-O2", "-Wall", "-o", str(exe), host_c, "-ldl", "-lm"], check=True)
    from test_c_host import run_host

    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    native = run_host(exe, fmus["FtcfController2Native"], tmp_path / "n", env=env)
    assert native.returncode == 0, native.stderr
    ldd = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
    assert "libpython" not in ldd
    rows = np.array([[float(v) for v in line.split(",")] for line in native.stdout.split()])
    assert rows.shape[1] == 4 and np.all(np.isfinite(rows))
    assert abs(rows[0, 3]) > 1.0  # u acted


def test_native_and_pythonfmu_loops_agree_on_the_master(fmus, numpy_pythonfmu):
    """ex2_case1 over 2 s on the master, native FMUs (generated C) against pythonfmu FMUs
    evaluating numpy's law and plant (checked on every pythonfmu instance the run made):
    the same computation in another language. Measured max |dx1|: 1e-12 where numpy's
    power is its own SIMD code (CPUs with AVX-512), exactly 0 where it is libm's pow, as
    the C's is (fractional powers amplify last-bit differences near zero crossings:
    bound 1e-9)."""
    from conftest import load
    from fmu_host import evaluates, pythonfmu_slaves

    from ftcf_fmu.engines.cosim import simulate_cosim

    d = fmus["FtcfController2"].parent
    sc = load("ex2_case1")
    before = {id(o) for o in pythonfmu_slaves()}
    a = simulate_cosim(sc, stop_time=2.0, fmus=d, progress=False)
    made = [o for o in pythonfmu_slaves() if id(o) not in before]
    assert sorted(evaluates(o) for o in made) == ["numpy", "numpy", "python"]  # law, plant, ref
    seen = {id(o) for o in pythonfmu_slaves()}
    b = simulate_cosim(sc, stop_time=2.0, fmus=d, progress=False, native=True)
    assert [o for o in pythonfmu_slaves() if id(o) not in seen] == []  # C only
    assert np.max(np.abs(a.x - b.x)) < 1e-9
    assert np.max(np.abs(a.u - b.u)) < 1e-6 * np.max(np.abs(a.u))


@pytest.mark.parametrize("case", ["ex1_case1", "ex1_case2", "ex2_case1", "ex2_case2", "ex2_case3"])
def test_paper_cases_with_native_fmus_meet_the_claims(fmus, case):
    """The paper's five cases over 50 s on the master with three native FMUs: the claim
    (|x1 - xd| < band for t >= 25 s) holds. Over the first 5 s, where |u| is large and
    the filter errors cross zero, the run agrees with the pythonfmu co-simulation to
    1e-8 in x: the same arithmetic in C, but |sigma|^0.2 and |phi|^0.7 amplify
    last-bit differences near zero crossings (measured up to 3e-10)."""
    from conftest import load

    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.metrics import summary

    d = fmus["FtcfController2"].parent
    sc = load(case)
    nat = simulate_cosim(sc, fmus=d, progress=False, native=True)
    s = summary(nat, band=sc.band, after=sc.after)
    assert s["claim_holds"], (case, s["max_abs_error_after"])
    py = simulate_cosim(sc, fmus=d, progress=False, stop_time=5.0)
    k = len(py.time)
    assert np.max(np.abs(nat.x[:k] - py.x)) < 1e-8


def test_without_a_compiler_the_pythonfmu_fmus_are_built_and_one_line_says_why(
    tmp_path, monkeypatch
):
    from ftcf_fmu.compiled import toolchain
    from ftcf_fmu.fmu.build import build_all

    monkeypatch.setattr(toolchain, "_compiler", lambda: None)
    lines = []
    paths = build_all(tmp_path, orders=(2,), log=lines.append)
    assert sorted(p.stem for p in paths) == sorted(
        [
            "FtcfController2",
            "FtcfPid2",
            "FtcfAdrc2",
            "FtcfPlantPulledCar",
            "FtcfPlantTunnelDiode",
            "FtcfPlantVanDerPol",
            "FtcfReference",
        ]
    )
    assert lines[-1] == "skipped the native FMUs: no C compiler (cc, gcc or clang) on PATH"
    assert sum("skipped" in line for line in lines) == 1


@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPlantPulledCar"])
def test_pythonfmu_fmus_fall_back_to_numpy_with_the_same_numbers(fmus, name, monkeypatch):
    """The pythonfmu controller and plant FMUs call the compiled C in their resources;
    without it (FTCF_NO_COMPILED=1, or a library that does not load) they run numpy's
    law and plant: the same numbers to 1e-12 over 50 steps."""
    outs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("FTCF_NO_COMPILED", flag)
        h = Host(fmus[name], f"f{flag}")
        try:
            h.init()
            for k in range(50):
                h.set(INPUTS[name])
                h.fmu.doStep(k * 1e-3, 1e-3)
            outs[flag] = np.array(h.get(*h.outputs()))
        finally:
            h.close()
    np.testing.assert_allclose(
        outs["0"], outs["1"], rtol=1e-12, atol=1e-12 * np.max(np.abs(outs["1"]))
    )


def test_sampled_and_monolithic_engines_fall_back_to_numpy(monkeypatch):
    """The in-process engines with the compiled law and plant, and with numpy's, each
    named in the run's record. The sampled engine: its C loop against its Python loop over
    numpy's law and plant, to 1e-10 over 2 s (the same steps; fractional powers amplify
    last-bit differences; exactly 0 where numpy's power is libm's pow, as the C's is).
    The monolithic engine: CVODE over the compiled loop against solve_ivp's RK45 over
    numpy's law and plant, within the oracle's stated accuracy (1e-4 in x1; measured
    2.3e-5); with FTCF_NO_COMPILED=1 it falls back to that RK45, warned and recorded."""
    from conftest import load

    from ftcf_fmu.compiled import cache as compiled
    from ftcf_fmu.engines.monolithic import simulate_monolithic
    from ftcf_fmu.engines.sampled import simulate_sampled
    from ftcf_fmu.errors import FallbackWarning

    sc = load("ex2_case1")
    runs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("FTCF_NO_COMPILED", flag)
        compiled._CACHE.clear()
        assert (compiled.fast_law(sc.controller) is None) == (flag == "1")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FallbackWarning)
            runs[flag] = (
                simulate_sampled(sc, stop_time=2.0),
                simulate_monolithic(sc, stop_time=2.0),
            )
        fell = [w for w in caught if issubclass(w.category, FallbackWarning)]
        assert len(fell) == (flag == "1"), [str(w.message) for w in fell]
    rk45 = simulate_monolithic(sc, stop_time=2.0, method="RK45")
    (s0, m0), (s1, m1) = runs["0"], runs["1"]
    assert s0.method.startswith("the kernel in C")
    assert s1.method == "the kernel in Python over numpy's law and numpy's plant"
    assert m0.method.startswith("cvode (") and m0.fallback is None
    assert m1.method == rk45.method == "RK45 (scipy solve_ivp)" and rk45.fallback is None
    assert m1.fallback.startswith("CVODE needs the compiled loop")
    assert np.max(np.abs(s0.x - s1.x)) < 1e-10
    assert 0 < np.max(np.abs(m0.x[:, 0] - rk45.x[:, 0])) < 1e-4  # the stated accuracy: x1


def test_native_terminate_after_reset_is_accepted_and_a_second_one_is_not(fmus):
    h = Host(fmus["FtcfReferenceNative"], "t")
    try:
        h.init()
        h.fmu.doStep(0.0, 1e-3)
        h.fmu.reset()
        h.fmu.terminate()  # nothing to end: fmi2OK, as the pythonfmu FMUs
        with pytest.raises(FMICallException, match="fmi2Terminate failed with status 3"):
            h.fmu.terminate()
        assert "fmi2Terminate is not allowed in terminated" in h.log_text()
    finally:
        h.fmu.freeInstance()


def test_the_compiled_cache_keys_on_casadi_s_installed_version(monkeypatch, tmp_path):
    """The compiled libraries' digest reads CasADi's version from its dist-info folder
    without importing anything; it is the version its metadata gives, and where that
    folder is not found (or two are) the metadata's, and "" without CasADi."""
    import importlib.metadata
    import importlib.util
    from types import SimpleNamespace

    from ftcf_fmu.compiled import cache as compiled

    assert compiled._casadi_version() == importlib.metadata.version("casadi")
    pkg = tmp_path / "site" / "casadi"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    fake = SimpleNamespace(origin=str(pkg / "__init__.py"))
    real_find = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n: fake if n == "casadi" else real_find(n)
    )
    assert compiled._casadi_version() == importlib.metadata.version("casadi")  # none found
    (tmp_path / "site" / "casadi-9.9.1.dist-info").mkdir()
    assert compiled._casadi_version() == "9.9.1"
    (tmp_path / "site" / "casadi-9.9.2.dist-info").mkdir()  # two: ask the metadata
    assert compiled._casadi_version() == importlib.metadata.version("casadi")
    monkeypatch.setattr(importlib.util, "find_spec", lambda n: None)
    monkeypatch.setattr(
        importlib.metadata,
        "version",
        lambda n: (_ for _ in ()).throw(importlib.metadata.PackageNotFoundError(n)),
    )
    assert compiled._casadi_version() == ""


@pytest.mark.parametrize(
    "name, hint",
    [
        ("FtcfController2", "set measurement_output = true"),
        ("FtcfController2Native", "FtcfController2OutputNative runs the law on the output"),
        ("FtcfController2OutputNative", None),
    ],
)
def test_a_diverged_full_state_law_names_the_law_on_the_output(fmus, name, hint):
    """x[1] = 1e150 overflows the law's state in the first step: fmi2Discard, and the
    message of a full-state controller names the likeliest cause in a host (x[2..n] left
    unconnected) and the FMU or parameter that runs the law on y; the Output twin's
    message has no such hint."""
    base = fmus["FtcfController2Native"]  # the Output twin is built beside it
    h = Host(base.with_name(f"{name}.fmu") if name not in fmus else fmus[name], "c")
    try:
        h.init()
        h.set({"x[1]": 1e150})
        with pytest.raises(FMICallException, match="status 2"):
            h.fmu.doStep(0.0, 1e-3)
        text = h.log_text()
        assert "the controller state became non-finite in the step from t = 0" in text, text
        if hint is None:
            assert "are not connected" not in text, text
        else:
            assert "if x[2..2] are not connected (y measured only)" in text and hint in text, text
    finally:
        h.close()

"""The FMUs: metadata, one step against the core, misuse, state, and two hosts."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from ci_skips import needs
from conftest import load
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_host import Host
from ftcf_fmu.plants import Disturbance, PulledCar
from scipy.integrate import solve_ivp

from ftcf_fmu.core import Law, Reference
from ftcf_fmu.core.law import hold_step
from ftcf_fmu.fmu.build import build_fmu, reference_spec

NAMES = [
    "FtcfAdrc2",
    "FtcfController2",
    "FtcfController3",
    "FtcfPid2",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfPlantVanDerPol",
    "FtcfReference",
]


@pytest.fixture(scope="session")
def fmus(built_fmus):
    """The pythonfmu FMUs (the native twins are tested in test_native.py, their FMI 3.0
    versions in test_fmi3.py)."""
    return {k: p for k, p in built_fmus.items() if not k.endswith(("Native", "NativeFmi3"))}


def md_root(path):
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def variables(path):
    return {sv.get("name"): sv for sv in md_root(path).find("ModelVariables")}


def test_every_fmu_is_built(fmus):
    assert sorted(fmus) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_finds_no_problem(fmus, name):
    from ftcf_fmu.fmu.validation import validate

    assert validate_fmu(str(fmus[name])) == [] and validate(fmus[name]) == []


#: Names the FMI 2.0 grammar accepts, and names it does not (quoted names: fmpy's parser)
LEGAL = ["x", "x[1]", "_a1", "state.w[1]", "a.b[2,3].c", "der(x)", "der(x[1],2)", "der", "'q r'"]
ILLEGAL = ["1x", "x[]", "x[1", "x y", "der(x", "a..b", "x[-1]", "x.", "", "der(x,)", "x[1].", "'"]


@pytest.mark.parametrize("name", LEGAL + ILLEGAL)
def test_the_build_s_name_check_is_fmpy_s(name):
    """fmu/validation.py matches a structured name by a regular expression first: each
    name it matches, fmpy's Lark parser of the grammar accepts, and its problems are
    fmpy's, word for word."""
    from types import SimpleNamespace

    from fmpy.validation import _validate_variable_names

    from ftcf_fmu.fmu.validation import STRUCTURED, _name_problems

    md = SimpleNamespace(
        variableNamingConvention="structured",
        modelVariables=[SimpleNamespace(name=name, sourceline=7)],
    )
    theirs = _validate_variable_names(md)
    assert (theirs == []) == (name in LEGAL)
    if STRUCTURED.fullmatch(name):
        assert theirs == []
    assert _name_problems(md) == theirs


def test_without_fmpy_s_name_parser_the_build_s_check_is_validate_fmu(fmus, monkeypatch):
    """``_validate_variable_names`` is fmpy's private function: an fmpy without it gets
    its public ``validate_fmu`` (here a marker list, to see which ran)."""
    import fmpy.validation as fv

    from ftcf_fmu.fmu.validation import validate

    monkeypatch.delattr(fv, "_validate_variable_names")
    monkeypatch.setattr(fv, "validate_fmu", lambda path: ["fmpy's validate_fmu ran"])
    assert validate(fmus["FtcfReference"]) == ["fmpy's validate_fmu ran"]


def test_the_build_s_check_reports_what_fmpy_s_does(fmus, tmp_path):
    """A bad name, a duplicate name and a backslash in a file path: the same list. What
    differs: the build's check parses none of the names its regular expression matches
    (fmpy's parses every one); the problems themselves are fmpy's in both."""
    from ftcf_fmu.fmu.validation import validate

    src = fmus["FtcfPlantVanDerPol"]
    with zipfile.ZipFile(src) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    md = files["modelDescription.xml"].decode()
    cases = {
        "name": md.replace('name="u"', 'name="1u"', 1),
        "duplicate": md.replace('name="u"', 'name="x[1]"', 1),
        "none": md,
    }
    for label, text in cases.items():
        path = tmp_path / f"{label}.fmu"
        with zipfile.ZipFile(path, "w") as zf:
            for n, data in files.items():
                zf.writestr(n, text if n == "modelDescription.xml" else data)
            zf.writestr("resources\\x.txt", b"")
        theirs = validate_fmu(str(path))
        assert theirs != [] and validate(path) == theirs, label


@pytest.mark.parametrize("name", NAMES)
def test_metadata(fmus, name):
    root = md_root(fmus[name])
    assert root.get("description")
    cs = root.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false"
    assert cs.get("canGetAndSetFMUstate") == "true"
    de = root.find("DefaultExperiment")
    assert (de.get("startTime"), de.get("stopTime"), de.get("stepSize")) == ("0", "50", "0.001")
    svs = list(root.find("ModelVariables"))
    assert all(sv.get("description") for sv in svs)
    outs = root.find("ModelStructure/Outputs")
    inits = root.find("ModelStructure/InitialUnknowns")
    n_out = sum(sv.get("causality") == "output" for sv in svs)
    assert len(outs) == n_out == len(inits) and n_out > 0


def test_controller_metadata(fmus):
    v = variables(fmus["FtcfController2"])
    real = lambda n: v[n].find("Real")  # noqa: E731
    assert real("alpha1[1]").get("min") == "0.5" and real("alpha1[1]").get("max") == "1"
    assert real("eta[1]").get("min") == "0" and real("eta[1]").get("max") == "1"
    # the law is unit-free (it takes the plant's units and time): no unit anywhere
    assert all(sv.find("Real") is None or sv.find("Real").get("unit") is None for sv in v.values())
    # Start values: the default scenario's (ex2_case1).
    assert float(real("l1[1]").get("start")) == 0.15
    assert float(real("l2[2]").get("start")) == 8.0
    assert float(real("c1[1]").get("start")) == 20.0
    v3 = variables(fmus["FtcfController3"])
    assert float(v3["l1[1]"].find("Real").get("start")) == 1.5  # third_order_diode
    assert "substeps" in v and "fuzzy_rules" in v and "integrator_order" in v
    # u depends directly on every input (feedthrough), declared so.
    root = md_root(fmus["FtcfController2"])
    idx = {sv.get("name"): str(i + 1) for i, sv in enumerate(root.find("ModelVariables"))}
    deps = {u.get("index"): u.get("dependencies") for u in root.find("ModelStructure/Outputs")}
    assert set(deps[idx["u"]].split()) == {idx[n] for n in ("x[1]", "x[2]", "xd", "xd_dot")}
    plant = md_root(fmus["FtcfPlantPulledCar"])
    assert all(u.get("dependencies") == "" for u in plant.find("ModelStructure/Outputs"))
    pv = variables(fmus["FtcfPlantPulledCar"])
    assert pv["x[1]"].find("Real").get("unit") == "m" and pv["M"].find("Real").get("unit") == "kg"
    # a disturbance has its channel's unit; the diode's time is in ns, and says so
    unit = lambda vs, n: vs[n].find("Real").get("unit")  # noqa: E731
    assert (unit(pv, "d_ext[1]"), unit(pv, "d_amplitude[2]"), unit(pv, "d_frequency[1]")) == (
        "m/s",
        "N",
        "rad/s",
    )
    dv = variables(fmus["FtcfPlantTunnelDiode"])
    assert unit(dv, "d_frequency[3]") == "rad/ns" and unit(dv, "u") == "V/ns3"
    assert "Time is in nanoseconds" in md_root(fmus["FtcfPlantTunnelDiode"]).get("description")
    rv = variables(fmus["FtcfReference"])
    assert unit(rv, "frequency") is None


def test_same_sources_same_model_description(tmp_path, fmus):
    a = build_fmu(reference_spec(), tmp_path / "a")
    b = build_fmu(reference_spec(), tmp_path / "b")
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        assert za.read("modelDescription.xml") == zb.read("modelDescription.xml")
    assert a.read_bytes() == b.read_bytes() == fmus["FtcfReference"].read_bytes()


def test_a_build_after_a_pythonfmu_fmu_ran_in_the_process_has_its_binaries(tmp_path, fmus):
    """A pythonfmu FMU run in-process leaves its copy of pythonfmu (no binaries) first on
    sys.path and in sys.modules; the CI run of 2026-12-19 built plant FMUs with no
    binaries/linux64 in such a test worker. In a fresh process: run one FMU, then build."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import sys, zipfile
        from fmpy import simulate_fmu
        simulate_fmu({str(fmus["FtcfReference"])!r}, stop_time=0.01, step_size=1e-3)
        import pythonfmu
        copy = pythonfmu.__file__
        assert "site-packages" not in copy, copy  # the premise: the FMU's copy is imported
        from ftcf_fmu.fmu.build import build_fmu, reference_spec
        p = build_fmu(reference_spec(), {str(tmp_path)!r})
        print(sorted(n for n in zipfile.ZipFile(p).namelist() if n.startswith("binaries/")))
        assert sys.modules["pythonfmu"].__file__ == copy  # put back for the running FMUs
        print(open(p, "rb").read() == open({str(fmus["FtcfReference"])!r}, "rb").read())
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    names, same = proc.stdout.strip().splitlines()[-2:]
    assert "binaries/linux64/FtcfReference.so" in names
    assert same == "True"  # byte for byte the FMU built in a clean process


def test_unique_module_names_and_private_packages(fmus):
    """Each FMU carries its code under a package name of its own:
    nothing under the public names ftcf_fmu or plants, and no import of them."""
    import re

    mods, privates = [], []
    for mid, p in fmus.items():
        carried = {"FtcfPid2": "|simple_pid", "FtcfAdrc2": "|pyadrc"}.get(mid, "")
        public = re.compile(rf"^\s*(from|import)\s+(ftcf_fmu|plants{carried})\b", re.M)
        with zipfile.ZipFile(p) as zf:
            names = zf.namelist()
            mods.append(zf.read("resources/slavemodule.txt").decode().strip())
            tops = {
                n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") > 1
            }
            assert "ftcf_fmu" not in tops and "plants" not in tops, tops
            (private,) = [t for t in tops if t.startswith(f"_{mid}_")]
            privates.append(private)
            assert f"resources/{private}/ftcf_fmu/core/law.py" in names  # self-contained
            assert f"resources/{private}/ftcf_fmu/plants/models.py" in names
            for n in names:
                if n.startswith(f"resources/{private}/") and n.endswith(".py"):
                    assert not public.search(zf.read(n).decode()), n
            script = zf.read(f"resources/{mods[-1]}.py").decode()
            assert not public.search(script), script
    assert len(set(mods)) == len(mods)
    assert len(set(privates)) == len(privates)


# ------------------------------------------------------------------- behaviour
@pytest.mark.parametrize("order, method", [(1, "euler"), (4, "rk4")])
@pytest.mark.parametrize("substeps", [1, 3])
def test_one_controller_step_equals_the_core(fmus, order, method, substeps):
    sc = load("ex2_case1")
    law = Law(sc.controller)
    h = Host(fmus["FtcfController2"], "c")
    try:
        h.init({"integrator_order": order, "substeps": substeps})
        names = ["x[1]", "x[2]", "xd", "xd_dot"]
        outs = h.outputs()
        x0, ref0 = np.array([0.2, 0.5]), (0.0, 0.05)
        h.set_real(names, [*x0, *ref0])
        s = law.initial_state(x0, *ref0)
        u, _, sig = law.rhs(s, x0, *ref0)
        got = dict(zip(outs, h.get(*outs), strict=True))
        assert got["u"] == pytest.approx(u, rel=1e-12, abs=1e-12)
        assert got["phi[2]"] == pytest.approx(sig.phi[1], rel=1e-12, abs=1e-12)
        for k in range(3):
            h.fmu.doStep(k * 1e-3, 1e-3)
            s = hold_step(law, s, x0, *ref0, 1e-3, substeps, method)
            x0 = x0 + np.array([0.01, -0.02])
            ref0 = (ref0[0] + 5e-5, ref0[1] - 1e-6)
            h.set_real(names, [*x0, *ref0])
            u, _, sig = law.rhs(s, x0, *ref0)
            got = dict(zip(outs, h.get(*outs), strict=True))
            assert abs(got["u"] - u) <= 1e-12 * max(1.0, abs(u))
            for m in range(2):
                assert got[f"A_hat[{m + 1}]"] == pytest.approx(sig.A_hat[m], abs=1e-12)
                assert got[f"psi[{m + 1}]"] == pytest.approx(sig.psi[m], abs=1e-12)
            assert got["pi[2]"] == pytest.approx(sig.pi[0], abs=1e-12)
    finally:
        h.close()


def test_plant_fmu_integrates_its_ode(fmus):
    # RK4, one step per 1 ms communication step (the default), u held: against
    # solve_ivp at rtol 1e-12.
    sc = load("ex2_case1")
    plant = PulledCar(disturbance=Disturbance.create(2, 0.1, 0.1))
    h = Host(fmus["FtcfPlantPulledCar"], "p")
    try:
        h.init()
        u = 0.3
        h.set_real(["u"], [u])
        for k in range(1000):
            h.fmu.doStep(k * 1e-3, 1e-3)
        got = np.array(h.get("x[1]", "x[2]"))
        assert h.get("y")[0] == got[0]
    finally:
        h.close()
    sol = solve_ivp(lambda t, x: plant.rhs(t, x, u), (0, 1), list(sc.x0), rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(got - sol.y[:, -1])) < 1e-10


def test_reference_fmu(fmus):
    ref = Reference("sine", 0.5, 0.1)
    h = Host(fmus["FtcfReference"], "r")
    try:
        h.init({"phase": 0.3})
        ref = Reference("sine", 0.5, 0.1, 0.3)
        for k in range(5):
            assert h.get("xd", "xd_dot") == pytest.approx(list(ref.scalar(k * 0.5)), abs=1e-15)
            h.fmu.doStep(k * 0.5, 0.5)
    finally:
        h.close()


@pytest.mark.parametrize(
    "name, params, message",
    [
        ("FtcfController2", {"alpha1[1]": 1.2}, "alpha1[1] = 1.2 is outside (0.5, 1)"),
        ("FtcfController2", {"varsigma[2]": -1.0}, "varsigma[2] = -1 is outside (0, inf)"),
        ("FtcfController3", {"gamma2": 0.5}, "gamma2 = 0.5 is outside (1, inf)"),
        ("FtcfController2", {"fuzzy_rules": 0}, "fuzzy_rules = 0 is outside [1, inf)"),
        ("FtcfController2", {"integrator_order": 2}, "integrator_order = 2 is not one of"),
        ("FtcfPlantPulledCar", {"M": 0.0}, "M = 0 is outside (0, inf)"),
        ("FtcfPlantVanDerPol", {"d_frequency[1]": -1.0}, "frequency[1] = -1 is outside [0, inf)"),
        ("FtcfReference", {"frequency": -0.1}, "frequency = -0.1 is outside [0, inf)"),
        ("FtcfPid2", {"kd": -1.0}, "kd = -1 is outside [0, inf)"),
        ("FtcfAdrc2", {"b0": 0.0}, "b0 = 0 is outside (0, inf)"),
        ("FtcfAdrc2", {"sample_time": 0.0}, "sample_time = 0.0 is outside (0, inf)"),
    ],
)
def test_parameter_out_of_range_fails_initialization_with_a_message(fmus, name, params, message):
    h = Host(fmus[name], "bad")
    # pythonfmu turns the exception into fmi2Fatal; after fmi2Fatal the FMI 2.0 standard
    # allows no further call on the instance, not even fmi2FreeInstance.
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 4"):
        h.init(params)
    assert message in h.log_text()
    assert "bad: invalid parameter" in h.log_text()


@pytest.mark.parametrize(
    "name, inputs, message",
    [
        ("FtcfController2", {"x[1]": math.nan}, "input x[1] = nan at t = 0 is not finite"),
        ("FtcfController2", {"xd_dot": math.inf}, "input xd_dot = inf at t = 0 is not finite"),
        ("FtcfPlantPulledCar", {"u": math.nan}, "input u = nan at t = 0 is not finite"),
        ("FtcfPlantTunnelDiode", {"d_ext[3]": -math.inf}, "input d_ext[3] = -inf"),
        ("FtcfPid2", {"xd": math.nan}, "input xd = nan at t = 0 is not finite"),
        ("FtcfAdrc2", {"x[1]": math.inf}, "input x[1] = inf at t = 0 is not finite"),
    ],
)
def test_nonfinite_input_ends_the_step_with_an_error(fmus, name, inputs, message):
    h = Host(fmus[name], "n")
    try:
        h.init()
        h.set(inputs)
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, 1e-3)
        assert message in h.log_text()
    finally:
        h.close()


@pytest.mark.parametrize("name", ["FtcfController2", "FtcfPlantPulledCar", "FtcfReference"])
@pytest.mark.parametrize("step", [0.0, -1e-3])
def test_nonpositive_step_is_an_error(fmus, name, step):
    h = Host(fmus[name], "s")
    try:
        h.init()
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, step)
        assert "is outside (0, inf)" in h.log_text()
    finally:
        h.close()


def test_state_becoming_nonfinite_is_an_error_not_nan(fmus):
    # The spring force k0 exp(-x1) x1 overflows for x1 = -800.
    h = Host(fmus["FtcfPlantPulledCar"], "o")
    try:
        h.init({"x0[1]": -800.0})
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            h.fmu.doStep(0.0, 1e-3)
        assert "the plant state became non-finite in the step from t = 0" in h.log_text()
        assert all(math.isfinite(v) for v in h.get("x[1]", "x[2]"))  # last good state kept
    finally:
        h.close()


def test_reset_returns_to_start_values(fmus):
    names = ["x[1]", "x[2]", "xd", "xd_dot"]
    inputs = [0.2, 0.5, 0.0, 0.05]
    fresh = Host(fmus["FtcfController2"], "fresh")
    h = Host(fmus["FtcfController2"], "r")
    try:
        fresh.init()
        fresh.set_real(names, inputs)
        u_fresh = fresh.get("u")[0]
        h.init({"l2[1]": 2.0})
        h.set_real(names, inputs)
        for k in range(5):
            h.fmu.doStep(k * 1e-3, 1e-3)
        assert h.get("u")[0] != u_fresh
        h.fmu.reset()
        h.fmu.setupExperiment(startTime=0.0)
        h.fmu.enterInitializationMode()  # getters exist from here on (FMI 2.0, 4.2.4)
        assert h.get("l2[1]")[0] == 8.0  # the start value again
        h.fmu.exitInitializationMode()
        h.set_real(names, inputs)
        assert h.get("u")[0] == u_fresh
    finally:
        fresh.close()
        h.close()


@pytest.mark.parametrize("name", ["FtcfPid2", "FtcfAdrc2"])
def test_baseline_refuses_a_step_other_than_its_sample_time(fmus, name):
    h = Host(fmus[name], "st")
    try:
        h.init({"sample_time": 1e-3})
        h.fmu.doStep(0.0, 1e-3)
        # fmi2Fatal, not fmi2Discard: fmpy's simulate_fmu ends quietly on a discard.
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 4"):
            h.fmu.doStep(1e-3, 2e-3)
        assert "step size 0.002 at t = 0.001 differs from sample_time = 0.001" in h.log_text()
    finally:
        pass  # after fmi2Fatal the standard allows no further call


@pytest.mark.parametrize("name", ["FtcfPid2", "FtcfAdrc2"])
def test_simulate_fmu_of_a_baseline_with_the_wrong_step_raises(fmus, name):
    """fmpy picks a step from the stop time unless output_interval is
    given; a baseline then says so with an exception, not two rows of zeros."""
    from fmpy import simulate_fmu

    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 4"):
        simulate_fmu(str(fmus[name]))  # 50 s, and fmpy steps at 0.064 s
    res = simulate_fmu(str(fmus[name]), stop_time=0.05, output_interval=1e-3)
    assert len(res) == 51


@pytest.mark.parametrize(
    "name", ["FtcfController2", "FtcfPlantTunnelDiode", "FtcfReference", "FtcfPid2", "FtcfAdrc2"]
)
def test_get_set_fmu_state_repeats_a_step_exactly(fmus, name):
    h = Host(fmus[name], "g")
    outs = h.outputs()
    ins = [v.name for v in h.md.modelVariables if v.causality == "input"]
    rng = np.random.default_rng(0)
    inputs = rng.normal(0, 0.3, (20, len(ins)))
    try:
        h.init()

        def run(k0):
            rec = []
            for k in range(k0, k0 + 10):
                if ins:
                    h.set_real(ins, inputs[k - k0])
                h.fmu.doStep(k * 1e-3, 1e-3)
                rec.append(h.get(*outs))
            return rec

        run(0)
        state = h.fmu.getFMUstate()
        first = run(10)
        h.fmu.setFMUstate(state)
        again = run(10)
        h.fmu.freeFMUstate(state)
        assert first == again  # bit-identical
        assert first[0] != first[-1]
    finally:
        h.close()


def test_two_controller_instances_are_independent(fmus):
    sc = load("ex2_case1")
    laws = [Law(sc.controller), Law(sc.controller.replace(l2=2.0))]
    hs = [Host(fmus["FtcfController2"], "a"), Host(fmus["FtcfController2"], "b")]
    names = ["x[1]", "x[2]", "xd", "xd_dot"]
    try:
        hs[0].init()
        hs[1].init({"l2[1]": 2.0, "l2[2]": 2.0})
        x, ref = np.array([0.2, 0.5]), (0.0, 0.05)
        states = [law.initial_state(x, *ref) for law in laws]
        for h in hs:
            h.set_real(names, [*x, *ref])
        for k in range(5):  # interleaved steps
            for h, law, i in zip(hs, laws, range(2), strict=True):
                h.fmu.doStep(k * 1e-3, 1e-3)
                states[i] = hold_step(law, states[i], x, *ref, 1e-3, 1, "euler")
        us = [h.get("u")[0] for h in hs]
        want = [float(law.rhs(s, x, *ref)[0]) for law, s in zip(laws, states, strict=True)]
        assert us == pytest.approx(want, rel=1e-12)
        assert abs(us[0] - us[1]) > 1e-3
    finally:
        for h in hs:
            h.close()


def test_every_fmu_of_the_project_in_one_process(fmus):
    hosts = [Host(fmus[n], f"i{i}") for i, n in enumerate(NAMES)]
    try:
        for h in hosts:
            h.init()
        for h in hosts:
            h.fmu.doStep(0.0, 1e-3)
            assert all(math.isfinite(v) for v in h.get(*h.outputs()))
    finally:
        for h in hosts:
            h.close()


def fmpy_closed_loop(fmus, t_end=2.0, h_step=1e-3):
    """Reference, controller and plant stepped Gauss-Seidel with fmpy."""
    c = Host(fmus["FtcfController2"], "c")
    p = Host(fmus["FtcfPlantPulledCar"], "p")
    r = Host(fmus["FtcfReference"], "r")
    x1 = []
    try:
        for f in (c, p, r):
            f.init()
        for k in range(int(round(t_end / h_step)) + 1):
            t = k * h_step
            x = p.get("x[1]", "x[2]")
            ref = r.get("xd", "xd_dot")
            x1.append(x[0])
            c.set_real(["x[1]", "x[2]", "xd", "xd_dot"], [*x, *ref])
            p.set_real(["u"], c.get("u"))
            if k * h_step < t_end - 1e-12:
                for f in (c, p, r):
                    f.fmu.doStep(t, h_step)
    finally:
        for f in (c, p, r):
            f.close()
    return np.array(x1)


def test_closed_loop_with_fmpy_tends_to_the_oracle(fmus, monolithic_run):
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    mono = simulate_monolithic(load("ex2_case1"), stop_time=2.0)
    x1 = fmpy_closed_loop(fmus)
    # First order in h = 1 ms, and the transient has |u| up to 49: measured 1.8e-3 at
    # t = 0.225 s, stated bound 2.5e-3; it shrinks to 4.3e-4 by t = 2 s.
    err = np.abs(x1 - mono.x[:, 0])
    assert err.max() < 2.5e-3
    assert err[-1] < 1e-3


@pytest.mark.parametrize("suffix", ["", "Native"])
def test_closed_loop_in_osp_libcosim(built_fmus, suffix):
    """A second host that this project did not write: OSP libcosim (C++), via libcosimpy;
    with the pythonfmu FMUs and with their native twins."""
    if suffix and "FtcfController2Native" not in built_fmus:
        needs("cc", "native FMUs not built")
    fmus = {k.removesuffix(suffix): v for k, v in built_fmus.items() if k.endswith(suffix)}
    import libcosimpy as libcosim  # required by the test extra: a missing one fails

    del libcosim
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from ftcf_fmu.engines.monolithic import simulate_monolithic

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(1_000_000)  # 1 ms in ns

    def add(name, instance):
        idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]), instance_name=instance))
        return idx, {v.name.decode(): v.reference for v in ex.slave_variables(idx)}

    c, cv = add("FtcfController2", "controller")
    p, pv = add("FtcfPlantPulledCar", "plant")
    r, rv = add("FtcfReference", "reference")
    for m in (1, 2):
        ex.connect_real_variables(p, pv[f"x[{m}]"], c, cv[f"x[{m}]"])
    ex.connect_real_variables(r, rv["xd"], c, cv["xd"])
    ex.connect_real_variables(r, rv["xd_dot"], c, cv["xd_dot"])
    ex.connect_real_variables(c, cv["u"], p, pv["u"])
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    obs.start_time_series(p, pv["x[1]"], CosimVariableType.REAL)
    assert ex.simulate_until(2_000_000_000)
    times, _, x1 = obs.time_series_real_samples(p, pv["x[1]"], 0, 2001)  # ns, step, value
    times, x1 = np.array(times) * 1e-9, np.array(x1)
    assert times[-1] == pytest.approx(2.0, abs=1.5e-3) and len(x1) >= 2000
    mono = simulate_monolithic(load("ex2_case1"), stop_time=2.0)
    want = np.interp(times, mono.time, mono.x[:, 0])
    # Measured 2.9e-3 (t = 0.165 s) and 1.1e-4 at t = 2 s; stated bounds 5e-3 and 1e-3.
    assert np.max(np.abs(x1 - want)) < 5e-3
    assert abs(x1[-1] - want[-1]) < 1e-3


def test_fmu_runs_its_own_copy_of_the_core(fmus, tmp_path):
    """The FMU imports the copy in its resources under its private package name and
    puts nothing under the public names into the host's sys.modules."""
    import subprocess
    import sys

    code = f"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = {str(fmus["FtcfController2"])!r}
md = read_model_description(path)
d = extract(path)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="FtcfController2",
              instanceName="c")
assert "ftcf_fmu" not in sys.modules
f.instantiate()
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.exitInitializationMode()
f.setReal([vr[n] for n in ("x[1]", "x[2]", "xd", "xd_dot")], [0.2, 0.5, 0.0, 0.05])
u = f.getReal([vr["u"]])[0]
f.doStep(0.0, 1e-3)
assert "ftcf_fmu" not in sys.modules and "plants" not in sys.modules  # nothing public
(law,) = [m for k, m in sys.modules.items()
          if k.startswith("_FtcfController2_") and k.endswith(".ftcf_fmu.core.law")]
(pl,) = [m for k, m in sys.modules.items()
         if k.startswith("_FtcfController2_") and k.endswith(".plants")]
print(law.__file__)
print(pl.__file__)
print(d)
print(repr(u))
f.terminate()
f.freeInstance()
"""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    core_file, plants_file, unzipdir, u = proc.stdout.split("\n")[:4]
    assert core_file.startswith(str(Path(unzipdir) / "resources"))
    assert plants_file.startswith(str(Path(unzipdir) / "resources"))
    law = Law(load("ex2_case1").controller)
    x0, ref0 = np.array([0.2, 0.5]), (0.0, 0.05)
    u_core = law.rhs(law.initial_state(x0, *ref0), x0, *ref0)[0]
    assert float(u) == pytest.approx(u_core, rel=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_simulates_with_fmpy_simulate_fmu(fmus, name):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmus[name]), stop_time=0.05, output_interval=1e-3)
    assert len(res) == 51
    for field in res.dtype.names:
        assert np.all(np.isfinite(res[field])), field
    if name == "FtcfReference":
        np.testing.assert_allclose(res["xd"], 0.5 * np.sin(0.1 * res["time"]), atol=1e-15)
    if name == "FtcfPlantPulledCar":
        assert res["x[1]"][0] == 0.2 and res["x[2]"][0] == 0.5  # x0 of ex2_case1


def test_the_private_copy_rewrites_every_import_form_the_package_uses():
    """The FMU builder's rewrite of a package's imports into its private name
    (``fmu/pythonfmu/private.py``): ``from P...`` and ``import P``, with or without a
    comment after it (a deferred import says why), each bound to the private copy; a
    form it cannot rewrite is refused with its line, not left to import the shared one."""
    from ftcf_fmu.errors import FtcfError
    from ftcf_fmu.fmu.pythonfmu.private import rewrite_imports

    src = (
        "import os\n"
        "from ftcf_fmu.core import law\n"
        "def f():\n"
        "    import pyadrc  # deferred: pyadrc, 846 ms at start-up\n"
        "    from ftcf_fmu.engines import kernel  # deferred: 2 ms\n"
    )
    got = rewrite_imports(src, "_Priv_1", ("ftcf_fmu", "pyadrc"), "x.py").splitlines()
    assert got[0] == "import os"
    assert got[1] == "from _Priv_1.ftcf_fmu.core import law"
    assert got[3] == "    import _Priv_1.pyadrc as pyadrc  # deferred: pyadrc, 846 ms at start-up"
    assert got[4] == "    from _Priv_1.ftcf_fmu.engines import kernel  # deferred: 2 ms"
    with pytest.raises(FtcfError, match=r"x\.py:1: 'import pyadrc\.sub' imports pyadrc"):
        rewrite_imports("import pyadrc.sub\n", "_Priv_1", ("pyadrc",), "x.py")

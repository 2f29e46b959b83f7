"""The law when only the output is measured (docs/law.md §9): the differentiator of the
FMI-free core, the law fed by it, the scenario key and the engines that take it."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from ci_skips import needs, needs_native
from conftest import SCENARIOS, load

from ftcf_fmu.cli import main
from ftcf_fmu.core import Controller, ControllerParams
from ftcf_fmu.core.differentiator import DifferentiatorParams, levant_gains
from ftcf_fmu.engines.loops import sampled_loop
from ftcf_fmu.errors import ConditionWarning, ParameterError


def _params(**kw) -> ControllerParams:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return ControllerParams(**kw)


@pytest.mark.parametrize(
    "r, published",
    [(1, (1.5, 1.1)), (2, (2.0, 2.12, 1.1)), (3, (3.0, 4.16, 3.06, 1.1))],
)
def test_levant_gains_are_the_published_non_recursive_ones(r, published):
    """Levant's non-recursive gains as the literature prints them (2 decimals), from the
    recursive 1.1, 1.5, 2, 3 (e.g. Levant and Livne 2020, Reichhartinger et al. 2018)."""
    assert levant_gains(r) == pytest.approx(published, abs=5e-3)


@pytest.mark.parametrize(
    "kw, said",
    [
        ({"order": 0}, "differentiator order = 0 must be an integer in [1, 5]"),
        ({"order": 6}, "differentiator order = 6 must be an integer in [1, 5]"),
        ({"order": 1.5}, "differentiator order = 1.5 must be an integer"),
        ({"lipschitz": 0.0}, "differentiator lipschitz = 0 is outside (0, inf]"),
        ({"bandwidth": -1.0}, "differentiator bandwidth = -1 is outside (0, inf]"),
        ({"degree": 0.7}, "differentiator degree = 0.7 is outside [0, 0.5]"),
        ({"lipschitz": float("nan")}, "differentiator lipschitz = nan is outside"),
    ],
)
def test_bad_differentiator_parameters_are_named(kw, said):
    with pytest.raises(ParameterError) as e:
        DifferentiatorParams(n=2, **kw)
    assert said in str(e.value)
    with pytest.raises(ParameterError) as e:  # the same through the controller's parameters
        _params(n=2, measurement="output", differentiator=kw)
    assert said in str(e.value)


@pytest.mark.parametrize(
    "kw, said",
    [
        ({"measurement": "outputs"}, "measurement = 'outputs' is not one of ('state', 'output')"),
        ({"differentiator": {"order": 2}}, "differentiator parameters are given but measurement"),
        (
            {"measurement": "output", "differentiator": {"gain": 2}},
            "unknown differentiator parameter(s) ['gain']",
        ),
    ],
)
def test_bad_measurement_settings_are_named(kw, said):
    with pytest.raises(ParameterError) as e:
        _params(n=2, **kw)
    assert said in str(e.value)


def _settling(p: DifferentiatorParams, e0s, *, stop=3.0):
    """docs/differentiator_settling.py's measure (the one its table comes from)."""
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location(
        "differentiator_settling", ROOT / "docs" / "differentiator_settling.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.settling(p, e0s, stop=stop)


def test_the_uniform_term_makes_convergence_independent_of_the_initial_error():
    """Second order, L = 2 >= |y'''|: with the uniform term (bandwidth 10, degree 0.1) the
    estimate of y' is within 1e-3 before 3 s from an initial error of 1 and of 100;
    Levant's terms alone (bandwidth ~ 0) take longer at 1 and have not converged at 100.
    Measured (docs/law.md §9.4): 1.08 s and 1.93 s with it; 1.85 s and > 6 s without."""
    with_it = DifferentiatorParams(n=3, order=2, lipschitz=2.0, bandwidth=10.0)
    without = DifferentiatorParams(n=3, order=2, lipschitz=2.0, bandwidth=1e-6)
    t_with, err_with = _settling(with_it, [1.0, 100.0])
    t_without, err_without = _settling(without, [1.0, 100.0])
    assert np.all(t_with < 2.5) and np.all(err_with < 1e-4)
    assert t_without[0] > t_with[0]
    assert t_without[1] >= 3.0 - 1e-9 and err_without[1] > 1e-2


def test_the_law_on_the_output_reads_x1_only_and_keeps_the_state_layout():
    """x_2..x_n are not read; the state is today's followed by w_0..w_r, with w(0) =
    (y(0), 0, .., 0); the full-state law is unchanged (same size, no w)."""
    full = Controller(_params(n=2))
    out = Controller(_params(n=2, measurement="output"))
    assert out.law.size == full.law.size + 3  # order n = 2: w_0, w_1, w_2
    s = out.init([0.2, 0.5], 0.0, 0.05)
    assert s.w.tolist() == [0.2, 0.0, 0.0]
    assert full.init([0.2, 0.5], 0.0, 0.05).w.size == 0
    assert s.theta_hat.shape == (2, 5)
    a = out.evaluate(s, [0.2, 0.5], 0.0, 0.05)
    b = out.evaluate(s, [0.2, -7.0], 0.0, 0.05)
    assert a.u == b.u and np.array_equal(a.derivative, b.derivative)
    # the estimate of y' is what the law uses for x_2: kappa_2 = w_1 - pi_2
    assert a.signals.kappa[1] == pytest.approx(s.w[1] - s.z1[0])
    c = full.evaluate(full.init([0.2, 0.5], 0.0, 0.05), [0.2, -7.0], 0.0, 0.05)
    assert c.u != b.u


def test_a_scenario_takes_measurement_and_its_differentiator_table(tmp_path):
    from ftcf_fmu.scenario import load_scenario

    sc = load("ex2_case1")
    assert sc.controller.measurement == "state" and sc.controller.differentiator is None
    f = tmp_path / "of.toml"
    f.write_text(
        _scenario_text("ex2_case1").replace(
            "[controller]\n",
            '[controller]\nmeasurement = "output"\n'
            "differentiator = { order = 2, lipschitz = 4.0, bandwidth = 40.0, degree = 0.2 }\n",
        )
    )
    c = load_scenario(f).controller
    assert c.measurement == "output"
    assert c.differentiator.as_dict() == {
        "order": 2,
        "lipschitz": 4.0,
        "bandwidth": 40.0,
        "degree": 0.2,
    }


def _scenario_text(name: str) -> str:
    return (SCENARIOS / f"{name}.toml").read_text()


@pytest.mark.parametrize(
    "extra, args, said",
    [
        (
            "differentiator = { order = 1 }\n",
            ["--native"],
            "the native FMU of the law on the output is generated for differentiator order",
        ),
        ("", ["--engine", "monolithic"], "not on the monolithic engine"),
        ("", ["--engine", "me"], "not on the me engine"),
        ("differentiator = { order = 0 }\n", [], "differentiator order = 0 must be"),
        ("differentiator = { degree = -1 }\n", [], "differentiator degree = -1 is outside"),
    ],
)
def test_what_cannot_take_the_output_law_says_so_with_exit_2(tmp_path, capsys, extra, args, said):
    src = _scenario_text("ex2_case1").replace(
        "[controller]\n", f'[controller]\nmeasurement = "output"\n{extra}'
    )
    f = tmp_path / "of.toml"
    f.write_text(src)
    assert main(["run", str(f), *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # refused before anything ran


def test_the_pythonfmu_controller_fmu_runs_the_output_law_on_the_master(built_fmus):
    """The done-when of the output law on the master (pythonfmu FMUs): ex2_case1 with y
    only is the sampled engine's run (the same law, its C in the FMU), x[2] is not read,
    and the x_hat outputs are y and the estimate of y' = x2 + d1."""
    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.engines.sampled import simulate_sampled

    sc = load("ex2_case1")
    out = dataclasses.replace(sc, controller=sc.controller.replace(measurement="output"))
    co = simulate_cosim(out, stop_time=5.0, progress=False, log=lambda m: None)
    sa = simulate_sampled(out, stop_time=5.0)
    np.testing.assert_allclose(co.x, sa.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(co.u, sa.u, rtol=0, atol=1e-7)
    full = simulate_cosim(sc, stop_time=5.0, progress=False, log=lambda m: None)
    assert np.abs(full.u - co.u).max() > 1e-3  # not the full-state law


X0 = {"x[1]": 0.2, "x[2]": 0.5, "xd": 0.0, "xd_dot": 0.05}


def test_the_x_hat_outputs_and_the_unread_inputs_of_the_pythonfmu_fmu(built_fmus):
    from fmu_host import Host

    h = Host(built_fmus["FtcfController2"], "of")
    try:
        h.init({"measurement_output": True, **X0})
        a = h.get("u", "x_hat[1]", "x_hat[2]")
        h.set({"x[2]": -3.0})
        b = h.get("u", "x_hat[1]", "x_hat[2]")
    finally:
        h.close()
    assert a == b and a[1:] == [0.2, 0.0]  # w(0) = (y(0), 0): x[2] is not read
    h = Host(built_fmus["FtcfController2"], "fs")
    try:
        h.init(X0)
        assert h.get("x_hat[1]", "x_hat[2]") == [0.2, 0.5]  # the whole state: x itself
    finally:
        h.close()


def test_the_native_controller_fmu_refuses_the_output_law_at_initialization(built_fmus):
    from fmpy.fmi1 import FMICallException
    from fmu_host import Host

    h = Host(built_fmus["FtcfController2Native"], "nat")
    try:
        with pytest.raises(FMICallException):
            h.init({"measurement_output": True, **X0})
        said = h.log_text()
    finally:
        h.fmu.freeInstance()
    assert "measurement_output = true: this native FMU runs the law on the whole state" in said


def test_the_output_law_meets_the_claim_on_the_sampled_engine():
    """ex2_case1 with y only: max |x1 - xd| after 25 s inside the paper's band, and below
    the full-state law's (the estimate of y' carries d_1, docs/law.md §9.1). 30 s of the
    50 s keep the test short; the study (docs/output-feedback.md) runs all 50 s."""
    from ftcf_fmu.engines.sampled import simulate_sampled

    sc = load("ex2_case1")
    out = dataclasses.replace(sc, controller=sc.controller.replace(measurement="output"))
    err = {}
    for name, s in (("state", sc), ("output", out)):
        tr = simulate_sampled(s, stop_time=30.0)
        e = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.claim.after]
        assert np.all(np.isfinite(e))
        err[name] = e.max()
    assert err["output"] < sc.claim.band
    assert err["output"] < err["state"]


@pytest.mark.parametrize(
    "n, diff",
    [(2, {}), (2, {"order": 1}), (3, {}), (3, {"order": 4, "degree": 0.3, "lipschitz": 2.0})],
)
def test_the_generated_c_of_the_output_law_is_the_numpy_law(n, diff):
    """The same Law.rhs traced into C (docs/law.md §9.5): equal to rounding at a random
    state, with x_2..x_n unread in both, and the same initial state."""
    from ftcf_fmu.compiled.cache import fast_law
    from ftcf_fmu.core import Law

    p = _params(n=n, measurement="output", differentiator=diff)
    c = fast_law(p)
    if c is None:
        needs("cc", "no compiled law here (no C compiler or CasADi)")
    law = Law(p)
    assert c.size == law.size
    rng = np.random.default_rng(n + len(diff))
    s = law.initial_state(np.full(n, 0.3), 0.1, 0.05) + 0.1 * rng.normal(size=law.size)
    x = rng.normal(size=n)
    u_a, ds_a, _ = law.rhs(s, x, 0.1, 0.05)
    u_b, ds_b, _ = c.rhs(s, x + np.r_[0.0, np.ones(n - 1)], 0.1, 0.05)
    assert u_b == pytest.approx(u_a, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(ds_b, ds_a, rtol=1e-12, atol=1e-11)
    np.testing.assert_array_equal(c.initial_state(x, 0.1, 0.05), law.initial_state(x, 0.1, 0.05))


def _output_twin(built_fmus, fmi3: bool = False):
    from ftcf_fmu.fmu.native.build import native_unavailable

    if native_unavailable() is not None:
        needs_native(f"native FMUs not built: {native_unavailable()}")
    base = built_fmus["FtcfController2NativeFmi3" if fmi3 else "FtcfController2Native"]
    return base.with_name(base.name.replace("Native", "OutputNative"))


def test_the_native_twin_of_the_output_law_validates_and_has_the_pythonfmu_variables(built_fmus):
    """FtcfController2OutputNative: the pythonfmu FMU's variables (measurement_output and
    differentiator_order start at true and n), the law's states and w_0..w_n (Model
    Exchange); its FMI 3.0 version validates too."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = _output_twin(built_fmus)
    assert validate_fmu(str(path)) == [] and validate_fmu(str(_output_twin(built_fmus, True))) == []
    md = read_model_description(str(path))
    py = read_model_description(str(built_fmus["FtcfController2"]))
    names = [v.name for v in md.modelVariables]
    assert names[: len(py.modelVariables)] == [v.name for v in py.modelVariables]
    start = {v.name: v.start for v in md.modelVariables}
    assert start["measurement_output"] in ("true", True) and int(start["differentiator_order"]) == 2
    assert md.numberOfContinuousStates == _params(n=2, measurement="output").state_size
    assert "state.w[2]" in names and "measurement_output = true" in md.description


def test_the_native_output_law_on_the_master_is_numpy_s_law(built_fmus):
    """Two codes: the native FMU (generated C) on the master and the sampled engine with
    numpy's law (compiled=False): the same trajectory to rounding over 5 s."""
    from ftcf_fmu.core import Law
    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.engines.sampled import LawSampled, simulate_sampled

    _output_twin(built_fmus)
    sc = load("ex2_case1")
    out = dataclasses.replace(sc, controller=sc.controller.replace(measurement="output"))
    co = simulate_cosim(out, stop_time=5.0, native=True, progress=False, log=lambda m: None)
    numpy = LawSampled(out.controller)
    numpy.law = Law(out.controller)  # (not the compiled law that LawSampled picks)
    sa = simulate_sampled(out, stop_time=5.0, compiled=False, controller=numpy)
    assert "numpy's law" in sa.method
    np.testing.assert_allclose(co.x, sa.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(co.u, sa.u, rtol=0, atol=1e-7)


@pytest.mark.parametrize("kind", ["CoSimulation", "ModelExchange"])
def test_the_fmi3_twin_of_the_output_law_runs_as_the_fmi2_one(built_fmus, kind):
    from fmpy import simulate_fmu

    from ftcf_fmu.fmu.names import controller_start_values

    sc = load("ex2_case1")
    t = np.arange(0, 501) * 1e-3
    sig = np.array(
        list(
            zip(
                t,
                0.2 + 0.05 * t,
                0.5 + 0 * t,
                0.5 * np.sin(0.1 * t),
                0.05 * np.cos(0.1 * t),
                strict=True,
            )
        ),
        dtype=[(k, float) for k in ("time", "x[1]", "x[2]", "xd", "xd_dot")],
    )
    start = controller_start_values(sc.controller.replace(measurement="output"))
    kw = (
        {"output_interval": 1e-3}
        if kind == "CoSimulation"
        else {"solver": "Euler", "step_size": 1e-4, "output_interval": 1e-4}
    )
    out = ["u", "x_hat[2]", "state.w[1]"]
    a, b = (
        simulate_fmu(
            str(_output_twin(built_fmus, fmi3)),
            fmi_type=kind,
            input=sig,
            stop_time=0.5,
            start_values=start,
            output=out,
            **kw,
        )
        for fmi3 in (False, True)
    )
    assert a.shape == b.shape
    for c in out:
        assert np.max(np.abs(a[c] - b[c])) <= 1e-12 * max(1.0, np.max(np.abs(a[c])))
    assert np.array_equal(a["x_hat[2]"], a["state.w[1]"]) and np.ptp(a["x_hat[2]"]) > 0.01


def test_the_batch_path_runs_the_output_law_in_c_and_in_numpy_alike():
    """The batch path (ftcf sweep's, Dask's) takes the law on the output: its compiled
    loop and its numpy pass give the same runs to 1e-5 over 10 s, and the compiled runs
    stay inside the claim's band over 30 s. The sign terms (the law's and the
    differentiator's) turn rounding into small differences: 2.0e-6 was measured over
    30 s where numpy's pow is not libm's (AVX-512), 0.0 over 10 s where it is. The
    numpy pass is 10 s, not 30 s: it takes 0.85 s a simulated second."""
    if sampled_loop() is None:  # asked when the test runs, not when it is collected
        needs("cc", "no compiled loop")
    from ftcf_fmu.engines.batch import simulate_batch

    sc = load("ex2_case1")
    out = dataclasses.replace(sc, controller=sc.controller.replace(measurement="output"))
    x0s = [[0.2, 0.5], [0.3, 0.0]]
    a = simulate_batch(out, x0s, stop_time=30.0, decimate=1)
    b = simulate_batch(out, x0s, stop_time=10.0, decimate=1, compiled=False)
    k = b.time.size
    np.testing.assert_array_equal(a.time[:k], b.time)
    np.testing.assert_allclose(a.x[:k], b.x, rtol=0, atol=1e-5)
    e = np.abs(a.error)[a.time >= sc.claim.after]
    assert np.all(e.max(axis=0) < sc.claim.band)


def test_the_study_command_writes_its_table_and_figures_and_refuses_bad_input(tmp_path, capsys):
    """ftcf output-feedback on one scenario, 1 s: the four controllers at the three noise
    levels, the table, the CSV and the two figures; a bad scenario writes nothing."""
    import csv

    out = tmp_path / "of"
    assert main(["output-feedback", "ex2_case1", "--stop-time", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "output_feedback.csv").open()))
    assert {(r["controller"], float(r["noise"])) for r in rows} == {
        (c, v) for c in ("state", "output", "pid", "adrc") for v in (0.0, 1e-4, 1e-3)
    }
    assert all(np.isfinite(float(r["iae"])) for r in rows)  # (the claim starts at 25 s)
    for name in ("output_feedback.md", "output_feedback_claims.png", "output_feedback_error.png"):
        assert (out / name).stat().st_size > 0
    bad = tmp_path / "bad"
    assert main(["output-feedback", "ex2_case1", "nosuch", "--out", str(bad)]) == 2
    assert "nosuch: no such scenario file" in capsys.readouterr().err
    assert not bad.exists()


def _observer_in_front():
    """docs/observer_check.py's observer (loaded as test_docs loads the docs' scripts)."""
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location(
        "observer_check", ROOT / "docs" / "observer_check.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.ObserverInFront


@pytest.mark.parametrize(
    "name, stop, tol", [("ex2_case1", 10.0, 1e-7), ("flexible_joint_equations", 0.1, 1e-9)]
)
def test_the_output_law_is_the_full_state_law_on_an_observer_that_uses_b_u(name, stop, tol):
    """docs/law.md §9.1/§9.2: the law on the output (its differentiator at order n with
    Levant's terms off, L = 1e-300, and d = 0: a linear observer that uses b u) is the
    full-state law fed by an extended-state observer in the plant's own coordinates
    (with its input and state gains). What differs: docs/observer_check.py's observer,
    written from its equations, against the law's own output path (derivative coordinates,
    generated C where it compiles). ex2_case1 (g = 1) over 10 s; the flexible joint
    (n = 4, g = [1, 40, 1]) over 0.1 s, since its loop amplifies a last-bit difference
    to O(1) in about a second (measured: 1e-12 in u at 0.1 s, 2 at 1 s)."""
    from ftcf_fmu.engines.sampled import simulate_sampled

    sc = load(name)
    sc = dataclasses.replace(sc, experiment=dataclasses.replace(sc.experiment, stop_time=stop))
    omega = 100.0
    observer = _observer_in_front()(sc.controller, omega)
    ref = simulate_sampled(sc, controller=observer, compiled=False)
    d = DifferentiatorParams(n=sc.n, lipschitz=1e-300, bandwidth=omega, degree=0.0)
    params = dataclasses.replace(sc.controller, measurement="output", differentiator=d)
    law = simulate_sampled(dataclasses.replace(sc, controller=params))
    assert len(law.u) == len(ref.u) and not np.array_equal(law.u, ref.u)  # two computations
    np.testing.assert_allclose(law.u, ref.u, rtol=0, atol=tol * max(1.0, np.max(np.abs(ref.u))))

"""A plant of the user's from equations in the scenario (plants/equations.py): parsed
safely, its structure checked, and run like a built-in plant in the engines that run
in-process (the FMUs of such a plant are not built yet: refused with one line)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ci_skips import needs_native
from conftest import ROOT, load
from ftcf_fmu.plants.equations import EquationError, equation_plant, evaluate, parse_equation
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftcf_fmu.cli import main
from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import load_scenario
from ftcf_fmu.scenario.equations import casadi_functions, check_structure

PENDULUM = """name = "pendulum"
[plant]
equations = ["x2", "-g_over_l*sin(x1) - damping*x2 + u"]
x0 = [0.5, 0.0]
[plant.parameters]
g_over_l = 9.81
damping = 0.5
[reference]
kind = "sine"
amplitude = 0.5
frequency = 0.5
[experiment]
stop_time = 20.0
[claim]
band = 0.01
after = 10.0
"""
NAMES = {"x1", "x2", "u", "t", "a"}


@pytest.mark.parametrize(
    "text, message",
    [
        ("__import__('os').system('true')", "calls what is not one of"),
        ("x1.real", "is not allowed"),
        ("[x1][0]", "is not allowed"),
        ("(lambda: x1)()", "calls what is not one of"),
        ("[x for x in (1,)]", "is not allowed"),
        ("'abc'", "is not a finite number"),
        ("True", "is not a finite number"),
        ("1e999", "is not a finite number"),
        ("y + 1", "unknown name 'y' (allowed: a, t, u, x1, x2"),
        ("sin(x1, x2)", "sin takes 1 argument(s)"),
        ("max(x1)", "max takes 2 argument(s)"),
        ("sin(x=x1)", "sin takes 1 argument(s)"),
        ("x1 +", "does not parse"),
        ("x1 if x2 else u", "is not allowed"),
        ("x1 < x2", "is not allowed"),
        ("x1 // 2", "is not allowed"),
        ("x" * 2001, "at most 2000"),
    ],
)
def test_the_parser_refuses_what_is_not_arithmetic_naming_the_equation_and_text(text, message):
    with pytest.raises(EquationError) as e:
        parse_equation(text, index=2, names=NAMES)
    assert str(e.value).startswith("equation 2 (x2'): ") and message in str(e.value)


def test_every_allowed_function_and_operator_evaluates_as_numpy_does():
    x1, x2, u, t, a = 0.3, -1.7, 2.0, 0.5, 1.25
    text = (
        "sin(x1) + cos(x2) + tan(x1) + exp(x1) + log(a) + sqrt(a) + abs(x2) + tanh(x2) "
        "+ sinh(x1) + cosh(x1) + atan(x2) + sign(x2) + min(x1, x2) + max(x1, x2) "
        "- x1**2 / a * u + -t + +a"
    )
    tree = parse_equation(text, index=1, names=NAMES)
    got = evaluate(tree, {"x1": x1, "x2": x2, "u": u, "t": t, "a": a})
    want = (
        math.sin(x1)
        + math.cos(x2)
        + math.tan(x1)
        + math.exp(x1)
        + math.log(a)
        + math.sqrt(a)
        + abs(x2)
        + math.tanh(x2)
        + math.sinh(x1)
        + math.cosh(x1)
        + math.atan(x2)
        - 1.0
        + min(x1, x2)
        + max(x1, x2)
        - x1**2 / a * u
        - t
        + a
    )
    assert got == pytest.approx(want, rel=1e-15)


@pytest.mark.parametrize(
    "equations, message",
    [
        (
            ["x2 + 0.3*x2**2", "u"],
            "d/dx2 is 1+(0.6*x2), not a constant; the law needs "
            "x1' = g1 x2 + f1(x1) with a constant g1 > 0",
        ),
        (["-2*x2", "u"], "the coefficient of x2 is -2, not > 0"),
        (["x2 + u", "u"], "equation 1 (x1' = x2 + u): depends on u"),
        (["x2 + x3", "x3", "u"], "equation 1 (x1' = x2 + x3): depends on x3"),
        (["x1", "u"], "the coefficient of x2 is 0, not > 0"),
        (["x2", "x1*u"], "d/du is x1, not a constant"),
        (["x2", "-u"], "the gain of u is -1"),
        (["x2", "sin(x1)"], "the gain of u is 0"),
    ],
)
def test_the_structure_is_checked_not_assumed(equations, message):
    with pytest.raises(EquationError) as e:
        check_structure(equation_plant(equations, {}))
    assert message in str(e.value), str(e.value)


def test_the_pulled_car_as_equations_is_the_built_in_plant():
    """The paper's Example 2 (M = 1 kg) written as equations: the same right-hand side to
    1e-12 at random states, inputs and times, the disturbance included."""
    sc = load("ex2_case1")
    builtin = sc.make_plant()
    p = builtin.parameters
    cls = equation_plant(["x2", "-k0*exp(-x1)*x1 - Fd*x2 + u"], {"k0": p["k0"], "Fd": p["Fd"]})
    assert check_structure(cls) == (1.0, (1.0,))
    mine = cls(disturbance=sc.disturbance)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 2))
    u = rng.normal(size=50)
    t = rng.uniform(0, 50, size=50)
    np.testing.assert_allclose(mine.rhs(t, x, u), builtin.rhs(t, x, u), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        mine.hold_step(1.0, x[0], u[0], 1e-3), builtin.hold_step(1.0, x[0], u[0], 1e-3), rtol=1e-12
    )


def test_the_generated_c_of_a_plant_from_equations_equals_its_numpy_model(tmp_path):
    from ftcf_fmu.compiled.cache import fast_plant
    from ftcf_fmu.compiled.toolchain import native_unavailable

    if native_unavailable():
        needs_native(native_unavailable())
    (tmp_path / "p.toml").write_text(PENDULUM)
    plant = load_scenario(tmp_path / "p.toml").make_plant()
    fast = fast_plant(plant)
    assert fast is not None
    x = np.array([0.4, -0.2])
    for k in range(5):
        want = plant.hold_step(k * 0.01, x, 0.3 * k, 1e-3)
        got = fast.hold_step(k * 0.01, x, 0.3 * k, 1e-3)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_a_scenario_with_equations_runs_in_process_and_meets_its_claim(tmp_path, capsys):
    f = tmp_path / "pendulum.toml"
    f.write_text(PENDULUM)
    assert main(["check", str(f)]) == 0
    assert main(["run", str(f), "--engine", "monolithic", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "pendulum: max |x1 - xd| for t >= 10 s" in out and "(band 0.01: pass)" in out
    assert (
        main(
            [
                "compare",
                str(f),
                "--engine",
                "sampled",
                "--controllers",
                "paper",
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 0
    )


def test_a_plant_from_equations_runs_on_the_master_and_in_every_engine(tmp_path, capsys):
    """Its FMUs (pythonfmu, native, FMI 3.0) are built on demand by ftcf run, cached by the
    equations' digest; the co-simulation (pythonfmu and native alike) is within the
    co-simulation's O(h) of the monolithic engine, and the Model Exchange engine and the
    monolithic engine, two integrations each within the oracle's accuracy of the
    solution, are within twice it of each other (measured 1.1e-4; docs/fmus.md)."""
    f = tmp_path / "pendulum.toml"
    f.write_text(
        PENDULUM.replace("stop_time = 20.0", "stop_time = 5.0").replace(
            "after = 10.0", "after = 2.5"
        )
    )
    runs = {}
    for engine, extra in (("monolithic", []), ("cosim", []), ("cosim", ["--native"]), ("me", [])):
        out = tmp_path / f"o_{engine}{'_native' if extra else ''}"
        assert main(["run", str(f), "--engine", engine, *extra, "--out", str(out)]) == 0
        runs[(engine, bool(extra))] = np.genfromtxt(out / "pendulum.csv", delimiter=",", names=True)
    mono = runs[("monolithic", False)]["x1"]
    np.testing.assert_allclose(runs[("cosim", True)]["x1"], runs[("cosim", False)]["x1"], atol=1e-8)
    assert np.max(np.abs(runs[("me", False)]["x1"] - mono)) < 2e-4  # docs/accuracy.md
    # The co-simulation converges to the oracle at first order in h (measured: 3.2e-3 at
    # h = 1 ms, the largest in the first second, and twice that at 2 ms).
    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    sc = load_scenario(f)
    ref = simulate_monolithic(sc)
    err = []
    for h in (2e-3, 1e-3):
        tr = simulate_cosim(sc, step=h, progress=False, log=lambda m: None, native=True)
        err.append(np.max(np.abs(tr.x[:, 0] - np.interp(tr.time, ref.time, ref.x[:, 0]))))
    assert 1.6 < err[0] / err[1] < 2.5 and err[1] < 5e-3, err


def test_the_pulled_car_as_equations_runs_as_the_built_in_on_the_master(tmp_path, monkeypatch):
    """ex2_case1 with its plant written as equations, on the master with native FMUs:
    the built-in plant's trajectory to 1e-10 (the same arithmetic in another order)."""
    from ftcf_fmu.engines.cosim import simulate_cosim
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus

    text = (ROOT / "scenarios" / "ex2_case1.toml").read_text()
    text = text.replace('model = "pulled_car"', 'equations = ["x2", "-k0*exp(-x1)*x1 - Fd*x2 + u"]')
    text = text.replace("M = 1.0\n", "").replace('name = "ex2_case1"', 'name = "eq_car"')
    f = tmp_path / "eq_car.toml"
    f.write_text(text)
    mine, builtin = load_scenario(f), load("ex2_case1")
    fmus = ensure_fmus()
    ensure_plant_fmus(mine, fmus)
    a = simulate_cosim(
        mine, stop_time=2.0, fmus=fmus, native=True, progress=False, log=lambda m: None
    )
    b = simulate_cosim(
        builtin, stop_time=2.0, fmus=fmus, native=True, progress=False, log=lambda m: None
    )
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    "change, message",
    [
        (
            ('"x2", "-g_over_l*sin(x1)', '"x2", "-g_over_l*sin(y)'),
            "plant.equations: equation 2 (x2'): unknown name 'y'",
        ),
        (
            ("equations = [", 'model = "pulled_car"\nequations = ['),
            "plant.model: a plant has a model or equations, not both",
        ),
        (("x0 = [0.5, 0.0]", "x0 = [0.5]"), "plant.x0: has 1 values"),
        (("damping = 0.5", 'damping = "x"'), "plant.parameters.damping: expected a number"),
        (
            ('equations = ["x2", "-g_over_l*sin(x1) - damping*x2 + u"]', 'equations = "x2"'),
            "plant.equations: expected a non-empty list of strings",
        ),
    ],
)
def test_a_bad_equations_scenario_names_the_file_and_the_key(tmp_path, change, message):
    f = tmp_path / "bad.toml"
    f.write_text(PENDULUM.replace(*change))
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    assert str(f) in str(e.value) and message in str(e.value), str(e.value)


# ------------------------------------------------------------------ fuzzing the parser
_LEAVES = st.sampled_from(["x1", "x2", "u", "t", "a", "0.5", "2", "1e-3"])


def _tree(depth: int):
    if depth == 0:
        return _LEAVES
    sub = _tree(depth - 1)
    unary = st.sampled_from(["sin", "cos", "tanh", "atan", "exp", "abs", "sign"])
    return st.one_of(
        _LEAVES,
        st.tuples(sub, st.sampled_from(["+", "-", "*"]), sub).map(
            lambda p: f"({p[0]} {p[1]} {p[2]})"
        ),
        st.tuples(unary, sub).map(lambda p: f"{p[0]}({p[1]} * 0.1)"),
        st.tuples(st.sampled_from(["min", "max"]), sub, sub).map(
            lambda p: f"{p[0]}({p[1]}, {p[2]})"
        ),
        sub.map(lambda s: f"-{s}"),
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=60))
def test_random_text_never_runs_code_and_never_raises_anything_but_its_error(text):
    try:
        tree = parse_equation(text, index=1, names=NAMES)
    except EquationError:
        return
    # accepted: then it is arithmetic on the allowed names and evaluates without code
    with np.errstate(all="ignore"):
        evaluate(tree, {"x1": 0.1, "x2": 0.2, "u": 0.3, "t": 0.4, "a": 0.5})


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_tree(3))
def test_random_expressions_evaluate_alike_in_numpy_and_in_casadi(text):
    import casadi as ca

    tree = parse_equation(text, index=1, names=NAMES)
    values = {"x1": 0.31, "x2": -0.7, "u": 1.3, "t": 0.25, "a": 0.9}
    syms = {k: ca.SX.sym(k) for k in values}
    expr = ca.SX(evaluate(tree, syms, functions=casadi_functions()))
    f = ca.Function("f", list(syms.values()), [expr])
    got = float(f(*values.values()))
    want = float(evaluate(tree, values))
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_an_input_gain_is_read_from_the_equations_and_given_to_the_law(tmp_path, capsys):
    """x2' = ... + 4 u: the controller's input_gain is set to 4 (docs/law.md §1); the law's
    u is a quarter of the b = 1 law's, its state derivative the same, and the loop tracks
    as well as the b = 1 plant does."""
    from ftcf_fmu.core.law import Law

    f = tmp_path / "pendulum4.toml"
    f.write_text(
        PENDULUM.replace("damping*x2 + u", "damping*x2 + 4*u").replace(
            'name = "pendulum"', 'name = "pendulum4"'
        )
    )
    sc = load_scenario(f)
    assert sc.controller.input_gain == 4.0 and sc.make_plant().input_gain() == 4.0
    law1 = Law(load_scenario(_write(tmp_path, PENDULUM)).controller)
    law4 = Law(sc.controller)
    s0 = law1.initial_state(np.array([0.4, 0.1]), 0.0, 0.25)
    u1, ds1, _ = law1.rhs(s0, np.array([0.4, 0.1]), 0.0, 0.25)
    u4, ds4, _ = law4.rhs(s0, np.array([0.4, 0.1]), 0.0, 0.25)
    assert u4 == u1 / 4.0
    np.testing.assert_array_equal(ds4, ds1)
    assert main(["run", str(f), "--engine", "monolithic", "--out", str(tmp_path / "o")]) == 0
    out4 = capsys.readouterr().out
    one = _write(tmp_path, PENDULUM)
    assert main(["run", str(one), "--engine", "monolithic", "--out", str(tmp_path / "o1")]) == 0
    out1 = capsys.readouterr().out  # b u = vartheta_n either way: the same figures
    assert "(band 0.01: pass)" in out4
    assert out4.split(";")[0].replace("pendulum4", "pendulum") == out1.split(";")[0]
    bad = tmp_path / "bad.toml"
    bad.write_text(
        f.read_text().replace("[reference]", "[controller]\ninput_gain = 2.0\n[reference]")
    )
    with pytest.raises(ScenarioError, match="input_gain = 2, but the plant's equations have b = 4"):
        load_scenario(bad)


def _write(tmp_path, text):
    f = tmp_path / "p1.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("kind", ["", "Native"], ids=["pythonfmu", "native"])
def test_the_controller_fmus_take_the_input_gain(built_fmus, kind):
    """Both controller FMUs have the parameter input_gain (default 1): with 2 their u is
    half the default's at the same inputs (the generated C traces the same law)."""
    from fmu_host import Host

    us = []
    for b in (1.0, 2.0):
        h = Host(built_fmus["FtcfController2" + kind], f"b{b}")
        try:
            h.init({"input_gain": b})
            h.set_real(["x[1]", "x[2]", "xd", "xd_dot"], [0.2, 0.5, 0.0, 0.05])
            us.append(h.get("u")[0])
        finally:
            h.close()
    assert us[1] == pytest.approx(us[0] / 2.0, rel=1e-15) and abs(us[0]) > 0.1


@pytest.mark.parametrize(
    "equations, gains",
    [
        (["2*x2", "u"], (2.0,)),
        (["x2", "K/J*x3 - B/J*x2", "-R/L*x3 + u/L"], (1.0, 2.0)),
        (["3*x2 + sin(x1)", "0.5*x3", "x1 + 4*u"], (3.0, 0.5)),
    ],
)
def test_constant_state_gains_are_read_from_the_equations(equations, gains):
    """x_m' = g_m x_{m+1} + f_m with constants g_m > 0 (docs/law.md §1): the check
    returns them; the input gain is read as before."""
    params = {"K": 0.1, "J": 0.05, "B": 0.025, "R": 0.5, "L": 0.1}
    used = {k: v for k, v in params.items() if any(k in e for e in equations)}
    found = check_structure(equation_plant(equations, used))
    assert found.state_gain == pytest.approx(gains, rel=1e-15)
    want_b = {2: 1.0, 3: 10.0 if "L" in used else 4.0}[len(equations)]
    assert found.input_gain == pytest.approx(want_b, rel=1e-15)


@pytest.mark.parametrize(
    "equation, parameters, part",
    [
        ("1/0 + u", {}, "'1/0' is inf"),
        ("0/0 + u", {}, "'0/0' is nan"),
        ("a/b*x1 + u", {"a": 1.0, "b": 0.0}, "'a/b' is inf with a = 1, b = 0"),
        ("10**400*x1 + u", {}, "'10**400' is inf"),
        ("(-1)**0.5*x1 + u", {}, "'(-1)**0.5' is nan"),
        ("log(0)*x2 + u", {}, "'log(0)' is -inf"),
        ("x1 + 2**(a*2e3) + u", {"a": 1.0}, "'2**(a*2e3)' is inf with a = 1"),
    ],
)
def test_a_constant_that_is_not_a_finite_number_is_an_equation_error(equation, parameters, part):
    """Arithmetic on numbers and parameters that gives no finite number is refused when
    the plant is made, naming the equation and the part (it was a ZeroDivisionError or
    an OverflowError traceback from the evaluator, or a complex number)."""
    with pytest.raises(EquationError) as e:
        equation_plant(["x2", equation], parameters)
    assert "equation 2 (x2')" in str(e.value) and part in str(e.value), str(e.value)


def test_the_evaluator_raises_no_arithmetic_error_of_python_numbers():
    """At run time a state can make a part non-finite (x1/x2 at x2 = 0): the evaluator
    gives IEEE values (numpy's), never a Python ZeroDivisionError, OverflowError or a
    complex number; the engines then report the non-finite state."""
    names = {"x1", "x2", "u", "t"}
    for text, want in (
        ("x1/x2", math.inf),
        ("x1**0.5", math.nan),
        ("x2**-1", math.inf),
        ("(x1*1e200)**2", math.inf),
    ):
        tree = parse_equation(text, index=1, names=names)
        with np.errstate(all="ignore"):
            got = evaluate(
                tree, {"x1": -1.0 if "0.5" in text else 1.0, "x2": 0.0, "u": 0.0, "t": 0.0}
            )
        assert isinstance(got, float) and not isinstance(got, complex)
        assert (math.isnan(got) and math.isnan(want)) or got == want, (text, got)

"""Plants in physical units, x_m' = g_m x_{m+1} + f_m with constants g_m > 0 (docs/law.md
§1): the law runs in z_m = g_1..g_{m-1} x_m. The oracle: the same plant rescaled by
hand (states z, coefficient 1, input gain b g_1..g_{n-1}) with state_gain = 1. What
differs between the two runs: the plant's equations (physical against scaled), the
states the controller reads, and the parameters it is told; the law's code is the same,
so they agree to rounding until the loop's sig^gamma terms amplify it (after the
tracking error first crosses zero, ~1.1 s here: docs/own-plant.md)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from conftest import SCENARIOS

from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.engines.sampled import simulate_sampled
from ftcf_fmu.errors import ConditionWarning, ParameterError, ScenarioError
from ftcf_fmu.scenario import load_scenario

PHYSICAL = """[plant]
equations = [
  "x2",
  "Kt/J*x3 - B/J*x2 - mgl/J*sin(x1)",
  "-R/L*x3 - Ke/L*x2 + u/L",
]"""
SCALED = """[plant]
equations = [
  "x2",
  "x3 - B/J*x2 - mgl/J*sin(x1)",
  "-R/L*x3 - Kt*Ke/(J*L)*x2 + Kt/(J*L)*u",
]"""


def _dc_motor(tmp_path, plant: str, name: str, extra: str = ""):
    text = (SCENARIOS / "dc_motor_equations.toml").read_text()
    head, rest = text.split("[plant]", 1)
    rest = "x0" + rest.split("x0", 1)[1]
    body = head.replace('name = "dc_motor_equations"', f'name = "{name}"') + plant + "\n" + rest
    body = body.replace("stop_time = 20.0", "stop_time = 1.0").replace(
        "[controller]", "[controller]" + extra
    )
    f = tmp_path / f"{name}.toml"
    f.write_text(body)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(f)


@pytest.fixture()
def pair(tmp_path):
    phys = _dc_motor(tmp_path, PHYSICAL, "phys")
    scaled = _dc_motor(tmp_path, SCALED, "scaled")
    return phys, scaled


def test_the_gains_are_read_from_the_physical_equations(pair):
    phys, scaled = pair
    np.testing.assert_allclose(phys.controller.state_gain, [1.0, 2.0], rtol=1e-15)  # Kt/J
    assert phys.controller.input_gain == pytest.approx(10.0, rel=1e-15)  # 1/L
    np.testing.assert_array_equal(scaled.controller.state_gain, [1.0, 1.0])
    assert scaled.controller.input_gain == pytest.approx(20.0, rel=1e-15)  # Kt/(J L)


def _agree(phys, scaled, atol=1e-9):
    """x1 and u the same, and x3 of the scaled plant g_2 times the physical one."""
    np.testing.assert_allclose(phys.x[:, 0], scaled.x[:, 0], rtol=0, atol=atol)
    np.testing.assert_allclose(2.0 * phys.x[:, 2], scaled.x[:, 2], rtol=0, atol=20 * atol)
    np.testing.assert_allclose(phys.u, scaled.u, rtol=0, atol=20 * atol)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_a_run_with_state_gains_equals_the_plant_rescaled_by_hand_sampled(pair, compiled):
    phys, scaled = pair
    a = simulate_sampled(phys, compiled=compiled)
    b = simulate_sampled(scaled, compiled=compiled)
    assert np.max(np.abs(a.x[:, 2] - b.x[:, 2])) > 0.1  # the states differ: x3 = i vs Kt i/J
    _agree(a, b)


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_a_run_with_state_gains_equals_the_plant_rescaled_by_hand_on_the_master(
    pair, built_fmus, native
):
    """The controller FMU's parameter state_gain (pythonfmu; native FMI 2.0 CS)."""
    from ftcf_fmu.fmu.build import ensure_plant_fmus

    fmus = built_fmus["FtcfPlantPulledCar"].parent
    phys, scaled = pair
    for sc in pair:
        ensure_plant_fmus(sc, fmus)
    a, b = (
        simulate_cosim(sc, fmus=fmus, native=native, progress=False, log=lambda m: None)
        for sc in (phys, scaled)
    )
    _agree(a, b)


def test_a_run_with_state_gains_equals_the_plant_rescaled_by_hand_in_the_me_engine(
    pair, built_fmus
):
    """The native controller FMU through its Model Exchange interface."""
    from ftcf_fmu.engines.modelexchange import simulate_me
    from ftcf_fmu.fmu.build import ensure_plant_fmus

    fmus = built_fmus["FtcfPlantPulledCar"].parent
    for sc in pair:
        ensure_plant_fmus(sc, fmus)
    # adaptive steps, chosen in two coordinates: the runs differ at the tolerance's level
    # (2e-6 at the default rtol), so a tight one
    a, b = (simulate_me(sc, fmus=fmus, rtol=1e-11, atol=1e-13, filter_atol=1e-13) for sc in pair)
    _agree(a, b, atol=1e-8)


def test_the_flexible_joint_in_physical_units_meets_its_claim_from_its_equations():
    """The issue's plant: the coefficient of x3 in x2' is K/I = 40 (it was refused); it
    runs unchanged, state_gain [1, 40, 1] and input_gain 2 read from the equations."""
    sc = load_scenario(SCENARIOS / "flexible_joint_equations.toml")
    np.testing.assert_allclose(sc.controller.state_gain, [1.0, 40.0, 1.0], rtol=1e-15)
    assert sc.controller.input_gain == pytest.approx(2.0)
    r = simulate_sampled(sc)
    late = r.time >= sc.claim.after
    assert np.max(np.abs(r.x[late, 0] - r.xd[late])) < sc.claim.band


def test_a_state_gain_that_disagrees_with_the_equations_is_refused(tmp_path):
    with pytest.raises(ScenarioError) as e:
        _dc_motor(tmp_path, PHYSICAL, "bad", "\nstate_gain = [1.0, 3.0]")
    assert "state_gain = [1.0, 3.0], but the plant's equations have g = [1.0, 2.0]" in str(e.value)
    told = _dc_motor(tmp_path, PHYSICAL, "ok", "\nstate_gain = [1.0, 2.0]")  # agreeing: fine
    np.testing.assert_allclose(told.controller.state_gain, [1.0, 2.0])


@pytest.mark.parametrize(
    "value, message",
    [
        (0.0, "state_gain[1] = 0 is outside (0, inf)"),
        ([1.0, -2.0], "state_gain[2] = -2 is outside (0, inf)"),
        ([1.0, float("inf")], "state_gain[2] = inf is outside (0, inf)"),
        ([1.0, 2.0, 3.0], "state_gain has 3 values, expected 1 or 2"),
    ],
)
def test_a_bad_state_gain_is_a_parameter_error_naming_it(value, message):
    with pytest.raises(ParameterError) as e:
        ControllerParams(n=3, state_gain=value)
    assert message in str(e.value), str(e.value)


def test_every_controller_fmu_has_the_state_gain_parameter(built_fmus):
    from fmpy import read_model_description

    for key in ("FtcfController3", "FtcfController3Native", "FtcfController3NativeFmi3"):
        md = read_model_description(str(built_fmus[key]))
        var = {v.name: v for v in md.modelVariables}
        for m in (1, 2):
            v = var[f"state_gain[{m}]"]
            assert v.causality == "parameter" and float(v.start) == 1.0, key
        assert "state_gain[3]" not in var


def test_state_gain_one_is_the_papers_law_bit_for_bit():
    """All g = 1: the scaling multiplies by 1.0, which changes no bit."""
    from ftcf_fmu.core.law import Law

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        p = ControllerParams(n=3)
        q = dataclasses.replace(p, state_gain=[1.0, 1.0])
    rng = np.random.default_rng(3)
    a, b = Law(p), Law(q)
    s = a.initial_state(np.array([0.3, 0.1, -0.2]), 0.1, 0.2)
    for _ in range(20):
        x = rng.normal(size=3)
        ua, da, _ = a.rhs(s, x, 0.3, -0.1)
        ub, db, _ = b.rhs(s, x, 0.3, -0.1)
        assert ua == ub and np.array_equal(da, db)
        s = s + 1e-3 * da

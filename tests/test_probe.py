"""``ftcf check --probe``: a plant FMU's structure estimated from its own steps. The
user's DC motor FMU (examples/dc_motor_fmu.py) looks strict-feedback with b = Kt/(J L) =
20; the same FMU with its states in the wrong order, or the gain untold, is warned of."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import SCENARIOS

from ftcf_fmu.cli import main
from ftcf_fmu.engines.probe import probe_plant_fmu
from ftcf_fmu.errors import ConditionWarning
from ftcf_fmu.scenario import load_scenario


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return load_scenario(path)


def _wrong_order(tmp_path, example_fmus):
    """The DC motor with x1 and x2 swapped and no gains told."""
    text = (SCENARIOS / "dc_motor_fmu.toml").read_text()
    text = text.replace('"../build/examples/DcMotor.fmu"', f'"{example_fmus / "DcMotor.fmu"}"')
    text = text.replace('x = ["angle", "speed", "current"]', 'x = ["speed", "angle", "current"]')
    text = text.replace(
        'x0 = ["angle0", "speed0", "current0"]', 'x0 = ["speed0", "angle0", "current0"]'
    )
    text = text.replace("input_gain = 10.0\n", "").replace("state_gain = [1.0, 2.0]\n", "")
    f = tmp_path / "wrong.toml"
    f.write_text(text)
    return f


def test_the_dc_motor_fmu_looks_strict_feedback_with_its_gain(example_fmus):
    r = probe_plant_fmu(_load(SCENARIOS / "dc_motor_fmu.toml"))
    assert r.warnings == ()
    assert r.gain == pytest.approx(10.0, rel=1e-6)  # 1 / L (the outputs are physical)
    J = r.jacobian  # d x_m' / d(x1, x2, x3, u) at each probed state
    np.testing.assert_allclose(J[:, 0, :], [[0, 1, 0, 0]] * len(J), atol=1e-6)
    np.testing.assert_allclose(J[:, 1, 2], 2.0, atol=1e-6)  # x2' = (Kt/J) x3 + f2
    np.testing.assert_allclose(J[:, 1, 1], -0.5, atol=1e-6)  # -B/J
    np.testing.assert_allclose(J[:, 2, 1], -1.0, atol=1e-6)  # -Ke/L
    assert len(r.states) == 4 and np.array_equal(r.states[0], [0.3, 0.0, 0.0])


def test_states_in_the_wrong_order_and_an_untold_gain_are_warned_of(tmp_path, example_fmus):
    r = probe_plant_fmu(_load(_wrong_order(tmp_path, example_fmus)))
    text = "\n".join(r.warnings)
    assert "x1' depends on x3" in text and "check the order of plant.variables.x" in text
    assert "the coefficient of x2 in x1' is -2" in text
    assert "set [controller] input_gain = 10" in text


def test_ftcf_check_probe_exits_one_on_a_warning_and_zero_otherwise(tmp_path, example_fmus, capsys):
    assert main(["check", str(SCENARIOS / "dc_motor_fmu.toml"), "--probe"]) == 0
    out = capsys.readouterr().out
    assert "probe of DcMotor.fmu at 4 states" in out and "x3' = f3 + 10 u" in out
    assert "looks strict-feedback near x0" in out
    assert main(["check", str(_wrong_order(tmp_path, example_fmus)), "--probe"]) == 2
    err = capsys.readouterr().err
    assert err.count("ftcf: warning:") == 4 and "probe: x1' depends on x3" in err
    assert main(["check", str(SCENARIOS / "pendulum_equations.toml"), "--probe"]) == 0
    assert "nothing to probe (equations, checked symbolically)" in capsys.readouterr().out

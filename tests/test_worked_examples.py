"""The worked examples of docs/own-plant.md: a pendulum with an input gain from equations,
and a third-order DC motor both from equations and as a user's FMU built with plain
pythonfmu by ``examples/dc_motor_fmu.py``. Each meets the claim its scenario states on
the master (pythonfmu and native FMUs around it), and the equations and the FMU give one
trajectory to far within the co-simulation's own error."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.cosim import simulate_cosim
from ftcf_fmu.fmu.build import ensure_plant_fmus


def _quiet(msg):
    return None


def _cosim(sc, fmus, **kw):
    ensure_plant_fmus(sc, fmus)
    return simulate_cosim(sc, fmus=fmus, progress=False, log=_quiet, **kw)


@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
@pytest.mark.parametrize("name", ["pendulum_equations", "dc_motor_equations", "dc_motor_fmu"])
def test_each_worked_example_meets_its_claim_on_the_master(
    example_fmus, default_fmus, name, native
):
    sc = load(name)
    tr = _cosim(sc, default_fmus, native=native)
    e = np.abs(tr.x[:, 0] - tr.xd)[tr.time >= sc.after]
    assert e.max() < sc.band, (name, native, e.max())
    if name == "pendulum_equations":  # b = 1/inertia, read from the equations
        assert sc.controller.input_gain == pytest.approx(4.0, rel=1e-15)
    if name == "dc_motor_equations":  # b = Kt/(J L)
        assert sc.controller.input_gain == pytest.approx(20.0, rel=1e-14)


def test_the_dc_motor_from_equations_and_as_a_pythonfmu_fmu_is_one_trajectory(
    example_fmus, default_fmus
):
    """Their plant FMUs integrate differently (one RK4 step of x per communication step;
    four RK4 sub-steps of angle, speed and current); on the master the two trajectories
    differ by far less than the co-simulation differs from the continuous loop (the
    oracle), and the user's FMU needs no more than what its scenario tells (docs
    figures: python docs/own_plant_check.py)."""
    from ftcf_fmu.engines.monolithic import simulate_monolithic

    eq, fmu = load("dc_motor_equations"), load("dc_motor_fmu")
    a = _cosim(eq, default_fmus)
    b = _cosim(fmu, default_fmus)
    between = np.max(np.abs(a.x - b.x), axis=0)
    oracle = simulate_monolithic(eq)
    cosim = np.max(np.abs(a.x - oracle.x), axis=0)
    # (measured: x1 1.8e-6 against 6.2e-4, x3 6.4e-4 against 3.2e-2 at h = 1 ms)
    assert np.all(between < 0.05 * cosim), (between, cosim)
    # for the first second, before the tracking error first crosses zero (where the
    # law's sig^gamma1 terms are not Lipschitz), they agree to rounding
    first = a.time <= 1.0
    assert np.max(np.abs(a.x[first] - b.x[first])) < 1e-9

"""The law's ablations: no observers, no compensation; the variant names."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ftcf_fmu.core import ControllerParams
from ftcf_fmu.core.law import Law
from ftcf_fmu.errors import ConditionWarning, ParameterError, ScenarioError
from ftcf_fmu.scenario import scenario_from_dict


def quiet(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return ControllerParams(**kw)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_no_observers_zeroes_A_hat_and_holds_xi(n):
    rng = np.random.default_rng(n)
    full, ablated = Law(quiet(n=n)), Law(quiet(n=n, observers=False))
    s = rng.normal(0, 0.3, (5, full.size))
    x = rng.normal(0, 0.5, (5, n))
    u1, ds1, sig1 = full.rhs(s, x, 0.1, 0.02)
    u0, ds0, sig0 = ablated.rhs(s, x, 0.1, 0.02)
    assert np.all(sig0.A_hat == 0) and np.any(sig1.A_hat != 0)
    assert np.all(ds0[..., full.s_xi] == 0)
    # u = vartheta_n differs by exactly the observer term -A_hat_n of the last step.
    np.testing.assert_allclose(u0 - u1, sig1.A_hat[..., -1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_no_compensation_zeroes_psi(n):
    rng = np.random.default_rng(10 + n)
    full, ablated = Law(quiet(n=n)), Law(quiet(n=n, compensation=False))
    s = rng.normal(0, 0.3, (5, full.size))
    x = rng.normal(0, 0.5, (5, n))
    _, ds0, sig0 = ablated.rhs(s, x, 0.1, 0.02)
    _, _, sig1 = full.rhs(s, x, 0.1, 0.02)
    assert np.all(sig0.psi == 0) and np.all(ds0[..., full.s_psi] == 0)
    np.testing.assert_allclose(sig0.phi, sig0.kappa)  # phi = kappa - psi = kappa
    assert np.any(sig1.psi != 0)
    # Same as the full law evaluated at psi = 0.
    s_zero = s.copy()
    s_zero[..., full.s_psi] = 0.0
    u_ref, ds_ref, _ = full.rhs(s_zero, x, 0.1, 0.02)
    u0, _, _ = ablated.rhs(s, x, 0.1, 0.02)
    np.testing.assert_allclose(u0, u_ref, rtol=1e-13)
    mask = np.ones(full.size, bool)
    mask[full.s_psi] = False
    np.testing.assert_allclose(ds0[..., mask], ds_ref[..., mask], rtol=1e-13)


@pytest.mark.parametrize(
    "kw, name",
    [
        ({}, "fixed-time"),
        ({"l3": 0.0}, "finite-time"),
        ({"l2": 0.0, "l3": 0.0}, "asymptotic"),
        ({"observers": False}, "fixed-time, no observers"),
        ({"l3": 0.0, "compensation": False}, "finite-time, no compensation"),
    ],
)
def test_variant_names(kw, name):
    assert quiet(**kw).variant == name


def test_flags_must_be_booleans():
    with pytest.raises(ParameterError, match="observers = 1 must be true or false"):
        quiet(observers=1)


def _data(**controller):
    return {
        "name": "v",
        "plant": {"model": "pulled_car", "x0": [0.2, 0.5]},
        "reference": {"kind": "sine", "amplitude": 0.5, "frequency": 0.1},
        "controller": controller,
    }


def test_scenario_reads_the_flags():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        sc = scenario_from_dict(_data(observers=False, compensation=False))
    assert sc.controller.observers is False and sc.controller.compensation is False


def test_scenario_rejects_a_non_boolean_flag():
    with pytest.raises(ScenarioError, match="controller.compensation: expected true or false"):
        scenario_from_dict(_data(compensation="no"))

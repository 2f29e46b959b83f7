"""Batch path: many initial conditions (and gains) in one numpy pass equal single runs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.batch import simulate_batch, stacked_law
from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ConditionWarning, InputError
from ftcf_fmu.metrics import settling_time


def quiet(p, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        return p.replace(**kw)


X0S = np.array([[0.2, 0.5], [0.35, 0.1], [1.5, -0.2]])


def test_a_batch_equals_its_runs_one_by_one():
    sc = load("ex2_case1")
    r = simulate_batch(sc, X0S, stop_time=1.0, decimate=5)
    for i, x0 in enumerate(X0S):
        one = simulate_batch(sc, x0[None], stop_time=1.0, decimate=5)
        np.testing.assert_allclose(r.x[:, i], one.x[:, 0], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(r.u[:, i], one.u[:, 0], rtol=1e-11, atol=1e-12)
        assert r.settle_phi1[i, 0] == one.settle_phi1[0, 0]


def test_stacked_gains_equal_separate_runs():
    sc = load("ex2_case1")
    params = [sc.controller, quiet(sc.controller, l3=0.0), quiet(sc.controller, l1=[1.5, 2.0])]
    r = simulate_batch(sc, X0S, controller=params, stop_time=0.5, decimate=5)
    for i, p in enumerate(params):
        one = simulate_batch(sc, X0S[i : i + 1], controller=p, stop_time=0.5, decimate=5)
        np.testing.assert_allclose(r.x[:, i], one.x[:, 0], rtol=1e-12, atol=1e-13)
    assert not np.allclose(r.x[:, 0], r.x[:, 1])


def test_batch_agrees_with_the_adaptive_monolithic_engine():
    sc = load("ex2_case1")
    r = simulate_batch(sc, np.array([sc.x0, [0.6, 0.5]]), stop_time=5.0, decimate=1)
    mono = simulate_monolithic(sc, stop_time=5.0)
    # Fixed-step RK4 at h = 1 ms against solve_ivp (docs/accuracy.md: the oracle's own
    # error is about 2e-5): measured 5.4e-5 over 10 s.
    assert np.max(np.abs(r.x[:, 0, 0] - mono.x[:, 0])) < 2e-4
    assert np.max(np.abs(r.x[:, 1, 0] - mono.x[:, 0])) > 1e-2  # the other run is another run


def test_settling_times_at_full_resolution_equal_the_metric():
    sc = load("ex2_case1")
    r = simulate_batch(sc, X0S, stop_time=3.0, decimate=1, bands=(0.01, 0.05))
    for i in range(len(X0S)):
        for j, band in enumerate((0.01, 0.05)):
            want = settling_time(r.time, r.phi[:, i, 0], band)
            assert r.settle_phi1[i, j] == pytest.approx(want, abs=1e-12)
            want = settling_time(r.time, r.kappa[:, i, 0], band)
            assert r.settle_kappa1[i, j] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"x0s": [[0.1, 0.2, 0.3]]}, "expected (B, n) with n = 2"),
        ({"x0s": [[np.nan, 0.2]]}, "non-finite"),
        ({"decimate": 0}, "decimate = 0 must be an integer >= 1"),
        ({"step": -1.0}, "step = -1.0 is outside (0, inf)"),
        ({"bands": (0.0,)}, "must be positive numbers"),
    ],
)
def test_bad_batch_input_is_named(kwargs, message):
    sc = load("ex2_case1")
    kw = {"x0s": [[0.2, 0.5]], "stop_time": 0.01, **kwargs}
    with pytest.raises(InputError) as exc:
        simulate_batch(sc, kw.pop("x0s"), **kw)
    assert message in str(exc.value)


def test_stacking_refuses_parameters_that_cannot_be_stacked():
    sc = load("ex2_case1")
    with pytest.raises(InputError, match=r"controller\[1\].gamma1 = 0.5 differs"):
        stacked_law([sc.controller, quiet(sc.controller, gamma1=0.5)])

"""Batch path: many initial conditions (and gains) in one numpy pass equal single runs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import load

from ftcf_fmu.engines.batch import simulate_batch, stacked_law
from ftcf_fmu.engines.loops import sampled_loop
from ftcf_fmu.engines.monolithic import simulate_monolithic
from ftcf_fmu.errors import ConditionWarning, InputError, ParameterError, SimulationError
from ftcf_fmu.metrics import settling_time

# The comparisons of the compiled loop with the numpy pass need the compiled loop (else
# both would be numpy).
needs_compiled = pytest.mark.needs("cc", lambda: sampled_loop() is not None, "no compiled loop")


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
        ({"x0s": [[0.1, 0.2, 0.3]]}, "expected (B, n) with B >= 1 and n = 2"),
        ({"x0s": np.empty((0, 2))}, "has shape (0, 2), expected (B, n) with B >= 1"),
        ({"x0s": [[np.nan, 0.2]]}, "non-finite"),
        ({"decimate": 0}, "decimate = 0 must be an integer >= 1"),
        ({"step": -1.0}, "step = -1.0 is not > 0 (seconds)"),  # every engine's check
        ({"bands": (0.0,)}, "must be positive numbers"),
    ],
)
def test_bad_batch_input_is_named(kwargs, message):
    sc = load("ex2_case1")
    kw = {"x0s": [[0.2, 0.5]], "stop_time": 0.01, **kwargs}
    kind = ParameterError if "step" in kwargs else InputError  # Experiment.grid's, shared
    with pytest.raises(kind) as exc:
        simulate_batch(sc, kw.pop("x0s"), **kw)
    assert message in str(exc.value)


def test_stacking_refuses_parameters_that_cannot_be_stacked():
    sc = load("ex2_case1")
    with pytest.raises(InputError, match=r"controller\[1\].gamma1 = 0.5 differs"):
        stacked_law([sc.controller, quiet(sc.controller, gamma1=0.5)])


@needs_compiled
def test_the_compiled_loop_equals_the_numpy_pass():
    sc = load("ex2_case1")
    params = [sc.controller, quiet(sc.controller, l3=0.0), quiet(sc.controller, l1=[1.5, 2.0])]
    kw = {"controller": params, "decimate": 5, "bands": (0.01, 0.05)}
    a = simulate_batch(sc, X0S, stop_time=1.0, compiled=True, **kw)
    b = simulate_batch(sc, X0S, stop_time=1.0, compiled=False, **kw)
    # The same loop over the generated law: equal to rounding over the first second
    # (measured 3.6e-16 in x) ...
    np.testing.assert_allclose(a.time, b.time, rtol=0, atol=1e-15)
    for name in ("x", "kappa", "phi", "psi"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-10, atol=1e-10)
    assert a.x.shape == b.x.shape and a.settle_phi1.shape == b.settle_phi1.shape
    # ... and over 10 s the law's sig^gamma terms amplify that rounding (1.7e-6 in x
    # measured), the settling times equal.
    a = simulate_batch(sc, X0S, stop_time=10.0, compiled=True, **kw)
    b = simulate_batch(sc, X0S, stop_time=10.0, compiled=False, **kw)
    assert np.max(np.abs(a.x - b.x)) < 1e-4
    np.testing.assert_array_equal(a.settle_phi1, b.settle_phi1)
    np.testing.assert_array_equal(a.settle_kappa1, b.settle_kappa1)
    assert np.isfinite(a.settle_phi1).all()


@needs_compiled
def test_the_compiled_loop_shares_runs_among_threads_bit_for_bit():
    sc = load("ex2_case1")
    x0s = np.column_stack([np.linspace(0.0, 2.0, 7), np.linspace(-1.0, 1.0, 7)])
    one = simulate_batch(sc, x0s, stop_time=0.5, decimate=3, threads=1)
    three = simulate_batch(sc, x0s, stop_time=0.5, decimate=3, threads=3)
    for name in ("time", "xd", "x", "u", "kappa", "phi", "psi", "settle_phi1", "settle_kappa1"):
        np.testing.assert_array_equal(getattr(one, name), getattr(three, name))


@pytest.mark.parametrize("compiled", [True, False])
def test_a_diverging_run_is_named_by_either_loop(compiled):
    sc = load("ex2_case1")
    x0s = np.array([[0.2, 0.5], [1e150, 0.0]])
    with pytest.raises(
        SimulationError,
        match=r"batch run 1 \(x0 = \[1e\+150, 0.0\]\): the state "
        r"became non-finite at t = ",
    ):
        simulate_batch(sc, x0s, stop_time=0.1, compiled=compiled)


@pytest.mark.parametrize("threads", [0, 1.5, True])
def test_bad_threads_are_named(threads):
    sc = load("ex2_case1")
    with pytest.raises(InputError, match=f"threads = {threads!r} must be an integer >= 1"):
        simulate_batch(sc, [[0.2, 0.5]], stop_time=0.01, threads=threads)


@needs_compiled
@pytest.mark.parametrize(
    "name", ["ex1_case1", "third_order_diode", "dc_motor_equations", "pendulum_equations"]
)
def test_the_compiled_loop_takes_every_plant_kind(name):
    # The paper's first and third-order plants and two from equations (a user's).
    sc = load(name)
    x0s = np.array([sc.x0, np.asarray(sc.x0) + 0.05])
    a = simulate_batch(sc, x0s, stop_time=0.5, compiled=True)
    b = simulate_batch(sc, x0s, stop_time=0.5, compiled=False)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-8, atol=1e-9)
    assert np.max(np.abs(a.x[:, 0] - a.x[:, 1])) > 1e-3  # two runs, not one twice


@needs_compiled
def test_the_compiled_loop_takes_the_loops_saturation_and_mismatch():
    import dataclasses

    from ftcf_fmu.scenario import Loop

    sc = load("ex2_case1")
    sc = dataclasses.replace(sc, loop=Loop(u_max=5.0, mismatch={"M": 1.2}))
    a = simulate_batch(sc, X0S, stop_time=1.0, compiled=True)
    b = simulate_batch(sc, X0S, stop_time=1.0, compiled=False)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    assert np.max(np.abs(a.u)) == 5.0  # the plant got the clipped u, and it is recorded
    clean = simulate_batch(load("ex2_case1"), X0S, stop_time=1.0)
    assert np.max(np.abs(a.x - clean.x)) > 0.1  # the mismatch and the limit act

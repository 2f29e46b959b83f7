"""Each block of the law on its own."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftcf_fmu.core.blocks import (
    adaptive_rhs,
    cancellation,
    command_filter_rhs,
    compensation_rhs,
    observer_estimate,
    observer_rhs,
    sig,
)


def test_sig():
    np.testing.assert_allclose(sig(np.array([-8.0, 0.0, 4.0]), 0.5), [-(8**0.5), 0.0, 2.0])


@pytest.mark.parametrize("epsilon", [1e-3, 0.1, 2.0])
def test_cancellation_bound_24(epsilon):
    # (24): |phi h + phi T| <= epsilon, everywhere, including phi h = 0.
    rng = np.random.default_rng(0)
    phi = np.concatenate([rng.normal(0, 3, 5000), [0.0, 1e-300, 0.0]])
    h = np.concatenate([rng.normal(0, 3, 5000), [5.0, 1.0, 0.0]])
    T = cancellation(phi, h, epsilon)
    assert np.all(np.isfinite(T))
    assert np.max(np.abs(phi * h + phi * T)) <= epsilon * (1 + 1e-12)
    # It is the paper's form -phi h^2 / (eps sign(phi h) + phi h) wherever that is defined.
    a = phi * h
    ok = a != 0
    paper = -phi[ok] * h[ok] ** 2 / (epsilon * np.sign(a[ok]) + a[ok])
    np.testing.assert_allclose(T[ok], paper, rtol=1e-12, atol=1e-300)


FILTER = dict(c1=20.0, c2=100.0, eta=0.4, alpha1=0.6, alpha2=1.1)


def run_filter(vartheta, t_end, z0=(0.0, 0.0), dt=2e-4, **p):
    """Classical RK4 on the filter alone. (An error-controlled solver crawls here: the
    slope of sig^(2 alpha1 - 1) is unbounded at sigma = 0, where the filter settles.)"""
    p = {**FILTER, **p}
    b1, b2 = 2 * p["alpha1"] - 1, 2 * p["alpha2"] - 1

    def f(t, z):
        return np.array(
            command_filter_rhs(
                z[0],
                z[1],
                vartheta(t),
                p["c1"],
                p["c2"],
                p["eta"],
                p["alpha1"],
                p["alpha2"],
                b1,
                b2,
            )
        )

    steps = int(round(t_end / dt))
    z = np.array(z0, dtype=float)
    out = np.empty((steps + 1, 2))
    out[0] = z
    for k in range(steps):
        t = k * dt
        k1 = f(t, z)
        k2 = f(t + dt / 2, z + dt / 2 * k1)
        k3 = f(t + dt / 2, z + dt / 2 * k2)
        k4 = f(t + dt, z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = z
    return dt * np.arange(steps + 1), out


@pytest.mark.parametrize("step", [0.1, 1.0, 10.0, 100.0])
def test_command_filter_reaches_constant_input_within_stated_time(step):
    # Stated: with the default gains (c1 = 20, c2 = 100), |pi - vartheta| < 1e-3 and
    # |pi_dot| < 1e-2 within 2 s for a constant input up to 100 away, and stays there.
    t, z = run_filter(lambda t: step, 4.0)
    late = t >= 2.0
    assert np.max(np.abs(z[late, 0] - step)) < 1e-3
    assert np.max(np.abs(z[late, 1])) < 1e-2
    assert np.max(np.abs(z[:, 0] - step)) > 0.5 * step  # it did start away from the input


def test_command_filter_settling_time_saturates_with_the_initial_error():
    # Fixed-time flavour: the time to reach |pi - vartheta| < 1e-3 grows by less and
    # less as the step grows by factors of 100 (a linear filter would add the same
    # log(100)/rate each time), and stays below 2 s up to a step of 1e6.
    def settle(step):
        t, z = run_filter(lambda t: step, 3.0, dt=5e-5)
        return t[np.nonzero(np.abs(z[:, 0] - step) >= 1e-3)[0][-1]]

    times = [settle(s) for s in (1.0, 1e2, 1e4, 1e6)]
    increments = np.diff(times)
    assert np.all(increments > 0)
    assert np.all(np.diff(increments) < 0)
    assert times[-1] < 2.0


def test_command_filter_tracks_a_sine_and_its_derivative():
    # pi follows vartheta = sin t, and pi_dot follows cos t.
    t, z = run_filter(np.sin, 10.0, z0=(0.0, 1.0))
    late = t >= 5.0
    assert np.max(np.abs(z[late, 0] - np.sin(t[late]))) < 2e-3
    assert np.max(np.abs(z[late, 1] - np.cos(t[late]))) < 2e-2


@pytest.mark.parametrize("varsigma", [0.2, 1.0, 5.0])
def test_observer_converges_to_constant_disturbance(varsigma):
    # Plant x' = x_next + f + d with f approximated exactly (h = f) and d constant:
    # A_hat' = varsigma (d - A_hat), so |A_hat - d| = |d| exp(-varsigma t).
    d, f = 0.7, -0.3
    x_next = lambda t: np.sin(t)  # noqa: E731 - any known signal

    def ode(t, y):
        x, xi = y
        A = observer_estimate(x, xi, varsigma)
        return [x_next(t) + f + d, observer_rhs(x_next(t), f, A)]

    t_end = 8.0 / varsigma
    sol = solve_ivp(ode, (0, t_end), [0.4, 0.4], rtol=1e-10, atol=1e-12)
    A_end = observer_estimate(sol.y[0, -1], sol.y[1, -1], varsigma)
    assert abs(A_end - d) < 1e-3 * d * 1.01  # exp(-8) = 3.4e-4
    assert abs(A_end - d) == pytest.approx(d * np.exp(-8.0), rel=1e-3)


def test_compensation_rhs_by_hand():
    psi = np.array([0.5, -0.2, 0.1])
    pi_next = np.array([1.0, 2.0])
    vth = np.array([0.8, 2.5])
    l1 = np.array([2.0, 3.0, 4.0])
    want = [
        (1.0 - 0.8) - 2.0 * 0.5 + (-0.2),
        (2.0 - 2.5) - 3.0 * (-0.2) + 0.1,
        -4.0 * 0.1,
    ]
    np.testing.assert_allclose(compensation_rhs(psi, pi_next, vth, l1), want, rtol=1e-14)


def test_compensation_last_channel_stays_zero():
    # psi_n' = -l_n1 psi_n: from psi_n(0) = 0 it stays 0 whatever the filter errors.
    psi = np.array([0.3, 0.0])
    d = compensation_rhs(psi, np.array([5.0]), np.array([-5.0]), np.array([0.15, 0.15]))
    assert d[-1] == 0.0
    assert d[0] == pytest.approx(10.0 - 0.15 * 0.3)


def test_adaptive_rhs_by_hand():
    phi = np.array([0.5, -1.0])
    basis = np.array([[0.25, 0.75], [0.5, 0.5]])
    th = np.array([[1.0, 0.0], [0.0, 2.0]])
    r1 = np.array([0.2, 0.4])
    want = [
        [0.2 * (0.5 * 0.25 - 2.0), 0.2 * (0.5 * 0.75)],
        [0.4 * (-0.5), 0.4 * (-0.5 - 4.0)],
    ]
    np.testing.assert_allclose(adaptive_rhs(phi, basis, th, r1), want, rtol=1e-14)

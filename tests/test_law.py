"""The composed law: against a scalar re-derivation, the sign check of docs/law.md §3, tiers."""

import math

import numpy as np
import pytest
from ftcf_fmu.plants import Disturbance, PulledCar, TunnelDiodeCircuit, VanDerPol
from scipy.integrate import solve_ivp

from ftcf_fmu.core import Controller, ControllerParams, Law
from ftcf_fmu.core.law import hold_step
from ftcf_fmu.errors import InputError


def sgnpow(s, a):
    return math.copysign(abs(s) ** a, s) if s != 0 else 0.0


def scalar_law(p: ControllerParams, s, x, xd, xd_dot):
    """docs/law.md §3 written as loops over m with Python floats: an independent oracle."""
    n, g = p.n, p.g
    z1, z2 = s[: n - 1], s[n - 1 : 2 * (n - 1)]
    k = 2 * (n - 1)
    psi, xi = s[k : k + n], s[k + n : k + 2 * n]
    th = np.reshape(s[k + 2 * n :], (n, g))
    pi = [None, None] + list(z1)  # pi[m] for m = 2..n
    pi_dot = [None, None] + list(z2)
    kappa, phi, h, A, vt = {}, {}, {}, {}, {}
    for m in range(1, n + 1):
        kappa[m] = x[0] - xd if m == 1 else x[m - 1] - pi[m]
        phi[m] = kappa[m] - psi[m - 1]
        mu = [math.exp(-sum((x[j] - c) ** 2 for j in range(m)) / p.width**2) for c in p.centres]
        basis = [v / sum(mu) for v in mu]
        h[m] = sum(b * t for b, t in zip(basis, th[m - 1], strict=True))
        a = phi[m] * h[m]
        # the paper's form: -phi h^2 / (eps sign(phi h) + phi h)
        T = 0.0 if a == 0 else -phi[m] * h[m] ** 2 / (p.epsilon * math.copysign(1, a) + a)
        A[m] = p.varsigma[m - 1] * (x[m - 1] - xi[m - 1])
        l1, l2, l3 = p.l1[m - 1], p.l2[m - 1], p.l3[m - 1]
        ref_dot = xd_dot if m == 1 else pi_dot[m]
        prev = 0.0 if m == 1 else phi[m - 1]
        vt[m] = (
            T
            - l1 * kappa[m]
            + ref_dot
            - prev
            - 0.25 * phi[m]
            - l2 * sgnpow(phi[m], p.gamma1)
            - l3 * sgnpow(phi[m], p.gamma2)
            - A[m]
        )
    return vt[n], kappa, phi, A, h, vt


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorized_law_equals_scalar_rederivation(n, seed):
    rng = np.random.default_rng(seed)
    p = ControllerParams(n=n, l1=rng.uniform(1.1, 3, n), l2=rng.uniform(0.1, 5, n))
    law = Law(p)
    s = rng.normal(0, 1, law.size)
    x = rng.normal(0, 1, n)
    xd, xd_dot = rng.normal(), rng.normal()
    u, ds, sig = law.rhs(s, x, xd, xd_dot)
    u_ref, kappa, phi, A, h, vt = scalar_law(p, s, x, xd, xd_dot)
    assert u == pytest.approx(u_ref, rel=1e-12, abs=1e-12)
    for m in range(1, n + 1):
        assert sig.kappa[m - 1] == pytest.approx(kappa[m], abs=1e-13)
        assert sig.phi[m - 1] == pytest.approx(phi[m], abs=1e-13)
        assert sig.A_hat[m - 1] == pytest.approx(A[m], abs=1e-13)
        assert sig.h_hat[m - 1] == pytest.approx(h[m], abs=1e-13)
    for m in range(1, n):
        assert sig.vartheta[m - 1] == pytest.approx(vt[m], rel=1e-12, abs=1e-12)


PLANTS = [
    VanDerPol(disturbance=Disturbance.create(2, [0.1, 0.2], 0.3, [0.0, 1.0])),
    PulledCar(disturbance=Disturbance.create(2, 0.1, 0.1)),
    TunnelDiodeCircuit(disturbance=Disturbance.create(3, [0.02, -0.03, 0.05], 0.7)),
]


@pytest.mark.parametrize("plant", PLANTS, ids=lambda p: p.key)
def test_sign_check_of_the_spec(plant):
    """docs/law.md §3, 'Sign check': along the closed loop,

    phi_m' = phi_{m+1} - phi_{m-1} - (l_m1 + 1/4) phi_m - l_m2 sig^g1 - l_m3 sig^g2
             + (f_m + T_m) + (d_m - A_m) + (pi_dot_m - d pi_m/dt)

    where the last term (filter output z2 against the true derivative z1') vanishes
    once the filter has converged. Computed with the chain rule from the law's own
    derivatives: if any sign in the law were wrong this would not hold.
    """
    n = plant.n
    rng = np.random.default_rng(7)
    p = ControllerParams(n=n, l1=1.7, l2=3.0, l3=0.8, varsigma=2.0, theta_hat0=0.3)
    law = Law(p)
    for _ in range(5):
        s = law.initial_state(rng.normal(0, 0.3, n), 0.1, 0.2) + rng.normal(0, 0.1, law.size)
        x = rng.normal(0, 0.5, n)
        t = rng.uniform(0, 10)
        xd, xd_dot = 0.3, -0.2
        u, ds, sig = law.rhs(s, x, xd, xd_dot)
        dx = plant.rhs(t, x, u)
        dz1 = ds[: n - 1]
        dpsi = ds[2 * (n - 1) : 2 * (n - 1) + n]
        # phi_m' by the chain rule: kappa_1' = x1' - xd', kappa_m' = x_m' - z1_{m-1}'.
        dkappa = dx.copy()
        dkappa[0] -= xd_dot
        dkappa[1:] -= dz1
        dphi = dkappa - dpsi
        phi = sig.phi
        f = plant.f(x)  # M = 1 for the pulled car: the class (1) exactly
        d = plant.d(t)
        T = -sig.h_hat * np.abs(phi * sig.h_hat) / (np.abs(phi * sig.h_hat) + p.epsilon)
        rhs = (
            -(p.l1 + 0.25) * phi
            - p.l2 * np.sign(phi) * np.abs(phi) ** p.gamma1
            - p.l3 * np.sign(phi) * np.abs(phi) ** p.gamma2
            + f
            + T
            + d
            - sig.A_hat
        )
        rhs[:-1] += phi[1:]
        rhs[1:] -= phi[:-1]
        rhs[1:] += sig.pi_dot - dz1  # filter output vs true derivative of pi
        np.testing.assert_allclose(dphi, rhs, rtol=1e-10, atol=1e-10)


def test_batch_equals_single_evaluations():
    p = ControllerParams(n=3)
    law = Law(p)
    rng = np.random.default_rng(3)
    S = rng.normal(0, 1, (7, law.size))
    X = rng.normal(0, 1, (7, 3))
    XD, XDD = rng.normal(0, 1, 7), rng.normal(0, 1, 7)
    U, DS, SIG = law.rhs(S, X, XD, XDD)
    for i in range(7):
        u, ds, sig = law.rhs(S[i], X[i], XD[i], XDD[i])
        assert U[i] == pytest.approx(u, rel=1e-14, abs=1e-14)
        np.testing.assert_allclose(DS[i], ds, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(SIG.phi[i], sig.phi, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_initial_state_options(n):
    x0 = np.linspace(0.1, 0.5, n)
    c = Controller(ControllerParams(n=n, theta_hat0=0.25))
    s = c.init(x0, 0.2, 0.1)
    out = c.evaluate(s, x0, 0.2, 0.1)
    np.testing.assert_allclose(out.signals.A_hat, 0.0, atol=1e-15)  # xi(0) = x(0)
    np.testing.assert_allclose(out.signals.psi, 0.0)
    np.testing.assert_allclose(s.theta_hat, 0.25)
    np.testing.assert_allclose(out.signals.pi, out.signals.vartheta, atol=1e-12)  # sigma(0) = 0
    np.testing.assert_allclose(s.z2, 0.0)
    c0 = Controller(ControllerParams(n=n, observer_init="zero", filter_init="zero"))
    s0 = c0.init(x0, 0.2, 0.1)
    np.testing.assert_allclose(s0.xi, 0.0)
    np.testing.assert_allclose(s0.z1, 0.0)


def test_first_order_plant_n1_tracks():
    # n = 1: no filter; x' = -x^3 + u + 0.2 sin(t) tracks 0.5 sin(0.5 t).
    p = ControllerParams(n=1, l1=2.0, varsigma=2.0)
    law = Law(p)
    assert law.size == 2 + p.g

    def f(t, y):
        x = y[:1]
        u, ds, _ = law.rhs(y[1:], x, 0.5 * np.sin(0.5 * t), 0.25 * np.cos(0.5 * t))
        return np.concatenate(([-(x[0] ** 3) + u + 0.2 * np.sin(t)], ds))

    y0 = np.concatenate(([1.0], law.initial_state(np.array([1.0]), 0.0, 0.25)))
    sol = solve_ivp(f, (0, 20), y0, rtol=1e-8, atol=1e-10, dense_output=True)
    t = np.linspace(10, 20, 101)
    e = sol.sol(t)[0] - 0.5 * np.sin(0.5 * t)
    assert np.max(np.abs(e)) < 1e-2
    assert abs(sol.y[0, 0] - 0.5 * np.sin(0)) > 0.9  # it started 1.0 away


@pytest.mark.parametrize("method, order", [("euler", 1), ("rk4", 4)])
def test_hold_step_convergence_order(method, order):
    # Inputs held, the controller is an autonomous ODE; away from sigma = 0
    # (filter_init="zero") it is smooth, and the sub-step error falls at the
    # method's order: ratio 2^order per halving.
    p = ControllerParams(n=2, filter_init="zero", theta_hat0=0.1)
    law = Law(p)
    x, xd, xdd = np.array([0.3, -0.2]), 0.1, 0.05
    s0 = law.initial_state(x, xd, xdd)
    ref = hold_step(law, s0, x, xd, xdd, 0.001, 1024, "rk4")
    errs = [
        np.max(np.abs(hold_step(law, s0, x, xd, xdd, 0.001, k, method) - ref)) for k in (1, 2, 4)
    ]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 0.8 * 2**order) and np.all(ratios < 1.25 * 2**order), ratios


def test_public_tier_validates_inputs():
    c = Controller(ControllerParams(n=2))
    s = c.init([0.1, 0.2], 0.0, 0.0)
    with pytest.raises(InputError, match="not finite"):
        c.evaluate(s, [np.nan, 0.2], 0.0, 0.0)
    with pytest.raises(InputError, match=r"xd = inf is not finite"):
        c.evaluate(s, [0.1, 0.2], np.inf, 0.0)
    with pytest.raises(InputError, match="expected a last axis of length n = 2"):
        c.evaluate(s, [0.1, 0.2, 0.3], 0.0, 0.0)
    with pytest.raises(InputError, match=r"h = 0 is outside \(0, inf\)"):
        c.step(s, [0.1, 0.2], 0.0, 0.0, h=0)
    with pytest.raises(InputError, match="substeps"):
        c.step(s, [0.1, 0.2], 0.0, 0.0, h=1e-3, substeps=0)
    with pytest.raises(InputError, match="method"):
        c.step(s, [0.1, 0.2], 0.0, 0.0, h=1e-3, method="rk2")
    other = Controller(ControllerParams(n=3)).init([0, 0, 0], 0, 0)
    with pytest.raises(InputError, match="needs"):
        c.evaluate(other, [0.1, 0.2], 0.0, 0.0)


def test_step_returns_new_state_and_leaves_old_one():
    c = Controller(ControllerParams(n=2))
    s = c.init([0.1, 0.2], 0.0, 0.05)
    v = s.vector.copy()
    s1 = c.step(s, [0.1, 0.2], 0.0, 0.05, h=1e-2, substeps=2)
    np.testing.assert_array_equal(s.vector, v)
    assert not np.array_equal(s1.vector, v)
    with pytest.raises(ValueError):
        s1.vector[0] = 1.0

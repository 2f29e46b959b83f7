import math

import numpy as np
import pytest
from ftcf_fmu.plants import PLANTS, Disturbance, PulledCar, TunnelDiodeCircuit, VanDerPol

from ftcf_fmu.core.reference import (
    REFERENCE_CODES,
    REFERENCE_KINDS,
    Reference,
    reference_code,
    reference_kind,
)
from ftcf_fmu.errors import ParameterError


def test_van_der_pol_by_hand():
    p = VanDerPol(disturbance=Disturbance.create(2, [0.1, 0.2], [0.1, 0.3], [0.0, 0.5]))
    t, x, u = 2.0, np.array([0.4, -0.3]), 1.5
    want = [
        -0.3 + 0.1 * math.sin(0.2),
        -0.4 + (-0.3) * (1 - 0.16) + 1.5 + 0.2 * math.sin(0.6 + 0.5),
    ]
    np.testing.assert_allclose(p.rhs(t, x, u), want, rtol=1e-14)


def test_pulled_car_by_hand():
    p = PulledCar(k0=0.33, Fd=1.1, M=2.0, disturbance=Disturbance.create(2, 0.1, 0.1))
    t, x, u = 3.0, np.array([0.2, 0.5]), 0.7
    d = 0.1 * math.sin(0.3)
    want = [0.5 + d, (-0.33 * math.exp(-0.2) * 0.2 - 1.1 * 0.5 + 0.7 + d) / 2.0]
    np.testing.assert_allclose(p.rhs(t, x, u), want, rtol=1e-14)


def test_tunnel_diode_circuit_is_the_circuit():
    # The strict-feedback form equals the circuit equations in physical variables.
    C1, L, R, C2 = 2.0, 5.0, 1.5, 3.0
    p = TunnelDiodeCircuit(C1=C1, L=L, R=R, C2=C2)
    v1, iL, v2, i_s = 0.35, 0.4, 1.2, 0.9
    x = np.array([v1, iL / C1, v2 / (L * C1)])
    u = i_s / (L * C1 * C2)
    h = TunnelDiodeCircuit.diode_current(v1)
    dv1 = (iL - h) / C1
    diL = (v2 - v1 - R * iL) / L
    dv2 = (i_s - iL) / C2
    want = [dv1, diL / C1, dv2 / (L * C1)]
    np.testing.assert_allclose(p.rhs(0.0, x, u), want, rtol=1e-13)
    # Khalil's h(v): h(0) = 0, rising, then a negative-resistance region.
    assert TunnelDiodeCircuit.diode_current(0.0) == 0.0
    assert TunnelDiodeCircuit.diode_current(0.1) > 0
    assert TunnelDiodeCircuit.diode_current(0.3) < TunnelDiodeCircuit.diode_current(0.2)


@pytest.mark.parametrize("key", sorted(PLANTS))
def test_strict_feedback_structure(key):
    # f_m depends on x_1..x_m only, and u enters the last channel only.
    plant = PLANTS[key]()
    n = plant.n
    rng = np.random.default_rng(1)
    x = rng.normal(0, 0.5, n)
    f = plant.f(x)
    for m in range(n):
        y = x.copy()
        y[m + 1 :] += rng.normal(0, 1, n - m - 1)
        assert plant.f(y)[m] == pytest.approx(f[m], abs=1e-15)
    du = plant.rhs(0.0, x, 1.0) - plant.rhs(0.0, x, 0.0)
    assert np.all(du[:-1] == 0) and du[-1] > 0


def test_third_order_plant_has_nonzero_f1_f2_f3():
    plant = TunnelDiodeCircuit()
    f = plant.f(np.array([0.3, 0.2, 0.1]))
    assert plant.n == 3 and np.all(f != 0)


@pytest.mark.parametrize("key", sorted(PLANTS))
def test_batch_rhs_equals_single(key):
    plant = PLANTS[key](disturbance=Disturbance.create(PLANTS[key].n, 0.1, 0.2, 0.3))
    rng = np.random.default_rng(2)
    X = rng.normal(0, 0.5, (6, plant.n))
    U = rng.normal(0, 1, 6)
    T = rng.uniform(0, 5, 6)
    batch = plant.rhs(T, X, U)
    for i in range(6):
        np.testing.assert_allclose(batch[i], plant.rhs(T[i], X[i], U[i]), rtol=1e-14)


def test_d_ext_adds_to_each_channel():
    plant = VanDerPol()
    x = np.array([0.1, 0.2])
    delta = plant.rhs(0.0, x, 0.0, d_ext=np.array([0.5, -0.25])) - plant.rhs(0.0, x, 0.0)
    np.testing.assert_allclose(delta, [0.5, -0.25])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: PulledCar(M=0.0), r"pulled_car parameter M = 0 is outside \(0, inf\)"),
        (lambda: PulledCar(Fd=-1.0), r"Fd = -1 is outside \[0, inf\)"),
        (lambda: PulledCar(k1=1.0), r"unknown parameter\(s\) \['k1'\]"),
        (lambda: TunnelDiodeCircuit(L=float("nan")), r"L = nan is outside"),
        (lambda: VanDerPol(mu="1"), r"mu = '1' must be a number"),
        (lambda: VanDerPol(disturbance=Disturbance.create(3)), "has 3 channels"),
        (lambda: Disturbance.create(2, [0.1, 0.2, 0.3]), "amplitude has 3 values"),
        (lambda: Disturbance.create(2, 0.1, -0.1), r"frequency\[1\] = -0.1 is outside"),
    ],
)
def test_plant_parameter_errors(make, message):
    with pytest.raises(ParameterError, match=message):
        make()


@pytest.mark.parametrize("kind", ["sine", "cosine", "constant"])
def test_reference_derivative(kind):
    ref = Reference(kind, amplitude=0.7, frequency=0.3, phase=0.4, offset=-0.2)
    t = np.linspace(0, 20, 201)
    xd, xdd = ref.evaluate(t)
    dt = 1e-6
    fd = (ref.evaluate(t + dt)[0] - ref.evaluate(t - dt)[0]) / (2 * dt)
    np.testing.assert_allclose(xdd, fd, atol=1e-8)
    for ti in (0.0, 3.3, 17.0):
        a, b = ref.scalar(ti)
        assert a == pytest.approx(float(ref.evaluate(ti)[0]), abs=1e-15)
        assert b == pytest.approx(float(ref.evaluate(ti)[1]), abs=1e-15)
    if kind == "constant":
        assert np.all(xd == -0.2)


def test_reference_errors():
    with pytest.raises(ParameterError, match="reference kind = 'square'"):
        Reference("square")
    with pytest.raises(ParameterError, match=r"frequency = -1 is outside \[0, inf\)"):
        Reference(frequency=-1.0)
    with pytest.raises(ParameterError, match="amplitude = nan"):
        Reference(amplitude=float("nan"))


def test_reference_codes_are_one_numbering_both_ways():
    """The FMUs' ``kind``: 1-based in the order of REFERENCE_KINDS, and back."""
    assert [reference_code(k) for k in REFERENCE_KINDS] == [1, 2, 3]
    assert [reference_kind(c) for c in REFERENCE_CODES.values()] == list(REFERENCE_KINDS)
    with pytest.raises(ParameterError, match="kind = 0 is not one of 1 = sine, 2 = cosine"):
        reference_kind(0)
    with pytest.raises(ParameterError, match="reference kind = 'square'"):
        reference_code("square")

"""The PID and ADRC baselines: the packages' own arithmetic behind an explicit state."""

from __future__ import annotations

import numpy as np
import pyadrc
import pytest
from simple_pid import PID

from ftcf_fmu.baselines import (
    AdrcController,
    AdrcParams,
    PidController,
    PidParams,
    adrc_from_bandwidth,
    pid_from_bandwidth,
)
from ftcf_fmu.errors import InputError, ParameterError

H = 1e-3


def _inputs(k):
    rng = np.random.default_rng(3)
    x = rng.normal(0, 0.5, (k, 2))
    t = H * np.arange(k)
    return x, 0.5 * np.sin(0.1 * t), 0.05 * np.cos(0.1 * t)


@pytest.mark.parametrize("u_max", [None, 0.7])
def test_pid_equals_simple_pid_called_in_sequence(u_max):
    p = PidParams(kp=3.0, ki=2.0, kd=0.4, u_max=u_max)
    c = PidController(p)
    lim = (None, None) if u_max is None else (-u_max, u_max)
    ref = PID(3.0, 2.0, 0.4, sample_time=None, output_limits=lim, differential_on_measurement=False)
    x, xd, xdd = _inputs(200)
    s = c.init(x[0], xd[0], xdd[0], H)
    for k in range(200):
        u, aux = c.output(s, x[k], xd[k], xdd[k], H)
        again, _ = c.output(s, x[k], xd[k], xdd[k], H)  # no side effect on the state
        ref.setpoint = xd[k]
        assert u == again == ref(x[k, 0], dt=H)
        s = c.update(s, x[k], xd[k], xdd[k], H, aux)
    if u_max is not None:
        assert abs(u) <= u_max


def test_adrc_equals_pyadrc_called_in_sequence():
    p = AdrcParams(b0=1.3, w_cl=4.0, k_eso=6.0, feedforward=False)
    c = AdrcController(p)
    ref = pyadrc.StateSpace(order=2, delta=H, b0=1.3, w_cl=4.0, k_eso=6.0)
    x, xd, xdd = _inputs(200)
    s = c.init(x[0], xd[0], xdd[0], H)
    ref.xhat = np.array([[x[0, 0]], [0.0], [0.0]])
    u_prev = 0.0
    for k in range(200):
        u, aux = c.output(s, x[k], xd[k], xdd[k], H)
        u_ref = ref(x[k, 0], u_prev, xd[k])
        assert u == pytest.approx(u_ref, rel=1e-14, abs=1e-14)
        u_prev = u_ref
        s = c.update(s, x[k], xd[k], xdd[k], H, aux)


def test_adrc_feedforward_adds_the_velocity_term():
    x, xd, xdd = np.array([0.0, 0.0]), 0.0, 1.0
    with_ff = AdrcController(AdrcParams(1.0, 5.0))
    without = AdrcController(AdrcParams(1.0, 5.0, feedforward=False))
    s1 = with_ff.init(x, xd, xdd, H)
    s0 = without.init(x, xd, xdd, H)
    u1, _ = with_ff.output(s1, x, xd, xdd, H)
    u0, _ = without.output(s0, x, xd, xdd, H)
    # Kp = w^2, Kd = 2 w: r = xd + (Kd/Kp) xd_dot adds Kp/b0 * (Kd/Kp) = Kd/b0 = 10.
    assert u1 - u0 == pytest.approx(10.0, rel=1e-12)


@pytest.mark.parametrize("w, b", [(1.0, 1.0), (8.0, 0.5), (0.3, 2.0)])
def test_pid_from_bandwidth_places_a_triple_pole(w, b):
    p = pid_from_bandwidth(w, b)
    roots = np.roots([1.0, b * p.kd, b * p.kp, b * p.ki])
    np.testing.assert_allclose(roots, -w, atol=2e-4 * w)  # a triple root: 1e-5 relative


def test_adrc_from_bandwidth():
    p = adrc_from_bandwidth(7.0, 0.5)
    assert (p.b0, p.w_cl, p.k_eso) == (0.5, 7.0, 5.0)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: PidParams(kp=-1.0, ki=0.0, kd=0.0), "kp = -1 is outside [0, inf)"),
        (lambda: PidParams(kp=1.0, ki=float("nan"), kd=0.0), "ki = nan is outside [0, inf)"),
        (lambda: PidParams(1.0, 0.0, 0.0, u_max=0.0), "u_max = 0 is outside (0, inf)"),
        (lambda: AdrcParams(b0=0.0, w_cl=1.0), "b0 = 0 is outside (0, inf)"),
        (lambda: AdrcParams(b0=1.0, w_cl="fast"), "w_cl = 'fast' must be a number"),
        (lambda: pid_from_bandwidth(-2.0, 1.0), "bandwidth = -2 is outside (0, inf)"),
        (lambda: AdrcController(AdrcParams(1.0, 1.0), n=3), "order n = 2, got n = 3"),
    ],
)
def test_bad_parameters_name_the_value_and_the_range(make, message):
    with pytest.raises(ParameterError) as exc:
        make()
    assert message in str(exc.value)


def test_adrc_refuses_another_step_than_its_own():
    c = AdrcController(AdrcParams(1.0, 2.0))
    s = c.init([0.1, 0.0], 0.0, 0.0, 1e-3)
    with pytest.raises(InputError, match="differs from the step 0.001"):
        c.output(s, [0.1, 0.0], 0.0, 0.0, 2e-3)

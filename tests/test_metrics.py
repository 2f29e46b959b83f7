"""The comparison metrics against values computed by hand on simple signals."""

import math

import numpy as np
import pytest

from ftcf_fmu import metrics as M

T = np.linspace(0.0, 2.0, 2001)  # h = 1 ms


def test_constant_error():
    e = np.full_like(T, -0.5)
    assert M.iae(T, e) == pytest.approx(1.0)  # 0.5 * 2
    assert M.ise(T, e) == pytest.approx(0.5)  # 0.25 * 2
    assert M.itae(T, e) == pytest.approx(1.0)  # 0.5 * 2^2 / 2
    assert M.rms(T, e) == pytest.approx(0.5)
    assert M.max_abs_after(T, e, 1.5) == 0.5
    assert M.settling_time(T, e, 0.6) == 0.0
    assert M.settling_time(T, e, 0.4) == math.inf


def test_ramp_error():
    e = 1.0 - T  # from 1 to -1: trapezoid is exact for a linear signal piece by piece
    assert M.iae(T, e) == pytest.approx(1.0, abs=1e-6)  # two triangles of area 1/2
    assert M.ise(T, e) == pytest.approx(2.0 / 3.0, abs=1e-6)  # int (1-t)^2 dt over [0, 2]
    # int t |1 - t| dt = 1/6 + 5/6 = 1
    assert M.itae(T, e) == pytest.approx(1.0, abs=1e-6)
    assert M.rms(T, e) == pytest.approx(math.sqrt(1.0 / 3.0), abs=1e-6)


def test_settling_time_of_a_decay():
    e = np.exp(-2.0 * T)
    # |e| < 0.1 from t = ln(10)/2 = 1.1513 on: the first sample after the last one outside
    ts = M.settling_time(T, e, 0.1)
    assert ts == pytest.approx(math.log(10) / 2, abs=1e-3)
    assert abs(e[np.searchsorted(T, ts)]) < 0.1
    assert abs(e[np.searchsorted(T, ts) - 1]) >= 0.1
    assert M.settling_time(T, e, 10.0) == 0.0
    assert M.settling_time(T, np.ones_like(T), 0.5) == math.inf


def test_control_metrics():
    u = np.where(T < 1.0, 2.0, -1.0)  # one jump of 3
    assert M.chattering(T, u) == pytest.approx(1.5)  # 3 over 2 s
    assert M.peak(u) == 2.0
    assert M.total_variation(u) == pytest.approx(3.0)
    # int u^2 = 4 * 1 + 1 * 1 = 5, the trapezoid smears the jump over one step of 1 ms
    assert M.energy(T, u) == pytest.approx(5.0, abs=5e-3)
    s = np.sin(2 * np.pi * T)  # two periods: total variation 8, energy 1
    assert M.total_variation(s) == pytest.approx(8.0, rel=1e-5)
    assert M.energy(T, s) == pytest.approx(1.0, rel=1e-6)


def test_tracking_metrics_bundle():
    e = np.exp(-2.0 * T)
    u = np.cos(T)
    m = M.tracking_metrics(T, e, u, band=0.1, window=0.5)
    assert m["iae"] == pytest.approx((1 - math.exp(-4)) / 2, rel=1e-6)
    assert m["max_abs_error_final_window"] == pytest.approx(math.exp(-3.0))
    assert m["peak_u"] == 1.0
    assert set(m) == {
        "iae",
        "ise",
        "itae",
        "rms",
        "max_abs_error_final_window",
        "settling_time",
        "peak_u",
        "energy_u",
        "total_variation_u",
        "chattering_u",
    }
    assert m["chattering_u"] == pytest.approx(m["total_variation_u"] / (T[-1] - T[0]))

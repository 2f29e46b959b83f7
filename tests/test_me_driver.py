"""The ME engine's compiled driver (``c/me_driver.c``) on three fake Model Exchange
"FMUs" made of ctypes callbacks: step for step solve_ivp's RK45 on a smooth loop, and
every way it stops (an FMI error, a non-finite state, an event it cannot locate)."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftcf_fmu.fmu.native.compiled import ME_CALLS, me_driver

pytestmark = pytest.mark.skipif(me_driver() is None, reason="no C compiler")

_C, _D, _U, _S = ctypes.c_void_p, ctypes.c_double, ctypes.c_uint, ctypes.c_size_t
_PD, _PU, _PI = ctypes.POINTER(_D), ctypes.POINTER(_U), ctypes.POINTER(ctypes.c_int)
SET_TIME = ctypes.CFUNCTYPE(ctypes.c_int, _C, _D)
VECTOR = ctypes.CFUNCTYPE(ctypes.c_int, _C, _PD, _S)
REAL = ctypes.CFUNCTYPE(ctypes.c_int, _C, _PU, _S, _PD)
COMPLETED = ctypes.CFUNCTYPE(ctypes.c_int, _C, ctypes.c_int, _PI, _PI)
# FMI 3.0's: fmi3Get/SetFloat64 take the number of values, the step's flags are bools
_PB = ctypes.POINTER(ctypes.c_bool)
REAL3 = ctypes.CFUNCTYPE(ctypes.c_int, _C, _PU, _S, _PD, _S)
COMPLETED3 = ctypes.CFUNCTYPE(ctypes.c_int, _C, ctypes.c_bool, _PB, _PB)

K, KI = 3.0, 0.5  # the fake controller's gains


class Fake:
    """One fake FMU: time, states, real variables by value reference, and its equations
    ``outputs(self)`` (sets variables from t, x and inputs) and ``derivatives(self)``."""

    def __init__(
        self, nx, outputs, derivatives=None, *, z=None, enter_at=None, fail=None, fmi3=False
    ):
        self.t, self.x, self.v = 0.0, [0.0] * nx, {}
        self.outputs, self.derivatives, self.z = outputs, derivatives, z
        self.enter_at, self.fail, self.completed, self.fmi3 = enter_at, fail, 0, fmi3
        self.fns = {
            "fmi2SetTime": SET_TIME(self._set_time),
            "fmi2SetContinuousStates": VECTOR(self._set_states),
            "fmi2GetDerivatives": VECTOR(self._get_derivatives),
            "fmi2GetEventIndicators": VECTOR(self._get_z),
            "fmi2GetReal": REAL(self._get_real),
            "fmi2SetReal": REAL(self._set_real),
            "fmi2CompletedIntegratorStep": COMPLETED(self._completed),
        }
        if fmi3:
            self.fns["fmi2GetReal"] = REAL3(self._get_float64)
            self.fns["fmi2SetReal"] = REAL3(self._set_float64)
            self.fns["fmi2CompletedIntegratorStep"] = COMPLETED3(self._completed)

    def _set_time(self, c, t):
        self.t = t
        return 0

    def _set_states(self, c, x, nx):
        self.x = [x[i] for i in range(nx)]
        return 0

    def _get_derivatives(self, c, dx, nx):
        if self.fail is not None and self.t >= self.fail:
            return 3  # fmi2Error
        for i, v in enumerate(self.derivatives(self)):
            dx[i] = v
        return 0

    def _get_z(self, c, z, nz):
        z[0] = self.z(self)
        return 0

    def _get_real(self, c, vr, nvr, value):
        self.outputs(self)
        for i in range(nvr):
            value[i] = self.v[vr[i]]
        return 0

    def _set_real(self, c, vr, nvr, value):
        for i in range(nvr):
            self.v[vr[i]] = value[i]
        return 0

    def _get_float64(self, c, vr, nvr, value, n_values):
        assert n_values == nvr  # scalars
        return self._get_real(c, vr, nvr, value)

    def _set_float64(self, c, vr, nvr, value, n_values):
        assert n_values == nvr
        return self._set_real(c, vr, nvr, value)

    def _completed(self, c, no_set, enter, terminate):
        self.completed += 1
        enter[0] = int(self.enter_at is not None and self.t >= self.enter_at)
        terminate[0] = 0
        return 0


def ref_outputs(m):
    m.v[0], m.v[1] = math.sin(m.t), math.cos(m.t)


def ctrl_outputs(m):  # inputs: 10 x, 11 xd, 12 xd_dot; outputs 20 u, 21 e
    e = m.v[10] - m.v[11]
    m.v[20] = -K * e + m.v[12] - KI * m.x[0]
    m.v[21] = e


def plant_outputs(m):  # output 0 x, input 1 u
    m.v[0] = m.x[0]


def loop(**plant_kw):
    ref = Fake(0, ref_outputs)
    ctrl = Fake(1, ctrl_outputs, lambda m: [m.v[10] - m.v[11]])
    plant = Fake(1, plant_outputs, lambda m: [-(m.x[0] ** 3) + m.v[1]], **plant_kw)
    return ref, ctrl, plant


def python_rhs(t, y):
    """The same closed loop written out: x' = -x^3 + u, z' = x - sin t."""
    x, z = y
    e = x - math.sin(t)
    u = -K * e + math.cos(t) - KI * z
    return [-(x**3) + u, e]


VRS = {"ref": [0, 1], "px": [0], "cin": [10, 11, 12], "u": [20], "pu": [1], "sig": [20, 21]}
T = 0.01 * np.arange(501)
Y0 = np.array([0.8, 0.0])


def run(models, *, hook=False, nz=0, u_max=None, rtol=1e-6, t=T):
    return me_driver().run(
        [(None, m.fns, len(m.x), m.fmi3) for m in models],
        vrs=VRS,
        n=1,
        u_max=u_max,
        hook=hook,
        needs_completed=hook,
        nz=nz,
        rtol=rtol,
        atol=np.full(2, 1e-9),
        t=t,
        y0=Y0,
    )


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-9])
def test_the_driver_is_solve_ivps_rk45_step_for_step(rtol):
    R, info = run(loop(), rtol=rtol)
    assert info["code"] == 0
    sol = solve_ivp(
        python_rhs, (T[0], T[-1]), Y0, method="RK45", t_eval=T, rtol=rtol, atol=np.full(2, 1e-9)
    )
    # The same steps (the same number of evaluations) and the same samples to rounding:
    # a smooth loop does not amplify it.
    assert info["rhs"] == sol.nfev
    np.testing.assert_allclose(R[:, 1], sol.y[0], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(R[:, 0], T)
    np.testing.assert_allclose(R[:, 2], np.sin(T), rtol=0, atol=1e-15)  # xd
    np.testing.assert_allclose(R[:, 3], np.cos(T), rtol=0, atol=1e-15)  # xd_dot
    u = -K * (sol.y[0] - np.sin(T)) + np.cos(T) - KI * sol.y[1]
    np.testing.assert_allclose(R[:, 4], u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R[:, 5], sol.y[0] - np.sin(T), rtol=0, atol=1e-13)  # e


def test_one_sample_is_the_initial_state_with_no_step():
    R, info = run(loop(), t=np.array([0.0]))
    assert info["code"] == 0 and info["steps"] == 0 and R.shape == (1, 6)
    assert R[0, 1] == Y0[0] and R[0, 2] == 0.0 and R[0, 3] == 1.0  # x, sin 0, cos 0


def test_the_loops_limit_clips_what_the_plant_gets():
    R, info = run(loop(), u_max=0.5)
    assert info["code"] == 0 and np.max(np.abs(R[:, 4])) == 0.5
    free, _ = run(loop())
    assert np.max(np.abs(free[:, 4])) > 1.0


def test_a_users_plant_gets_a_completed_step_after_each_accepted_one():
    models = loop(z=lambda m: m.x[0] + 10.0)  # an indicator that never changes sign
    R, info = run(models, hook=True, nz=1)
    assert info["code"] == 0
    assert models[2].completed == info["steps"] + 1  # and one at t0, as solve_ivp's hook


def test_a_users_fmi3_plant_gets_its_own_calls_with_the_same_result():
    # An FMI 3.0 plant: fmi3Get/SetFloat64 (with the number of values) and
    # fmi3CompletedIntegratorStep (bool flags) through the same driver, the same numbers.
    two = loop(z=lambda m: m.x[0] + 10.0)
    three = loop(z=lambda m: m.x[0] + 10.0, fmi3=True)
    a, ia = run(two, hook=True, nz=1)
    b, ib = run(three, hook=True, nz=1)
    assert ia["code"] == ib["code"] == 0 and three[2].completed == ib["steps"] + 1
    np.testing.assert_array_equal(a, b)
    R, info = run(loop(enter_at=1.0, fmi3=True), hook=True)
    assert R is None and info["code"] == 4 and 1.0 < info["t"] < 1.5


@pytest.mark.parametrize(
    "kw, code, index, t_min, t_max",
    [
        ({"z": lambda m: m.x[0] - 0.5}, 5, 0, 0.0, 5.0),  # x falls through 0.5
        ({"enter_at": 1.0}, 4, 0, 1.0, 1.5),
    ],
)
def test_an_event_it_cannot_locate_stops_the_run_with_its_time(kw, code, index, t_min, t_max):
    models = loop(**kw)
    R, info = run(models, hook=True, nz=1 if "z" in kw else 0)
    assert R is None and info["code"] == code and info["index"] == index
    assert t_min < info["t"] < t_max


def test_an_fmi_error_names_the_model_the_call_and_the_status():
    R, info = run(loop(fail=2.0))
    assert R is None and info["code"] == 1 and info["index"] == 3
    assert info["model"] == 2 and ME_CALLS[info["call"]] == "fmi2GetDerivatives"
    assert 2.0 <= info["t"] < 2.5


def test_a_non_finite_state_stops_the_run():
    ref, ctrl, plant = loop()
    plant.derivatives = lambda m: [m.x[0] ** 2 * 50.0]  # blows up in finite time
    R, info = run((ref, ctrl, plant))
    assert R is None and info["code"] in (2, 3) and 0.0 < info["t"] < 1.0

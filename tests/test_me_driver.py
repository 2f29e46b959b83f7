"""The ME engine's compiled driver (``c/me_driver.c``: SUNDIALS CVODE over the FMUs'
function pointers) on three fake Model Exchange "FMUs" made of ctypes callbacks: it
converges to the loop's solution with its tolerance, locates a state event where the
solution crosses, ends a piece at a time event and where the plant asks for one, and
every way it stops (an FMI error, a non-finite state, termination)."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftcf_fmu.engines.kernel import wiring_plan
from ftcf_fmu.engines.me_driver import CODE_EVENT, ME_CALLS, me_driver

pytestmark = pytest.mark.needs("cc", lambda: me_driver() is not None, "no C compiler")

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


#: The fakes' value references of the closed loop's wiring (core/loop.py), and the
#: controller's recorded outputs (u first)
VRS = {
    ("plant", "x"): [0],
    ("plant", "u"): [1],
    ("reference", "xd"): [0],
    ("reference", "xd_dot"): [1],
    ("controller", "x"): [10],
    ("controller", "xd"): [11],
    ("controller", "xd_dot"): [12],
    ("controller", "u"): [20],
}
SIG = [20, 21]
T = 0.01 * np.arange(501)
Y0 = np.array([0.8, 0.0])


def run(models, *, hook=False, nz=0, u_max=None, rtol=1e-6, t=T, t_stop=None, on_event=None):
    return me_driver().run(
        [(None, m.fns, len(m.x), m.fmi3) for m in models],
        wiring=wiring_plan(VRS, u_max=u_max),
        vr_sig=SIG,
        n=1,
        needs_completed=hook,
        nz=nz,
        rtol=rtol,
        atol=np.full(2, 1e-9),
        t=t,
        y0=Y0,
        t_stop=t_stop,
        on_event=on_event,
    )


def reference(t_eval=T, **kw):
    """The loop's solution to 1e-12 (DOP853 on the loop written out)."""
    return solve_ivp(
        python_rhs, (0.0, 5.0), Y0, method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-14, **kw
    )


def test_cvode_converges_to_the_loops_solution_with_its_tolerance():
    ref = reference()
    errors = []
    for rtol in (1e-4, 1e-6, 1e-8):
        R, info = run(loop(), rtol=rtol)
        assert info["code"] == 0 and info["steps"] > 0 and info["rhs"] >= info["steps"]
        errors.append(np.max(np.abs(R[:, 1] - ref.y[0])))
        np.testing.assert_array_equal(R[:, 0], T)
        np.testing.assert_allclose(R[:, 2], np.sin(T), rtol=0, atol=1e-15)  # xd, exact
        np.testing.assert_allclose(R[:, 3], np.cos(T), rtol=0, atol=1e-15)  # xd_dot
        # the records read the FMUs set to CVODE's interpolant: e is the loop's there
        np.testing.assert_allclose(R[:, 5], R[:, 1] - np.sin(T), rtol=0, atol=1e-15)
    assert errors[0] < 1e-3 and errors[1] < 1e-5 and errors[2] < 1e-7
    assert errors[0] > errors[1] > errors[2]  # the error follows the tolerance


def test_one_sample_is_the_initial_state_with_no_step():
    R, info = run(loop(), t=np.array([0.0]))
    assert info["code"] == 0 and info["steps"] == 0 and R.shape == (1, 6)
    assert R[0, 1] == Y0[0] and R[0, 2] == 0.0 and R[0, 3] == 1.0  # x, sin 0, cos 0


def test_the_loops_limit_clips_what_the_plant_gets():
    R, info = run(loop(), u_max=0.5)
    assert info["code"] == 0 and np.max(np.abs(R[:, 4])) == 0.5
    free, _ = run(loop())
    assert np.max(np.abs(free[:, 4])) > 1.0


def test_a_users_plant_gets_a_completed_step_after_each_step():
    models = loop()
    R, info = run(models, hook=True)
    assert info["code"] == 0 and info["steps"] > 10
    assert models[2].completed == info["steps"]


def test_a_users_fmi3_plant_gets_its_own_calls_with_the_same_result():
    # An FMI 3.0 plant: fmi3Get/SetFloat64 (with the number of values) and
    # fmi3CompletedIntegratorStep (bool flags) through the same driver, the same numbers.
    two, three = loop(), loop(fmi3=True)
    a, ia = run(two, hook=True)
    b, ib = run(three, hook=True)
    assert ia["code"] == ib["code"] == 0 and three[2].completed == ib["steps"]
    np.testing.assert_array_equal(a, b)


def crossings(level: float) -> np.ndarray:
    """Where the loop's x crosses ``level`` (DOP853's event location, to 1e-12)."""

    def z(t, y):
        return y[0] - level

    return reference(t_eval=None, events=z).t_events[0]


def test_a_state_event_is_located_where_the_solution_crosses():
    # The plant's indicator x - 0.7: CVODE's root finding ends a piece at each zero and
    # the handler gets the time and the state there; an event that changes nothing
    # leaves the solution as it was.
    seen = []

    def on_event(info, y):
        assert info["code"] == CODE_EVENT and info["index"] == 0
        seen.append((info["t"], y[0]))
        return y, math.inf

    models = loop(z=lambda m: m.x[0] - 0.7)  # x falls through 0.7, rises, falls
    R, info = run(models, nz=1, rtol=1e-9, on_event=on_event)
    exact = crossings(0.7)
    assert info["code"] == 0 and info["events"] == len(exact) == len(seen) == 3
    np.testing.assert_allclose([s[0] for s in seen], exact, rtol=0, atol=1e-7)
    np.testing.assert_allclose([s[1] for s in seen], 0.7, rtol=0, atol=1e-7)
    np.testing.assert_allclose(R[:, 1], reference().y[0], rtol=0, atol=1e-6)


def test_an_event_changes_the_state_the_next_piece_starts_from():
    # At the first crossing the handler halves x (a plant's reinit): the run goes on
    # from there, and after the event the record is the loop's solution from that state.
    t_e = crossings(0.5)[0]
    models = loop(z=lambda m: m.x[0] - 0.5 if m.armed else 1.0)
    models[2].armed = True  # a discrete state of the plant: the event disarms it

    def on_event(info, y):
        models[2].armed = False
        y[0] *= 0.5
        return y, math.inf

    R, info = run(models, nz=1, rtol=1e-9, on_event=on_event)
    assert info["code"] == 0 and info["events"] == 1
    after = T > t_e
    y_e = reference(t_eval=[t_e]).y[:, 0] * [0.5, 1.0]
    rest = solve_ivp(
        python_rhs, (t_e, 5.0), y_e, method="DOP853", t_eval=T[after], rtol=1e-12, atol=1e-14
    )
    np.testing.assert_allclose(R[after, 1], rest.y[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(R[~after, 1], reference().y[0][~after], rtol=0, atol=1e-6)


def test_a_time_event_ends_a_piece_at_its_time_and_the_plant_may_ask_for_one():
    seen = []

    def on_event(info, y):
        seen.append((info["index"], info["t"]))
        return y, (2.0 if len(seen) == 1 else math.inf)

    R, info = run(loop(), t_stop=1.25, on_event=on_event)
    assert info["code"] == 0 and seen == [(2, 1.25), (2, 2.0)]  # exactly at its time
    free, _ = run(loop())
    np.testing.assert_allclose(R[:, 1], free[:, 1], rtol=0, atol=1e-5)
    asked = []
    R, info = run(
        loop(enter_at=1.0, fmi3=True),
        hook=True,
        t=T[T <= 1.1],  # (to 5 s: 125,840 pieces, 15 s)
        on_event=lambda info, y: asked.append(info) or (y, math.inf),
    )
    # the fake asks after every step from t = 1: the first one after 1.0 ends a piece
    assert info["code"] == 0 and asked[0]["index"] == 1 and 1.0 <= asked[0]["t"] < 1.1
    assert R.shape[0] == np.count_nonzero(T <= 1.1) and np.all(np.isfinite(R))


def test_without_a_handler_an_event_ends_the_run_with_its_time():
    R, info = run(loop(z=lambda m: m.x[0] - 0.5), nz=1, rtol=1e-9)
    assert R is None and info["code"] == CODE_EVENT and info["index"] == 0
    assert abs(info["t"] - crossings(0.5)[0]) < 1e-7


def test_an_fmi_error_names_the_model_the_call_and_the_status():
    R, info = run(loop(fail=2.0))
    assert R is None and info["code"] == 1 and info["index"] == 3
    assert info["model"] == 2 and ME_CALLS[info["call"]] == "fmi2GetDerivatives"
    assert 2.0 <= info["t"] < 2.5


def test_a_plant_that_asks_to_terminate_stops_the_run():
    ref, ctrl, plant = loop(enter_at=1.0)
    plant._completed = lambda c, no_set, enter, terminate: (
        terminate.__setitem__(0, int(plant.t >= 1.0)) or enter.__setitem__(0, 0) or 0
    )
    plant.fns["fmi2CompletedIntegratorStep"] = COMPLETED(plant._completed)
    R, info = run((ref, ctrl, plant), hook=True)
    assert R is None and info["code"] == 4 and 1.0 <= info["t"] < 1.5


def test_a_non_finite_state_stops_the_run():
    ref, ctrl, plant = loop()
    plant.derivatives = lambda m: [m.x[0] ** 2 * 50.0]  # blows up in finite time
    R, info = run((ref, ctrl, plant))
    assert R is None and info["code"] in (2, 3) and 0.0 < info["t"] < 1.0


def test_sundials_is_fmpy_s_libraries_loaded_without_fmpy_or_through_it_where_not_found(
    monkeypatch,
):
    """``_sundials`` loads fmpy's own five libraries from fmpy's folder (the same files
    ``fmpy.sundials`` loads), and where that folder has no libraries for this platform it
    takes ``fmpy.sundials``' objects instead."""
    import platform
    from pathlib import Path

    from fmpy.sundials import libraries as lib

    from ftcf_fmu.engines import me_driver as md

    names = ("sundials_core", "sundials_nvecserial", "sundials_sunmatrixdense")
    names += ("sundials_sunlinsoldense", "sundials_cvode")
    direct = md._sundials()
    assert [Path(d._name).resolve() for d in direct] == [
        Path(getattr(lib, k)._name).resolve() for k in names
    ]
    assert all(d is not getattr(lib, k) for d, k in zip(direct, names, strict=True))
    assert hasattr(direct[4], "CVodeCreate") and hasattr(direct[0], "SUNContext_Create")
    assert hasattr(direct[2], "SUNDenseMatrix") and hasattr(direct[3], "SUNLinSol_Dense")
    monkeypatch.setattr(platform, "machine", lambda: "no-such-arch")
    assert md._sundials() == tuple(getattr(lib, k) for k in names)

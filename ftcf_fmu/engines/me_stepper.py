"""A Model Exchange plant FMU's integration between communication points in C
(``ftcf_fmu/engines/c/me_stepper.c``): the binding :class:`~ftcf_fmu.engines.me_slave.MESlave`
steps through, and whose functions the compiled loops call as a co-simulation FMU's
(:attr:`CStepper.functions`: component, get, set, doStep, all with FMI 2.0's
signatures). Built on first use like the engines' other C; None where it cannot be
(no compiler, ``FTCF_NO_COMPILED=1``, fmpy's SUNDIALS not loadable for CVODE): then
:class:`MESlave` integrates in Python, the same calls in the same order."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ftcf_fmu.compiled.cache import _compile_shared, _loaded
from ftcf_fmu.engines.me_model import FMI3_NAMES, MAX_EVENT_ITERATIONS

__all__ = ["CStepper", "c_stepper"]

_vp, _PD = ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)

#: ``me_stepper.c``'s ``call`` codes, by FMI 2.0's names
STEPPER_CALLS = (
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2CompletedIntegratorStep",
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
)


def _struct():
    from ftcf_fmu.engines.me_driver import _MEModel  # deferred: 9 ms at start-up

    class Stepper(ctypes.Structure):  # c/me_stepper.c's ftcf_me_stepper
        _fields_ = [
            ("m", _MEModel),
            ("get_states", _vp),
            ("enter_event", _vp),
            ("update", _vp),
            ("enter_ct", _vp),
            ("nz", ctypes.c_int),
            ("needs_completed", ctypes.c_int),
            ("rk4", ctypes.c_int),
            ("substeps", ctypes.c_int),
            ("max_iterations", ctypes.c_int),
            ("rtol", ctypes.c_double),
            ("atol", ctypes.c_double),
            ("cv", _vp),
            ("x", _PD),
            ("work", _PD),
            ("time", ctypes.c_double),
            ("next_event", ctypes.c_double),
            ("last_event", ctypes.c_double),
            ("has_next", ctypes.c_int),
            ("events", ctypes.c_long),
            ("ctx", _vp),
            ("mem", _vp),
            ("A", _vp),
            ("LS", _vp),
            ("xv", _vp),
            ("av", _vp),
            ("reason", ctypes.c_int),
            ("call", ctypes.c_int),
            ("status", ctypes.c_int),
            ("flag", ctypes.c_int),
            ("t_fail", ctypes.c_double),
        ]

    return Stepper


class _Library:
    def __init__(self, library: Path) -> None:
        lib = self._lib = ctypes.CDLL(str(library))
        self.Stepper = _struct()
        self.work = lib.ftcf_me_stepper_work
        self.work.restype, self.work.argtypes = ctypes.c_size_t, [ctypes.c_int] * 2
        for name in ("init", "sync", "free"):
            setattr(self, name, getattr(lib, f"ftcf_me_stepper_{name}"))
        self.init.argtypes = [_vp]
        self.sync.argtypes = [_vp, ctypes.c_double]
        self.free.argtypes, self.free.restype = [_vp], None
        self.do_step = lib.ftcf_me_do_step
        self.do_step.argtypes = [_vp, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        self.address = {
            k: ctypes.cast(getattr(lib, f"ftcf_me_{k}"), _vp).value
            for k in ("get_real", "set_real", "do_step")
        }


def _build(out_dir: Path) -> Path:
    """me_stepper.c with the RK4 step generated from ``core/loop.py`` beside it."""
    from ftcf_fmu.compiled.codegen import (  # deferred: loads casadi (19 ms)
        generate_c,
        rk4_parts_function,
    )

    src = Path(__file__).parent / "c" / "me_stepper.c"
    parts = generate_c([rk4_parts_function("ftcf_me")], Path(out_dir) / "ftcf_me_rk4.c")
    lib = Path(out_dir) / "libftcf_me_stepper.so"
    return _compile_shared([src, parts], lib, "-ffp-contract=off", "-w")


class CStepper:
    """``me_stepper.c``'s stepper over one :class:`~ftcf_fmu.engines.me_model._Model` in
    continuous-time mode at ``t``, its next time event ``next_event`` (None: none)."""

    def __init__(self, lib: _Library, model, integrator, t: float, next_event) -> None:
        from ftcf_fmu.engines.me_driver import cv_api, me_model  # deferred: 9 ms at start-up

        self._lib, self.model = lib, model
        fns, nx = model._fns, int(model.nx)
        nz = int(model.md.numberOfEventIndicators or 0)
        comp = model.fmu.component
        comp = comp.value if isinstance(comp, ctypes.c_void_p) else comp
        m = me_model(comp, fns, nx, model.fmi3)

        def addr(name):
            return ctypes.cast(fns[name], _vp).value if name in fns else None

        self.x = np.zeros(nx)
        self._work = np.zeros(lib.work(nx, nz))
        rk4 = integrator.method == "rk4"
        self._cv = None if rk4 else cv_api()
        ex = getattr(model.md, "modelExchange", None)
        s = self.s = lib.Stepper(
            m,
            addr("fmi2GetContinuousStates"),
            addr("fmi2EnterEventMode"),
            addr("fmi2NewDiscreteStates"),
            addr("fmi2EnterContinuousTimeMode"),
            nz,
            int(bool(getattr(ex, "needsCompletedIntegratorStep", True))),
            int(rk4),
            int(integrator.substeps),
            MAX_EVENT_ITERATIONS,
            float(integrator.rtol),
            float(integrator.atol),
            None if rk4 else ctypes.addressof(self._cv),
            self.x.ctypes.data_as(_PD),
            self._work.ctypes.data_as(_PD),
        )
        s.time = float(t)
        s.has_next, s.next_event = int(next_event is not None), float(next_event or 0.0)
        self.ref = ctypes.addressof(s)
        self.status = lib.init(self.ref)

    @property
    def functions(self) -> tuple[int, int, int, int, int]:
        """``(component, get, set, doStep, fmi3)`` as the compiled loops take a
        co-simulation FMU's: this stepper, with FMI 2.0's signatures."""
        a = self._lib.address
        return (self.ref, a["get_real"], a["set_real"], a["do_step"], 0)

    def do_step(self, t: float, h: float) -> int:
        return self._lib.do_step(self.ref, t, h, 1)

    def sync(self, t: float) -> int:
        return self._lib.sync(self.ref, t)

    def failure(self, name: str) -> str:
        """The last failure's message: the FMU, the call and the time."""
        s, md = self.s, self.model.md
        t, model = s.t_fail, md.modelName
        if s.reason == 1:
            call = STEPPER_CALLS[s.call]
            call = FMI3_NAMES.get(call, call) if self.model.fmi3 else call
            return (
                f"{name}: {call} returned status {s.status} at t = {t:g}: "
                f"{self.model.last_message()}"
            )
        completed = (
            "fmi3CompletedIntegratorStep" if self.model.fmi3 else "fmi2CompletedIntegratorStep"
        )
        return {
            2: f"{name}: the states became non-finite at t = {t:g}",
            3: f"{name}: CVODE failed at t = {t:g} (flag {s.flag})",
            4: f"{name}: {model} asked to terminate at t = {t:g} ({completed})",
            5: f"{name}: {model} asked to terminate at t = {t:g} (event iteration)",
            6: (
                f"{name}: the event iteration of {model} did not converge at t = {t:g}: it "
                f"still asked for another discrete-state update after "
                f"{MAX_EVENT_ITERATIONS} updates"
            ),
            7: (
                f"{name}: {model} keeps asking for a time event at t = {t:g} "
                f"(nextEventTime = {s.next_event:g})"
            ),
        }.get(s.reason, f"{name}: the step failed at t = {t:g}")

    def close(self) -> None:
        if self.ref:
            self._lib.free(self.ref)
            self.ref = 0


def c_stepper(model, integrator, t: float, next_event) -> CStepper | None:
    """The C stepper of ``model`` (None where it cannot be built or set up here: the
    Python integration runs)."""

    if not model.nx:  # no continuous state (CVODE's dummy): the Python integration
        return None
    lib = _loaded("ftcf_me_stepper", _build, _Library)
    if lib is None:
        return None
    try:
        stepper = CStepper(lib, model, integrator, t, next_event)
    except OSError:  # fmpy's SUNDIALS cannot be loaded here
        return None
    if stepper.status:
        stepper.close()
        return None
    return stepper

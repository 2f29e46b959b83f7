"""A Model Exchange plant FMU stepped as a co-simulation FMU: the integrator between
communication points.

The co-simulation master, the sampled engine and the probe step a plant FMU with
``doStep``; a plant exported by a modelling tool (Modelica tools, CasADi's
``DaeBuilder.export_fmu``, which writes FMI 3.0 Model Exchange only) often has no
co-simulation interface. :class:`MESlave` gives such an FMU (FMI 2.0 or 3.0) the
``FMU2Slave`` methods the engines call, and integrates it over each ``doStep(t, h)``
with its inputs held (they are set at the communication point, as a co-simulation
FMU's are). The FMU's own functions do the work (``fmi2SetTime``,
``fmi2SetContinuousStates``, ``fmi2GetDerivatives``, ``fmi2GetEventIndicators``:
:class:`ftcf_fmu.engines.me_model._Model`, the ME engine's wrapper); what this
module adds is how time advances (:class:`Integrator`). Where a C compiler is, the
integration runs in C (:mod:`ftcf_fmu.engines.me_stepper`, ``c/me_stepper.c``: the
calls below, in the same order, so the same numbers bit for bit), and the compiled
loops call it as a co-simulation FMU's doStep; the Python below is its rendering for a
machine without one (``compiled=False``, ``FTCF_NO_COMPILED=1``):

``"cvode"`` (default)
    SUNDIALS CVODE (BDF, Newton with a dense Jacobian by differences), the one fmpy
    ships (:class:`fmpy.sundials.CVodeSolver`), re-initialised at every communication
    point (the held input jumps there). ``rtol`` and ``atol`` are its tolerances
    (``atol`` for every state); state events are located by CVODE's root finding.
``"rk4"``
    the classical Runge-Kutta method, ``substeps`` fixed steps per communication step:
    one step is what the project's own plant FMUs take (``plants/base.py``), so a plant
    brought as a Model Exchange FMU gives their co-simulation to rounding
    (``tests/test_me_slave.py``). A state event inside a step is located by bisection
    on the step's length (to ``1e-12 (1 + |t|)``).

Either way, a time event (``nextEventTime``) ends an integration piece at that time;
at a state or time event the FMU goes through event mode and its event iteration
(at most :data:`MAX_EVENT_ITERATIONS` updates, else :class:`MEEventError`), and the
states it changed are read again; ``fmi2CompletedIntegratorStep`` (FMI 3.0's) is called
after every accepted step (every piece reached by CVODE in its normal mode; every RK4
step) unless the FMU says it is not needed, and an event it asks for is handled there.
An FMU that asks to terminate, or a call that fails, is an :class:`MEError` naming
the FMU, the call and the time.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from ftcf_fmu.core.loop import rk4_step
from ftcf_fmu.engines.fmu_files import check_fmu_file
from ftcf_fmu.engines.me_model import (
    MAX_EVENT_ITERATIONS,
    MEError,
    MEEventError,
    _Model,
    event_iteration,
)
from ftcf_fmu.scenario.integrators import INTEGRATORS, Integrator

__all__ = [
    "INTEGRATORS",
    "MAX_EVENT_ITERATIONS",
    "Integrator",
    "MEEventError",
    "MESlave",
    "open_plant",
]


class _NoInput:
    """fmpy's CVodeSolver applies its ``input`` in the root function: the inputs here
    are held over the step, set by the engine at the communication point."""

    @staticmethod
    def apply(*_args, **_kw) -> None:
        return None


_vp, _sz = ctypes.c_void_p, ctypes.c_size_t
_GET2 = ctypes.CFUNCTYPE(ctypes.c_int, _vp, _vp, _sz, _vp)
_GET3 = ctypes.CFUNCTYPE(ctypes.c_int, _vp, _vp, _sz, _vp, _sz)


class MESlave:
    """A Model Exchange FMU (FMI 2.0 or 3.0) with the ``FMU2Slave`` methods the engines
    call (module docstring). ``t0`` is the start time the engine will set up."""

    def __init__(
        self,
        path,
        md,
        instance_name: str,
        *,
        t0: float = 0.0,
        integrator: Integrator | None = None,
        compiled: bool = True,
        x0_states: tuple[tuple[str, float], ...] = (),
    ) -> None:
        self.path = Path(path)
        self.md = md
        self.name = instance_name
        self.t0 = float(t0)
        self.integrator = integrator or Integrator()
        self.fmi3 = str(md.fmiVersion).startswith("3")
        self.model = None
        self.messages: list[str] = []
        self.nx = int(md.numberOfContinuousStates or 0)
        self.nz = int(md.numberOfEventIndicators or 0)
        self.needs_completed = bool(getattr(md.modelExchange, "needsCompletedIntegratorStep", True))
        self._events = 0  # state and time events handled in Python
        self._next_event: float | None = None
        self._solver = None
        #: the C integration (engines/me_stepper.py) where it can be had, else Python's
        self._compiled = compiled
        self.stepper = None
        #: continuous states set after initialization (the scenario's x0, by state name)
        self.x0_states = tuple(x0_states)
        self._error = ""

    # -------------------------------------------------------------- FMU2Slave's
    def instantiate(self, loggingOn: bool = False, **_) -> None:

        self.model = _Model(self.name, self.path, {}, self.t0, {})
        self.model.messages = self.messages  # one list for its life (the master keeps it)
        fmu = self.model.fmu
        from ftcf_fmu.engines.fmi3 import Fmi3Values  # deferred: 1 ms at start-up

        self._values = Fmi3Values(fmu, self.md) if self.fmi3 else fmu
        f = self.model._fns
        c = fmu.component
        self._c = c
        self._set_time = functools.partial(f["fmi2SetTime"], c)
        self._set_x = functools.partial(f["fmi2SetContinuousStates"], c)
        self._get_x = functools.partial(f["fmi2GetContinuousStates"], c)
        self._get_dx = functools.partial(f["fmi2GetDerivatives"], c)
        self._get_z = functools.partial(f["fmi2GetEventIndicators"], c) if self.nz else None
        n = max(self.nx, 1)
        self._x = (ctypes.c_double * n)()
        self._dx = (ctypes.c_double * n)()
        self._zbuf = (ctypes.c_double * max(self.nz, 1))()

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        if float(startTime) != self.t0:  # _Model set it up at instantiation
            raise MEError(f"{self.name}: set up at t = {startTime:g}, made for {self.t0:g}")
        return 0

    def enterInitializationMode(self):
        self.model.call("fmi2EnterInitializationMode")

    def exitInitializationMode(self):
        """Leave initialization mode, run the event iteration, enter continuous-time
        mode and read the states: the FMU is ready for its first ``doStep``."""
        self.model.call("fmi2ExitInitializationMode")
        self._time = self.t0
        self._iterate(self.t0)
        self.model.call("fmi2EnterContinuousTimeMode")
        self._read_states()
        if self.x0_states:  # the scenario's x0 into the states it names
            names, values = zip(*self.x0_states, strict=True)
            x = np.array(self.x, dtype=float)
            x[self.state_positions(names)] = values
            self._put(self.t0, x)
            self._read_states()
        if self._compiled:
            from ftcf_fmu.engines.me_stepper import c_stepper  # deferred: 2 ms at start-up

            self.stepper = c_stepper(self.model, self.integrator, self.t0, self._next_event)
        if self.stepper is None and self.integrator.method == "cvode":
            self._solver = self._cvode()

    @property
    def events(self) -> int:
        """State and time events handled (tests, the run's JSON)."""
        return self._events + (self.stepper.s.events if self.stepper is not None else 0)

    def step_failure(self) -> str | None:
        """Why the last doStep failed (the FMU's function and the time), where the C
        integration failed in a loop that called it directly, also kept in
        :attr:`messages`; None where it did not fail."""
        st = self.stepper
        if st is None or not st.s.reason:
            return None
        text = st.failure(self.name)
        if not self.messages or self.messages[-1] != text:
            self.messages.append(text)
        return text

    @property
    def last_event(self) -> float | None:
        """The time of the last event the C integration handled (None: none, or Python's)."""
        s = self.stepper
        return s.s.last_event if s is not None and s.s.events else None

    def getReal(self, vr):
        return self._values.getReal(vr)

    def setReal(self, vr, values):
        return self._values.setReal(vr, values)

    def setInteger(self, vr, values):
        return self._values.setInteger(vr, values)

    def setBoolean(self, vr, values):
        return self._values.setBoolean(vr, values)

    def setString(self, vr, values):
        return self._values.setString(vr, values)

    def doStep(
        self,
        currentCommunicationPoint,
        communicationStepSize,
        noSetFMUStatePriorToCurrentPoint=True,
    ):
        from fmpy.fmi1 import FMICallException  # deferred: fmpy, 30 ms at start-up

        status = self._step(float(currentCommunicationPoint), float(communicationStepSize))
        if status > 1:
            raise FMICallException(function="fmi2DoStep", status=status)
        return status

    def reset(self):
        self._close_stepper()
        self._solver = None
        self.model.fmu.reset()
        if not self.fmi3:  # FMI 3.0: the start time goes with fmi3EnterInitializationMode
            self.model.fmu.setupExperiment(startTime=self.t0)

    def terminate(self):
        return None  # _Model.close terminates

    def _close_stepper(self) -> None:
        if self.stepper is not None:
            self.stepper.close()
            self.stepper = None

    def freeInstance(self):
        self._close_stepper()
        self._solver = None
        if self.model is not None:
            self.model.close()
            self.model = None

    def state_positions(self, names) -> list[int] | None:
        """Where the variables ``names`` are in the continuous-state vector (from the
        model structure's derivatives), or None if one of them is not a state."""
        states = [
            d.variable.derivative.name
            for d in self.md.derivatives
            if d.variable.derivative is not None
        ]
        if not all(n in states for n in names):
            return None
        return [states.index(n) for n in names]

    def set_states(self, positions, values) -> None:
        """Set continuous states (after initialization): the probe starts the FMU at a
        state this way when it has no start values for x."""
        st = self.stepper
        t = st.s.time if st is not None else self._time
        x = np.array(st.x if st is not None else self.x, dtype=float)
        x[list(positions)] = values
        self._put(t, x)
        if st is not None:
            if st.sync(t):
                raise MEError(st.failure(self.name))
            return
        self._read_states()
        if self._solver is not None:
            self._solver.reset(self._time)

    # the master's fast loop: the raw getters/setters bound to addresses, and doStep
    def bind_get(self, vrs_at: int, n: int, values_at: int):
        return self._bind("fmi2GetReal", vrs_at, n, values_at)

    def bind_set(self, vrs_at: int, n: int, values_at: int):
        return self._bind("fmi2SetReal", vrs_at, n, values_at)

    def _bind(self, name, vrs_at, n, values_at):
        dll = self.model.fmu.dll
        if self.fmi3:
            f = _GET3(("fmi3GetFloat64" if name == "fmi2GetReal" else "fmi3SetFloat64", dll))
            return functools.partial(f, self._c, vrs_at, n, values_at, n)
        return functools.partial(_GET2((name, dll)), self._c, vrs_at, n, values_at)

    def bind_step(self):
        def step(t: float, h: float, no_set: int) -> int:
            return self._step(t, h)

        return step

    # ----------------------------------------------------------------- stepping
    def _step(self, t: float, h: float) -> int:
        """Integrate over ``[t, t + h]`` with the inputs held; the fmi2Status (3 after a
        failure, its reason in :attr:`messages`)."""
        if self.stepper is not None:  # in C (me_stepper.c)
            if self.stepper.do_step(t, h) == 0:
                return 0
            self._error = self.step_failure()
            return 3
        try:
            if self.integrator.method == "cvode":
                self._advance_cvode(t, t + h)
            else:
                self._advance_rk4(t, t + h, h / self.integrator.substeps)
        except MEError as exc:
            self._error = str(exc)
            self.messages.append(str(exc))
            return 3
        return 0

    def _check(self, status: int, call: str, t: float) -> None:
        if status > 1:
            raise MEError(
                f"{self.name}: {call} returned status {status} at t = {t:g}: "
                f"{self.model.last_message()}"
            )

    def _read_states(self) -> None:
        if self.nx:
            self._check(self._get_x(self._x, self.nx), "fmi2GetContinuousStates", self._time)
        self.x = np.array(self._x[: self.nx])

    def _put(self, t: float, x) -> None:
        """The FMU at time ``t`` and states ``x``."""
        self._check(self._set_time(ctypes.c_double(t)), "fmi2SetTime", t)
        if self.nx:
            self._x[:] = [float(v) for v in x]
            self._check(self._set_x(self._x, self.nx), "fmi2SetContinuousStates", t)

    def _f(self, t: float, x) -> np.ndarray:
        self._put(t, x)
        self._check(self._get_dx(self._dx, self.nx), "fmi2GetDerivatives", t)
        return np.array(self._dx[: self.nx])

    def _z(self) -> np.ndarray:
        """The event indicators at the FMU's current time and states."""
        self._check(self._get_z(self._zbuf, self.nz), "fmi2GetEventIndicators", self._time)
        return np.array(self._zbuf[: self.nz])

    def _next_piece_end(self, t_end: float) -> tuple[float, bool]:
        """Where the next piece ends: ``t_end`` or an earlier time event."""
        te = self._next_event
        if te is not None and te <= t_end + 1e-12 * (1 + abs(t_end)):
            return min(te, t_end), True
        return t_end, False

    def _time_events_due(self, t: float) -> None:
        """Handle the time events due at ``t`` (``nextEventTime <= t``) before a piece
        starts; an FMU that keeps asking for one at ``t`` is an error."""
        for _ in range(MAX_EVENT_ITERATIONS):
            te = self._next_event
            if te is None or te > t + 1e-12 * (1 + abs(t)):
                return
            self._event(t)
        raise MEEventError(
            f"{self.name}: {self.md.modelName} keeps asking for a time event "
            f"at t = {t:g} (nextEventTime = {self._next_event:g})"
        )

    def _advance_rk4(self, t: float, t_end: float, dt: float) -> None:
        tol = 1e-12 * (1 + abs(t_end))
        while t < t_end - tol:
            self._time_events_due(t)
            stop, timed = self._next_piece_end(t_end)
            b = min(t + dt, stop)
            if stop - b < tol:  # no sliver of a step before the piece's end
                b = stop
            x_new = self._rk4(t, self.x, b - t)
            event = False
            if self.nz:
                z0 = self._z_at(t, self.x)
                z1 = self._z_at(b, x_new)
                if np.any((z0 > 0) != (z1 > 0)):
                    b, x_new = self._locate(t, self.x, b, z0)
                    event = True
            self._put(b, x_new)
            self._time, self.x = b, x_new
            t = b
            event |= timed and abs(t - stop) <= tol
            if self._completed(t) or event:
                self._event(t)

    def _rk4(self, t: float, x, dt: float) -> np.ndarray:
        """One RK4 step of the FMU's derivatives (the plants' own step, :func:`rk4_step`)."""
        return rk4_step(self._f, t, x, dt)

    def _z_at(self, t: float, x) -> np.ndarray:
        self._put(t, x)
        self._time = t
        return self._z()

    def _locate(self, t: float, x, b: float, z0) -> tuple[float, np.ndarray]:
        """The first sign change of an indicator in ``(t, b]``, by bisection on the RK4
        step's length: the time just after it and the state there."""
        lo, hi = 0.0, b - t
        x_hi = self._rk4(t, x, hi)
        while hi - lo > 1e-12 * (1 + abs(t)):
            mid = (lo + hi) / 2
            x_mid = self._rk4(t, x, mid)
            if np.any((z0 > 0) != (self._z_at(t + mid, x_mid) > 0)):
                hi, x_hi = mid, x_mid
            else:
                lo = mid
        return t + hi, x_hi

    def _completed(self, t: float) -> bool:
        """fmi2CompletedIntegratorStep where the FMU needs it: whether it asks for event
        mode (termination is an error)."""
        if not self.needs_completed:
            return False
        enter, terminate = self.model.completed_step()
        if terminate:
            raise MEEventError(
                f"{self.name}: {self.md.modelName} asked to terminate at "
                f"t = {t:g} (fmi2CompletedIntegratorStep)"
            )
        return enter

    def _event(self, t: float) -> None:
        """Event mode at ``t``: the event iteration, continuous-time mode, the states
        read again (the FMU may have changed them)."""
        self._events += 1
        self.model.fmu.enterEventMode()
        self._iterate(t)
        self.model.call("fmi2EnterContinuousTimeMode")
        self._time = t
        self._read_states()
        if self._solver is not None:
            self._solver.reset(t)

    def _iterate(self, t: float) -> None:
        """The event iteration at ``t``; keeps the next time event."""
        self._next_event = event_iteration(self.model, t, self.name)

    # --------------------------------------------------------------------- CVODE
    def _cvode(self):
        from fmpy.sundials import CVodeSolver  # deferred: fmpy, 34 ms at start-up

        it = self.integrator
        ratio = it.atol / it.rtol

        def nominals(ptr, n):  # CVodeSolver's abstol is nominal * rtol: make it atol
            for i in range(n):
                ptr[i] = ratio
            return 0

        def guard(fn, call):
            def wrapped(*args):
                status = fn(*args)
                if status > 1 and not self._error:
                    self._error = (
                        f"{self.name}: {call} returned status {status}: {self.model.last_message()}"
                    )
                return status

            return wrapped

        def set_time(t):
            return guard(self._set_time, "fmi2SetTime")(ctypes.c_double(t))

        get_z = guard(self._get_z, "fmi2GetEventIndicators") if self.nz else (lambda p, n: 0)
        return CVodeSolver(
            nx=self.nx,
            nz=self.nz,
            get_x=guard(self._get_x, "fmi2GetContinuousStates"),
            set_x=guard(self._set_x, "fmi2SetContinuousStates"),
            get_dx=guard(self._get_dx, "fmi2GetDerivatives"),
            get_z=get_z,
            get_nominals=nominals,
            set_time=set_time,
            input=_NoInput(),
            startTime=self.t0,
            relativeTolerance=it.rtol,
        )

    def _advance_cvode(self, t: float, t_end: float) -> None:
        solver = self._solver
        tol = 1e-12 * (1 + abs(t_end))
        self._error = ""
        solver.reset(t)  # the held inputs jumped at t
        while t < t_end - tol:
            self._time_events_due(t)
            stop, timed = self._next_piece_end(t_end)
            try:
                state_event, _, t_ret = solver.step(t, stop)
            except RuntimeError as exc:  # fmpy's message of a CVODE failure
                raise MEError(f"{self.name}: CVODE failed at t = {t:g}: {exc}") from None
            if self._error:
                raise MEError(self._error + f" (t = {t:g})")
            t = t_ret
            self._check(self._set_time(ctypes.c_double(t)), "fmi2SetTime", t)
            self._time = t
            self._read_states()
            if not np.all(np.isfinite(self.x)):
                raise MEError(f"{self.name}: the states became non-finite at t = {t:g}")
            event = state_event or (timed and abs(t - stop) <= tol)
            if self._completed(t) or event:
                self._event(t)


def open_plant(spec, instance_name: str, *, t0: float = 0.0):
    """The plant FMU of ``spec`` (a :class:`~ftcf_fmu.scenario.PlantFmu`) as the engines
    step it, not yet instantiated: ``(model description, FMU, extraction folder)``. An
    :class:`MESlave` where the scenario says ``interface = "me"`` (it extracts the FMU
    itself: the folder is None), else the co-simulation FMU (FMI 2.0, or 3.0 behind its
    calls). Raises :class:`~ftcf_fmu.errors.FmuFileError` for a file that cannot be
    loaded here."""
    from fmpy import extract  # deferred: fmpy, 46 ms at start-up

    from ftcf_fmu.engines.fmi3 import cs_slave  # deferred: 1 ms at start-up

    if spec.interface == "me":
        md = check_fmu_file(spec.path, "modelExchange")
        slave = MESlave(
            spec.path,
            md,
            instance_name,
            t0=t0,
            integrator=spec.integrator,
            x0_states=spec.x0_states,
        )
        return md, slave, None
    md = check_fmu_file(spec.path, "coSimulation")
    folder = extract(str(spec.path))
    return md, cs_slave(md, folder, instance_name), folder

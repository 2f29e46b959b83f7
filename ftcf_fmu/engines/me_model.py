"""One Model Exchange FMU instantiated for an integrator (FMI 2.0, or 3.0 behind FMI
2.0's names): its value references and its raw functions, the inner loop's calls. The ME
engine (:mod:`~ftcf_fmu.engines.modelexchange`) integrates several as one ODE; the
plant adapter (:mod:`~ftcf_fmu.engines.me_slave`) steps one between communication
points."""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from pathlib import Path

from ftcf_fmu.engines.fmu_files import check_fmu_file, fmi2_callbacks
from ftcf_fmu.errors import ScenarioError, SimulationError

__all__ = ["FMI3_NAMES", "MAX_EVENT_ITERATIONS", "MEError", "MEEventError", "event_iteration"]

#: Event iterations (fmi2NewDiscreteStates / fmi3UpdateDiscreteStates) at one event
#: before the FMU is said not to converge.
MAX_EVENT_ITERATIONS = 100


class MEError(SimulationError):
    """An FMU call failed in the Model Exchange engine (the message names it)."""


class MEEventError(MEError):
    """A Model Exchange FMU's event iteration did not converge, or it asked to stop."""


_STATUS = {2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}


#: The FMI 3.0 functions of the FMI 2.0 calls this engine makes (the raw functions;
#: fmi3Get/SetFloat64 take the number of values as well, see :meth:`_Model.call`).
FMI3_NAMES = {
    "fmi2SetTime": "fmi3SetTime",
    "fmi2SetContinuousStates": "fmi3SetContinuousStates",
    "fmi2GetContinuousStates": "fmi3GetContinuousStates",
    "fmi2GetDerivatives": "fmi3GetContinuousStateDerivatives",
    "fmi2GetEventIndicators": "fmi3GetEventIndicators",
    "fmi2GetReal": "fmi3GetFloat64",
    "fmi2SetReal": "fmi3SetFloat64",
    "fmi2EnterInitializationMode": "fmi3EnterInitializationMode",
    "fmi2ExitInitializationMode": "fmi3ExitInitializationMode",
    "fmi2EnterContinuousTimeMode": "fmi3EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep": "fmi3CompletedIntegratorStep",
    "fmi2EnterEventMode": "fmi3EnterEventMode",
    "fmi2NewDiscreteStates": "fmi3UpdateDiscreteStates",
    "fmi2Terminate": "fmi3Terminate",
}


class _Model:
    """One FMU instantiated for Model Exchange (FMI 2.0, or a user's plant in FMI 3.0),
    its value references and fast calls, by FMI 2.0's names."""

    def __init__(self, name: str, path: Path, start: dict, t0: float, registry: dict) -> None:
        from fmpy import extract  # deferred: fmpy, 32 ms at start-up

        from ftcf_fmu.engines.fmi3 import Fmi3Values, set_value  # deferred: 1 ms at start-up

        self.name = name
        md = check_fmu_file(path, "modelExchange")
        self.md = md
        self.fmi3 = str(md.fmiVersion).startswith("3")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.nx = md.numberOfContinuousStates
        self._t0 = t0
        self._dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="ftcf_me_"))
        kw = dict(
            unzipDirectory=self._dir,
            modelIdentifier=md.modelExchange.modelIdentifier,
            instanceName=name,
        )
        if self.fmi3:
            from fmpy.fmi3 import FMU3Model  # deferred: fmpy, 35 ms at start-up

            self.fmu = FMU3Model(guid=md.instantiationToken, **kw)
        else:
            from fmpy.fmi2 import FMU2Model  # deferred: fmpy, 29 ms at start-up

            self.fmu = FMU2Model(guid=md.guid, **kw)
        self._fns = self.functions()  # by FMI 2.0's names, mapped once
        self.messages: list[str] = []
        registry[name] = self
        self.instantiated = False

        def logger(env, instance, status, category, message):
            # fmpy's proxy sends every FMU's messages here: attribute them by instance
            text = message.decode(errors="replace")
            target = registry.get(instance.decode(errors="replace") if instance else name, self)
            target.messages.append(text)

        def logger3(env, status, category, message):  # FMI 3.0: a callback per instance
            self.messages.append(message.decode(errors="replace"))

        try:
            if self.fmi3:
                self._cb = logger3
                self.fmu.instantiate(loggingOn=False, logMessage=logger3)
            else:
                self._cb = fmi2_callbacks(logger)
                self.fmu.instantiate(loggingOn=False, callbacks=self._cb)
            self.instantiated = True
            if not self.fmi3:  # FMI 3.0: the start time goes with fmi3EnterInitializationMode
                self.fmu.setupExperiment(startTime=t0)
        except Exception as exc:  # noqa: BLE001 - fmpy's FMICallException and OSError
            raise MEError(
                f"{name}: {path.name} failed to instantiate: {exc}; {self.last_message()}"
            ) from None
        values = Fmi3Values(self.fmu, md) if self.fmi3 else self.fmu
        var = {v.name: v for v in md.modelVariables}
        for k, v in start.items():
            if k not in var:
                raise ScenarioError(f"{name}: {path.name} has no variable {k!r}")
            set_value(values, var[k], v)

    def reals(self, names) -> tuple:
        """A value-reference array for ``names`` and an output buffer of its size."""
        vr = (ctypes.c_uint * len(names))(*(self.vr[n] for n in names))
        return vr, (ctypes.c_double * len(names))()

    def functions(self) -> dict:
        """The raw FMI functions by FMI 2.0's names (:data:`FMI3_NAMES` for FMI 3.0)."""
        fns = self.fmu._functions
        if not self.fmi3:
            return fns
        return {k: fns[v] for k, v in FMI3_NAMES.items() if v in fns}

    def call(self, what: str, *args) -> None:
        """The raw FMI function ``what`` (no fmpy wrapper: this is the ODE's inner loop);
        a status worse than fmi2Warning is an :class:`MEError` with the FMU's message.
        ``what`` is FMI 2.0's name; an FMI 3.0 FMU gets its own function."""
        if self.fmi3:
            if what in ("fmi2GetReal", "fmi2SetReal"):
                args = (*args, args[1])  # nValues: scalars only (arrays are refused)
            elif what == "fmi2EnterInitializationMode":
                args = (False, 0.0, self._t0, False, 0.0)
        status = self._fns[what](self.fmu.component, *args)
        if status > 1:
            raise MEError(
                f"{self.name}: {what} returned {_STATUS.get(status, status)}: {self.last_message()}"
            )

    def completed_step(self) -> tuple[bool, bool]:
        """fmi2CompletedIntegratorStep (fmi3's with its Booleans): (enter event mode,
        terminate)."""
        flag = ctypes.c_bool if self.fmi3 else ctypes.c_int
        enter, terminate = flag(0), flag(0)
        self.call("fmi2CompletedIntegratorStep", 1, ctypes.byref(enter), ctypes.byref(terminate))
        return bool(enter.value), bool(terminate.value)

    def last_message(self) -> str:
        return self.messages[-1] if self.messages else "(no message)"

    def close(self) -> None:
        try:
            if self.instantiated:
                self._fns["fmi2Terminate"](self.fmu.component)  # the run is over
                self.fmu.freeInstance()
            self.fmu.freeLibrary()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


def event_iteration(model: _Model, t: float, who: str) -> float | None:
    """The event iteration of ``model`` at ``t`` (in event or initialization mode):
    discrete-state updates until none is needed; returns the next time event
    (``nextEventTime``) or None. ``who`` names the FMU in the errors
    (:class:`MEEventError`: it asked to terminate, or did not converge in
    :data:`MAX_EVENT_ITERATIONS` updates)."""
    fmu = model.fmu
    for _ in range(MAX_EVENT_ITERATIONS):
        info = fmu.updateDiscreteStates() if model.fmi3 else fmu.newDiscreteStates()
        needed, terminate = bool(info[0]), bool(info[1])
        if terminate:
            raise MEEventError(
                f"{who}: {model.md.modelName} asked to terminate at t = {t:g} (event iteration)"
            )
        if not needed:
            return float(info[5]) if info[4] else None
    raise MEEventError(
        f"{who}: the event iteration of {model.md.modelName} did not converge at "
        f"t = {t:g}: it still asked for another discrete-state update after "
        f"{MAX_EVENT_ITERATIONS} updates"
    )

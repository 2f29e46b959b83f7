"""An FMI 3.0 co-simulation FMU behind the FMI 2.0 calls the engines make.

The master, the sampled engine and the probe step FMI 2.0 FMUs through fmpy's
``FMU2Slave``; a plant FMU of the user's may be FMI 3.0. :class:`Fmi3AsFmi2` wraps
fmpy's ``FMU3Slave`` with the subset of ``FMU2Slave``'s methods they use
(``setupExperiment`` keeps the start time and tolerance for
``fmi3EnterInitializationMode``; ``getReal``/``setReal`` are ``fmi3Get/SetFloat64``;
``setInteger`` the variable's own integer type), and gives the master's fast loop the
raw ``fmi3GetFloat64``/``fmi3SetFloat64``/``fmi3DoStep`` bound as FMI 2.0's are
(:meth:`Fmi3AsFmi2.bind_get`, :meth:`bind_set`, :meth:`bind_step`). Not used: event
mode, early return, clocks, arrays (a variable with dimensions is refused where the
scenario is read). :func:`cs_slave` opens either version; :func:`set_value` sets a
start value by its type in either (the engines' one setter).
"""

from __future__ import annotations

import ctypes
import functools

__all__ = ["Fmi3AsFmi2", "Fmi3Values", "binary_path", "cs_slave", "set_value"]

_vp, _sz = ctypes.c_void_p, ctypes.c_size_t
_GET = ctypes.CFUNCTYPE(ctypes.c_int, _vp, _vp, _sz, _vp, _sz)
_STEP = ctypes.CFUNCTYPE(
    ctypes.c_int, _vp, ctypes.c_double, ctypes.c_double, ctypes.c_bool, _vp, _vp, _vp, _vp
)


def binary_path(md) -> str:
    """The FMI 3.0 binary's path inside the archive on this platform."""
    from fmpy import platform_tuple, sharedLibraryExtension  # deferred: fmpy, 31 ms at start-up

    return f"binaries/{platform_tuple}/{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"


def set_value(fmu, var, value) -> None:
    """Set the model variable ``var`` (fmpy's ``ModelVariable``) of ``fmu`` (an
    ``FMU2Slave``, ``FMU2Model`` or :class:`Fmi3Values`) to ``value``, by its type."""
    if var.type in ("Real", "Float64"):
        fmu.setReal([var.valueReference], [float(value)])
    elif var.type == "Boolean":
        fmu.setBoolean([var.valueReference], [bool(value)])
    else:
        fmu.setInteger([var.valueReference], [int(value)])


def cs_slave(md, unzip_dir: str, instance_name: str):
    """fmpy's ``FMU2Slave`` for an FMI 2.0 FMU, :class:`Fmi3AsFmi2` for an FMI 3.0 one."""
    if str(md.fmiVersion).startswith("3"):
        return Fmi3AsFmi2(md, unzip_dir, instance_name)
    from fmpy.fmi2 import FMU2Slave  # deferred: fmpy, 30 ms at start-up

    return FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip_dir,
        instanceName=instance_name,
        modelIdentifier=md.coSimulation.modelIdentifier,
    )


class Fmi3Values:
    """FMI 2.0's getReal/setReal/setInteger/setBoolean/setString on fmpy's FMI 3.0 FMU
    ``self.fmu`` (an FMU3Slave or FMU3Model), each variable by its own FMI 3.0 type."""

    def __init__(self, fmu, md) -> None:
        self.fmu = fmu
        self._types = {v.valueReference: v.type for v in md.modelVariables}

    def getReal(self, vr):
        return self.fmu.getFloat64(list(vr))

    def setReal(self, vr, values):
        return self.fmu.setFloat64(list(vr), list(values))

    def setInteger(self, vr, values):
        kind = self._types[vr[0]]  # Int32, UInt64, Enumeration...
        setter = getattr(self.fmu, "setInt64" if kind == "Enumeration" else f"set{kind}")
        return setter(list(vr), list(values))

    def setBoolean(self, vr, values):
        return self.fmu.setBoolean(list(vr), list(values))

    def setString(self, vr, values):
        return self.fmu.setString(list(vr), list(values))


class Fmi3AsFmi2(Fmi3Values):
    """An FMI 3.0 co-simulation FMU with the FMI 2.0 methods the engines call."""

    def __init__(self, md, unzip_dir: str, instance_name: str) -> None:
        from fmpy.fmi3 import FMU3Slave  # deferred: fmpy, 33 ms at start-up

        self.md = md
        super().__init__(
            FMU3Slave(
                guid=md.instantiationToken,
                unzipDirectory=unzip_dir,
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            ),
            md,
        )
        self._t0, self._tol = 0.0, None
        self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]

    @property
    def dll(self):
        return self.fmu.dll

    @property
    def component(self):
        return self.fmu.component

    def instantiate(self, loggingOn: bool = False, logMessage=None, **_) -> None:
        self.fmu.instantiate(loggingOn=loggingOn, logMessage=logMessage)

    def setupExperiment(self, tolerance=None, startTime=0.0, stopTime=None):
        self._t0, self._tol = startTime, tolerance
        return 0

    def enterInitializationMode(self):
        return self.fmu.enterInitializationMode(tolerance=self._tol, startTime=self._t0)

    def exitInitializationMode(self):
        return self.fmu.exitInitializationMode()

    def doStep(
        self,
        currentCommunicationPoint,
        communicationStepSize,
        noSetFMUStatePriorToCurrentPoint=True,
    ):
        return self.fmu.doStep(
            currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint
        )

    def reset(self):
        return self.fmu.reset()

    def terminate(self):
        return self.fmu.terminate()

    def freeInstance(self):
        return self.fmu.freeInstance()

    # the master's fast loop: the raw functions, bound to addresses
    def bind_get(self, vrs_at: int, n: int, values_at: int):
        f = _GET(("fmi3GetFloat64", self.dll))
        return functools.partial(f, self.component, vrs_at, n, values_at, n)

    def bind_set(self, vrs_at: int, n: int, values_at: int):
        f = _GET(("fmi3SetFloat64", self.dll))
        return functools.partial(f, self.component, vrs_at, n, values_at, n)

    def bind_step(self):
        f = _STEP(("fmi3DoStep", self.dll))
        c = self.component
        refs = [ctypes.byref(x) for x in self._flags]

        def step(t: float, h: float, no_set: int) -> int:
            return f(c, t, h, bool(no_set), *refs)

        return step

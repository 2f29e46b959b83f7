"""A minimal fmpy host for the FMU tests (the real master is ftcf_fmu's, later)."""

from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from ftcf_fmu.engines.master import fmi2_callbacks


class Host:
    """One FMU instance with logging on; ``messages`` collects what the FMU logs."""

    def __init__(self, path, name: str, unzipdir=None) -> None:
        self.md = read_model_description(str(path))
        self.dir = unzipdir or extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def logger(env, instance, status, category, message):
            self.messages.append((status, message.decode()))

        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        cb = fmi2_callbacks(logger)
        self._callbacks = cb  # keep alive
        self.fmu.instantiate(loggingOn=True, callbacks=cb)

    def init(self, params: dict | None = None, t0: float = 0.0) -> None:
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        self.set(params)
        self.fmu.exitInitializationMode()

    def set(self, values: dict | None = None) -> None:
        for name, v in (values or {}).items():
            typ = self.var[name].type
            if typ == "Real":
                self.fmu.setReal([self.vr[name]], [float(v)])
            elif typ == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(v)])
            else:
                self.fmu.setBoolean([self.vr[name]], [bool(v)])

    def set_real(self, names, values) -> None:
        self.fmu.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def get(self, *names) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def outputs(self) -> list[str]:
        return [v.name for v in self.md.modelVariables if v.causality == "output"]

    def close(self) -> None:
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()

    def log_text(self) -> str:
        return "\n".join(m for _, m in self.messages)


def pythonfmu_slaves() -> list:
    """The Python objects of the pythonfmu FMU instances alive in the interpreter the test
    shares with them (pythonfmu 0.7 runs every FMU in the host's own interpreter, and
    keeps freed instances)."""
    import gc

    found = []
    for o in gc.get_objects():
        try:  # no __getattr__ (ctypes' library loaders load a library of that name)
            d = object.__getattribute__(o, "__dict__")
        except (AttributeError, TypeError):
            continue
        if isinstance(d, dict) and "instance_name" in d and "log_queue" in d:
            found.append(o)
    return found


def pythonfmu_slave(instance_name: str):
    """The Python object of a live pythonfmu FMU instance: the tests that compare a
    pythonfmu FMU with a native one check through it which law or plant the FMU
    evaluates, so they fail if both sides run the same C."""
    found = [
        o
        for o in pythonfmu_slaves()
        if object.__getattribute__(o, "__dict__")["instance_name"] == instance_name
    ]
    if len(found) != 1:
        raise LookupError(f"{len(found)} live pythonfmu instances are named {instance_name!r}")
    return found[0]


def evaluates(slave) -> str:
    """``"numpy"`` or ``"compiled C"``: what a pythonfmu controller or plant slave
    evaluates (its ``_law`` or ``_stepper``); ``"python"`` for one with neither."""
    target = getattr(slave, "_law", None) or getattr(slave, "_stepper", None)
    if target is None:
        return "python"
    return "compiled C" if type(target).__name__ in ("BoundLaw", "BoundPlant") else "numpy"

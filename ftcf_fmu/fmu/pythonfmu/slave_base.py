"""The pythonfmu slaves' common part: :class:`_Slave`, an FMI 2.0 co-simulation slave that
registers its variables with their units and ranges, checks every FMI call against the
standard's state machine (:class:`FmiUsageError`), refuses a non-finite input or state
with fmi2Discard and a message naming it, and saves and restores its state. The
controller, plant and reference slaves (:mod:`ftcf_fmu.fmu.pythonfmu.slaves`) and the
baselines' (:mod:`ftcf_fmu.fmu.pythonfmu.baseline_slaves`) subclass it.
"""

from __future__ import annotations

import math
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real

from ftcf_fmu.compiled.cache import compiled_disabled
from ftcf_fmu.errors import FtcfError
from ftcf_fmu.fmu.pythonfmu.faults import fmi_text, guard_exceptions, register_exit_finalizer

__all__ = ["FmiUsageError"]

_AUTHOR = "ftcf-fmu"
_LICENSE = "MIT"

# FMI 2.0 co-simulation states (standard, section 4.2.4) that the slaves tell apart.
# _FAILED is the standard's stepFailed: after a doStep that returned fmi2Discard.
_INSTANTIATED, _INITIALIZATION, _STEPPING, _TERMINATED, _FAILED = (
    "instantiated",
    "initialization mode",
    "step mode",
    "terminated",
    "step failed (after a discarded doStep)",
)
_GETTABLE = (_INITIALIZATION, _STEPPING, _FAILED, _TERMINATED)
_SETTABLE = (_INSTANTIATED, _INITIALIZATION, _STEPPING)


_TIME_WORDS = {"s": "seconds", "ns": "nanoseconds"}


_RESTORE = "; restore a state with fmi2SetFMUstate, or fmi2Reset"


class FmiUsageError(ValueError):
    """An FMI call that the FMU's state or the variable does not allow.

    pythonfmu turns every Python exception into fmi2Fatal (``handle_py_exception``
    in ``PySlaveInstance.cpp``); the message, ``%``-escaped, reaches the host's logger.
    """

    def __init__(self, message: str) -> None:
        super().__init__(fmi_text(message))


class _Slave(Fmi2Slave):
    """Common to every slave: variables with the metadata the builder writes into the
    XML, the FMI state machine (a fixed parameter cannot be set after initialization,
    ``doStep`` only at the last communication point plus the last step), checked
    variable access, ``%``-safe logging and the exit-time finalizer of
    :mod:`ftcf_fmu.fmu.pythonfmu.faults`.

    Subclasses implement ``_exit_init`` (validate, raising :class:`FtcfError`),
    ``_do_step`` (return False after logging an error, for fmi2Discard),
    ``_output``, ``_state`` and ``_restore``.
    """

    author = _AUTHOR
    license = _LICENSE

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        guard_exceptions(cls)  # faults.py, fault 4: every subclass's FMI methods

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        #: name -> {"unit", "min", "max"} for the builder's post-processing.
        self.meta: dict[str, dict] = {}
        #: output name -> list of input names it depends on directly.
        self.output_deps: dict[str, list[str]] = {}
        self._in_names: list[str] = []
        self._phase = _INSTANTIATED
        self._t_next: float | None = None  # the communication point doStep expects
        self._getters: dict = {}  # (type, value references) -> checked getters
        self._setters: dict = {}
        self._out_index: dict[int, int] = {}  # output value reference -> _output index
        register_exit_finalizer(self.resources, type(self).__name__)

    # ------------------------------------------------------------ registration
    def _meta(self, name, unit=None, lo=None, hi=None):
        m = {}
        if unit:
            m["unit"] = unit
        if lo is not None and math.isfinite(lo):
            m["min"] = lo
        if hi is not None and math.isfinite(hi):
            m["max"] = hi
        if m:
            self.meta[name] = m

    def _param(self, var_cls, convert, name, store: dict, key, start, desc, unit, lo, hi):
        """A fixed parameter kept in ``store[key]``, converted with ``convert``; it can
        be set before ``exitInitializationMode`` only."""
        store[key] = convert(start)

        def get():
            return store[key]

        def set_(v):
            if self._phase in (_STEPPING, _TERMINATED, _FAILED):
                raise FmiUsageError(
                    f"{self.instance_name}: {name} is a fixed parameter; it can be set "
                    f"before exitInitializationMode only, not in {self._phase}"
                )
            store[key] = convert(v)

        self.register_variable(
            var_cls(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description=desc,
                getter=get,
                setter=set_,
            )
        )
        self._meta(name, unit, lo, hi)

    def _real_param(self, name, store: dict, key, start, desc, unit=None, lo=None, hi=None):
        self._param(Real, float, name, store, key, start, desc, unit, lo, hi)

    def _int_param(self, name, store: dict, key, start, desc, lo=None, hi=None):
        self._param(Integer, int, name, store, key, start, desc, None, lo, hi)

    def _bool_param(self, name, store: dict, key, start, desc):
        self._param(Boolean, bool, name, store, key, start, desc, None, None, None)

    def _real_input(self, name, buf: list, i: int, desc, unit=None):
        def get():
            return buf[i]

        def set_(v):
            buf[i] = float(v)
            self._dirty = True

        self.register_variable(
            Real(
                name,
                causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                start=0.0,
                description=desc,
                getter=get,
                setter=set_,
            )
        )
        self._meta(name, unit)
        self._in_names.append(name)

    def _real_output(self, name, index: int, desc, unit=None, depends_on=()):
        def get():
            return self._output(index)

        var = Real(
            name,
            causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous,
            description=desc,
            getter=get,
        )
        self.register_variable(var)
        self._out_index[var.value_reference] = index
        self._meta(name, unit)
        self.output_deps[name] = list(depends_on)

    # ------------------------------------------------------------------ logging
    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        """pythonfmu's ``log`` with ``%`` escaped (the host formats the message)."""
        super().log(fmi_text(msg), status, category, debug)

    def _error(self, msg: str) -> None:
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error)

    # ------------------------------------------------------- checked variables
    def _variable(self, vr: int, typ: type, setting: bool):
        var = self.vars.get(vr)
        if var is None:
            raise FmiUsageError(
                f"{self.instance_name}: unknown value reference {vr}; this FMU has the "
                f"value references 0..{len(self.vars) - 1}"
            )
        if not isinstance(var, typ):
            raise FmiUsageError(
                f"{self.instance_name}: {var.name} (value reference {vr}) is of type "
                f"{type(var).__name__}, not {typ.__name__}"
            )
        if setting and var.setter is None:
            raise FmiUsageError(
                f"{self.instance_name}: {var.name} is an output; only inputs and "
                "parameters can be set"
            )
        return var

    def _get(self, vrs, typ, convert):
        # A master asks for the same value references at every step: their getters are
        # checked once and kept (the check's messages are those of _variable).
        key = (typ, tuple(vrs))
        getters = self._getters.get(key)
        if getters is None:
            getters = [self._variable(vr, typ, False).getter for vr in vrs]
            if typ is Real and all(vr in self._out_index for vr in vrs):
                getters = [self._out_index[vr] for vr in vrs]  # outputs only: one read
                self._getters[key] = ("outputs", getters)
            else:
                self._getters[key] = getters
            getters = self._getters[key]
        if getters[0] == "outputs":
            values = self._outputs(getters[1])
            if not all(map(math.isfinite, values)):  # never a silent NaN (logged; pythonfmu
                self._non_finite(vrs, values)  # gives a getter no status but fmi2Fatal)
            return values
        return [convert(g()) for g in getters]

    def _non_finite(self, vrs, values) -> None:
        names = [
            self.vars[vr].name for vr, v in zip(vrs, values, strict=True) if not math.isfinite(v)
        ]
        self._error(
            f"fmi2GetReal: output {', '.join(names)} is not finite (from a non-finite "
            "input or state)"
        )

    def _outputs(self, indices: list[int]) -> list[float]:
        """The outputs at ``indices`` (the order of ``_output``), in one go."""
        return [float(self._output(i)) for i in indices]

    def _set(self, vrs, values, typ):
        key = (typ, tuple(vrs))
        setters = self._setters.get(key)
        if setters is None:
            setters = [self._variable(vr, typ, True).setter for vr in vrs]
            self._setters[key] = setters
        for f, value in zip(setters, values, strict=True):
            f(value)

    def to_xml(self, *args, **kwargs):
        # pythonfmu's builder reads the start values through get_real while it writes the
        # modelDescription (an instance that no host sees): let those reads through.
        phase, self._phase = self._phase, _INITIALIZATION
        try:
            root = super().to_xml(*args, **kwargs)
        finally:
            self._phase = phase
        for el in root.iter():  # xs:double spells infinity INF (Python writes inf)
            for key in ("start", "max"):
                if el.get(key) in ("inf", "-inf"):
                    el.set(key, el.get(key).upper())
        return root

    def _refuse(self, call: str, why: str = "") -> None:
        raise FmiUsageError(f"{self.instance_name}: {call} is not allowed in {self._phase}{why}")

    def get_real(self, vrs):
        if self._phase not in _GETTABLE:
            self._refuse("fmi2GetReal", " (outputs exist from fmi2EnterInitializationMode on)")
        return self._get(vrs, Real, float)

    def get_integer(self, vrs):
        if self._phase not in _GETTABLE:
            self._refuse("fmi2GetInteger")
        return self._get(vrs, Integer, int)

    def get_boolean(self, vrs):
        if self._phase not in _GETTABLE:
            self._refuse("fmi2GetBoolean")
        return self._get(vrs, Boolean, bool)

    def set_real(self, vrs, values):
        if self._phase not in _SETTABLE:
            self._refuse("fmi2SetReal", _RESTORE)
        self._set(vrs, values, Real)

    def set_integer(self, vrs, values):
        if self._phase not in _SETTABLE:
            self._refuse("fmi2SetInteger", _RESTORE)
        self._set(vrs, values, Integer)

    def set_boolean(self, vrs, values):
        if self._phase not in _SETTABLE:
            self._refuse("fmi2SetBoolean", _RESTORE)
        self._set(vrs, values, Boolean)

    # ---------------------------------------------------------- state machine
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self._phase != _INSTANTIATED:
            self._refuse("fmi2SetupExperiment")
        self._t_next = float(start_time)

    def enter_initialization_mode(self):
        if self._phase != _INSTANTIATED:
            self._refuse("fmi2EnterInitializationMode")
        self._phase = _INITIALIZATION

    def exit_initialization_mode(self):
        if self._phase != _INITIALIZATION:
            self._refuse("fmi2ExitInitializationMode")
        try:
            self._exit_init()
        except FtcfError as exc:
            self._error(f"invalid parameter: {exc}")
            raise FmiUsageError(f"{self.instance_name}: invalid parameter: {exc}") from None
        self._phase = _STEPPING

    def terminate(self):
        # The standard allows it in step mode and after a discarded step; it is also
        # accepted right after instantiation or fmi2Reset (nothing to end): hosts call it
        # before fmi2FreeInstance whatever happened (docs/fmus.md).
        if self._phase not in (_STEPPING, _FAILED, _INSTANTIATED):
            self._refuse("fmi2Terminate")
        self._phase = _TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._phase != _STEPPING:
            self._error(
                f"doStep at t = {current_time:g} in {self._phase}"
                + (_RESTORE if self._phase == _FAILED else "")
            )
            return False
        if not self._step(current_time, step_size):
            self._phase = _FAILED  # the standard's stepFailed: restore a state, or reset
            return False
        return True

    def _step(self, current_time: float, step_size: float) -> bool:
        if not (step_size > 0 and math.isfinite(step_size)):
            self._error(f"step size {step_size!r} at t = {current_time:g} is outside (0, inf)")
            return False
        t_next = self._t_next
        if t_next is not None and not (
            abs(current_time - t_next) <= 1e-9 * max(abs(t_next), step_size)
        ):
            self._error(
                f"doStep at t = {current_time!r}, but the last communication point plus "
                f"the last step is t = {t_next!r}; this FMU steps forward from there only "
                "(roll back with fmi2SetFMUstate)"
            )
            return False
        if not self._do_step(current_time, step_size):
            return False
        self._t_next = current_time + step_size
        return True

    def _get_fmu_state(self):
        return {"t_next": self._t_next, "phase": self._phase, **self._state()}

    def _set_fmu_state(self, state):
        self._t_next = state["t_next"]
        self._phase = state["phase"]
        self._restore(state)

    def _inputs_finite(self, values, t: float) -> bool:
        """False (after an error message naming the input) if an input is not finite;
        ``values`` are the inputs in registration order."""
        for name, v in zip(self._in_names, values, strict=True):
            if not math.isfinite(v):
                self._error(f"input {name} = {v!r} at t = {t:g} is not finite")
                return False
        return True

    def _load_compiled(self, make, what: str):
        """``make(folder)`` for the compiled C this FMU carries in its own resource
        location (:func:`compiled_folder`), or None: then the numpy ``what`` serves,
        equal to rounding. Which one runs is said through the FMI logger (category
        ``logAll``; a library that is there and does not load, ``logStatusWarning``)
        and kept in :attr:`implementation`."""
        folder = compiled_folder(self.resources)
        found = None
        if compiled_disabled():
            why = "FTCF_NO_COMPILED=1 is set"
        elif folder is None or not folder.is_dir():
            why = "this FMU carries no compiled C"
        else:
            try:
                found = make(folder)
                why = "" if found is not None else f"no library for it in {folder}"
            except OSError as exc:
                why = f"its library in {folder} does not load ({exc})"
                self.log(
                    f"{self.instance_name}: the compiled {what} {why}; the numpy {what} "
                    "runs instead (equal to rounding, slower)",
                    Fmi2Status.warning,
                )
        #: ``"compiled"`` (the generated C) or ``"numpy"``: which law or plant runs.
        self.implementation = "numpy" if found is None else "compiled"
        self.log(
            f"{self.instance_name}: the {self.implementation} {what} runs"
            + (f" ({why})" if why else f" (from {folder})")
        )
        return found

    def _exit_init(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _do_step(self, t: float, h: float) -> bool:  # pragma: no cover - overridden
        raise NotImplementedError

    def _output(self, index: int) -> float:  # pragma: no cover - overridden
        raise NotImplementedError

    def _state(self) -> dict:  # pragma: no cover - overridden
        raise NotImplementedError

    def _restore(self, state: dict) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


guard_exceptions(_Slave)


#: The top-level name of this copy of the package: in an FMU, its private package
#: (:mod:`ftcf_fmu.fmu.pythonfmu.private`), whose folder is ``resources/<private>/``.
_PRIVATE = __name__.partition(".")[0]


def compiled_folder(resources: str | None) -> Path | None:
    """Where the builder put this FMU's compiled law or plant: ``<resources>/<private>/
    native`` of the instance's own resource location (FMI 2.0 guarantees that folder only
    until ``fmi2FreeInstance``: fmpy's ``simulate_fmu`` deletes it after every run, and
    the next run's instance has a new one), or None outside an FMU."""
    if not resources:
        return None
    return Path(resources) / _PRIVATE / "native"

"""A co-simulation master on fmpy's ``FMU2Slave``.

Fixed communication step, time as an integer step count (``t_k = t0 + k h``),
Gauss-Seidel by default with the order derived from the declared dependencies
(an output that depends directly on inputs is read only after those inputs are
set), or Jacobi (every connected output is read at ``t_k`` before any input is
set). Every FMU is instantiated with logging on and its messages are passed to
``log``; an error names the FMU instance, the FMI call and the time; every FMU
is terminated and freed in a ``finally`` (except one that returned fmi2Fatal, on
which FMI 2.0 allows no further call).
"""

from __future__ import annotations

import math
import shutil
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ftcf_fmu.engines.fmu_files import check_fmu_file, extract_pythonfmu, fmi2_callbacks
from ftcf_fmu.engines.kernel import LOOPS, Progress, run_loop
from ftcf_fmu.engines.master_plan import call_plan, plan_transfers
from ftcf_fmu.errors import ScenarioError, SimulationError

__all__ = [
    "Component",
    "Connection",
    "CosimError",
    "Master",
    "ALGORITHMS",
    "check_fmu_file",
    "fmi2_callbacks",
]

ALGORITHMS = ("gauss-seidel", "jacobi")


class CosimError(SimulationError):
    """An FMI call failed during a co-simulation (names instance, call and time).

    ``instance``, ``call`` and ``time`` say where; ``rows`` is the recorded structured
    array of the communication points completed before the failure (``None`` if it
    failed before the first one).
    """

    def __init__(self, message: str, *, instance=None, call=None, time=None, rows=None):
        super().__init__(message)
        self.instance, self.call, self.time, self.rows = instance, call, time, rows


@dataclass(frozen=True)
class Component:
    """One FMU instance: its name, its ``.fmu`` file and the start values to set.

    ``state_outputs``: outputs known to be states (a strict-feedback plant's ``x``),
    taken to depend on no input when the FMU declares no dependencies for them (FMI 2.0
    would have them depend on every input: plain pythonfmu FMUs declare none)."""

    name: str
    fmu: Path
    start_values: Mapping[str, float | int | bool] = field(default_factory=dict)
    state_outputs: tuple[str, ...] = ()
    #: ``"me"``: the FMU's Model Exchange interface, integrated between communication
    #: points by ``integrator`` (:class:`ftcf_fmu.engines.me_slave.MESlave`)
    interface: str = "cs"
    integrator: object = None
    #: a Model Exchange FMU's continuous states set after its initialization
    #: (``(state, value)``: a plant FMU's scenario ``x0``)
    x0_states: tuple = ()


@dataclass(frozen=True)
class Connection:
    """``source`` output to ``target`` input, each written ``"instance.variable"``."""

    source: str
    target: str

    def split(self) -> tuple[tuple[str, str], tuple[str, str]]:
        out = []
        for end in (self.source, self.target):
            inst, sep, var = end.partition(".")
            if not sep or not inst or not var:
                raise ScenarioError(f"connection end {end!r} is not of the form instance.variable")
            out.append((inst, var))
        return out[0], out[1]


class _Instance:
    """An instantiated FMU with its variables, dependencies and log buffer."""

    def __init__(
        self, comp: Component, log: Callable[[str], None], registry: dict, t0: float = 0.0
    ) -> None:
        from fmpy import extract  # deferred: fmpy, 31 ms at start-up
        from fmpy.fmi2 import FMU2Slave  # deferred: fmpy, 31 ms at start-up

        path = Path(comp.fmu)
        self.name = comp.name
        me = comp.interface == "me"
        self.md = check_fmu_file(path, "modelExchange" if me else "coSimulation")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.fatal = False
        self.instantiated = False
        #: an FMU behind adapted calls (FMI 3.0, Model Exchange): its own instantiate
        #: and bindings of the fast loop
        self.adapted = me or str(self.md.fmiVersion).startswith("3")
        self.fmi3 = str(self.md.fmiVersion).startswith("3")
        self._init_deps(comp)
        if me:  # integrated here between communication points (engines/me_slave.py)
            from ftcf_fmu.engines.me_slave import MESlave  # deferred: 16 ms at start-up

            self.unzipdir = None
            self.fmu = MESlave(
                path,
                self.md,
                comp.name,
                t0=t0,
                integrator=comp.integrator,
                x0_states=comp.x0_states,
            )
            self.messages = self.fmu.messages
            self._logger3 = None
            return
        pythonfmu = "pythonfmu" in str(self.md.generationTool or "").lower()
        self.unzipdir = extract_pythonfmu(path) if pythonfmu else extract(str(path))

        def logger(env, instance, status, category, message):
            # Attribute the message by the instance name the FMU passes: fmpy's logger
            # proxy sends every FMU's messages to the logger registered last.
            text = message.decode(errors="replace")
            name = instance.decode(errors="replace") if instance else comp.name
            target = registry.get(name, self)
            target.messages.append(text)
            if status:  # fmi2OK's messages (which law runs, say) are kept, not printed
                log(f"[{target.name}] {text}")

        if self.fmi3:  # a user's FMI 3.0 plant, behind the FMI 2.0 calls (engines/fmi3.py)
            from ftcf_fmu.engines.fmi3 import Fmi3AsFmi2  # deferred: 1 ms at start-up

            def logger3(env, status, category, message):
                text = message.decode(errors="replace")
                self.messages.append(text)
                if status:
                    log(f"[{self.name}] {text}")

            self._logger3 = logger3
            self.fmu = Fmi3AsFmi2(self.md, self.unzipdir, comp.name)
        else:
            self._cb = fmi2_callbacks(logger)
            self.fmu = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=self.unzipdir,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=comp.name,
            )

    def _init_deps(self, comp: Component) -> None:
        """The direct dependencies of each output, by name (None: on all inputs)."""
        inputs = [v for v in self.md.modelVariables if v.causality == "input"]
        self.inputs = {v.name for v in inputs}
        self.deps: dict[str, set[str]] = {}
        for u in self.md.outputs:
            if u.dependencies is None and u.variable.name in comp.state_outputs:
                self.deps[u.variable.name] = set()
            elif u.dependencies is None:
                self.deps[u.variable.name] = set(self.inputs)
            else:
                self.deps[u.variable.name] = {d.name for d in u.dependencies}

    def vr(self, name: str) -> int:
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise ScenarioError(f"{self.name} has no variable {name!r}") from None

    def name_of(self, vr: int) -> str:
        """The name of the Real variable with value reference ``vr``."""
        for name, v in self.vars.items():
            if v.valueReference == vr and v.type in ("Real", "Float64"):
                return name
        raise ScenarioError(f"{self.name} has no Real variable with value reference {vr}")


class _Caller:
    """One FMI call of the set-up: remembered for the watchdog (``state["setup"]``), and
    fmpy's exception turned into a :class:`CosimError` naming the instance, the call,
    the time and what the FMU logged during the call."""

    def __init__(self, state: dict) -> None:
        self.state = state

    def __call__(self, i: _Instance, name: str, fn, *args):
        from fmpy.fmi1 import FMICallException  # deferred: fmpy, 28 ms at start-up

        self.state["setup"] = (i.name, name)
        seen = len(i.messages)
        try:
            return fn(*args)
        except FMICallException as exc:
            if getattr(exc, "status", None) == 4 or "status 4" in str(exc):
                i.fatal = True
            new = " | ".join(m.replace("\n", " ") for m in i.messages[seen:])
            said = f"; the FMU said: {new}" if new else ""
            raise CosimError(
                f"{i.name}: {name} failed at t = {self.state['t']:g} ({exc}){said}",
                instance=i.name,
                call=name,
                time=self.state["t"],
            ) from None


class Master:
    """Connect FMUs and run them with a fixed communication step.

    Parameters
    ----------
    components : iterable of Component
    connections : iterable of Connection
    step : float
        Communication step ``h > 0``.
    start_time : float
    algorithm : {"gauss-seidel", "jacobi"}
    record : iterable of str
        ``"instance.variable"`` names recorded at every communication point.
    log : callable, optional
        Receives every message the FMUs log (default: dropped).
    periods, input_noise, input_limits : mapping, optional
        The loop between the FMUs (docs/scenarios.md, "The loop").
    loop : {None, "c", "python"}
        The stepping loop (:mod:`ftcf_fmu.engines.kernel`): None, C over the FMUs'
        functions where it can run (a C compiler, no Model Exchange instance, not
        ``FTCF_NO_COMPILED=1``), else Python; ``"c"`` raises where C cannot run.
    """

    def __init__(
        self,
        components: Iterable[Component],
        connections: Iterable[Connection],
        *,
        step: float,
        start_time: float = 0.0,
        algorithm: str = "gauss-seidel",
        record: Iterable[str] = (),
        log: Callable[[str], None] | None = None,
        periods: Mapping[str, int] | None = None,
        input_noise: Mapping[str, np.ndarray] | None = None,
        input_limits: Mapping[str, tuple[float, float]] | None = None,
        loop: str | None = None,
    ) -> None:
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ScenarioError(f"communication step = {step!r} is outside (0, inf)")
        if algorithm not in ALGORITHMS:
            raise ScenarioError(f"algorithm = {algorithm!r} is not one of {ALGORITHMS}")
        self.components = list(components)
        names = [c.name for c in self.components]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ScenarioError(f"instance names {sorted(dup)} are used twice")
        self.connections = list(connections)
        self.step = float(step)
        self.start_time = float(start_time)
        self.algorithm = algorithm
        self.record = list(record)
        self.log = log or (lambda msg: None)
        # The loop between the FMUs (docs/scenarios.md, "The loop"): an instance stepped
        # every N communication steps (its inputs read and its outputs held in between),
        # noise added to an input ("inst.var" -> one value per communication point) and
        # an input clipped to [lo, hi] as it is set.
        self.periods = {k: int(v) for k, v in (periods or {}).items()}
        for name, k in self.periods.items():
            if name not in names or k < 1:
                raise ScenarioError(f"period of {name!r}: {k!r} (an instance, >= 1 steps)")
        self.input_noise = dict(input_noise or {})
        self.input_limits = dict(input_limits or {})
        if loop not in (None, *LOOPS):
            raise ScenarioError(
                f"loop = {loop!r} is not one of {LOOPS} or None (C where it can run)"
            )
        #: the stepping loop asked for (None: C where it can run, else Python) and, after
        #: :meth:`run`, the one that ran ("c" or "python") and its wall time in seconds
        self.loop_choice, self.loop, self.loop_seconds = loop, None, None

    # ---------------------------------------------------------------- planning
    def _plan(self, inst: dict[str, _Instance]):
        """Check the wiring and derive the transfer order (:mod:`~ftcf_fmu.engines.
        master_plan`)."""
        return plan_transfers(self, inst)

    # --------------------------------------------------------------------- run
    def run(
        self,
        stop_time: float,
        *,
        progress: Callable[[int, int], None] | None = None,
        call_timeout: float | None = None,
        on_hang: Callable[[CosimError], None] | None = None,
    ):
        """Run from ``start_time`` to ``stop_time``; returns the recorded structured array.

        The array has a field ``time`` and one per recorded variable, one row per
        communication point ``t_k = t0 + k h``, ``k = 0..N``.

        ``call_timeout`` (seconds): a watchdog thread calls ``on_hang`` with a
        :class:`CosimError` naming the instance, the FMI call and the time (and the rows
        completed) when one FMI call has not returned for that long. A call into an FMU
        cannot be interrupted from Python, so ``on_hang`` decides what to do (``ftcf
        run`` writes the partial result and ends the process); without it the watchdog
        only logs.
        """
        steps = self._steps(stop_time)
        inst: dict[str, _Instance] = {}
        prog = Progress()
        state = {
            "t": self.start_time,
            "progress": prog,
            "labels": [],
            "setup": ("?", "fmi2Instantiate"),
        }
        done = None
        if call_timeout is not None:
            done = self._watchdog(state, float(call_timeout), on_hang)
        call = _Caller(state)
        try:
            self._instantiate(inst, state)
            transfers = self._plan(inst)
            self._initialise(inst, transfers, call)
            rec = [(name.partition(".")[0], name.partition(".")[2]) for name in self.record]
            data, column_of = self._loop(inst, transfers, rec, steps, state, progress)
        except CosimError as exc:
            blamed = self._blame(exc, state)
            if blamed is not None:
                raise blamed from None
            raise
        finally:
            if done is not None:
                done.set()
            self._teardown(inst)
        out = self._rows(data, column_of)
        bad = self._first_non_finite(out)
        if bad is not None:
            raise self._non_finite_error(out, bad)
        return out

    # ------------------------------------------------------------ the phases
    def _steps(self, stop_time: float) -> int:
        """The number of communication steps to ``stop_time`` (a whole number >= 1)."""
        span = (float(stop_time) - self.start_time) / self.step
        steps = int(round(span))
        if steps < 1 or abs(span - steps) > 1e-6 * max(1.0, span):
            raise ScenarioError(
                f"stop time {stop_time:g} is not a whole number (>= 1) of steps "
                f"{self.step:g} after {self.start_time:g}"
            )
        return steps

    def _instantiate(self, inst: dict[str, _Instance], state: dict) -> None:
        """Load and instantiate every component, in order, into ``inst``."""
        for comp in self.components:
            state["setup"] = (comp.name, "fmi2Instantiate")
            i = _Instance(comp, self.log, inst, self.start_time)
            inst[comp.name] = i
            try:
                if i.adapted:
                    i.fmu.instantiate(loggingOn=True, logMessage=i._logger3)
                else:
                    i.fmu.instantiate(loggingOn=True, callbacks=i._cb)
            except Exception as exc:
                raise CosimError(f"{i.name}: fmi2Instantiate failed ({exc})") from None
            i.instantiated = True

    def _initialise(self, inst: dict[str, _Instance], transfers, call) -> None:
        """Set up, enter initialization mode, set the start values, exchange the
        connected values once, and leave initialization mode, every component."""
        t0 = self.start_time
        for comp in self.components:
            i = inst[comp.name]
            call(i, "fmi2SetupExperiment", i.fmu.setupExperiment, None, t0)
            call(i, "fmi2EnterInitializationMode", i.fmu.enterInitializationMode)
            self._set_start(i, comp.start_values, call)
        self._exchange(transfers, call)
        for comp in self.components:
            i = inst[comp.name]
            call(i, "fmi2ExitInitializationMode", i.fmu.exitInitializationMode)

    @staticmethod
    def _teardown(inst: dict[str, _Instance]) -> None:
        """Terminate and free every instance that was instantiated and is not fatal
        (the standard allows no call on an instance after fmi2Fatal), then remove the
        extracted files of every freed FMU that runs no Python: its library stays loaded
        (fmpy does not unload it), and the standard needs the resources only until
        fmi2FreeInstance. A pythonfmu FMU's folder stays while the process lives, one
        per content, for every later instance of the same bytes
        (:func:`~ftcf_fmu.engines.fmu_files.extract_pythonfmu`)."""
        for i in inst.values():
            if not i.instantiated or i.fatal:
                continue
            try:
                i.fmu.terminate()
            except Exception:
                pass
            try:
                i.fmu.freeInstance()
            except Exception:
                continue
            if i.unzipdir is None:  # a Model Exchange FMU's adapter removed its own
                continue
            if "pythonfmu" not in str(i.md.generationTool or "").lower():
                shutil.rmtree(i.unzipdir, ignore_errors=True)
            # a pythonfmu FMU's folder is its content's, kept for the next instances and
            # removed at exit (extract_pythonfmu)

    def _blame(self, exc: CosimError, state: dict) -> CosimError | None:
        """Attach the rows completed before a failure to ``exc``; if an output went
        non-finite before it, that is the fault: the error naming it (else None)."""
        if "data" not in state:
            return None
        data, column_of = state.pop("data")
        rows = self._rows(data[: state["progress"].rows], column_of)
        exc.rows = rows
        bad = self._first_non_finite(rows)
        if bad is None:
            return None
        return self._non_finite_error(rows, bad, then=exc)

    @staticmethod
    def _non_finite_error(rows: np.ndarray, bad, then: CosimError | None = None) -> CosimError:
        k, names = bad
        t_bad = float(rows["time"][k])
        text = f"{', '.join(names)} not finite at t = {t_bad:g} (read with fmi2GetReal)"
        return CosimError(
            text if then is None else f"{text}; then {then}",
            instance=names[0].partition(".")[0],
            call="fmi2GetReal",
            time=t_bad,
            rows=rows[:k],
        )

    def _watchdog(self, state: dict, timeout: float, on_hang):
        """Start the thread of ``run``'s ``call_timeout``; returns the event that stops it.

        The loop stores the index of the call it is in and the communication point
        (``state["progress"]``, also from C); the same call at the same point for
        ``timeout`` seconds is a hang."""
        done = threading.Event()

        def watch():
            last, since = None, time.monotonic()
            while not done.wait(min(0.5, timeout / 4)):
                prog = state["progress"]
                key = (prog.call, prog.k, state["setup"])
                if key != last:
                    last, since = key, time.monotonic()
                    continue
                if time.monotonic() - since < timeout:
                    continue
                j = prog.call
                iname, call = state["labels"][j] if j >= 0 else state["setup"]
                t = self.start_time + prog.k * self.step if j >= 0 else state["t"]
                rows = None
                if "data" in state:
                    data, column_of = state["data"]
                    rows = self._rows(data[: prog.rows], column_of)
                exc = CosimError(
                    f"{iname}: {call} did not return within {timeout:g} s at "
                    f"t = {t:g} (the FMU hangs)",
                    instance=iname,
                    call=call,
                    time=t,
                    rows=rows,
                )
                if on_hang is None:
                    self.log(str(exc))
                else:
                    on_hang(exc)
                return

        threading.Thread(target=watch, name="ftcf-watchdog", daemon=True).start()
        return done

    def _first_non_finite(self, rows: np.ndarray):
        """``(row, [recorded names])`` of the first row with a non-finite value, or None."""
        if not len(rows) or not self.record:
            return None
        ok = np.all([np.isfinite(rows[n]) for n in self.record], axis=0)
        if ok.all():
            return None
        k = int(np.argmin(ok))
        return k, [n for n in self.record if not np.isfinite(rows[n][k])]

    def _rows(self, data: np.ndarray, column_of: list[int]) -> np.ndarray:
        """The recorded columns of the first ``len(data)`` communication points."""
        k = len(data)
        out = np.empty(k, dtype=[("time", "f8")] + [(n, "f8") for n in self.record])
        out["time"] = self.start_time + self.step * np.arange(k)
        for pos, name in enumerate(self.record):
            out[name] = data[:, column_of[pos]]
        return out

    def _loop(self, inst, transfers, rec, steps, state, progress):
        """The stepping loop (:func:`ftcf_fmu.engines.kernel.run_loop`: in C over the
        FMUs' own functions where it can run, else in Python); returns the recorded rows
        and each recorded variable's column.

        Every transferred output has a column of the row of its communication point:
        a transfer reads the outputs into that row and sets the inputs from it, so a
        recorded variable that is also transferred costs no call of its own, and
        nothing is allocated per step. fmpy's wrappers (argument conversion, status
        checks, call logging) cost about as much as a native FMU's own work, so they
        serve the setup only."""
        plan, column_of, transforms, col = self._call_plan(inst, transfers, rec)
        for name, z in self.input_noise.items():
            if len(z) < steps + 1:
                raise ScenarioError(
                    f"input noise of {name!r}: {len(z)} values for {steps + 1} communication "
                    "points (one a point is needed)"
                )
        data = np.empty((steps + 1, max(col, 1)))
        state["data"] = (data, column_of)
        state["labels"] = [(p[0], p[1]) for p in plan] + [(n, "fmi2DoStep") for n in inst]
        prog = state["progress"]
        began = time.perf_counter()
        self.loop, failed = run_loop(
            inst,
            plan,
            transforms,
            self.periods,
            data,
            t0=self.start_time,
            h=self.step,
            prog=prog,
            progress=progress,
            loop=self.loop_choice,
        )
        self.loop_seconds = time.perf_counter() - began
        if failed is not None:
            j, status = failed
            iname, call_name = state["labels"][j]
            i = inst[iname]
            if status == 4:
                i.fatal = True
            t = self.start_time + prog.k * self.step
            state["t"] = t
            if hasattr(i.fmu, "step_failure"):  # a Model Exchange FMU: why its step failed
                i.fmu.step_failure()
            said = " | ".join(m.replace("\n", " ") for m in i.messages[-5:])
            said = f"; the FMU said: {said}" if said else ""
            names = {2: "discard", 3: "error", 4: "fatal", 5: "pending"}
            raise CosimError(
                f"{iname}: {call_name} failed at t = {t:g} (status {status}, "
                f"{names.get(status, '?')}){said}",
                instance=iname,
                call=call_name,
                time=t,
            )
        del state["data"]
        return data, column_of

    def _call_plan(self, inst, transfers, rec):
        """:func:`~ftcf_fmu.engines.master_plan.call_plan` of this master."""
        return call_plan(self, inst, transfers, rec)

    def _exchange(self, transfers, call) -> None:
        if self.algorithm == "jacobi":
            values = [
                call(tr.src, "fmi2GetReal", tr.src.fmu.getReal, tr.src_vrs) for tr in transfers
            ]
            for tr, v in zip(transfers, values, strict=True):
                call(tr.dst, "fmi2SetReal", tr.dst.fmu.setReal, tr.dst_vrs, v)
            return
        for tr in transfers:
            v = call(tr.src, "fmi2GetReal", tr.src.fmu.getReal, tr.src_vrs)
            call(tr.dst, "fmi2SetReal", tr.dst.fmu.setReal, tr.dst_vrs, v)

    @staticmethod
    def _set_start(i: _Instance, values: Mapping, call) -> None:
        for name, value in values.items():
            var = i.vars.get(name)
            if var is None:
                raise ScenarioError(f"{i.name} has no variable {name!r}")
            vr = [var.valueReference]
            if var.type in ("Real", "Float64"):
                call(i, "fmi2SetReal", i.fmu.setReal, vr, [float(value)])
            elif var.type in ("Integer", "Enumeration") or var.type.startswith(("Int", "UInt")):
                call(i, "fmi2SetInteger", i.fmu.setInteger, vr, [int(value)])
            elif var.type == "Boolean":
                call(i, "fmi2SetBoolean", i.fmu.setBoolean, vr, [bool(value)])
            else:
                call(i, "fmi2SetString", i.fmu.setString, vr, [str(value)])

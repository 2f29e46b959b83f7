"""The Model Exchange engine: the scenario's native FMUs as Model Exchange FMUs,
connected here and integrated as one ODE by SUNDIALS CVODE (fmpy's libraries) called
in C over the FMUs' own functions (``c/me_driver.c``, :mod:`ftcf_fmu.engines.
me_driver`); :func:`scipy.integrate.solve_ivp` calling them from Python is the
cross-check (``method`` any of its methods).

The native controller, plant and reference FMUs (``ftcf_fmu.fmu.native.build``) hold
both FMI 2.0 interfaces in one binary. Here they are instantiated as
``fmi2ModelExchange``; the ODE's state is the plant's continuous states followed by
the controller's (the monolithic engine's order), and one evaluation of its
right-hand side at ``(t, y)`` is: ``fmi2SetTime`` on each FMU; the states into the
plant and the controller (``fmi2SetContinuousStates``); the reference's ``xd``,
``xd_dot`` and the plant's ``x`` into the controller; its ``u`` (clipped to the
loop's ``u_max``) into the plant; ``fmi2GetDerivatives`` of both. CVODE runs the
monolithic engine's method (Adams, fixed-point iteration: no Jacobian) at its
tolerances (:data:`ME_TOLERANCES`). The samples at
``t_k = t0 + k h`` read every output of the FMUs, as the co-simulation records them.

A plant FMU of the user's (``[plant] fmu``) takes the place of the native plant when it
has a Model Exchange interface (FMI 2.0 or 3.0: an FMI 3.0 FMU gets its own functions
for FMI 2.0's, :data:`FMI3_NAMES`): its continuous states join the ODE's, its
outputs ``plant.variables.x`` feed the controller and ``u`` drives its input
``plant.variables.u``. Such an FMU gets what FMI 2.0 asks of an integrator that the
project's FMUs do not need: ``fmi2CompletedIntegratorStep`` after every step (unless
the FMU says it is not needed), and its events. CVODE's root finding locates the zeros
of its event indicators (solve_ivp's terminal events on the cross-check path), its
``nextEventTime`` ends an integration piece at that time, and a step after which it asks
for event mode ends one there; at each the FMU goes through event mode and its event
iteration (:func:`~ftcf_fmu.engines.me_model.event_iteration`, the plant adapter's),
its states are read again and CVODE starts again from them. ``Trajectory.events`` counts
them.

What it cannot run: the baselines (discrete-time, co-simulation only), measurement
noise and a controller period (a sampled loop: use the cosim or sampled engine), a
plant FMU with no Model Exchange interface.
"""

from __future__ import annotations

import ctypes
import dataclasses
import warnings
from pathlib import Path

import numpy as np

from ftcf_fmu.engines import SOLVE_IVP_METHODS
from ftcf_fmu.engines.kernel import transform, wiring_plan
from ftcf_fmu.engines.me_model import (
    _STATUS,
    MAX_EVENT_ITERATIONS,
    MEError,
    MEEventError,
    _Model,
    event_iteration,
)
from ftcf_fmu.engines.monolithic import DEFAULT_TOLERANCES
from ftcf_fmu.errors import FallbackWarning, InputError, ScenarioError, SimulationError
from ftcf_fmu.paths import fmu_dir
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.trajectory import Trajectory, signal_columns

__all__ = ["ME_TOLERANCES", "MEError", "require_me_plant", "simulate_me"]

#: The engine's tolerances: the monolithic engine's (the filter states' absolute
#: tolerance 1e-4 is what keeps a 50 s run within its time target: at 1e-5 CVODE takes
#: twice the steps, docs/fmus.md)
ME_TOLERANCES = dict(DEFAULT_TOLERANCES)


def require_me_plant(sc: Scenario) -> None:
    """Refuse (ScenarioError, one line) a plant FMU this engine cannot integrate: one
    without a Model Exchange interface (FMI 2.0 or 3.0). Nothing to check for the other
    plants."""
    if sc.plant_fmu is None:
        return
    from fmpy import read_model_description  # deferred: fmpy, 34 ms at start-up

    md = read_model_description(str(sc.plant_fmu.path))
    if md.modelExchange is None:
        raise ScenarioError(
            f"scenario {sc.name!r}: the plant is an FMU ({sc.plant_fmu.path.name}) with no "
            "Model Exchange interface; the me engine integrates Model Exchange FMUs: a "
            "co-simulation-only plant FMU runs on the co-simulation master (ftcf run) and "
            "in the sampled engine (ftcf compare --engine sampled, tune, fair-tune)"
        )


def simulate_me(
    scenario: Scenario,
    *,
    step: float | None = None,
    stop_time: float | None = None,
    fmus: Path | None = None,
    rtol: float = ME_TOLERANCES["rtol"],
    atol: float = ME_TOLERANCES["atol"],
    filter_atol: float = ME_TOLERANCES["filter_atol"],
    method: str = "cvode",
) -> Trajectory:
    """Run ``sc`` with its native FMUs as Model Exchange FMUs (module docstring).

    ``method``: ``"cvode"``, SUNDIALS CVODE (fmpy's libraries) called in C
    (``c/me_driver.c``) over the FMUs' function pointers, with its root finding for a
    plant FMU's state events (where there is no C compiler or ``FTCF_NO_COMPILED`` is
    set: solve_ivp's RK45, a :class:`~ftcf_fmu.errors.FallbackWarning` and
    ``Trajectory.fallback`` say so); or a :func:`scipy.integrate.solve_ivp` method (the
    Python callback path, the cross-check, with solve_ivp's event location).

    Raises
    ------
    InputError
        ``method`` is none of these.
    ScenarioError
        The scenario asks for what this engine cannot do (noise, a period), or a
        native FMU is missing.
    SimulationError
        An FMU call failed (:class:`MEError`, naming the FMU, the call and its
        message), the integrator failed, or a state became non-finite.
    """
    sc = scenario
    from ftcf_fmu.engines.cosim import (  # deferred: 4 ms at start-up
        scenario_system,
        trajectory_from_record,
    )

    methods = ("cvode", *SOLVE_IVP_METHODS)
    if method not in methods:
        raise InputError(f"method = {method!r} is not one of {', '.join(methods)}")
    sc.require_continuous_loop("me engine")
    sc.require_full_state("me engine")
    require_me_plant(sc)
    fmus = Path(fmus) if fmus else fmu_dir()
    components, _, _ = scenario_system(sc, fmus, native=True)
    exp = sc.experiment
    n = sc.n
    t0, h, steps = exp.grid(step, stop_time)
    t = t0 + h * np.arange(steps + 1)

    models: dict[str, _Model] = {}
    registry: dict[str, _Model] = {}
    try:
        for comp in components:
            models[comp.name] = _Model(
                comp.name, Path(comp.fmu), dict(comp.start_values), t0, registry
            )
        return _run(sc, models, t, n, rtol, atol, filter_atol, method, trajectory_from_record)
    finally:
        for m in models.values():
            m.close()


class _Wiring:
    """The connections of the three FMUs, made from the closed loop's wiring
    (:func:`~ftcf_fmu.engines.kernel.wiring_plan`: reference -> controller -> the loop's
    clip -> plant, plant -> controller) over their value references and one row, the
    FMUs' initialization, and the record's columns."""

    def __init__(self, sc, models: dict, n: int) -> None:
        self.sc, self.models, self.n = sc, models, n
        ref, ctrl, plant = models["reference"], models["controller"], models["plant"]
        self.ref, self.ctrl, self.plant = ref, ctrl, plant
        self.wiring = self._plan()
        plan, transforms, columns, width = self.wiring
        self.col_x, self.col_ref = columns[("plant", "x")], columns[("reference", "xd")]
        self.u_col = columns[("plant", "u")]  # the u the plant gets
        self.row = (ctypes.c_double * width)()
        self._calls = [  # (FMU, its function, value references, how many, the row there)
            (
                models[part],
                fn,
                (ctypes.c_uint * len(refs))(*refs),
                len(refs),
                (ctypes.c_double * len(refs)).from_buffer(self.row, off * 8),
                transforms.get(j),
            )
            for j, (part, fn, refs, off) in enumerate(plan)
        ]
        self.sig_names = ["u"] + list(signal_columns(n))
        self.vr_sig, self.buf_sig = ctrl.reals(self.sig_names)
        self.xp, self.dxp = (ctypes.c_double * plant.nx)(), (ctypes.c_double * plant.nx)()
        self.xc, self.dxc = (ctypes.c_double * ctrl.nx)(), (ctypes.c_double * ctrl.nx)()

    def _plan(self):
        """``(plan, transforms, columns, width)``: the connections' calls (the clipped
        set's values clipped to the loop's ``u_max`` first), each output's and input's
        column, the row's width (:func:`~ftcf_fmu.engines.kernel.wiring_plan`)."""
        sc, n, ref, ctrl, plant = self.sc, self.n, self.ref, self.ctrl, self.plant
        vrs = {
            ("plant", "x"): [plant.vr[x] for x in sc.plant_x_names],
            ("plant", "u"): [plant.vr[sc.plant_u_name]],
            ("reference", "xd"): [ref.vr["xd"]],
            ("reference", "xd_dot"): [ref.vr["xd_dot"]],
            ("controller", "x"): [ctrl.vr[f"x[{m}]"] for m in range(1, n + 1)],
            ("controller", "xd"): [ctrl.vr["xd"]],
            ("controller", "xd_dot"): [ctrl.vr["xd_dot"]],
            ("controller", "u"): [ctrl.vr["u"]],
        }
        return wiring_plan(vrs, u_max=sc.loop.u_max)

    def connect(self, time: float, set_time: bool = True) -> float:
        """The exchange at ``time``: the ``u`` the plant receives (clipped)."""
        if set_time:  # in initialization mode the time is setupExperiment's
            self.ref.call("fmi2SetTime", ctypes.c_double(time))
        for model, fn, vr, k, at, tf in self._calls:
            if tf is not None:
                transform(tf, self.row, 0)
            model.call(fn, vr, k, at)
        return self.row[self.u_col]

    def set_states(self, time, y) -> None:
        nxp = len(self.xp)
        for m in self.models.values():
            m.call("fmi2SetTime", ctypes.c_double(time))
        self.xp[:] = y[:nxp].tolist()
        self.xc[:] = y[nxp:].tolist()
        self.plant.call("fmi2SetContinuousStates", self.xp, nxp)
        self.ctrl.call("fmi2SetContinuousStates", self.xc, len(self.xc))

    def initialize(self, t0: float):
        """Initialization: the inputs at ``t0`` (the controller's states follow them), then
        the event iteration (nothing to update) and continuous-time mode. The initial
        state ``[x_plant, x_controller]`` and the plant's next time event (or None)."""
        for m in self.models.values():
            m.call("fmi2EnterInitializationMode")
        self.connect(t0, set_time=False)
        t_event = None
        for m in self.models.values():
            m.call("fmi2ExitInitializationMode")
            nxt = event_iteration(m, t0, m.name)  # the project's FMUs: no events, None
            if m is self.plant:
                t_event = nxt
            m.call("fmi2EnterContinuousTimeMode")
        self.connect(t0)
        self.plant.call("fmi2GetContinuousStates", self.xp, len(self.xp))
        self.ctrl.call("fmi2GetContinuousStates", self.xc, len(self.xc))
        y0 = np.concatenate((np.array(self.xp[:]), np.array(self.xc[:])))
        if not np.all(np.isfinite(y0)):
            raise SimulationError(f"scenario {self.sc.name!r}: the initial state is not finite")
        return y0, t_event

    def columns(self) -> list[str]:
        sc = self.sc
        u_col = f"plant.{sc.plant_u_name}" if sc.loop.u_max is not None else "controller.u"
        cols = ["time"] + [f"plant.{x}" for x in sc.plant_x_names]
        cols += ["reference.xd", "reference.xd_dot", u_col]
        return cols + [f"controller.{c}" for c in signal_columns(self.n)]


def _run(sc, models, t, n, rtol, atol, filter_atol, method, from_record):
    w = _Wiring(sc, models, n)
    y0, t_event = w.initialize(t[0])
    loop = _Loop(sc, w.plant, w.ctrl, w.set_states, w.connect, w.xp, w.dxp, w.dxc)
    loop.t_event = t_event
    atol_v = np.full(y0.size, atol)
    off = len(w.xp) if sc.plant_fmu is not None else n  # the controller's states follow
    atol_v[off : off + 2 * (n - 1)] = filter_atol  # the monolithic engine's filter states
    cols = w.columns()
    rec = np.zeros(t.size, dtype=[(c, float) for c in cols])
    fallback = None
    if method == "cvode":
        from ftcf_fmu.engines.me_driver import me_driver  # deferred: 5 ms at start-up

        driver = me_driver()
        if driver is not None:
            R = _run_compiled(driver, loop, models, t, rtol, atol_v, y0, w)
            for i, c in enumerate(cols):
                rec[c] = R[:, i]
            how = "cvode (SUNDIALS CVODE, fmpy's, in c/me_driver.c over the FMUs' functions)"
            traj = from_record(sc, rec)
            events = loop.events if loop.user else None
            return dataclasses.replace(traj, engine="me", method=how, events=events)
        method = "RK45"  # no C compiler, or FTCF_NO_COMPILED: solve_ivp, said in the record
        fallback = "cvode needs the compiled driver (a C compiler); solve_ivp's RK45 ran"
        warnings.warn(f"scenario {sc.name!r}: the me engine's {fallback}", FallbackWarning, 2)

    def record(k):
        u = w.connect(t[k])
        w.ctrl.call("fmi2GetReal", w.vr_sig, len(w.sig_names), w.buf_sig)
        x, r = w.row[w.col_x : w.col_x + n], w.row[w.col_ref : w.col_ref + 2]
        rec[k] = (t[k], *x, *r, u, *w.buf_sig[1:])

    _run_solve_ivp(loop, method, t, y0, rtol, atol_v, record)
    how = f"{method} (scipy solve_ivp over the FMUs' functions)"
    traj = from_record(sc, rec)
    return dataclasses.replace(
        traj,
        engine="me",
        method=how,
        fallback=fallback,
        events=loop.events if loop.user else None,
    )


class _Stop(Exception):
    pass


class _Loop:
    """The closed loop through the FMUs (:func:`_run`'s functions), and what the two
    integrations share: the right-hand side, the plant's event indicators and its
    event handling."""

    def __init__(self, sc, plant, ctrl, set_states, connect, xp, dxp, dxc) -> None:
        self.sc, self.plant, self.ctrl = sc, plant, ctrl
        self.set_states, self.connect = set_states, connect
        self.xp, self.dxp, self.dxc = xp, dxp, dxc
        self.user = sc.plant_fmu is not None
        self.needs_completed, self.nz = _event_needs(plant) if self.user else (False, 0)
        self.z = (ctypes.c_double * max(self.nz, 1))()
        self._z_at: tuple | None = None  # the (t, y) the indicators in self.z are of
        self.t_event: float | None = None
        self.events = 0

    def rhs(self, time, y):
        if not np.all(np.isfinite(y)):
            raise _Stop(time)
        self.set_states(time, y)
        self.connect(time)
        self.plant.call("fmi2GetDerivatives", self.dxp, len(self.dxp))
        self.ctrl.call("fmi2GetDerivatives", self.dxc, len(self.dxc))
        return np.concatenate((np.frombuffer(self.dxp), np.frombuffer(self.dxc)))

    def indicator(self, i: int):
        """solve_ivp's event function of the plant's indicator ``i`` (terminal)."""

        def z(time, y):
            at = (time, np.asarray(y).tobytes())
            if at != self._z_at:  # solve_ivp asks each indicator at the same (t, y)
                self.set_states(time, y)
                self.connect(time)
                self.plant.call("fmi2GetEventIndicators", self.z, self.nz)
                self._z_at = at
            return self.z[i]

        z.terminal = True
        return z

    def event(self, time: float, y: np.ndarray) -> tuple[np.ndarray, float]:
        """The plant's event at ``time`` (state ``y``): event mode, its event iteration
        (and the time events due then), continuous-time mode, its states read again.
        Returns the state after it and the next stop (the next time event or inf)."""
        plant = self.plant
        self._z_at = None  # the event may change the indicators at the same (t, y)
        self.set_states(time, y)
        self.connect(time)
        for _ in range(MAX_EVENT_ITERATIONS):
            self.events += 1
            plant.call("fmi2EnterEventMode")
            self.t_event = event_iteration(plant, time, "plant")
            plant.call("fmi2EnterContinuousTimeMode")
            if self.t_event is None or self.t_event > time + 1e-12 * (1 + abs(time)):
                break
        else:
            raise MEEventError(
                f"plant: {plant.md.modelName} keeps asking for a time event at t = {time:g}"
            )
        nxp = len(self.xp)
        plant.call("fmi2GetContinuousStates", self.xp, nxp)
        y = np.array(y, dtype=float)
        y[:nxp] = self.xp[:]
        return y, np.inf if self.t_event is None else self.t_event

    def stop(self, end: float) -> float:
        return end if self.t_event is None else min(self.t_event, end)


def _run_solve_ivp(loop: _Loop, method, t, y0, rtol, atol_v, record) -> None:
    """The cross-check: solve_ivp over the FMUs in pieces between the plant's events
    (its indicators as terminal event functions, its time events as a piece's end);
    ``record(k)`` reads sample ``k`` with the FMUs set to it. scipy is imported here, not
    by the engine: CVODE's runs do not pay its import (about 0.4 s)."""
    from scipy.integrate import solve_ivp  # deferred: scipy, 400 ms at start-up

    sc, end = loop.sc, float(t[-1])
    hooks = [_integrator_steps(loop)] if loop.user else []
    hooks += [loop.indicator(i) for i in range(loop.nz)]
    t0, y, k = float(t[0]), np.array(y0, dtype=float), 0
    while True:
        stop = loop.stop(end)
        k_end = int(np.searchsorted(t, stop, side="right"))
        try:
            sol = solve_ivp(
                loop.rhs,
                (t0, stop),
                y,
                method=method,
                t_eval=t[k:k_end],
                rtol=rtol,
                atol=atol_v,
                events=hooks or None,
                dense_output=True,
            )
        except _Stop as exc:
            raise SimulationError(_diverged(sc, exc.args[0])) from None
        except MEError as exc:
            raise type(exc)(f"scenario {sc.name!r}: {exc}") from None
        if sol.status < 0:
            raise SimulationError(f"scenario {sc.name!r}: the integrator stopped: {sol.message}")
        t_end = stop
        if sol.status == 1:  # a terminal event: an indicator's zero, its side taken past it
            roots = [(float(te[0]), i) for i, te in enumerate(sol.t_events) if len(te)]
            t_root, i = min(roots)
            t_end = _past_root(hooks[i], sol.sol, t0, t_root, stop)
        k0 = k
        for j in range(k0, k_end):
            if t[j] > t_end:
                break
            loop.set_states(t[j], sol.sol(t[j]))
            record(j)
            k = j + 1
        if k > t.size - 1 and t_end >= end:
            return
        y_end = sol.sol(t_end)
        y, _ = loop.event(t_end, y_end)
        t0 = t_end


def _past_root(z, dense, t0: float, t_root: float, stop: float) -> float:
    """The first time after ``t_root`` (solve_ivp's located zero of the indicator ``z``,
    on either side of it, or on it) where ``z`` has the sign opposite to its sign before
    the zero, strictly: the event's time, as a Model Exchange integrator takes it (from
    the near side or the zero itself the next piece would find the same zero again)."""
    tiny = 1e-12 * (1 + abs(t_root))
    t_before = max(t0, t_root - 1e3 * tiny)
    before = np.sign(z(t_before, dense(t_before)))
    t, dt = t_root, tiny
    while np.sign(z(t, dense(t))) != -before and t < stop:
        t, dt = min(t_root + dt, stop), 2 * dt
    return t


def _diverged(sc: Scenario, time: float) -> str:
    return (
        f"scenario {sc.name!r}: the closed-loop state became non-finite at t = {time:g} "
        "(the loop diverged)"
    )


def _event_needs(plant: _Model) -> tuple[bool, int]:
    """Whether the plant needs fmi2CompletedIntegratorStep, and its event indicators."""
    me = plant.md.modelExchange
    return bool(getattr(me, "needsCompletedIntegratorStep", True)), int(
        plant.md.numberOfEventIndicators or 0
    )


def _asked(plant: _Model, what: str, time: float) -> str:
    return (
        f"plant: {plant.md.modelName} asked for {what} at t = {time:g} after a step; the "
        "solve_ivp cross-check handles state and time events, not one asked for there: "
        "run --method cvode (the default)"
    )


def _run_compiled(driver, loop: _Loop, models, t, rtol, atol_v, y0, w) -> np.ndarray:
    """The integration and the samples in C (``c/me_driver.c``): CVODE over the FMUs'
    own function pointers, the connections the calls of :func:`_run`'s wiring ``w``
    (:class:`_Wiring`), the plant's events handled here (:meth:`_Loop.event`) between the
    pieces. Returns the records (time, x, xd, xd_dot, u, the controller's outputs after
    u); a failure is the Python path's error."""
    from ftcf_fmu.engines.me_driver import ME_CALLS  # deferred: 5 ms at start-up

    sc, plant = loop.sc, loop.plant
    y0 = np.array(y0, dtype=float)
    if loop.t_event is not None and loop.t_event <= t[0] + 1e-12 * (1 + abs(t[0])):
        y0, _ = loop.event(float(t[0]), y0)  # a time event due at the start
    order = (models["reference"], models["controller"], plant)
    R, info = driver.run(
        [(m.fmu.component, m._fns, m.nx, m.fmi3) for m in order],
        wiring=w.wiring,
        vr_sig=list(w.vr_sig),
        n=sc.n,
        needs_completed=loop.needs_completed,
        nz=loop.nz,
        rtol=rtol,
        atol=atol_v,
        t=t,
        y0=y0,
        t_stop=loop.t_event,
        on_event=lambda info, y: loop.event(info["t"], y),
    )
    code, time = info["code"], info["t"]
    if code == 0:
        return R
    who = f"scenario {sc.name!r}"
    if code == 1:
        m = order[info["model"]]
        status = _STATUS.get(info["index"], info["index"])
        raise MEError(
            f"{who}: {m.name}: {ME_CALLS[info['call']]} returned {status}: {m.last_message()}"
        )
    if code == 2:
        raise SimulationError(_diverged(sc, time))
    if code == 4:
        raise MEEventError(f"{who}: plant: {plant.md.modelName} asked to terminate at t = {time:g}")
    raise SimulationError(
        f"{who}: the integrator stopped: CVODE failed with flag {info['index']} at t = {time:g}"
    )


def _integrator_steps(loop: _Loop):
    """solve_ivp's event function for a user's plant FMU: at each accepted step ``(t, y)``
    the FMUs are set to it and the plant's ``fmi2CompletedIntegratorStep`` is called
    (unless its model description says it is not needed). An FMU that asks there for
    event mode or termination stops the run (:class:`MEError`)."""

    def hook(time: float, y) -> float:
        if loop.needs_completed:
            loop.set_states(time, y)
            loop.connect(time)
            enter, terminate = loop.plant.completed_step()
            if enter or terminate:
                raise MEError(_asked(loop.plant, "event mode" if enter else "termination", time))
        return 1.0

    return hook

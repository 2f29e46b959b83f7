"""The Model Exchange engine: the scenario's native FMUs as Model Exchange FMUs,
connected here and integrated as one ODE by :func:`scipy.integrate.solve_ivp`.

The native controller, plant and reference FMUs (``ftcf_fmu.fmu.native.build``) hold
both FMI 2.0 interfaces in one binary. Here they are instantiated as
``fmi2ModelExchange``; the ODE's state is the plant's continuous states followed by
the controller's (the monolithic engine's order), and one evaluation of its
right-hand side at ``(t, y)`` is: ``fmi2SetTime`` on each FMU; the states into the
plant and the controller (``fmi2SetContinuousStates``); the reference's ``xd``,
``xd_dot`` and the plant's ``x`` into the controller; its ``u`` (clipped to the
loop's ``u_max``) into the plant; ``fmi2GetDerivatives`` of both. The integrator
and its settings are the monolithic engine's (:data:`ftcf_fmu.engines.monolithic.
DEFAULT_TOLERANCES`, the filter states' own absolute tolerance), so the two engines
integrate the same ODE, one through the FMUs' generated C and one through the
project's Python (``tests/test_modelexchange.py``: equal to the oracle's stated
accuracy on the five paper cases). The samples at ``t_k = t0 + k h`` read every output
of the FMUs, as the co-simulation records them.

A plant FMU of the user's (``[plant] fmu``) takes the place of the native plant when it
has a Model Exchange interface (FMI 2.0 or 3.0: an FMI 3.0 FMU gets its own functions
for FMI 2.0's, :data:`FMI3_NAMES`): its continuous states join the ODE's, its
outputs ``plant.variables.x`` feed the controller and ``u`` drives its input
``plant.variables.u``. Such an FMU gets what FMI 2.0 asks of an integrator that the
project's FMUs do not need: ``fmi2CompletedIntegratorStep`` after every accepted step
(unless the FMU says it is not needed), and its event indicators are watched: this
engine does not locate events, so an indicator that changes sign, or an FMU that asks
for event mode, stops the run with a message naming the time (the co-simulation master
runs such an FMU, whose own solver handles its events).

What it cannot run: the baselines (discrete-time, co-simulation only), measurement
noise and a controller period (a sampled loop: use the cosim or sampled engine), a
plant FMU with no Model Exchange interface.
"""

from __future__ import annotations

import ctypes
import dataclasses
from pathlib import Path

import numpy as np

from ftcf_fmu.engines.me_model import _STATUS, MEError, _Model
from ftcf_fmu.engines.monolithic import DEFAULT_TOLERANCES
from ftcf_fmu.errors import InputError, ScenarioError, SimulationError
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.trajectory import Trajectory, signal_columns

__all__ = ["MEError", "require_me_plant", "simulate_me"]


def require_me_plant(sc: Scenario) -> None:
    """Refuse (ScenarioError, one line) a plant FMU this engine cannot integrate: one
    without a Model Exchange interface (FMI 2.0 or 3.0). Nothing to check for the other
    plants."""
    if sc.plant_fmu is None:
        return
    from fmpy import read_model_description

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
    rtol: float = DEFAULT_TOLERANCES["rtol"],
    atol: float = DEFAULT_TOLERANCES["atol"],
    filter_atol: float = DEFAULT_TOLERANCES["filter_atol"],
    method: str = "dopri5",
) -> Trajectory:
    """Run ``sc`` with its native FMUs as Model Exchange FMUs (module docstring).

    ``method``: ``"dopri5"``, the integration in C (``c/me_driver.c``: solve_ivp's RK45,
    step for step, over the FMUs' function pointers; solve_ivp's RK45 where no C compiler
    is there), or a :func:`scipy.integrate.solve_ivp` method (the Python callback path,
    the cross-check).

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
    from scipy.integrate import solve_ivp

    sc = scenario
    from ftcf_fmu.engines import SOLVE_IVP_METHODS
    from ftcf_fmu.engines.cosim import scenario_system, trajectory_from_record
    from ftcf_fmu.fmu.paths import fmu_dir

    methods = ("dopri5", *SOLVE_IVP_METHODS)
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
        return _run(
            sc, models, t, n, rtol, atol, filter_atol, method, solve_ivp, trajectory_from_record
        )
    finally:
        for m in models.values():
            m.close()


def _run(sc, models, t, n, rtol, atol, filter_atol, method, solve_ivp, from_record):
    ref, ctrl, plant = models["reference"], models["controller"], models["plant"]
    c_in = [f"x[{m}]" for m in range(1, n + 1)] + ["xd", "xd_dot"]
    x_names, u_name = sc.plant_x_names, sc.plant_u_name
    vr_ref, buf_ref = ref.reals(["xd", "xd_dot"])
    vr_px, buf_px = plant.reals(list(x_names))
    vr_cin, buf_cin = ctrl.reals(c_in)
    vr_u, buf_u = ctrl.reals(["u"])
    vr_pu, buf_pu = plant.reals([u_name])
    sig_names = ["u"] + list(signal_columns(n))
    vr_sig, buf_sig = ctrl.reals(sig_names)
    nxp, nxc = plant.nx, ctrl.nx
    xp = (ctypes.c_double * nxp)()
    xc = (ctypes.c_double * nxc)()
    dxp = (ctypes.c_double * nxp)()
    dxc = (ctypes.c_double * nxc)()
    u_max = sc.loop.u_max

    # Initialization: the inputs at t0 (the controller's states follow them), then the
    # event iteration (nothing to update) and continuous-time mode.
    for m in models.values():
        m.call("fmi2EnterInitializationMode")

    def connect(time: float, set_time: bool = True) -> float:
        if set_time:  # in initialization mode the time is setupExperiment's
            ref.call("fmi2SetTime", ctypes.c_double(time))
        ref.call("fmi2GetReal", vr_ref, 2, buf_ref)
        plant.call("fmi2GetReal", vr_px, n, buf_px)
        for m in range(n):
            buf_cin[m] = buf_px[m]
        buf_cin[n], buf_cin[n + 1] = buf_ref[0], buf_ref[1]
        ctrl.call("fmi2SetReal", vr_cin, n + 2, buf_cin)
        ctrl.call("fmi2GetReal", vr_u, 1, buf_u)
        u = buf_u[0]
        if u_max is not None:
            u = min(max(u, -u_max), u_max)
        buf_pu[0] = u
        plant.call("fmi2SetReal", vr_pu, 1, buf_pu)
        return u

    connect(t[0], set_time=False)
    for m in models.values():
        m.call("fmi2ExitInitializationMode")
        if any(m.discrete_update()):  # never, for these FMUs: they have no events
            raise MEError(f"{m.name}: asked for a discrete-state update or termination")
        m.call("fmi2EnterContinuousTimeMode")
    connect(t[0])
    plant.call("fmi2GetContinuousStates", xp, nxp)
    ctrl.call("fmi2GetContinuousStates", xc, nxc)
    y0 = np.concatenate((np.array(xp[:]), np.array(xc[:])))
    if not np.all(np.isfinite(y0)):
        raise SimulationError(f"scenario {sc.name!r}: the initial state is not finite")

    class _Stop(Exception):
        pass

    def set_states(time, y):
        for m in models.values():
            m.call("fmi2SetTime", ctypes.c_double(time))
        xp[:] = y[:nxp].tolist()
        xc[:] = y[nxp:].tolist()
        plant.call("fmi2SetContinuousStates", xp, nxp)
        ctrl.call("fmi2SetContinuousStates", xc, nxc)

    def rhs(time, y):
        if not np.all(np.isfinite(y)):
            raise _Stop(time)
        set_states(time, y)
        connect(time)
        plant.call("fmi2GetDerivatives", dxp, nxp)
        ctrl.call("fmi2GetDerivatives", dxc, nxc)
        return np.concatenate((np.frombuffer(dxp), np.frombuffer(dxc)))

    atol_v = np.full(y0.size, atol)
    off = nxp if sc.plant_fmu is not None else n  # the controller's states follow the plant's
    atol_v[off : off + 2 * (n - 1)] = filter_atol  # the monolithic engine's filter states
    u_col = f"plant.{u_name}" if u_max is not None else "controller.u"
    cols = ["time"] + [f"plant.{x}" for x in x_names]
    cols += ["reference.xd", "reference.xd_dot", u_col]
    cols += [f"controller.{c}" for c in signal_columns(n)]
    rec = np.zeros(t.size, dtype=[(c, float) for c in cols])
    if method == "dopri5":
        from ftcf_fmu.fmu.native.compiled import me_driver

        driver = me_driver()
        if driver is not None:
            vrs = {"ref": vr_ref, "px": vr_px, "cin": vr_cin, "u": vr_u, "pu": vr_pu, "sig": vr_sig}
            R = _run_compiled(
                driver, sc, models, t, n, rtol, atol_v, y0, {k: list(v) for k, v in vrs.items()}
            )
            for i, c in enumerate(cols):
                rec[c] = R[:, i]
            how = "dopri5 (c/me_driver.c over the FMUs' functions)"
            return dataclasses.replace(from_record(sc, rec), engine="me", method=how)
        method = "RK45"  # no C compiler: the same method in solve_ivp

    # A user's plant FMU: what FMI 2.0 asks of an integrator after each accepted step,
    # through solve_ivp's event hook (called once per accepted step, with its t and y;
    # it returns 1: never an event, the solution is unchanged).
    events = [_integrator_steps(plant, set_states, connect)] if sc.plant_fmu is not None else None
    try:
        sol = solve_ivp(
            rhs, (t[0], t[-1]), y0, method=method, t_eval=t, rtol=rtol, atol=atol_v, events=events
        )
    except _Stop as exc:
        raise SimulationError(_diverged(sc, exc.args[0])) from None
    except MEError as exc:
        raise MEError(f"scenario {sc.name!r}: {exc}") from None
    if sol.status != 0 or sol.y.shape[1] != t.size:
        raise SimulationError(f"scenario {sc.name!r}: the integrator stopped: {sol.message}")

    # The samples: every output the co-simulation records, read from the FMUs.
    Y = sol.y.T
    for k in range(t.size):
        set_states(t[k], Y[k])
        u = connect(t[k])
        ctrl.call("fmi2GetReal", vr_sig, len(sig_names), buf_sig)
        row = [t[k], *buf_px[:n], buf_ref[0], buf_ref[1], u, *buf_sig[1:]]
        rec[k] = tuple(row)
    how = f"{method} (scipy solve_ivp over the FMUs' functions)"
    return dataclasses.replace(from_record(sc, rec), engine="me", method=how)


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
        f"plant: {plant.md.modelName} asked for {what} at t = {time:g}; the me engine "
        "locates no events: run it on the co-simulation master (ftcf run)"
    )


def _sign_change(plant: _Model, k: int, time: float) -> str:
    return (
        f"plant: event indicator {k} of {plant.md.modelName} changed sign by t = "
        f"{time:g}; the me engine locates no events: run it on the co-simulation master "
        "(ftcf run)"
    )


def _run_compiled(driver, sc, models, t, n, rtol, atol_v, y0, vrs) -> np.ndarray:
    """The integration and the samples in C (``c/me_driver.c``): solve_ivp's RK45 over
    the FMUs' own function pointers, the connections' value references ``vrs`` those of
    :func:`_run`. Returns the records (time, x, xd, xd_dot, u, the controller's outputs
    after u); a failure is the Python path's error."""
    from ftcf_fmu.fmu.native.compiled import ME_CALLS

    ref, ctrl, plant = models["reference"], models["controller"], models["plant"]
    user = sc.plant_fmu is not None
    needed, nz = _event_needs(plant) if user else (False, 0)
    order = (ref, ctrl, plant)
    R, info = driver.run(
        [(m.fmu.component, m._fns, m.nx, m.fmi3) for m in order],
        vrs=vrs,
        n=n,
        u_max=sc.loop.u_max,
        hook=user,
        needs_completed=needed,
        nz=nz,
        rtol=rtol,
        atol=atol_v,
        t=t,
        y0=y0,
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
    if code == 3:
        raise SimulationError(
            f"{who}: the integrator stopped: Required step size is less "
            f"than spacing between numbers (t = {time:g})."
        )
    if code == 4:
        raise MEError(
            f"{who}: " + _asked(plant, "event mode" if info["index"] == 0 else "termination", time)
        )
    raise MEError(f"{who}: " + _sign_change(plant, info["index"], time))


def _integrator_steps(plant: _Model, set_states, connect):
    """solve_ivp's event function for a user's plant FMU: at each accepted step ``(t, y)``
    the FMUs are set to it, the plant's ``fmi2CompletedIntegratorStep`` is called (unless
    its model description says it is not needed) and its event indicators are compared
    with the last step's. An FMU that asks for event mode or termination, or whose
    indicator changes sign, stops the run (:class:`MEError`): this engine locates no
    events."""
    needed, nz = _event_needs(plant)
    z = (ctypes.c_double * nz)() if nz else None
    last: list = []

    def hook(time: float, y) -> float:
        set_states(time, y)
        connect(time)
        if needed:
            enter, terminate = plant.completed_step()
            if enter or terminate:
                raise MEError(_asked(plant, "event mode" if enter else "termination", time))
        if nz:
            plant.call("fmi2GetEventIndicators", z, nz)
            signs = [v > 0 for v in z]
            if last and signs != last[0]:
                k = next(i for i, (a, b) in enumerate(zip(signs, last[0], strict=True)) if a != b)
                raise MEError(_sign_change(plant, k, time))
            last[:] = [signs]
        return 1.0

    return hook

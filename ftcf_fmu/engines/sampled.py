"""In-process sampled engine: the co-simulation's semantics without FMI.

At ``t_k = t0 + k h`` the controller reads ``x(t_k)``, ``xd(t_k)``, ``xd_dot(t_k)``
and outputs ``u_k``; over ``[t_k, t_k + h)`` the plant takes one RK4 step with
``u_k`` held (:meth:`plants.base.Plant.hold_step`, the plant FMU's own step) and
the controller advances its state with its inputs held (docs/law.md §7). This is
exactly what the master does with the FMUs (Gauss-Seidel order reference ->
controller -> plant), so it is the oracle for every controller's FMU
(``tests/test_compare.py`` checks the FMUs against it) and the fast path for
tuning the baselines.

A *sampled controller* is any object with

* ``init(x0, xd0, xd_dot0, h) -> s`` (flat state vector),
* ``output(s, x, xd, xd_dot, h) -> (u, aux)`` (no side effects on ``s``),
* ``update(s, x, xd, xd_dot, h, aux) -> s_next``;

:class:`LawSampled` is the paper's law in that form (the controller FMU's
defaults: one explicit Euler step per communication step, reusing the
derivative evaluated with the output), and :mod:`ftcf_fmu.baselines` has the PID
and the ADRC.

The law and the plant's RK4 step run as the C generated from them
(:mod:`ftcf_fmu.compiled.cache`) where CasADi and a C compiler are there, else in numpy;
the two agree to rounding (``tests/test_native.py``).
"""

from __future__ import annotations

import math
import shutil

import numpy as np

from ftcf_fmu.core.controller import check_integrator
from ftcf_fmu.core.law import Law, Signals, hold_step
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.engines.me_slave import MESlave
from ftcf_fmu.errors import SimulationError
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.trajectory import Trajectory, nan_signals

__all__ = ["LawSampled", "simulate_sampled"]


class LawSampled:
    """The paper's law as a sampled controller (the controller FMU's ``do_step``)."""

    kind = "law"

    def __init__(
        self, params: ControllerParams, *, method: str = "euler", substeps: int = 1
    ) -> None:
        from ftcf_fmu.compiled.cache import fast_law

        check_integrator(method, substeps)
        self.params = params
        # The compiled law where it can be had (the same Law.rhs, generated C), else numpy.
        self.law = fast_law(params) or Law(params)
        self.n = params.n
        self.method, self.substeps = method, substeps

    def init(self, x0, xd0, xd_dot0, h: float) -> np.ndarray:
        return self.law.initial_state(np.asarray(x0, dtype=float), xd0, xd_dot0)

    def output(self, s, x, xd, xd_dot, h):
        u, ds, sig = self.law.rhs(s, x, xd, xd_dot)
        return float(u), (ds, sig)

    def update(self, s, x, xd, xd_dot, h, aux) -> np.ndarray:
        return hold_step(self.law, s, x, xd, xd_dot, h, self.substeps, self.method, aux[0])


class FmuPlant:
    """A plant FMU of the user's stepped by the sampled engine itself (no master): the
    same calls a co-simulation makes (set ``u``, ``doStep``, read ``x``). The FMU holds
    the state; :meth:`hold_step` ignores the ``x`` it is given (the FMU's own last
    outputs) and returns the new outputs."""

    def __init__(self, sc: Scenario) -> None:
        from ftcf_fmu.engines.fmi3 import set_value
        from ftcf_fmu.engines.me_slave import open_plant

        spec = sc.plant_fmu
        self.name = spec.path.name
        # FMI 2.0 or 3.0; co-simulation, or Model Exchange integrated here (me_slave.py)
        md, self.fmu, self._dir = open_plant(spec, "plant", t0=sc.experiment.start_time)
        var = {v.name: v for v in md.modelVariables}
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=sc.experiment.start_time)
        self.fmu.enterInitializationMode()
        for name, value in spec.start_values.items():
            set_value(self.fmu, var[name], value)
        self.fmu.exitInitializationMode()
        self._u = [var[spec.u].valueReference]
        self._x = [var[x].valueReference for x in spec.x]

    def outputs(self) -> np.ndarray:
        return np.array(self.fmu.getReal(self._x))

    @property
    def kind(self) -> str:
        """What steps it in the compiled loop: its doStep, or the Model Exchange
        integration in C."""
        if isinstance(self.fmu, MESlave):
            return f"the plant FMU's Model Exchange functions ({self.fmu.integrator.method} in C)"
        return "the plant FMU's doStep"

    @property
    def in_c(self) -> bool:
        """Whether the compiled loop can step it through functions: a co-simulation FMU,
        or a Model Exchange FMU integrated in C (not where its integration is Python's)."""
        return not isinstance(self.fmu, MESlave) or self.fmu.stepper is not None

    def failure(self, call: int, status: int, t: float) -> str:
        """What a failed call of the compiled loop says (``call``: 0 set u, 1 doStep, 2
        get x): the Model Exchange integration's own message (the FMU's function and its
        time) where it failed, else the call, its status and the time."""
        why = self.fmu.step_failure() if call == 1 and isinstance(self.fmu, MESlave) else None
        if why is not None:
            return f"plant FMU {self.name}: {why}"
        what = ("set u", "doStep", "get x")[call]
        return f"plant FMU {self.name}: {what} returned status {status} at t = {t:g}"

    def c_plant(self):
        """The FMU's functions for the compiled loop (``c/sampled_loop.c``)."""
        from ftcf_fmu.engines.loops import SampledLoop

        return SampledLoop.fmu_plant(self.fmu, self._u[0], self._x)

    def hold_step(self, t, x, u, h, substeps=1, d_ext=None) -> np.ndarray:
        from fmpy.fmi1 import FMICallException

        try:
            self.fmu.setReal(self._u, [float(u)])
            self.fmu.doStep(currentCommunicationPoint=float(t), communicationStepSize=float(h))
            return self.outputs()
        except FMICallException as exc:
            raise SimulationError(f"plant FMU {self.name}: {exc} at t = {t:g}") from None

    def close(self) -> None:
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            if self._dir is not None:
                shutil.rmtree(self._dir, ignore_errors=True)


def simulate_sampled(
    scenario: Scenario,
    *,
    step: float | None = None,
    stop_time: float | None = None,
    controller=None,
    name: str | None = None,
    abort_above: float | None = None,
    compiled: bool = True,
) -> Trajectory:
    """Run ``controller`` (default: the scenario's law as :class:`LawSampled`) in-process.

    ``abort_above``: stop with a SimulationError as soon as ``|u| > abort_above`` (the
    tuning of the baselines uses it to reject a candidate early; not the actuator's
    saturation, which is the scenario's ``[loop] u_max``).

    ``compiled``: the law on a built-in plant or one from equations runs as one call
    into C (``ftcf_fmu/engines/c/sampled_loop.c``: the same loop over the same
    generated functions, bit for bit the Python loop's, ``tests/test_sampled_compiled.py``)
    where the compiled law and plant are available; ``False``, or a baseline, or a plant
    FMU: the Python loop.

    Raises
    ------
    SimulationError
        The plant state or ``u`` became non-finite (the loop diverged), or ``|u|``
        passed ``abort_above``.
    """
    sc = scenario
    u_limit = abort_above
    from ftcf_fmu.compiled.cache import fast_plant

    ctrl = LawSampled(sc.controller) if controller is None else controller
    if sc.plant_fmu is not None:  # the user's plant FMU, stepped here
        plant = FmuPlant(sc)
        try:
            loop = _compiled_loop(ctrl, plant) if compiled else None
            if loop is not None:  # the loop in C, over the FMU's own functions
                return _run_compiled(
                    loop,
                    sc,
                    ctrl,
                    plant.c_plant(),
                    step,
                    stop_time,
                    name,
                    u_limit,
                    x0=plant.outputs(),
                    fmu=plant,
                )
            return _run(sc, ctrl, plant, step, stop_time, name, u_limit)
        finally:
            plant.close()
    plant = sc.make_plant()
    plant = fast_plant(plant) or plant  # the plant's compiled RK4 step, else numpy
    if compiled:
        loop = _compiled_loop(ctrl, plant)
        if loop is not None:
            return _run_compiled(loop, sc, ctrl, plant, step, stop_time, name, u_limit)
    return _run(sc, ctrl, plant, step, stop_time, name, u_limit)


def _compiled_loop(ctrl, plant):
    """The compiled loop when the controller is the compiled law and the plant the
    compiled step (else None)."""
    from ftcf_fmu.compiled.cache import BoundLaw, BoundPlant
    from ftcf_fmu.engines.loops import sampled_loop

    if isinstance(ctrl, LawSampled) and isinstance(ctrl.law, BoundLaw):
        if isinstance(plant, BoundPlant) or (isinstance(plant, FmuPlant) and plant.in_c):
            return sampled_loop()
    return None


def _run_compiled(
    loop, sc, ctrl, plant, step, stop_time, name, u_limit, *, x0=None, fmu=None
) -> Trajectory:
    """:func:`_run` as one call into C (its records the same numbers); ``plant`` a
    compiled plant, or a plant FMU's functions (``fmu`` its :class:`FmuPlant`, ``x0``
    its x)."""
    exp = sc.experiment
    t0, h, steps = exp.grid(step, stop_time)
    t = t0 + h * np.arange(steps + 1)
    n, lp = sc.n, sc.loop
    noise = lp.noise(steps + 1, n) if lp.noisy else None
    x0 = np.array(sc.x0 if x0 is None else x0, dtype=float)
    res = loop.run(
        ctrl.law,
        plant,
        t=t,
        h=h,
        x0=x0,
        reference=sc.reference,
        period=lp.period_steps(h),
        noise=noise,
        u_max=lp.u_max,
        u_limit=u_limit,
        method=ctrl.method,
        substeps=ctrl.substeps,
    )
    if "failed" in res:
        code, k, x, u = res["failed"]
        who = f"scenario {sc.name!r} ({name or ctrl.kind})"
        if code == 1:
            raise SimulationError(
                f"{who}: the loop diverged at t = {t[k]:g} (x = {x.tolist()}, u = {u!r})"
            )
        if code == 3:
            raise SimulationError(
                f"{fmu.failure(plant.call, plant.status, t[k])} (x = {x.tolist()}, u = {u!r})"
            )
        raise SimulationError(
            f"{who}: |u| = {abs(u):.4g} passed abort_above = {u_limit:g} at t = {t[k]:g}"
        )
    out = res["out"]
    law = ctrl.law
    signals = Signals(*[out[:, sl] for sl in law._slices])
    return Trajectory(
        name=name or sc.name,
        time=t,
        x=res["x"],
        xd=res["xd"][:, 0],
        xd_dot=res["xd"][:, 1],
        u=res["u"],
        signals=signals,
        engine="sampled",
        method=(
            "compiled loop (c/sampled_loop.c over the generated law and plant)"
            if fmu is None
            else f"compiled loop (c/sampled_loop.c over the generated law and {fmu.kind})"
        ),
    )


def _python_method(ctrl, plant) -> str:
    """The record of a Python loop: which law and plant it evaluated."""
    from ftcf_fmu.compiled.cache import BoundLaw, BoundPlant

    law = getattr(ctrl, "law", None)
    what = (
        type(ctrl).__name__
        if law is None
        else ("compiled law" if isinstance(law, BoundLaw) else "numpy law")
    )
    stepper = (
        "plant FMU"
        if isinstance(plant, FmuPlant)
        else ("compiled plant" if isinstance(plant, BoundPlant) else "numpy plant")
    )
    return f"Python loop ({what}, {stepper})"


def _run(sc, ctrl, plant, step, stop_time, name, u_limit) -> Trajectory:
    """The sampled loop of :func:`simulate_sampled` with its plant (a plant object with
    ``hold_step``, or an :class:`FmuPlant`)."""
    ref = sc.reference
    exp = sc.experiment
    t0, h, steps = exp.grid(step, stop_time)
    t = t0 + h * np.arange(steps + 1)
    n = sc.n
    X = np.empty((steps + 1, n))
    U = np.empty(steps + 1)
    XD = np.empty((steps + 1, 2))
    sigs = [] if isinstance(ctrl, LawSampled) else None
    x = plant.outputs() if isinstance(plant, FmuPlant) else np.array(sc.x0, dtype=float)
    d0 = np.zeros(n)
    s = None
    # The loop (docs/scenarios.md, "The loop"): the controller samples every N steps
    # (its u held in between), reads x with the scenario's noise, and the plant gets u
    # clipped to u_max; the same numbers as the master's (tests/test_loop.py).
    loop = sc.loop
    N = loop.period_steps(h)
    noise = loop.noise(steps + 1, n) if loop.noisy else None
    u = u_act = 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps + 1):
            xd, xdd = ref.scalar(t[k])
            if k % N == 0:
                xm = x + noise[k] if noise is not None else x
                if s is None:
                    s = ctrl.init(xm, xd, xdd, h * N)
                u, aux = ctrl.output(s, xm, xd, xdd, h * N)
                sample = (xm, xd, xdd, aux)
                u_act = loop.clip(u)
            if not (math.isfinite(u) and all(map(math.isfinite, x))):
                raise SimulationError(
                    f"scenario {sc.name!r} ({name or ctrl.kind}): the loop diverged at "
                    f"t = {t[k]:g} (x = {x.tolist()}, u = {u!r})"
                )
            if u_limit is not None and abs(u_act) > u_limit:
                raise SimulationError(
                    f"scenario {sc.name!r} ({name or ctrl.kind}): |u| = {abs(u_act):.4g} passed "
                    f"abort_above = {u_limit:g} at t = {t[k]:g}"
                )
            X[k], U[k], XD[k] = x, u_act, (xd, xdd)
            if sigs is not None:
                sigs.append(sample[3][1])
            if k == steps:
                break
            if k % N == 0:
                s = ctrl.update(s, sample[0], sample[1], sample[2], h * N, sample[3])
            x = plant.hold_step(t[k], x, u_act, h, 1, d0)
    if sigs is not None:
        signals = Signals(*(np.array(f) for f in zip(*sigs, strict=True)))
    else:
        signals = nan_signals(steps + 1, n, X[:, 0] - XD[:, 0])
    return Trajectory(
        name=name or sc.name,
        time=t,
        x=X,
        xd=XD[:, 0],
        xd_dot=XD[:, 1],
        u=U,
        signals=signals,
        engine="sampled",
        method=_python_method(ctrl, plant),
    )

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

The run is the kernel (:mod:`ftcf_fmu.engines.kernel`, the master's loop too) over
three components: the reference, the controller and the plant. The law and the plant's
RK4 step run as the C generated from them (:mod:`ftcf_fmu.compiled.cache`,
``c/components.c``) under the kernel in C where CasADi and a C compiler are there, else
in numpy under its Python loop; the two agree to rounding (``tests/test_native.py``).
"""

from __future__ import annotations

import ctypes
import shutil

import numpy as np

from ftcf_fmu.compiled.cache import BoundLaw, BoundPlant, fast_law, fast_plant
from ftcf_fmu.core.controller import check_integrator
from ftcf_fmu.core.law import Law, hold_step, output_size, output_vector, split_outputs
from ftcf_fmu.core.params import ControllerParams
from ftcf_fmu.engines.kernel import (
    ABOVE_LIMIT,
    NOT_FINITE,
    Guard,
    Progress,
    fmu_binder,
    fmu_functions,
    run,
    wiring_plan,
)
from ftcf_fmu.engines.me_slave import MESlave, open_plant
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
    same calls a co-simulation makes (set ``u``, ``doStep``, read ``x``), made by the
    kernel over the FMU's own functions (:meth:`functions`, :meth:`binder`). The FMU
    holds the state."""

    def __init__(self, sc: Scenario) -> None:
        from ftcf_fmu.engines.fmi3 import set_value  # deferred: 1 ms at start-up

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
        """What steps it: its doStep, or the Model Exchange integration (in C, or in
        Python where there is no compiler)."""
        if isinstance(self.fmu, MESlave):
            where = "C" if self.fmu.stepper is not None else "Python"
            method = self.fmu.integrator.method
            return f"the plant FMU's Model Exchange functions ({method} in {where})"
        return "the plant FMU's doStep"

    @property
    def in_c(self) -> bool:
        """Whether the kernel in C can step it through functions: a co-simulation FMU,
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

    def functions(self) -> tuple:
        """Its ``(component, get, set, doStep, fmi3)`` for the kernel in C (an FMU behind
        an adapter, :meth:`binder`'s, is FMI 3.0's where it has a library)."""
        return fmu_functions(self.fmu, self._adapted)

    def binder(self):
        """Its binding for the kernel's Python loop (its raw functions; an adapter's, an
        FMI 3.0 or a Model Exchange FMU, its own)."""
        return fmu_binder(self.fmu, adapted=self._adapted)

    @property
    def _adapted(self) -> bool:
        return hasattr(self.fmu, "bind_step")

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

    ``compiled``: the run is the kernel (:mod:`ftcf_fmu.engines.kernel`) over the
    reference, the controller and the plant as its components. In C (``c/kernel.c``
    over ``c/components.c``'s generated law, plant and reference, or the plant FMU's
    functions) where the law and the plant are compiled; ``False``, a baseline, or no C
    compiler: the kernel's Python loop over the same components in Python.

    Raises
    ------
    SimulationError
        The plant state or ``u`` became non-finite (the loop diverged), ``|u|`` passed
        ``abort_above``, or a call of the plant FMU failed.
    """

    sc = scenario
    ctrl = LawSampled(sc.controller) if controller is None else controller
    if sc.plant_fmu is not None:  # the user's plant FMU, stepped here
        plant = FmuPlant(sc)
        try:
            return _run(sc, ctrl, plant, step, stop_time, name, abort_above, compiled)
        finally:
            plant.close()
    plant = sc.make_plant()
    plant = fast_plant(plant) or plant  # the plant's compiled RK4 step, else numpy
    return _run(sc, ctrl, plant, step, stop_time, name, abort_above, compiled)


def _span(vrs, first: int = 0) -> slice:
    """The value references ``vrs`` (consecutive, as the sampled plan's are) as a slice
    of a component's array whose element 0 is ``first``."""
    a = vrs[0] - first
    if list(vrs) != list(range(vrs[0], vrs[0] + len(vrs))):
        raise ValueError(f"value references {list(vrs)} are not consecutive")
    return slice(a, a + len(vrs))


class _Python:
    """A component of the kernel's Python loop (:func:`~ftcf_fmu.engines.kernel.run`, in Python):
    :meth:`bind` gives its get, set and doStep over the row buffer: a get copies
    :meth:`outputs` (the outputs from value reference ``first_out``) into the row, a set
    copies the row into ``inputs`` (from value reference 0), :meth:`step` is the doStep."""

    first_out, n_outputs = 0, 0

    def bind(self, rowbuf, row):
        def get(vrs, off):
            src, dst, outputs = _span(vrs, self.first_out), slice(off, off + len(vrs)), self.outputs
            if src == slice(0, self.n_outputs):  # all of them (the cheaper copy)

                def call() -> int:
                    row[dst] = outputs()
                    return 0

            else:

                def call() -> int:
                    row[dst] = outputs()[src]
                    return 0

            return call

        def set_(vrs, off):
            dst, src, inputs = _span(vrs), slice(off, off + len(vrs)), self.inputs
            if len(vrs) == 1:  # one value (the cheaper copy)
                i = vrs[0]

                def call() -> int:
                    inputs[i] = rowbuf[off]
                    self.fresh = False
                    return 0

            else:

                def call() -> int:
                    inputs[dst] = row[src]
                    self.fresh = False
                    return 0

            return call

        return get, set_, self.step


class _PyPlant(_Python):
    """A plant object with ``hold_step`` (value references: ``x`` 0..n-1, ``u`` n)."""

    def __init__(self, plant, x0) -> None:
        self.plant, self.x = plant, np.array(x0, dtype=float)
        self.inputs, self.n_outputs = np.zeros(len(self.x) + 1), len(self.x)
        self.d0 = np.zeros(len(self.x))

    def outputs(self) -> np.ndarray:
        return self.x

    def step(self, t: float, h: float, no_set: int) -> int:
        self.x = self.plant.hold_step(t, self.x, float(self.inputs[-1]), h, 1, self.d0)
        return 0


class _PyReference(_Python):
    """The reference on the grid ``t0 + k h`` (value references: ``xd`` 0, ``xd_dot`` 1)."""

    def __init__(self, reference, t0: float, h: float) -> None:
        self.ref, self.t0, self.h, self.k, self.fresh = reference, t0, h, 0, False
        self.out, self.n_outputs = np.zeros(2), 2

    def outputs(self) -> np.ndarray:
        if not self.fresh:
            self.out[:] = self.ref.scalar(self.t0 + self.k * self.h)
            self.fresh = True
        return self.out

    def step(self, t: float, h: float, no_set: int) -> int:
        self.k += 1
        self.fresh = False
        return 0


class _PyController(_Python):
    """A sampled controller (value references: inputs ``x`` 0..n-1, ``xd`` n, ``xd_dot``
    n+1; outputs from n+2: ``u``, then the law's signals where it is :class:`LawSampled`),
    as ``c/components.c``'s law: its state at the first sample, the output at the
    sample, the update over the hold with the sample's inputs."""

    def __init__(self, ctrl, n: int, hold: float, n_out: int) -> None:
        self.ctrl, self.n, self.hold, self.first_out = ctrl, n, hold, n + 2
        self.inputs, self.out, self.n_outputs = np.zeros(n + 2), np.zeros(n_out), n_out
        self.signals = isinstance(ctrl, LawSampled)
        self.s, self.fresh = None, False

    def outputs(self) -> np.ndarray:
        if not self.fresh:
            n, v = self.n, self.inputs
            self.sample = (v[:n].copy(), float(v[n]), float(v[n + 1]))
            if self.s is None:
                self.s = self.ctrl.init(*self.sample, self.hold)
            u, self.aux = self.ctrl.output(self.s, *self.sample, self.hold)
            if self.signals:
                self.out[:] = output_vector(u, self.aux[1])
            else:
                self.out[0] = u
            self.fresh = True
        return self.out

    def step(self, t: float, h: float, no_set: int) -> int:
        if not self.fresh:
            self.outputs()
        self.s = self.ctrl.update(self.s, *self.sample, self.hold, self.aux)
        self.fresh = False
        return 0

    def functions(self, keep: list) -> tuple:
        """Its get, set and doStep as C functions (ctypes callbacks) for the kernel in C,
        ``(component, get, set, doStep, fmi3)``: a baseline or numpy's law between the
        generated plant and reference. An exception is kept in :attr:`error` and the
        call returns fmi2Fatal (4), which ends the run; :func:`_run` raises it."""
        first = self.first_out
        self.error = None

        def guarded(fn):
            def call(*args) -> int:
                try:
                    return fn(*args)
                except BaseException as exc:  # raised again after the kernel returns
                    self.error = exc
                    return 4

            return call

        def get(c, vr, nvr, v) -> int:
            o = self.outputs()
            for i in range(nvr):
                v[i] = o[vr[i] - first]
            return 0

        def set_(c, vr, nvr, v) -> int:
            inputs = self.inputs
            for i in range(nvr):
                inputs[vr[i]] = v[i]
            self.fresh = False
            return 0

        step = _STEP(guarded(lambda c, t, h, no_set: self.step(t, h, no_set)))
        fns = (_RW(guarded(get)), _RW(guarded(set_)), step)
        keep.extend(fns)
        return (0, *(ctypes.cast(f, ctypes.c_void_p).value for f in fns), 0)


_RW = ctypes.CFUNCTYPE(
    ctypes.c_int,
    ctypes.c_void_p,
    ctypes.POINTER(ctypes.c_uint),
    ctypes.c_size_t,
    ctypes.POINTER(ctypes.c_double),
)
_STEP = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int
)


def _run(sc, ctrl, plant, step, stop_time, name, u_limit, compiled) -> Trajectory:
    """The sampled loop of :func:`simulate_sampled` as the kernel over three components:
    the reference, the controller and the plant (a plant object, or an
    :class:`FmuPlant`). One row a point: ``x`` (n), ``xd``, ``xd_dot``, the controller's
    outputs (``u`` first), then the controller's inputs with noise (``x + noise``, ``xd``,
    ``xd_dot``) and the ``u`` the plant gets (clipped), each where the loop has them."""
    from ftcf_fmu.engines.loops import sampled_loop  # deferred: 3 ms at start-up

    t0, h, steps = sc.experiment.grid(step, stop_time)
    n, lp = sc.n, sc.loop
    N = lp.period_steps(h)
    fmu = plant if isinstance(plant, FmuPlant) else None
    x0 = fmu.outputs() if fmu is not None else np.array(sc.x0, dtype=float)
    law = getattr(ctrl, "law", None)
    n_out = output_size(n) if isinstance(ctrl, LawSampled) else 1
    vr_x, vr_u = (fmu._x, fmu._u) if fmu is not None else (list(range(n)), [n])
    plan, transforms, c, col = _plan(lp, n, n_out, steps, vr_x, vr_u)
    c_x, c_ref = c[("plant", "x")], c[("reference", "xd")]
    c_u, u_col = c[("controller", "u")], c[("plant", "u")]  # u, and u as the plant gets it
    limit_col = None if u_limit is None else u_col
    guard = Guard((*range(c_x, c_x + n), c_u), limit_col, u_limit or 0.0)
    data, row = np.empty((steps + 1, col)), np.zeros(col)
    kw = dict(t0=t0, h=h, prog=Progress(), guard=guard, row=row)
    periods = {"controller": N}
    gen = sampled_loop() if compiled else None
    # the kernel in C where the plant is C's (generated, or an FMU's functions), the
    # controller the generated law's or a Python one called back from C
    in_c = gen is not None and (fmu.in_c if fmu is not None else isinstance(plant, BoundPlant))
    generated = isinstance(law, BoundLaw) and isinstance(ctrl, LawSampled)
    with np.errstate(over="ignore", invalid="ignore"):
        if in_c:
            keep = []  # the arrays and callbacks the components point into, alive for the run
            py = None if generated else _PyController(ctrl, n, h * N, n_out)
            fns = {
                "plant": fmu.functions() if fmu else gen.plant(plant, x0, keep=keep),
                "reference": gen.reference(sc.reference, t0=t0, h=h, keep=keep),
                "controller": (
                    py.functions(keep)
                    if py is not None
                    else gen.law(law, method=ctrl.method, substeps=ctrl.substeps, keep=keep)
                ),
            }
            failed = run(fns, plan, transforms, periods, data, in_c=True, **kw)
            if py is not None and py.error is not None:
                raise py.error
        else:
            binders = {
                "plant": fmu.binder() if fmu else _PyPlant(plant, x0).bind,
                "reference": _PyReference(sc.reference, t0, h).bind,
                "controller": _PyController(ctrl, n, h * N, n_out).bind,
            }
            failed = run(binders, plan, transforms, periods, data, in_c=False, **kw)
    t = t0 + h * np.arange(steps + 1)
    if failed is not None:
        at = (row[c_x : c_x + n], row[c_u], row[u_col])
        _raise(sc, ctrl, name, fmu, failed, kw["prog"].k, t, *at, u_limit)
    X, U, out = data[:, c_x : c_x + n], data[:, u_col], data[:, c_u : c_u + n_out]
    if isinstance(ctrl, LawSampled):
        signals = split_outputs(out, n)[1]
    else:
        signals = nan_signals(steps + 1, n, X[:, 0] - data[:, c_ref])
    where = "C" if in_c else "Python"
    return Trajectory(
        name=name or sc.name,
        time=t,
        x=np.ascontiguousarray(X),
        xd=data[:, c_ref].copy(),
        xd_dot=data[:, c_ref + 1].copy(),
        u=U.copy(),
        signals=signals,
        engine="sampled",
        method=f"the kernel in {where} over {_what(ctrl, plant)}",
    )


def _plan(lp, n: int, n_out: int, steps: int, vr_x, vr_u):
    """The sampled loop's calls of one point: the closed loop's wiring
    (:func:`~ftcf_fmu.engines.kernel.wiring_plan`) over the three components' value
    references (the controller's signals read with its ``u``), with the loop's noise on
    the controller's ``x`` and its clip: ``wiring_plan``'s ``(plan, transforms, columns,
    width)``."""
    vrs = {
        ("plant", "x"): vr_x,
        ("plant", "u"): vr_u,
        ("reference", "xd"): [0],
        ("reference", "xd_dot"): [1],
        ("controller", "x"): range(n),
        ("controller", "xd"): [n],
        ("controller", "xd_dot"): [n + 1],
        ("controller", "u"): [n + 2],
    }
    extra = {("controller", "u"): range(n + 3, n + 2 + n_out)}
    noise = {("controller", "x"): list(lp.noise(steps + 1, n).T)} if lp.noisy else None
    return wiring_plan(vrs, extra=extra, u_max=lp.u_max, noise=noise)


def _raise(sc, ctrl, name, fmu, failed, k, t, x, u, u_act, u_limit):
    """The run's failure as a SimulationError: a call of the plant FMU (which, at which
    time), or the guard's (diverged, or ``|u|`` above ``abort_above``); ``x``, ``u`` and
    ``u_act`` the failed point's state, the controller's u and the u the plant gets."""
    j, code = failed
    x, u, u_act = np.asarray(x), float(u), float(u_act)
    who = f"scenario {sc.name!r} ({name or ctrl.kind})"
    if code == NOT_FINITE:
        raise SimulationError(
            f"{who}: the loop diverged at t = {t[k]:g} (x = {x.tolist()}, u = {u!r})"
        )
    if code == ABOVE_LIMIT:
        raise SimulationError(
            f"{who}: |u| = {abs(u_act):.4g} passed abort_above = {u_limit:g} at t = {t[k]:g}"
        )
    call = {4: 0, 5: 1, 0: 2}.get(j, 1)  # set u, the plant's doStep, get x (_plan's order)
    raise SimulationError(f"{fmu.failure(call, code, t[k])} (x = {x.tolist()}, u = {u_act!r})")


def _what(ctrl, plant) -> str:
    """Which controller and plant a run stepped."""

    law = getattr(ctrl, "law", None)
    what = (
        type(ctrl).__name__
        if law is None
        else ("the compiled law" if isinstance(law, BoundLaw) else "numpy's law")
    )
    if isinstance(plant, FmuPlant):
        return f"{what} and {plant.kind}"
    stepper = "the compiled" if isinstance(plant, BoundPlant) else "numpy's"
    return f"{what} and {stepper} plant"

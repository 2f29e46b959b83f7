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
(:mod:`ftcf_fmu.fmu.native.compiled`) where CasADi and a C compiler are there, else in numpy;
the two agree to rounding (``tests/test_native.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ftcf_fmu.core.law import Law, Signals, check_integrator, hold_step
from ftcf_fmu.core.params import ControllerParams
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
        from ftcf_fmu.fmu.native.compiled import fast_law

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


def simulate_sampled(
    sc: Scenario,
    controller=None,
    *,
    step: float | None = None,
    stop_time: float | None = None,
    name: str | None = None,
    u_limit: float | None = None,
) -> Trajectory:
    """Run ``controller`` (default: the scenario's law as :class:`LawSampled`) in-process.

    ``u_limit``: stop with a SimulationError as soon as ``|u| > u_limit`` (the tuning
    of the baselines uses it to reject a candidate early).

    Raises
    ------
    SimulationError
        The plant state or ``u`` became non-finite (the loop diverged), or ``|u|``
        passed ``u_limit``.
    """
    from ftcf_fmu.fmu.native.compiled import fast_plant

    ctrl = LawSampled(sc.controller) if controller is None else controller
    plant = sc.make_plant()
    plant = fast_plant(plant) or plant  # the plant's compiled RK4 step, else numpy
    ref = sc.reference
    exp = sc.experiment
    h = exp.step if step is None else float(step)
    t_end = exp.stop_time if stop_time is None else float(stop_time)
    steps = int(round((t_end - exp.start_time) / h))
    t = exp.start_time + h * np.arange(steps + 1)
    n = sc.n
    X = np.empty((steps + 1, n))
    U = np.empty(steps + 1)
    XD = np.empty((steps + 1, 2))
    sigs = [] if isinstance(ctrl, LawSampled) else None
    x = np.array(sc.x0, dtype=float)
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
                    f"u_limit = {u_limit:g} at t = {t[k]:g}"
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
        name=name or sc.name, time=t, x=X, xd=XD[:, 0], xd_dot=XD[:, 1], u=U,
        signals=signals, engine="sampled",
    )  # fmt: skip

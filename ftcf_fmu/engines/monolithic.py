"""Monolithic reference simulator: plant and controller as one ODE (the oracle).

The closed loop ``y = [x, s]`` (plant state, flat controller state) is integrated
with no sampling of ``u``: the controller is a continuous-time system here, which is
what a co-simulation tends to as ``h -> 0`` (docs/law.md §7). The default method is
SUNDIALS CVODE in C (``c/me_driver.c``, the ME engine's driver) over the loop's one
description traced and compiled (:func:`ftcf_fmu.core.loop.closed_loop`, the batch's
library); a :func:`scipy.integrate.solve_ivp` method is the cross-check, and RK45 the
fallback where CVODE cannot run or stops, with a
:class:`~ftcf_fmu.errors.FallbackWarning` and the switch recorded in the result
(``Trajectory.method``, ``fallback``).

Tolerances. The command filter (10) has the terms ``sig^(2 alpha1 - 1)(sigma)``
whose slope is unbounded at ``sigma = 0``; after its fixed-time transient the
filter sits at ``sigma ~ 0`` and an error-controlled step on the filter states
collapses to ~1e-5 s (a 5 s run at ``rtol = 1e-6`` took 1e6 evaluations). Those
states therefore get their own absolute tolerance ``filter_atol`` (default 1e-4):
the filter's sub-``filter_atol`` chatter does not reach ``x1`` at the level of the
stated accuracy. Every other state gets ``atol``. The accuracy is measured, not
assumed: ``tests/test_monolithic.py`` checks the defaults against a run at 100x
tighter ``rtol``/``atol`` and 100x tighter ``filter_atol``, and ``docs/accuracy.md``
gives the figures.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from ftcf_fmu.compiled.cache import fast_law, fast_plant, law_values
from ftcf_fmu.core.law import Law
from ftcf_fmu.core.loop import closed_loop
from ftcf_fmu.core.ops import NUMPY
from ftcf_fmu.engines import SOLVE_IVP_METHODS
from ftcf_fmu.errors import FallbackWarning, InputError, SimulationError
from ftcf_fmu.scenario import Scenario
from ftcf_fmu.trajectory import Trajectory

__all__ = ["simulate_monolithic", "DEFAULT_TOLERANCES", "closed_loop_rhs"]

#: Default tolerances of the oracle (see the module docstring and docs/accuracy.md).
DEFAULT_TOLERANCES = {"rtol": 3e-8, "atol": 3e-10, "filter_atol": 1e-4}


#: What a run on the default method records as its method.
CVODE = "cvode (SUNDIALS CVODE, fmpy's, in c/me_driver.c over the generated closed loop)"


def _integrate(sc, plant, t, y0, rtol: float, atol) -> tuple[np.ndarray | None, str | None]:
    """The closed loop's state at every ``t_k`` (``plant``: the scenario's) by CVODE
    (Adams, fixed-point iteration, per-state ``atol``: the ME engine's set-up, in
    ``c/me_driver.c``) over the loop's generated right-hand side
    (:func:`~ftcf_fmu.engines.loops.closed_loop`: core/loop.py's ``closed_loop``
    traced, the batch's library); or None and why (no C compiler, ``FTCF_NO_COMPILED``,
    CVODE stopped): the caller runs solve_ivp."""
    from ftcf_fmu.engines.loops import closed_loop, loop_values  # deferred: 4 ms at start-up
    from ftcf_fmu.engines.me_driver import me_driver  # deferred: 10 ms at start-up

    loop = closed_loop(plant, sc.controller, sc.reference.kind, sc.loop.u_max is not None)
    driver = me_driver() if loop is not None else None
    if driver is None:
        return None, "CVODE needs the compiled loop and driver (a C compiler)"
    Y, info = driver.run_loop(
        loop,
        law_values(sc.controller),
        loop_values(plant, sc.reference, sc.loop.u_max),
        n=sc.n,
        rtol=rtol,
        atol=atol,
        t=t,
        y0=y0,
    )
    if Y is not None:
        return Y, None
    why = "a non-finite state" if info["code"] == 2 else "CVODE failed"
    return None, f"CVODE stopped ({why} at t = {info['t']:g})"


def _method(method: str) -> str:
    """``method`` checked: ``"cvode"`` or a solve_ivp method (``"cvodes"``, the CasADi
    integrator of 0.2.0 that ``"cvode"`` replaced, runs ``"cvode"`` with a warning)."""

    if method == "cvodes":
        warnings.warn(
            "method 'cvodes' (CasADi's CVODES, up to 0.2.0) is now 'cvode' (SUNDIALS CVODE in C)",
            DeprecationWarning,
            stacklevel=3,
        )
        return "cvode"
    methods = ("cvode", *SOLVE_IVP_METHODS)
    if method not in methods:
        raise InputError(f"method = {method!r} is not one of {', '.join(methods)}")
    return method


class _NonFinite(Exception):
    def __init__(self, t: float) -> None:
        self.t = t


def closed_loop_rhs(
    law: Law, plant, reference, *, check: bool = False, on_time=None, u_max: float | None = None
):
    """The closed-loop right-hand side ``f(t, y)`` for ``y = [x, s]``: the loop's one
    description, :func:`ftcf_fmu.core.loop.closed_loop`, on floats.

    ``y`` may have leading batch axes (shape (..., n + size)): the batch path
    (:mod:`ftcf_fmu.engines.batch`) evaluates many runs in one call.

    With ``check=True`` a non-finite derivative raises an internal exception that
    :func:`simulate_monolithic` turns into a :class:`SimulationError`. ``on_time(t)``,
    if given, is called with every time the integrator evaluates (the progress bar).
    """
    n = law.n
    ref = reference.scalar
    isfinite = np.isfinite

    def clip(u):  # the loop's actuator saturation (Loop.clip's operation)
        return u if u_max is None else NUMPY.clip(u, u_max)

    def f(t, y):
        dx, ds, _, _ = closed_loop(
            t, y[..., :n], y[..., n:], law=law.rhs, plant=plant.rhs, reference=ref, clip=clip
        )
        out = np.empty_like(y)
        out[..., :n] = dx
        out[..., n:] = ds
        if check and not isfinite(out).all():
            raise _NonFinite(t)
        if on_time is not None:
            on_time(t)
        return out

    return f


def _progress_bar(name: str, t0: float, t_end: float, steps: int, progress: bool | None):
    """A tqdm bar over simulated seconds, updated at most every 1 % of the horizon."""
    show = sys.stdout.isatty() if progress is None else progress
    if not show or (progress is None and steps < 20000):
        return None, None
    from tqdm import tqdm  # deferred: tqdm, 22 ms at start-up

    span = t_end - t0
    fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} s [{elapsed}]"
    bar = tqdm(
        total=round(span, 6), desc=name, unit="s", mininterval=0.5, leave=False, bar_format=fmt
    )
    seen = [t0]

    def on_time(t):
        if t - seen[0] >= 0.01 * span:
            seen[0] = t
            bar.update(min(t, t_end) - t0 - bar.n)

    return bar, on_time


def simulate_monolithic(
    scenario: Scenario,
    *,
    step: float | None = None,
    stop_time: float | None = None,
    rtol: float = DEFAULT_TOLERANCES["rtol"],
    atol: float = DEFAULT_TOLERANCES["atol"],
    filter_atol: float = DEFAULT_TOLERANCES["filter_atol"],
    method: str = "cvode",
    progress: bool | None = False,
) -> Trajectory:
    """Simulate a scenario as one ODE and sample it at ``t_k = t0 + k h``.

    Parameters
    ----------
    scenario : Scenario
    step : float, optional
        The sample interval h of the result (default: the scenario's step).
    stop_time : float, optional
        Stop at another time than the scenario's stop time (a whole number of steps).
    rtol, atol : float
        The integrator's tolerances (CVODE's or ``solve_ivp``'s) for the plant,
        compensation, observer and adaptive states (defaults 3e-8 and 3e-10,
        docs/accuracy.md).
    filter_atol : float
        Absolute tolerance for the command-filter states (see module docstring).
    method : str
        ``"cvode"`` (default): SUNDIALS CVODE (fmpy's libraries) in C over the loop's
        generated right-hand side, no Python in the step loop (:func:`_integrate`;
        where there is no C compiler, ``FTCF_NO_COMPILED`` is set, or CVODE stops,
        ``"RK45"`` runs instead, with a :class:`~ftcf_fmu.errors.FallbackWarning`, and
        gives its result or its diagnosis). A ``solve_ivp`` method (``"RK45"``,
        ``"DOP853"``, ...): the Python-driven integration, the cross-check.
    progress : bool or None
        A progress bar on stderr over the simulated time (``None``: when stdout is a
        terminal and the run has 20,000 steps or more, as the co-simulation does).

    Returns
    -------
    Trajectory
        Sampled states, reference, control and diagnostics.

    Raises
    ------
    SimulationError
        The integrator failed or a state became non-finite.
    """
    method = _method(method)
    scenario.require_continuous_loop("monolithic engine")
    scenario.require_full_state("monolithic engine")
    run = _OracleRun(
        scenario,
        step=step,
        stop_time=stop_time,
        rtol=rtol,
        atol=atol,
        filter_atol=filter_atol,
        method=method,
        progress=progress,
    )
    return run.solve()


class _OracleRun:
    """One run of the oracle: its grid, initial state and right-hand side, how it is
    integrated (CVODE, else solve_ivp), and how its samples become a Trajectory."""

    def __init__(self, scenario, *, step, stop_time, rtol, atol, filter_atol, method, progress):
        self.scenario, self.loop = scenario, scenario.loop
        self.law = law = Law(scenario.controller)
        self.plant = scenario.make_plant()
        self.ref = ref = scenario.reference
        self.n = n = law.n
        t0, self.h, steps = scenario.experiment.grid(step, stop_time)
        self.t0 = t0
        self.t = t0 + self.h * np.arange(steps + 1)  # integer step count, t_k = t0 + k h
        x0 = np.asarray(scenario.x0, dtype=float)
        # The law's initial state from its generated C where it can be had, as the
        # controller FMUs compute it (the ME engine's start): numpy's exp, power and tanh
        # leave glibc's by a bit on some CPUs (AVX-512 kernels), which the law amplifies.

        init = fast_law(scenario.controller)
        with np.errstate(all="ignore"):
            s0 = (init or law).initial_state(x0, *ref.scalar(t0))
        self.y0 = np.concatenate((x0, s0))
        if not np.all(np.isfinite(self.y0)):
            raise SimulationError(
                f"scenario {scenario.name!r}: the controller's initial state is not finite for "
                f"x0 = {x0.tolist()} (the law's powers of the initial error overflow)"
            )
        self.rtol = rtol
        self.atol_v = np.full(self.y0.size, atol)
        self.atol_v[n : n + 2 * (n - 1)] = filter_atol
        self.method = method
        self.used, self.fallback = f"{method} (scipy solve_ivp)", None

        self.bar, self.on_time = _progress_bar(scenario.name, t0, self.t[-1], steps, progress)

    def _rhs(self, on_time=None):
        """solve_ivp's right-hand side: the law and the plant as the generated C where it
        can be had (made only on this path: CVODE's is the compiled loop), the signals
        of the samples numpy's, vectorized over them."""

        return closed_loop_rhs(
            fast_law(self.scenario.controller) or self.law,
            fast_plant(self.plant) or self.plant,
            self.ref,
            check=True,
            on_time=on_time,
            u_max=self.loop.u_max,
        )

    def _solve_ivp(self, t_eval, rhs=None):
        # imported here: scipy.integrate takes about 1 s to import, and the default
        # method (CVODE) does not need it
        from scipy.integrate import solve_ivp  # deferred: scipy, 379 ms at start-up

        with np.errstate(over="ignore", invalid="ignore"):
            return solve_ivp(
                self._rhs(self.on_time) if rhs is None else rhs,
                (t_eval[0], t_eval[-1]),
                self.y0,
                method=self.method,
                t_eval=t_eval,
                rtol=self.rtol,
                atol=self.atol_v,
            )

    def _sampled(self, t_eval, y) -> Trajectory:
        n = self.n
        x, s = y[:, :n], y[:, n:]
        xd, xd_dot = self.ref.evaluate(t_eval)
        u, _, signals = self.law.rhs(s, x, xd, xd_dot)  # the same law, over the samples
        return Trajectory(
            name=self.scenario.name,
            time=t_eval,
            x=x,
            xd=xd,
            xd_dot=xd_dot,
            u=self.loop.clip(u),
            signals=signals,
            engine="monolithic",
            method=self.used,
            fallback=self.fallback,
        )

    def _partial(self, t_fail) -> Trajectory | None:
        """The samples before ``t_fail``, integrated again (only on failure)."""
        t = self.t
        keep = min(int(np.ceil((t_fail - self.t0) / self.h)), t.size)  # samples t_k < t_fail
        if keep < 1:
            return None
        if keep == 1:
            return self._sampled(t[:1], self.y0[None, :])
        try:  # without the progress bar, which is closed
            sol = self._solve_ivp(t[:keep], self._rhs())
        except _NonFinite:
            return None
        if sol.status != 0 or sol.y.shape[1] != keep or not np.all(np.isfinite(sol.y)):
            return None
        with np.errstate(all="ignore"):
            return self._sampled(t[:keep], sol.y.T)

    def _cvode(self) -> Trajectory | None:
        """CVODE's run (:func:`_integrate`), or None after saying why solve_ivp's RK45
        runs instead."""
        sc = self.scenario
        with np.errstate(all="ignore"):
            Y, self.fallback = _integrate(sc, self.plant, self.t, self.y0, self.rtol, self.atol_v)
        if Y is not None:
            self.used = CVODE
            if self.bar is not None:
                self.bar.close()
            return self._sampled(self.t, Y)
        # solve_ivp's RK45: its result, or its diagnosis and partial result
        self.method, self.used = "RK45", "RK45 (scipy solve_ivp)"
        warnings.warn(
            f"scenario {sc.name!r}: the monolithic engine ran solve_ivp's RK45, "
            f"not CVODE: {self.fallback}",
            FallbackWarning,
            stacklevel=4,
        )
        return None

    def solve(self) -> Trajectory:
        if self.method == "cvode":
            done = self._cvode()
            if done is not None:
                return done
        name, t = self.scenario.name, self.t
        try:
            sol = self._solve_ivp(t)
        except _NonFinite as exc:
            raise SimulationError(
                f"scenario {name!r}: the closed-loop state became non-finite "
                f"at t = {exc.t:g} (the loop diverged)",
                partial=self._partial(exc.t),
            ) from None
        finally:
            if self.bar is not None:
                self.bar.close()
        if sol.status != 0 or sol.y.shape[1] != t.size:
            reached = sol.t[-1] if sol.t.size else self.t0
            raise SimulationError(
                f"scenario {name!r}: the monolithic integrator stopped at t = {reached:g}: "
                f"{sol.message}",
                partial=self._partial(reached),
            )
        y = sol.y.T
        if not np.all(np.isfinite(y)):
            bad = int(np.argmax(~np.all(np.isfinite(y), axis=1)))
            raise SimulationError(
                f"scenario {name!r}: the closed-loop state became non-finite at t = {t[bad]:g}",
                partial=self._sampled(t[:bad], y[:bad]) if bad >= 1 else None,
            )
        return self._sampled(t, y)

"""Batch path: the monolithic closed loop for many initial conditions in one call.

The closed loop of :func:`ftcf_fmu.engines.monolithic.closed_loop_rhs` (continuous-time
controller, no sampling of ``u``) is integrated with classical RK4 at a fixed step
for ``B`` initial plant states. Two implementations of the one loop:

- **compiled** (the default where CasADi and a C compiler are there): every run in C
  (``ftcf_batch_loop`` in ``ftcf_fmu/engines/c/batch_loop.c``) over the generated law and
  plant functions, the runs shared among ``threads`` (one per core by default);
- **numpy** (``compiled=False``, and the reference): every stage is one call of the
  law and the plant on arrays of shape ``(B, ...)`` (``Law.rhs`` broadcasts over batch
  axes).

``tests/test_batch.py`` checks that a batch equals its runs one by one (to rounding),
that the two implementations agree (to rounding, amplified by the law's sig^gamma
terms over the horizon) and the adaptive monolithic engine (to the stated accuracy).

What is kept: the samples every ``decimate`` steps of ``x``, ``u``, ``kappa``,
``phi`` and ``psi``, and, at every step, the last time each of ``|kappa_1|`` and
``|phi_1|`` was at or above each band (the settling times, at the full resolution).

The runs may also differ in the law's per-step and per-filter gains (``l1``,
``l2``, ``l3``, ``r1``, ``varsigma``, ``c1``, ``c2``, ``eta``, ``alpha1``,
``alpha2``): a list of parameter sets, one per run, is stacked into one law whose
gains have a batch axis (the numpy pass; the compiled loop takes each run's parameter
vector), so a study over gains is one call too.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ftcf_fmu.compiled.cache import law_values
from ftcf_fmu.core.law import Law
from ftcf_fmu.core.loop import rk4_step
from ftcf_fmu.core.params import PER_FILTER, PER_STEP, ControllerParams
from ftcf_fmu.engines.monolithic import closed_loop_rhs
from ftcf_fmu.errors import InputError, SimulationError
from ftcf_fmu.scenario import Scenario

__all__ = ["BatchResult", "simulate_batch"]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Decimated samples of a batch of runs (axis 0: sample, axis 1: run).

    ``settle_kappa1`` / ``settle_phi1`` (shape (B, len(bands))) are the settling times
    into each band measured from ``t0``: the step after the last one with ``|.| >= band``;
    ``inf`` if the run was still outside at the end.
    """

    time: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    u: np.ndarray
    kappa: np.ndarray
    phi: np.ndarray
    psi: np.ndarray
    bands: tuple[float, ...]
    #: shape (B, len(bands))
    settle_kappa1: np.ndarray
    settle_phi1: np.ndarray

    @property
    def error(self) -> np.ndarray:
        return self.x[..., 0] - self.xd[:, None]


_STACKED = PER_STEP + PER_FILTER + ("beta1", "beta2")
_SHARED = (
    "n",
    "epsilon",
    "gamma1",
    "gamma2",
    "width",
    "observers",
    "compensation",
    "input_gain",
    "u_max",
)


def stacked_law(params) -> Law:
    """One :class:`Law` for a list of parameter sets that differ only in their
    per-step / per-filter gains: those become arrays of shape (B, n) / (B, n - 1)."""
    params = list(params)
    if not params or not all(isinstance(p, ControllerParams) for p in params):
        raise InputError("controller must be a ControllerParams or a non-empty list of them")
    first = params[0]
    for i, p in enumerate(params[1:], start=1):
        for name in _SHARED:
            if getattr(p, name) != getattr(first, name):
                raise InputError(
                    f"controller[{i}].{name} = {getattr(p, name)!r} differs from "
                    f"controller[0].{name} = {getattr(first, name)!r}; a batch may differ in "
                    f"the gains {', '.join(PER_STEP + PER_FILTER)} only"
                )
        if not np.array_equal(p.centres, first.centres) or p.theta_hat0 != first.theta_hat0:
            raise InputError(f"controller[{i}] has other fuzzy centres or theta_hat0")
        if (p.observer_init, p.filter_init) != (first.observer_init, first.filter_init):
            raise InputError(f"controller[{i}] has another observer_init or filter_init")
    law = Law(first)
    for name in _STACKED:
        setattr(law, name, np.stack([getattr(p, name) for p in params]))
    return law


def simulate_batch(
    scenario: Scenario,
    x0s,
    *,
    controller=None,
    step: float | None = None,
    stop_time: float | None = None,
    decimate: int = 10,
    bands=None,
    compiled: bool = True,
    threads: int | None = None,
) -> BatchResult:
    """Integrate the closed loop of ``sc`` from every initial plant state in ``x0s``.

    Parameters
    ----------
    sc : Scenario
    x0s : array_like, shape (B, n)
        Initial plant states, one row per run.
    controller : ControllerParams or list of B ControllerParams, optional
        The law's parameters (default: the scenario's), one set for every run or
        one per run (see :func:`stacked_law`).
    step : float, optional
        RK4 step (default: the scenario's communication step).
    stop_time : float, optional
    decimate : int
        Keep every ``decimate``-th sample.
    bands : float or sequence of float, optional
        Bands of the settling times (default: :attr:`Scenario.band`, the claim's band or 0.01).
    compiled : bool
        Run the compiled loop where it is available (module docstring); ``False``: numpy.
    threads : int, optional
        Threads of the compiled loop (default: one per core this process may use).

    Raises
    ------
    InputError
        ``x0s`` has the wrong shape or is not finite, or ``step``/``decimate`` are bad.
    SimulationError
        A run's state became non-finite (the message names the run and the time).
    """
    sc = scenario
    params = sc.controller if controller is None else controller
    n = sc.n
    x0s = np.asarray(x0s, dtype=float)
    if x0s.ndim != 2 or x0s.shape[1] != n or x0s.shape[0] == 0:
        raise InputError(f"x0s has shape {x0s.shape}, expected (B, n) with B >= 1 and n = {n}")
    if isinstance(params, ControllerParams):
        law = Law(params)
    else:
        params = list(params)
        if len(params) != x0s.shape[0]:
            raise InputError(f"controller has {len(params)} parameter sets for {x0s.shape[0]} runs")
        law = stacked_law(params)
    if law.n != n:
        raise InputError(f"controller is for n = {law.n}, scenario {sc.name!r} has n = {n}")
    if not np.all(np.isfinite(x0s)):
        raise InputError("x0s has non-finite entries")
    if isinstance(decimate, bool) or not isinstance(decimate, int) or decimate < 1:
        raise InputError(f"decimate = {decimate!r} must be an integer >= 1")
    t0, h, steps = sc.experiment.grid(step, stop_time)
    if bands is None:
        bands = sc.band
    bands = tuple(float(b) for b in np.atleast_1d(bands))
    if not bands or not all(math.isfinite(b) and b > 0 for b in bands):
        raise InputError(f"bands = {bands!r} must be positive numbers")
    band_arr = np.array(bands)

    sc.require_continuous_loop("batch path", h)
    plant = sc.make_plant()
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        raise InputError(f"threads = {threads!r} must be an integer >= 1")
    if compiled:
        res = _compiled(sc, params, plant, x0s, t0, h, steps, decimate, band_arr, threads)
        if res is not None:
            return res
    return _numpy_pass(sc, law, plant, x0s, t0, h, steps, decimate, band_arr)


def _numpy_pass(sc, law, plant, x0s, t0, h, steps, decimate, band_arr) -> BatchResult:
    """The batch as one numpy pass: every RK4 stage is one call of the law and the plant
    on arrays of shape (B, ...)."""
    n, ref, bands = sc.n, sc.reference, tuple(band_arr.tolist())
    f = closed_loop_rhs(law, plant, ref, u_max=sc.loop.u_max)
    B = x0s.shape[0]
    y = np.concatenate((x0s, law.initial_state(x0s, *ref.scalar(t0))), axis=1)

    keep = steps // decimate + 1
    T = np.empty(keep)
    X = np.empty((keep, B, n))
    XD = np.empty(keep)
    U = np.empty((keep, B))
    K = np.empty((keep, B, n))
    P = np.empty((keep, B, n))
    S = np.empty((keep, B, n))
    last_k = np.full((B, len(bands)), -1)
    last_p = np.full((B, len(bands)), -1)
    j = 0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps + 1):
            t = t0 + k * h  # integer step count
            xd, xdd = ref.scalar(t)
            x = y[:, :n]
            u, _, sig = law.rhs(y[:, n:], x, xd, xdd)
            u = sc.loop.clip(u)
            last_k[np.abs(sig.kappa[:, :1]) >= band_arr] = k
            last_p[np.abs(sig.phi[:, :1]) >= band_arr] = k
            if k % decimate == 0:
                T[j], X[j], XD[j], U[j] = t, x, xd, u
                K[j], P[j], S[j] = sig.kappa, sig.phi, sig.psi
                j += 1
            if k == steps:
                break
            y = rk4_step(f, t, y, h)
            if not np.all(np.isfinite(y)):
                bad = int(np.argmax(~np.all(np.isfinite(y), axis=1)))
                raise SimulationError(
                    f"scenario {sc.name!r}, batch run {bad} (x0 = {x0s[bad].tolist()}): "
                    f"the state became non-finite at t = {t + h:g}"
                )

    return BatchResult(
        time=T[:j],
        x=X[:j],
        xd=XD[:j],
        u=U[:j],
        kappa=K[:j],
        phi=P[:j],
        psi=S[:j],
        bands=bands,
        settle_kappa1=_settle(last_k, h, steps),
        settle_phi1=_settle(last_p, h, steps),
    )


def _settle(last, h: float, steps: int) -> np.ndarray:
    out = np.where(last < 0, 0.0, (last + 1) * h)
    return np.where(last == steps, math.inf, out)


def _compiled(sc, params, plant, x0s, t0, h, steps, decimate, band_arr, threads):
    """The batch on the compiled loop, or None where it is not available (numpy runs)."""
    from ftcf_fmu.engines.loops import (  # deferred: 4 ms at start-up
        closed_loop,
        loop_values,
        sampled_loop,
    )

    first = params if isinstance(params, ControllerParams) else params[0]
    u_max = sc.loop.u_max
    loop = closed_loop(plant, first, sc.reference.kind, u_max is not None)
    driver = sampled_loop()
    if loop is None or driver is None:
        return None
    if isinstance(params, ControllerParams):
        law_p = law_values(params)
    else:
        law_p = np.stack([law_values(p) for p in params])
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    r = driver.batch(
        loop,
        law_p=law_p,
        p=loop_values(plant, sc.reference, u_max),
        t0=t0,
        h=h,
        steps=steps,
        x0s=x0s,
        decimate=decimate,
        bands=band_arr,
        threads=threads,
    )
    failed = np.flatnonzero(r["fail"] >= 0)
    if failed.size:  # the earliest, as the numpy pass reports it
        bad = int(failed[np.argmin(r["fail"][failed])])
        t_bad = t0 + (r["fail"][bad] + 1) * h
        raise SimulationError(
            f"scenario {sc.name!r}, batch run {bad} (x0 = {x0s[bad].tolist()}): "
            f"the state became non-finite at t = {t_bad:g}"
        )
    return BatchResult(
        time=r["time"],
        x=r["x"],
        xd=r["xd"],
        u=r["u"],
        kappa=r["kappa"],
        phi=r["phi"],
        psi=r["psi"],
        bands=tuple(band_arr.tolist()),
        settle_kappa1=_settle(r["last_k"], h, steps),
        settle_phi1=_settle(r["last_p"], h, steps),
    )

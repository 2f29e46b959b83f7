"""One tuning method for every controller.

The question a control engineer asks is "is the law good?", not "are the paper's gains
good?": every controller gets its gains from the same optimiser, the same cost and the
same budget.

Cost. Over a set of scenarios (the paper's cases, say), the mean of ``IAE_s /
IAE_ref_s``, the IAE of ``|x1 - xd|`` relative to the paper's law at the paper's gains
on the same scenario (so every case weighs the same). Budget: on every scenario the
peak ``|u|`` and the total variation of ``u`` (its chattering) may not exceed the paper
law's, which is what the paper's own gains spend. A candidate over the budget costs
``PENALTY`` plus its relative excess (so the optimiser still sees which way is in); one
that diverges costs ``DIVERGED``.

Optimiser. :func:`scipy.optimize.differential_evolution`: maintained, global (the cost
has plateaus and kinks: the budget, divergence), needs no gradient, takes box bounds
and a seed (the result is reproducible: the same seed, the same gains), on the base-10
logarithm of each gain. The runs are the in-process sampled engine
(:mod:`ftcf_fmu.engines.sampled`, the co-simulation's semantics, the law's compiled C), the
one engine that runs every controller.

Search boxes (:data:`SEARCH`) stay within the stability conditions: the law's
``l_{m,1} > 1`` (docs/law.md §3: the paper's 0.15 breaks it), ``l_{m,2}, l_{m,3} > 0``,
positive filter, adaptation and observer gains; the finite-time law (74) is the same
with ``l_{m,3} = 0``; PID ``kp, ki, kd > 0``; ADRC ``w_cl, k_eso, b0 > 0``. The result
says which gains ended within 1 % (in log) of a bound of their box.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ftcf_fmu import metrics
from ftcf_fmu.errors import ConditionWarning, ScenarioError, SimulationError
from ftcf_fmu.scenario import Scenario

__all__ = ["SEARCH", "FairTuning", "fair_tune", "fair_tune_files", "reference_figures"]

#: log10 search boxes of the tuned gains, per controller (a gain applies to every step
#: m of the law, or to every filter).
SEARCH: dict[str, dict[str, tuple[float, float]]] = {
    "paper": {"l1": (1.01, 20.0), "l2": (0.1, 50.0), "l3": (0.1, 50.0), "c1": (1.0, 200.0),
              "c2": (1.0, 2000.0), "r1": (0.01, 5.0), "varsigma": (0.05, 50.0)},
    "finite_time": {"l1": (1.01, 20.0), "l2": (0.1, 50.0), "c1": (1.0, 200.0),
                    "c2": (1.0, 2000.0), "r1": (0.01, 5.0), "varsigma": (0.05, 50.0)},
    "pid": {"kp": (0.1, 5000.0), "ki": (0.01, 50000.0), "kd": (0.01, 500.0)},
    "adrc": {"w_cl": (0.1, 200.0), "k_eso": (1.0, 20.0), "b0": (0.2, 5.0)},
}  # fmt: skip
PENALTY = 1e3
DIVERGED = 1e6


@dataclass(frozen=True)
class FairTuning:
    """The result of :func:`fair_tune`."""

    kind: str
    values: dict[str, float]
    cost: float
    #: per scenario: IAE, peak |u|, TV(u) of the tuned controller and of the reference
    per_scenario: dict[str, dict[str, float]]
    at_bound: tuple[str, ...]
    evaluations: int
    seed: int
    within_budget: bool


def reference_figures(scenarios, *, stop_time=None) -> dict[str, dict[str, float]]:
    """IAE, peak |u| and TV(u) of the paper's law at the paper's gains, per scenario:
    the cost's normalisation and the budget."""
    from ftcf_fmu.engines.sampled import simulate_sampled

    out = {}
    for sc in scenarios:
        tr = simulate_sampled(sc, stop_time=stop_time)
        out[sc.name] = _figures(tr)
    return out


def _figures(tr) -> dict[str, float]:
    return {
        "iae": metrics.iae(tr.time, tr.error),
        "peak_u": metrics.peak(tr.u),
        "tv_u": metrics.total_variation(tr.u),
    }


def _controller(kind: str, sc: Scenario, values: dict[str, float]):
    from ftcf_fmu.baselines import AdrcParams, PidParams

    if kind in ("paper", "finite_time"):
        n = sc.n
        per_step = {k: [values[k]] * n for k in ("l1", "l2", "l3", "r1", "varsigma") if k in values}
        per_filter = {k: [values[k]] * (n - 1) for k in ("c1", "c2") if k in values}
        if kind == "finite_time":
            per_step["l3"] = [0.0] * n
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditionWarning)
            return sc.controller.replace(**per_step, **per_filter)
    if kind == "pid":
        return PidParams(kp=values["kp"], ki=values["ki"], kd=values["kd"])
    return AdrcParams(b0=values["b0"], w_cl=values["w_cl"], k_eso=values["k_eso"])


def fair_tune(
    kind: str,
    scenarios,
    *,
    seed: int = 1,
    maxiter: int = 30,
    popsize: int = 8,
    stop_time: float | None = None,
    reference: dict | None = None,
) -> FairTuning:
    """Tune controller ``kind`` (a key of :data:`SEARCH`) on ``scenarios`` by the one
    method of the module docstring; returns the gains, the cost and the figures.

    ``stop_time`` shortens every run (tests); ``reference`` is
    :func:`reference_figures` when it was computed already.
    """
    from scipy.optimize import differential_evolution

    from ftcf_fmu.engines.sampled import simulate_sampled
    from ftcf_fmu.studies.compare import sampled_controller

    if kind not in SEARCH:
        raise ScenarioError(f"controller {kind!r} is not one of {', '.join(SEARCH)}")
    scenarios = list(scenarios)
    if kind == "adrc" and any(sc.n != 2 for sc in scenarios):
        raise ScenarioError(
            "the adrc baseline is for plants of order n = 2 (pyadrc implements first- and "
            "second-order ADRC only)"
        )
    ref = reference or reference_figures(scenarios, stop_time=stop_time)
    names = list(SEARCH[kind])
    bounds = [(math.log10(lo), math.log10(hi)) for lo, hi in SEARCH[kind].values()]
    count = [0]

    def run(values):
        per = {}
        for sc in scenarios:
            ctrl = sampled_controller(_controller(kind, sc, values), sc.n)
            limit = 10 * ref[sc.name]["peak_u"]  # far over the budget: stop early
            tr = simulate_sampled(sc, ctrl, stop_time=stop_time, u_limit=limit)
            per[sc.name] = _figures(tr)
        return per

    def cost(z) -> float:
        count[0] += 1
        values = {k: float(10.0**v) for k, v in zip(names, z, strict=True)}
        try:
            per = run(values)
        except (SimulationError, ValueError, ArithmeticError):
            return DIVERGED
        return _cost(per, ref)

    res = differential_evolution(
        cost, bounds, seed=seed, maxiter=maxiter, popsize=popsize, polish=False, tol=1e-6,
        init="sobol" if popsize * len(names) >= 4 else "latinhypercube",
    )  # fmt: skip
    values = {k: float(f"{10.0**v:.6g}") for k, v in zip(names, res.x, strict=True)}
    per = run(values)
    per_out = {s: {**per[s], **{f"ref_{k}": v for k, v in ref[s].items()}} for s in per}
    at = tuple(k for k, v, (lo, hi) in zip(names, res.x, bounds, strict=True)
               if min(v - lo, hi - v) < 0.01 * (hi - lo))  # fmt: skip
    within = all(per[s]["peak_u"] <= ref[s]["peak_u"] * (1 + 1e-9)
                 and per[s]["tv_u"] <= ref[s]["tv_u"] * (1 + 1e-9) for s in per)  # fmt: skip
    return FairTuning(kind, values, _cost(per, ref), per_out, at, count[0], seed, within)


def _cost(per: dict, ref: dict) -> float:
    excess = 0.0
    for s, f in per.items():
        excess += max(0.0, f["peak_u"] / ref[s]["peak_u"] - 1.0)
        excess += max(0.0, f["tv_u"] / ref[s]["tv_u"] - 1.0)
    iae = float(np.mean([f["iae"] / ref[s]["iae"] for s, f in per.items()]))
    if not math.isfinite(iae):
        return DIVERGED
    return PENALTY + excess if excess > 0 else iae


def _tune_files(kind, paths, kwargs) -> FairTuning:
    """:func:`fair_tune` on the scenario files ``paths`` (a worker process's task)."""
    import warnings

    from ftcf_fmu.errors import ConditionWarning
    from ftcf_fmu.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConditionWarning)
        scenarios = [load_scenario(p) for p in paths]
        return fair_tune(kind, scenarios, **kwargs)


def fair_tune_files(kinds, paths, *, workers: int = 1, **kwargs):
    """:func:`fair_tune` of each controller of ``kinds`` on the scenario files ``paths``,
    yielding ``(kind, FairTuning)`` in the order of ``kinds``; with ``workers > 1`` the
    controllers are tuned in that many processes at once (each tuning is the same
    seeded computation, so the results are those of one process, to the bit)."""
    kinds, paths = list(kinds), [str(p) for p in paths]
    if workers <= 1 or len(kinds) <= 1:
        for kind in kinds:
            yield kind, _tune_files(kind, paths, kwargs)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")  # nothing inherited: loaded FMUs, threads
    with ProcessPoolExecutor(max_workers=min(workers, len(kinds)), mp_context=ctx) as pool:
        futures = [pool.submit(_tune_files, kind, paths, kwargs) for kind in kinds]
        for kind, f in zip(kinds, futures, strict=True):
            yield kind, f.result()
